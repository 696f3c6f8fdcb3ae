fn main() -> std::process::ExitCode {
    rig_recorder::process::main()
}
