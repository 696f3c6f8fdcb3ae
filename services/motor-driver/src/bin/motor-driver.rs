//! `motor-driver`: motor requests into MotorCommand frames, MotorState frames into MotorStatus.

fn main() -> std::process::ExitCode {
    rig_motor_driver::process::main()
}
