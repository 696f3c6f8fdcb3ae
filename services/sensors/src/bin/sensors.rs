//! `sensors`: SteeringState and GripForce CAN frames into the SensorSample topic.

fn main() -> std::process::ExitCode {
    rig_sensors::process::main()
}
