//! `rig`, the rig's supervisor; see [`rig_supervisor`].

fn main() -> std::process::ExitCode {
    rig_supervisor::main()
}
