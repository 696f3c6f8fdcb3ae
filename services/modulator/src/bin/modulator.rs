//! `modulator`: the automation's impedance gains Z_A and intent θ_A for the 1 kHz loop.

fn main() -> std::process::ExitCode {
    rig_modulator::process::main()
}
