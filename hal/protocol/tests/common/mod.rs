//! A generic DBC signal codec on top of can-dbc's parsed signals, independent of the crate's
//! own bit packing, and the mapping from the crate's structs to named physical values.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use can_dbc::{ByteOrder, Dbc, Message as DbcMessage, MessageId, NumericValue, Signal, ValueType};
use rig_protocol::{Message, MessageSpec};

static DBC: std::sync::LazyLock<Dbc> = std::sync::LazyLock::new(|| {
    Dbc::try_from(rig_config::RIG_DBC).expect("rig.dbc parses with can-dbc 10.0.0")
});

/// The parsed DBC (parsed once per test binary).
pub fn dbc() -> &'static Dbc {
    &DBC
}

pub fn dbc_message(dbc: &Dbc, id: u16) -> &DbcMessage {
    dbc.messages
        .iter()
        .find(|m| m.id == MessageId::Standard(id))
        .unwrap_or_else(|| panic!("no message {id:#x} in the DBC"))
}

pub fn num(v: &NumericValue) -> f64 {
    match *v {
        NumericValue::Uint(u) => u as f64,
        NumericValue::Int(i) => i as f64,
        NumericValue::Double(d) => d,
    }
}

/// Bit positions (LSB first) a signal occupies, in can-dbc's numbering.
fn bit_positions(sig: &Signal) -> Vec<u64> {
    let mut out = Vec::new();
    match sig.byte_order {
        ByteOrder::LittleEndian => {
            for i in 0..sig.size {
                out.push(sig.start_bit + i);
            }
        }
        ByteOrder::BigEndian => {
            // Motorola: start bit is the MSB; walk towards the LSB in sawtooth order.
            let mut pos = sig.start_bit;
            for _ in 0..sig.size {
                out.push(pos);
                pos = if pos.is_multiple_of(8) {
                    pos + 15
                } else {
                    pos - 1
                };
            }
            out.reverse();
        }
    }
    out
}

/// Raw value of a signal as a signed or unsigned integer.
pub fn get_raw(sig: &Signal, data: &[u8]) -> i128 {
    let mut raw: u128 = 0;
    for (i, pos) in bit_positions(sig).into_iter().enumerate() {
        let byte = data[(pos / 8) as usize];
        if (byte >> (pos % 8)) & 1 == 1 {
            raw |= 1 << i;
        }
    }
    if sig.value_type == ValueType::Signed && raw & (1 << (sig.size - 1)) != 0 {
        raw as i128 - (1i128 << sig.size)
    } else {
        raw as i128
    }
}

pub fn set_raw(sig: &Signal, data: &mut [u8], raw: i128) {
    let bits = (raw as u128) & ((1u128 << sig.size) - 1);
    for (i, pos) in bit_positions(sig).into_iter().enumerate() {
        let b = &mut data[(pos / 8) as usize];
        let mask = 1u8 << (pos % 8);
        if (bits >> i) & 1 == 1 {
            *b |= mask;
        } else {
            *b &= !mask;
        }
    }
}

pub fn decode_signal(sig: &Signal, data: &[u8]) -> f64 {
    get_raw(sig, data) as f64 * sig.factor + sig.offset
}

/// DBC-side encoding: raw = round((phys - offset) / factor), half away from zero.
pub fn encode_signal(sig: &Signal, data: &mut [u8], phys: f64) {
    let raw = ((phys - sig.offset) / sig.factor).round() as i128;
    set_raw(sig, data, raw);
}

/// Independent, bitwise CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF).
pub fn crc8_ref(bytes: &[u8]) -> u8 {
    let mut crc: u8 = 0xFF;
    for &b in bytes {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0x1D
            } else {
                crc << 1
            };
        }
    }
    crc ^ 0xFF
}

/// The E2E CRC the way docs/can-protocol.md states it.
pub fn e2e_crc_ref(id: u16, payload: &[u8]) -> u8 {
    let mut v = vec![(id & 0xFF) as u8, (id >> 8) as u8];
    v.extend_from_slice(&payload[1..]);
    crc8_ref(&v)
}

fn b(x: bool) -> f64 {
    if x { 1.0 } else { 0.0 }
}

/// The physical value of every DBC signal (except Crc and Counter) of a message.
pub fn physical(msg: &Message) -> Vec<(&'static str, f64)> {
    match msg {
        Message::EStop(m) => vec![
            ("Reason", m.reason as u8 as f64),
            ("Detail", m.detail as f64),
        ],
        Message::MotorCommand(m) => vec![("Mode", m.mode as u8 as f64), ("Duty", m.duty)],
        Message::MotorState(m) => {
            let f = &m.faults;
            vec![
                ("Mode", m.mode as u8 as f64),
                ("AppliedDuty", m.applied_duty),
                ("Current", m.current_a),
                ("BusVoltage", m.bus_voltage_v),
                ("WatchdogTripped", b(f.watchdog_tripped)),
                ("Overcurrent", b(f.overcurrent)),
                ("Undervoltage", b(f.undervoltage)),
                ("EStopLatched", b(f.estop_latched)),
                ("CrcErrorSeen", b(f.crc_error_seen)),
                ("SequenceErrorSeen", b(f.sequence_error_seen)),
                ("Overtemperature", b(f.overtemperature)),
                ("BridgeFault", b(f.bridge_fault)),
            ]
        }
        Message::SteeringState(m) => {
            let s = &m.status;
            vec![
                ("EncoderFault", b(s.encoder_fault)),
                ("TorqueFault", b(s.torque_fault)),
                ("TorqueOverrange", b(s.torque_overrange)),
                ("NotHomed", b(s.not_homed)),
                ("EncoderCount", m.encoder_count as f64),
                ("Torque", m.torque_nm),
            ]
        }
        Message::GripForce(m) => {
            let s = &m.status;
            vec![
                ("SampleStale", b(s.sample_stale)),
                ("AdcSaturated", b(s.adc_saturated)),
                ("NotTared", b(s.not_tared)),
                ("SensorFault", b(s.sensor_fault)),
                ("RawCount", m.raw_count as f64),
                ("Force", m.force_n),
            ]
        }
        Message::Heartbeat(m) => vec![
            ("State", m.state as u8 as f64),
            ("Uptime", m.uptime_ms as f64),
            ("ErrorCount", m.error_count as f64),
        ],
    }
}

pub fn spec_of(id: u16) -> &'static MessageSpec {
    rig_protocol::spec::spec_for_id(id).expect("id in the table")
}
