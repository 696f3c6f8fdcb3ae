//! `plant`: the rig's 1 kHz loop (estimator, impedance law, vehicle model).

fn main() -> std::process::ExitCode {
    rig_plant::process::main()
}
