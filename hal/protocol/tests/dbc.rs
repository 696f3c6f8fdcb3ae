//! The codecs against the DBC: the message table, and round trips in both directions through a
//! generic DBC signal codec built on can-dbc's parse of `rig-config/dbc/rig.dbc`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use can_dbc::{AttributeValue, ByteOrder, Comment, MessageId};
use common::*;
use proptest::prelude::*;
use rig_protocol::{
    AliveCounter, EStop, EStopReason, GripForce, GripStatus, Heartbeat, MESSAGES, Message,
    MessageKind, MotorCommand, MotorFaults, MotorMode, MotorState, NmtState, Node, SendType,
    SteeringState, SteeringStatus, decode_any,
};

fn attr_int(v: Option<&AttributeValue>) -> Option<i64> {
    match v? {
        AttributeValue::Uint(u) => Some(*u as i64),
        AttributeValue::Int(i) => Some(*i),
        AttributeValue::Double(d) => Some(*d as i64),
        AttributeValue::String(_) => None,
    }
}

#[test]
fn table_matches_dbc() {
    let dbc = dbc();
    assert_eq!(
        dbc.messages.len(),
        MESSAGES.len(),
        "same number of messages"
    );
    let nodes: Vec<&str> = dbc.nodes.iter().map(|n| n.0.as_str()).collect();
    assert_eq!(nodes, ["HOST", "MOTOR", "STEERING", "GRIP"]);
    for spec in &MESSAGES {
        let m = dbc_message(dbc, spec.id);
        let id = MessageId::Standard(spec.id);
        assert_eq!(m.name, spec.name, "{:#x}", spec.id);
        assert_eq!(m.size, u64::from(spec.dlc), "{} dlc", spec.name);
        assert!(m.size <= 8, "{}: classic CAN", spec.name);
        assert_eq!(
            m.transmitter.as_deref(),
            Some(spec.sender.dbc_name()),
            "{} sender",
            spec.name
        );
        assert_eq!(
            attr_int(dbc.resolved_message_attribute(id, "GenMsgCycleTime")),
            Some(i64::from(spec.cycle_ms_ceil())),
            "{} GenMsgCycleTime",
            spec.name
        );
        assert_eq!(
            attr_int(dbc.resolved_message_attribute(id, "RigCycleTimeUs")),
            Some(i64::from(spec.cycle_us)),
            "{} RigCycleTimeUs",
            spec.name
        );
        // GenMsgSendType is ENUM "Cyclic","IfActive": the value is the index.
        let send_type = attr_int(dbc.message_attribute(id, "GenMsgSendType"));
        let expected = match spec.send_type {
            SendType::Cyclic => 0,
            SendType::IfActive => 1,
        };
        assert_eq!(send_type, Some(expected), "{} GenMsgSendType", spec.name);
        let crc = m.signals.iter().find(|s| s.name == "Crc");
        let ctr = m.signals.iter().find(|s| s.name == "Counter");
        if spec.e2e {
            let (crc, ctr) = (crc.expect("Crc"), ctr.expect("Counter"));
            assert_eq!(
                (crc.start_bit, crc.size),
                (0, 8),
                "{} Crc at byte 0",
                spec.name
            );
            assert_eq!(
                (ctr.start_bit, ctr.size),
                (8, 4),
                "{} Counter at byte 1 low nibble",
                spec.name
            );
            assert_eq!(num(&ctr.max), 14.0);
        } else {
            assert!(
                crc.is_none() && ctr.is_none(),
                "{} is not protected",
                spec.name
            );
        }
        assert!(
            dbc.message_comment(id).is_some_and(|c| !c.is_empty()),
            "{} comment",
            spec.name
        );
        match spec.kind {
            MessageKind::EStop(n) => assert_eq!(spec.id, u16::from(n.node_id())),
            MessageKind::Heartbeat(n) => assert_eq!(spec.id, 0x700 + u16::from(n.node_id())),
            _ => {}
        }
    }
    // Ids sorted = priority order, unique, 11-bit; the e-stops win arbitration against all.
    let ids: Vec<u16> = MESSAGES.iter().map(|m| m.id).collect();
    assert!(ids.windows(2).all(|w| w[0] < w[1]) && ids.iter().all(|&i| i <= 0x7FF));
    let protected: Vec<u16> = MESSAGES.iter().filter(|m| m.e2e).map(|m| m.id).collect();
    assert_eq!(protected, rig_protocol::spec::E2E_DATA_IDS);
}

#[test]
fn every_signal_documented_and_fits() {
    let dbc = dbc();
    let enum_tables = ["NmtState", "MotorMode", "EStopReason", "Flag"];
    let tables: Vec<&str> = dbc.value_tables.iter().map(|t| t.name.as_str()).collect();
    assert_eq!(tables, enum_tables);
    for m in &dbc.messages {
        let mut used = 0u64;
        for s in &m.signals {
            assert_eq!(
                s.byte_order,
                ByteOrder::LittleEndian,
                "{}.{}: Intel byte order",
                m.name,
                s.name
            );
            assert!(
                s.start_bit + s.size <= m.size * 8,
                "{}.{} fits the DLC",
                m.name,
                s.name
            );
            let mask = if s.size == 64 {
                u64::MAX
            } else {
                ((1u64 << s.size) - 1) << s.start_bit
            };
            assert_eq!(used & mask, 0, "{}.{} overlaps", m.name, s.name);
            used |= mask;
            assert!(!s.unit.is_empty(), "{}.{} has a unit", m.name, s.name);
            assert!(
                dbc.signal_comment(m.id, &s.name)
                    .is_some_and(|c| !c.is_empty()),
                "{}.{} has a comment",
                m.name,
                s.name
            );
            let is_enum = s.size == 1 || ["Mode", "Reason", "State"].contains(&s.name.as_str());
            assert_eq!(
                dbc.value_descriptions_for_signal(m.id, &s.name).is_some(),
                is_enum,
                "{}.{} value table",
                m.name,
                s.name
            );
        }
    }
    assert!(
        dbc.comments
            .iter()
            .any(|c| matches!(c, Comment::Plain { .. }))
    );
}

#[test]
fn dbc_agrees_with_rig_config_presets() {
    let dbc = dbc();
    let sig = |id: u16, name: &str| {
        dbc.signal_by_name(MessageId::Standard(id), name)
            .unwrap()
            .clone()
    };
    use rig_protocol::spec::*;
    for preset in rig_config::presets::names() {
        let cfg = rig_config::RigConfig::preset(preset).unwrap();
        let (s, n, m) = (&cfg.sensors, &cfg.nodes, &cfg.motor);
        assert_eq!(
            (n.fast_cycle_s * 1e6).round() as u32,
            FAST_CYCLE_US,
            "{preset}"
        );
        assert_eq!(
            (n.heartbeat_cycle_s * 1e6).round() as u32,
            HEARTBEAT_CYCLE_US,
            "{preset}"
        );
        assert_eq!(
            (1e6 / s.grip_rate_hz).round() as u32,
            GRIP_CYCLE_US,
            "{preset}"
        );
        let torque = sig(ids::STEERING_STATE, "Torque");
        assert!(
            (torque.factor - s.torque_resolution_nm).abs() < 1e-12,
            "{preset}: torque LSB"
        );
        assert!(
            num(&torque.max) >= s.torque_range_nm,
            "{preset}: torque range fits"
        );
        assert_eq!(
            sig(ids::GRIP_FORCE, "RawCount").size,
            s.grip_adc_bits,
            "{preset}"
        );
        assert!(
            num(&sig(ids::GRIP_FORCE, "Force").max) >= 1.5 * s.grip_capacity_n,
            "{preset}"
        );
        assert!(
            num(&sig(ids::MOTOR_STATE, "BusVoltage").max) >= m.supply_voltage_v,
            "{preset}"
        );
        assert!(
            num(&sig(ids::MOTOR_STATE, "Current").max) >= 2.0 * m.current_limit_a,
            "{preset}"
        );
        assert!(
            n.motor_duty_limit <= num(&sig(ids::MOTOR_COMMAND, "Duty").max),
            "{preset}"
        );
        let cpr = s.encoder_pulses_per_rev * s.encoder_edges_per_pulse;
        assert_eq!(cpr, 16384, "{preset}: 4096 PPR x4");
    }
}

// ---------------------------------------------------------------------------------------------
// Round trips.

/// Codec -> bytes -> generic DBC decoder: every signal within half an LSB, CRC and counter
/// as documented.
fn check_codec_to_dbc(msg: &Message, counter: AliveCounter) {
    let dbc = dbc();
    let frame = msg.encode(counter);
    let spec = msg.spec();
    assert_eq!(frame.raw_id(), spec.id);
    assert_eq!(usize::from(frame.dlc), frame.payload().len());
    let m = dbc_message(dbc, spec.id);
    let data = frame.payload();
    for (name, phys) in physical(msg) {
        let s = m
            .signals
            .iter()
            .find(|s| s.name == name)
            .unwrap_or_else(|| panic!("{} has {name}", m.name));
        let got = decode_signal(s, data);
        assert!(
            (got - phys).abs() <= s.factor / 2.0 + 1e-9,
            "{}.{name}: codec {phys} -> DBC {got} (LSB {})",
            m.name,
            s.factor
        );
    }
    if spec.e2e {
        let crc = m.signals.iter().find(|s| s.name == "Crc").unwrap();
        let ctr = m.signals.iter().find(|s| s.name == "Counter").unwrap();
        assert_eq!(decode_signal(ctr, data), f64::from(counter.value()));
        assert_eq!(
            decode_signal(crc, data),
            f64::from(e2e_crc_ref(spec.id, data))
        );
    }
    // And the codec reads back its own frame.
    let (back, c) = decode_any(frame.id, data).unwrap();
    assert_eq!(c, spec.e2e.then_some(counter));
    let (a, b) = (physical(msg), physical(&back));
    for ((n, x), (_, y)) in a.iter().zip(&b) {
        let lsb = m.signals.iter().find(|s| s.name == *n).unwrap().factor;
        assert!(
            (x - y).abs() <= lsb / 2.0 + 1e-9,
            "{}.{n}: {x} -> {y}",
            m.name
        );
    }
}

/// Generic DBC encoder -> bytes -> codec: each signal's value picked from `seeds` (value
/// tables for enums, uniform over [min, max] otherwise), CRC computed as documented.
fn check_dbc_to_codec(index: usize, seeds: &[u64]) {
    let dbc = dbc();
    let spec = &MESSAGES[index % MESSAGES.len()];
    let m = dbc_message(dbc, spec.id);
    let mut data = vec![0u8; spec.dlc as usize];
    let mut expected = Vec::new();
    for (i, s) in m.signals.iter().enumerate() {
        if s.name == "Crc" {
            continue;
        }
        let seed = seeds[i % seeds.len()];
        let phys = if let Some(vd) = dbc.value_descriptions_for_signal(m.id, &s.name) {
            vd[(seed % vd.len() as u64) as usize].id as f64
        } else {
            let (lo, hi) = (num(&s.min), num(&s.max));
            let v = lo + (seed as f64 / u64::MAX as f64) * (hi - lo);
            // Quantise as the DBC encoder will, staying inside [min, max].
            let q = ((v - s.offset) / s.factor).round() * s.factor + s.offset;
            q.clamp(lo, hi)
        };
        encode_signal(s, &mut data, phys);
        expected.push((s.name.clone(), phys, s.factor));
    }
    if spec.e2e {
        data[0] = e2e_crc_ref(spec.id, &data);
    }
    let (msg, counter) = decode_any(embedded_can::StandardId::new(spec.id).unwrap(), &data)
        .unwrap_or_else(|e| panic!("{}: {e} for {data:02x?}", m.name));
    assert_eq!(msg.spec().id, spec.id);
    let got = physical(&msg);
    for (name, phys, lsb) in &expected {
        if name == "Counter" {
            assert_eq!(counter.map(|c| f64::from(c.value())), Some(*phys));
            continue;
        }
        let (_, v) = got
            .iter()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("{name}"));
        assert!(
            (v - phys).abs() <= lsb / 2.0 + 1e-9,
            "{}.{name}: DBC {phys} -> codec {v}",
            m.name
        );
    }
    assert_eq!(
        got.len() + if spec.e2e { 2 } else { 0 },
        m.signals.len(),
        "{}: all signals mapped",
        m.name
    );
    // Re-encoding the decoded message gives back the DBC's bytes.
    assert_eq!(
        msg.encode(counter.unwrap_or_default()).payload(),
        &data[..],
        "{}",
        m.name
    );
}

fn samples() -> Vec<Message> {
    vec![
        EStop {
            source: Node::Host,
            reason: EStopReason::OperatorButton,
            detail: 0,
        }
        .into(),
        EStop {
            source: Node::Motor,
            reason: EStopReason::Overcurrent,
            detail: 7,
        }
        .into(),
        EStop {
            source: Node::Steering,
            reason: EStopReason::SensorFault,
            detail: 1,
        }
        .into(),
        EStop {
            source: Node::Grip,
            reason: EStopReason::Test,
            detail: 255,
        }
        .into(),
        MotorState {
            mode: MotorMode::Duty,
            applied_duty: -0.3333,
            current_a: 12.34,
            bus_voltage_v: 24.25,
            faults: MotorFaults {
                crc_error_seen: true,
                bridge_fault: true,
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
            raw_count: -8_388_608,
            force_n: 42.1234,
            status: GripStatus {
                not_tared: true,
                ..Default::default()
            },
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
            uptime_ms: 123_456_789,
            error_count: 3,
        }
        .into(),
        Heartbeat {
            node: Node::Motor,
            state: NmtState::PreOperational,
            uptime_ms: 0,
            error_count: 0,
        }
        .into(),
        Heartbeat {
            node: Node::Steering,
            state: NmtState::Boot,
            uptime_ms: u32::MAX,
            error_count: u16::MAX,
        }
        .into(),
        Heartbeat {
            node: Node::Grip,
            state: NmtState::Stopped,
            uptime_ms: 1,
            error_count: 1,
        }
        .into(),
    ]
}

#[test]
fn every_message_codec_to_dbc() {
    let s = samples();
    let ids: Vec<u16> = s.iter().map(|m| m.spec().id).collect();
    assert_eq!(
        ids,
        MESSAGES.iter().map(|m| m.id).collect::<Vec<_>>(),
        "one sample per message"
    );
    for (i, m) in s.iter().enumerate() {
        check_codec_to_dbc(m, AliveCounter::wrapping(i as u8 * 3));
    }
}

#[test]
fn every_message_dbc_to_codec() {
    for i in 0..MESSAGES.len() {
        check_dbc_to_codec(i, &[0, u64::MAX, u64::MAX / 2, 12345, 1 << 63]);
    }
}

#[test]
fn rounding_is_to_nearest_not_truncation() {
    // can.md's dbc-codegen trap: 0.5 N·m at 0.002 must be raw 250, never 249.
    let f = SteeringState {
        torque_nm: 0.5,
        ..Default::default()
    }
    .encode(AliveCounter::ZERO);
    assert_eq!(i16::from_le_bytes([f.data[6], f.data[7]]), 250);
    for (phys, raw) in [
        (0.0029, 1),
        (0.0031, 2),
        (-0.0031, -2),
        (0.001, 1),
        (-0.001, -1),
        (49.999, 25_000),
    ] {
        let f = SteeringState {
            torque_nm: phys,
            ..Default::default()
        }
        .encode(AliveCounter::ZERO);
        assert_eq!(
            i16::from_le_bytes([f.data[6], f.data[7]]),
            raw,
            "{phys} N·m"
        );
    }
    for (phys, raw) in [
        (0.12345, 1235),
        (-0.12344, -1234),
        (0.3, 3000),
        (0.00005, 1),
    ] {
        let f = MotorCommand {
            mode: MotorMode::Duty,
            duty: phys,
        }
        .encode(AliveCounter::ZERO);
        assert_eq!(
            i16::from_le_bytes([f.data[2], f.data[3]]),
            raw,
            "duty {phys}"
        );
    }
}

#[test]
fn encoding_saturates() {
    let duty = |d: f64| {
        let f = MotorCommand {
            mode: MotorMode::Duty,
            duty: d,
        }
        .encode(AliveCounter::ZERO);
        MotorCommand::decode(f.id, f.payload()).unwrap().0.duty
    };
    assert_eq!(duty(1.5), 1.0);
    assert_eq!(duty(-7.0), -1.0);
    assert_eq!(duty(f64::INFINITY), 1.0);
    assert_eq!(duty(f64::NEG_INFINITY), -1.0);
    assert_eq!(duty(f64::NAN), 0.0);
    let torque = |t: f64| {
        let f = SteeringState {
            torque_nm: t,
            ..Default::default()
        }
        .encode(AliveCounter::ZERO);
        SteeringState::decode(f.id, f.payload())
            .unwrap()
            .0
            .torque_nm
    };
    assert!((torque(1e9) - 65.534).abs() < 1e-9);
    assert!((torque(-1e9) + 65.534).abs() < 1e-9);
    let f = GripForce {
        raw_count: i32::MAX,
        force_n: -1e12,
        ..Default::default()
    }
    .encode(AliveCounter::ZERO);
    let g = GripForce::decode(f.id, f.payload()).unwrap().0;
    assert_eq!(g.raw_count, 8_388_607);
    assert!((g.force_n + 838.8607).abs() < 1e-9);
    let f = MotorState {
        bus_voltage_v: -3.0,
        current_a: 1e6,
        ..Default::default()
    }
    .encode(AliveCounter::ZERO);
    let s = MotorState::decode(f.id, f.payload()).unwrap().0;
    assert_eq!((s.bus_voltage_v, s.current_a), (0.0, 327.67));
}

fn phys_range(lo: f64, hi: f64) -> impl Strategy<Value = f64> {
    lo..=hi
}

prop_compose! {
    fn motor_mode()(v in 0u8..4) -> MotorMode { MotorMode::from_raw(v).unwrap() }
}
prop_compose! {
    fn node()(v in 1u8..5) -> Node { Node::from_node_id(v).unwrap() }
}

fn any_message() -> impl Strategy<Value = Message> {
    prop_oneof![
        (node(), 0u8..11, any::<u8>()).prop_map(|(source, r, detail)| Message::EStop(EStop {
            source,
            reason: EStopReason::from_raw(r).unwrap(),
            detail
        })),
        (
            motor_mode(),
            phys_range(-1.0, 1.0),
            phys_range(-327.67, 327.67),
            phys_range(0.0, 63.75),
            any::<u8>()
        )
            .prop_map(|(mode, applied_duty, current_a, bus_voltage_v, f)| {
                Message::MotorState(MotorState {
                    mode,
                    applied_duty,
                    current_a,
                    bus_voltage_v,
                    faults: MotorFaults {
                        watchdog_tripped: f & 1 != 0,
                        overcurrent: f & 2 != 0,
                        undervoltage: f & 4 != 0,
                        estop_latched: f & 8 != 0,
                        crc_error_seen: f & 16 != 0,
                        sequence_error_seen: f & 32 != 0,
                        overtemperature: f & 64 != 0,
                        bridge_fault: f & 128 != 0,
                    },
                })
            }),
        (any::<i32>(), phys_range(-65.534, 65.534), 0u8..16).prop_map(
            |(encoder_count, torque_nm, f)| {
                Message::SteeringState(SteeringState {
                    encoder_count,
                    torque_nm,
                    status: SteeringStatus {
                        encoder_fault: f & 1 != 0,
                        torque_fault: f & 2 != 0,
                        torque_overrange: f & 4 != 0,
                        not_homed: f & 8 != 0,
                    },
                })
            }
        ),
        (
            -8_388_608i32..=8_388_607,
            phys_range(-838.8607, 838.8607),
            0u8..16
        )
            .prop_map(|(raw_count, force_n, f)| {
                Message::GripForce(GripForce {
                    raw_count,
                    force_n,
                    status: GripStatus {
                        sample_stale: f & 1 != 0,
                        adc_saturated: f & 2 != 0,
                        not_tared: f & 4 != 0,
                        sensor_fault: f & 8 != 0,
                    },
                })
            }),
        (motor_mode(), phys_range(-1.0, 1.0))
            .prop_map(|(mode, duty)| Message::MotorCommand(MotorCommand { mode, duty })),
        (
            node(),
            prop_oneof![Just(0u8), Just(4), Just(5), Just(0x7F)],
            any::<u32>(),
            any::<u16>()
        )
            .prop_map(
                |(node, s, uptime_ms, error_count)| Message::Heartbeat(Heartbeat {
                    node,
                    state: NmtState::from_raw(s).unwrap(),
                    uptime_ms,
                    error_count
                })
            ),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn prop_codec_to_dbc(msg in any_message(), c in 0u8..15) {
        check_codec_to_dbc(&msg, AliveCounter::new(c).unwrap());
    }

    #[test]
    fn prop_dbc_to_codec(index in 0usize..12, seeds in prop::collection::vec(any::<u64>(), 16)) {
        check_dbc_to_codec(index, &seeds);
    }
}
