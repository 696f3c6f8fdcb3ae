//! Prints the worst-case bus load of the protocol: `cargo run -p rig-protocol --example busload`.
//!
//! Frame length with worst-case bit stuffing, 11-bit id, `n` data bytes: `55 + 10 n` bits
//! (including the 3-bit interframe space). Load = Σ bits × rate / bit rate.

use rig_protocol::{MESSAGES, SendType};

fn main() {
    let rates = [1_000_000.0, 500_000.0];
    println!("| message | id | DLC | bits | rate (Hz) | bit/s | 1 Mbit/s | 500 kbit/s |");
    println!("|---|---|---|---|---|---|---|---|");
    let (mut normal, mut estops) = (0.0, 0.0);
    for m in &MESSAGES {
        let bps = m.worst_case_bits_per_s();
        match m.send_type {
            SendType::Cyclic => normal += bps,
            SendType::IfActive => estops += bps,
        }
        println!(
            "| {}{} | 0x{:03X} | {} | {} | {} | {} | {:.2} % | {:.2} % |",
            m.name,
            if m.send_type == SendType::IfActive {
                " (while active)"
            } else {
                ""
            },
            m.id,
            m.dlc,
            m.worst_case_bits(),
            1e6 / f64::from(m.cycle_us),
            bps,
            100.0 * bps / rates[0],
            100.0 * bps / rates[1],
        );
    }
    for (label, bps) in [
        ("total, no e-stop active", normal),
        ("total, all four e-stops active", normal + estops),
    ] {
        println!(
            "| **{label}** | | | | | {bps} | {:.2} % | {:.2} % |",
            100.0 * bps / rates[0],
            100.0 * bps / rates[1]
        );
    }
}
