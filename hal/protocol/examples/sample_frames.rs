//! Prints one frame of every message as candump -L lines, for a cross-check with other DBC
//! tools: `cargo run -q -p rig-protocol --example sample_frames | cantools decode rig-config/dbc/rig.dbc`

use rig_protocol::*;

fn main() {
    let msgs: [Message; 12] = [
        EStop {
            source: Node::Host,
            reason: EStopReason::OperatorButton,
            detail: 0,
        }
        .into(),
        EStop {
            source: Node::Motor,
            reason: EStopReason::Overcurrent,
            detail: 2,
        }
        .into(),
        EStop {
            source: Node::Steering,
            reason: EStopReason::SensorFault,
            detail: 3,
        }
        .into(),
        EStop {
            source: Node::Grip,
            reason: EStopReason::Test,
            detail: 4,
        }
        .into(),
        MotorState {
            mode: MotorMode::Duty,
            applied_duty: -0.3333,
            current_a: 12.34,
            bus_voltage_v: 24.25,
            faults: MotorFaults {
                crc_error_seen: true,
                ..Default::default()
            },
        }
        .into(),
        SteeringState {
            encoder_count: -123_456,
            torque_nm: 0.5,
            status: SteeringStatus {
                not_homed: true,
                ..Default::default()
            },
        }
        .into(),
        GripForce {
            raw_count: 1_234_567,
            force_n: 42.1234,
            status: GripStatus::default(),
        }
        .into(),
        MotorCommand {
            mode: MotorMode::Duty,
            duty: 0.9,
        }
        .into(),
        Heartbeat {
            node: Node::Host,
            state: NmtState::Operational,
            uptime_ms: 123_456,
            error_count: 0,
        }
        .into(),
        Heartbeat {
            node: Node::Motor,
            state: NmtState::PreOperational,
            uptime_ms: 1,
            error_count: 2,
        }
        .into(),
        Heartbeat {
            node: Node::Steering,
            state: NmtState::Boot,
            uptime_ms: 0,
            error_count: 0,
        }
        .into(),
        Heartbeat {
            node: Node::Grip,
            state: NmtState::Stopped,
            uptime_ms: 99,
            error_count: 65_535,
        }
        .into(),
    ];
    for (i, m) in msgs.iter().enumerate() {
        let f = m.encode(AliveCounter::wrapping(i as u8));
        let hex: String = f.payload().iter().map(|b| format!("{b:02X}")).collect();
        println!("(1700000000.{:06}) vcan0 {:03X}#{hex}", i, f.raw_id());
    }
}
