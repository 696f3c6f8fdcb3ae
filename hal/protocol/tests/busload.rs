//! Pins the bus-load numbers quoted in docs/can-protocol.md (printed by
//! `cargo run -p rig-protocol --example busload`).

use rig_protocol::{MESSAGES, SendType, spec::worst_case_frame_bits};

#[test]
fn worst_case_bus_load() {
    assert_eq!(worst_case_frame_bits(8), 135);
    assert_eq!(worst_case_frame_bits(4), 95);
    let sum = |f: fn(SendType) -> bool| -> f64 {
        MESSAGES
            .iter()
            .filter(|m| f(m.send_type))
            .map(|m| m.worst_case_bits_per_s())
            .sum()
    };
    let normal = sum(|s| s == SendType::Cyclic);
    let all = normal + sum(|s| s == SendType::IfActive);
    assert!((normal - 380_800.0).abs() < 1e-6, "{normal}");
    assert!((all - 418_800.0).abs() < 1e-6, "{all}");
    // Under 50 % at 1 Mbit/s even with every e-stop repeating; 500 kbit/s is too tight.
    assert!(all / 1e6 < 0.5);
    assert!(normal / 5e5 > 0.7);
}
