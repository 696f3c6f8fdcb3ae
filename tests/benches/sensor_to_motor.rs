//! Sensor frame in → motor command frame out, on the virtual bus, through the real processes
//! in real time: `sensors` (event-woken by the bus), `plant` (the 1 kHz loop) and
//! `motor-driver` (its own 1 kHz ticker), started from `target/release` as `rig up` starts
//! them (`--domain D --scenario uncooperative-assistive --clock real-time`). This bench plays
//! the steering and grip nodes on the bus itself (SteeringState every 1 ms, GripForce at
//! 80 Hz, E2E counters from `rig_protocol`), and no emulator or modulator runs.
//!
//! ```sh
//! cargo build --release --bins
//! cargo bench -p rig-tests --bench sensor_to_motor
//! ```
//!
//! What is measured, per sample (`RIG_BENCH_SAMPLES`, default 2000):
//! * **reaction**: the node holds the column still for 20-22 ms (a random length, so the
//!   step lands at a random phase of the services' 1 kHz tickers), then sends one
//!   SteeringState with the encoder count stepped by ≈ 0.05 rad. With no modulator the plant
//!   runs its fallback impedance (zero in this preset) and the torque-mode duty is the
//!   back-EMF term, ∝ the estimated rate, so the step shows as a duty jump of ≈ 0.02 in the
//!   first loop cycle that takes it. The sample is the time from that send to the bus
//!   timestamp of the first MotorCommand frame whose duty moved by more than 0.005 from the
//!   last one before the step. It is split at the plant's tick that took the step (the first
//!   `RigState` on iceoryx2 with the new angle): *to plant tick* (bus hop + `sensors` +
//!   IPC + wait for the plant's next tick: up to one 1 ms period) and *plant tick → frame*
//!   (IPC + wait for the motor-driver's next tick: a phase fixed by when the two processes
//!   started, anywhere in 0-1 ms from one run to the next).
//! * **next frame**: every SteeringState send → the next MotorCommand frame on the bus
//!   (whatever it carries): the wait for the motor-driver's tick, uniform over one period.
//! * reference, same run: one bus hop, MotorCommand bus timestamp → its receipt here.
//!
//! The bench also plays the motor node (a MotorState per 1 ms echoing the last command),
//! since the motor driver latches its safe state without one. A VM stall long enough for a
//! safety timeout latches it anyway; the bench then asks for a reset on `rig/safety/command`
//! (as `rig reset` does) and counts it. The services are stopped with SIGTERM and reaped;
//! the domain's files are removed.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{DomainFiles, Service, Stats, domain, machine, release_bins};
use rig_can::{AnyBus, CanBus, CanFrame};
use rig_config::{BusSection, Scenario};
use rig_contract::ipc::{Domain, IpcError, Reader};
use rig_contract::{RIG_STATE, RigState, SAFETY_COMMAND, SafetyCommand, SafetyCommandCode, Stamp};
use rig_core::{Clock, MonotonicClock, monotonic_ns};
use rig_protocol::{
    CounterGen, GripForce, Message, MotorFaults, MotorMode, MotorState, RawFrame, SteeringState,
    decode_any,
};
use std::process::Command;
use std::sync::Arc;
use std::time::Duration;

const SCENARIO: &str = "uncooperative-assistive";
const PERIOD_NS: u64 = 1_000_000;
const GRIP_PERIOD_NS: u64 = 12_500_000;
const STEP_RAD: f64 = 0.05;
const THRESHOLD: f64 = 0.005;
const SETTLE_NS: u64 = 20_000_000;
const SETTLE_JITTER_NS: u64 = 2_000_000;
const GIVE_UP_NS: u64 = 100_000_000;
const WARMUP_NS: u64 = 2_000_000_000;
/// No sample for this long while measuring: give up (the rig is stuck, e.g. latched).
const STUCK_NS: u64 = 60_000_000_000;
/// A Disabled MotorCommand while measuring means the safe-state latch is set (a VM stall
/// long enough for a safety timeout): ask for a reset at most this often.
const RESET_EVERY_NS: u64 = 100_000_000;

fn frame(raw: RawFrame) -> CanFrame {
    CanFrame::standard(raw.id.as_raw(), raw.payload()).expect("a rig frame is a valid CAN frame")
}

/// xorshift64*: the settle jitter only needs to be spread, not good.
struct Rng(u64);
impl Rng {
    fn below(&mut self, n: u64) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) % n.max(1)
    }
}

enum Phase {
    Settle {
        until_ns: u64,
    },
    Wait {
        t_step_ns: u64,
        duty_before: f64,
        angle: f64,
        plant_tick_ns: Option<u64>,
    },
}

/// Takes the plant's rig states: the first one after the step with the new angle is the
/// plant's tick that took the step; cycles with stale sensors are counted.
fn drain_states(
    states: &mut Reader<RigState>,
    phase: &mut Phase,
    s: &mut Samples,
) -> Result<(), IpcError> {
    states.drain(|st| {
        s.states += 1;
        s.stale_cycles += u64::from(st.sensors_stale);
        if let Phase::Wait {
            t_step_ns,
            angle,
            plant_tick_ns,
            ..
        } = phase
            && plant_tick_ns.is_none()
            && st.stamp.t_ns > *t_step_ns
            && (st.column_angle_rad - *angle).abs() < 1e-6
        {
            *plant_tick_ns = Some(st.stamp.t_ns);
        }
    })?;
    Ok(())
}

#[derive(Default)]
struct Samples {
    states: u64,
    stale_cycles: u64,
    reaction_us: Vec<f64>,
    to_plant_us: Vec<f64>,
    plant_to_frame_us: Vec<f64>,
    reaction_rx_us: Vec<f64>,
    next_frame_us: Vec<f64>,
    hop_us: Vec<f64>,
    frame_gap_us: Vec<f64>,
    jumps: Vec<f64>,
    gave_up: usize,
    resets: usize,
}

fn show(name: &str, v: &[f64]) {
    match Stats::of(v) {
        Some(s) => println!(
            "{name:<52} n={:<6} p50 {:>8.1} µs  p90 {:>8.1}  p99 {:>8.1}  max {:>9.1} µs  ({:.2} / {:.2} periods at p50 / p99)",
            s.n,
            s.p50,
            s.p90,
            s.p99,
            s.max,
            s.p50 / 1e3,
            s.p99 / 1e3
        ),
        None => println!("{name:<52} no samples"),
    }
}

fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let [sensors, plant, motor] = release_bins(["sensors", "plant", "motor-driver"]);
    let samples: usize = std::env::var("RIG_BENCH_SAMPLES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2000)
        .max(1);
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    println!("machine: {}", machine());

    let d = domain("s2m", 0);
    let files = DomainFiles(d.clone());
    let scenario = Scenario::shipped(SCENARIO).expect("shipped scenario");
    let mut cfg = scenario.rig_config(SCENARIO).expect("scenario config");
    cfg.rig.domain = d.clone();
    // As the services do without --hardware (rig_service::force_virtual).
    if !matches!(cfg.bus, BusSection::Virtual { .. }) {
        cfg.bus = BusSection::Virtual {
            name: "vbus0".into(),
            reader_queue_frames: rig_can::vbus::DEFAULT_QUEUE_FRAMES,
        };
    }
    let counts_per_rev =
        (cfg.sensors.encoder_pulses_per_rev * cfg.sensors.encoder_edges_per_pulse) as f64;
    let step_counts = (STEP_RAD * counts_per_rev / std::f64::consts::TAU).round() as i32;
    let step_rad = f64::from(step_counts) * std::f64::consts::TAU / counts_per_rev;

    let result = {
        let clock: Arc<dyn Clock> = Arc::new(MonotonicClock);
        let mut bus = AnyBus::open(&d, &cfg.bus, "bench-node", clock).expect("open the bus");
        let ipc = Domain::open(&d, "bench").expect("iceoryx2 domain");
        let mut states = ipc.reader(RIG_STATE).expect("rig state reader");
        let mut safety = ipc.writer(SAFETY_COMMAND).expect("safety command writer");
        let mut last_reset = 0u64;
        let mut motor_node = CounterGen::new();
        let mut last_mode = MotorMode::Disabled;
        let mut last_sample = monotonic_ns();
        let mut children: Vec<Service> = [
            ("sensors", &sensors),
            ("plant", &plant),
            ("motor-driver", &motor),
        ]
        .into_iter()
        .map(|(name, path)| {
            let mut cmd = Command::new(path);
            cmd.args([
                "--domain",
                &d,
                "--scenario",
                SCENARIO,
                "--clock",
                "real-time",
            ])
            .env("RUST_LOG", "error");
            Service::spawn(name, cmd)
        })
        .collect();
        let lines: Vec<_> = children.iter_mut().map(Service::lines).collect();
        println!(
            "sensors, plant, motor-driver started on domain {d} (pids {}); this process plays the steering, grip and motor nodes",
            children
                .iter()
                .map(|c| c.pid().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );

        let mut steering = CounterGen::new();
        let mut grip = CounterGen::new();
        let mut rng = Rng(monotonic_ns() | 1);
        let mut s = Samples::default();
        let mut counts = 0i32;
        let mut last_duty = 0.0f64;
        let mut last_frame_ts: Option<u64> = None;
        let mut pending_sends: std::collections::VecDeque<u64> = Default::default();
        let mut first_command: Option<u64> = None;
        let mut next_send = monotonic_ns();
        let mut next_grip = next_send;
        let mut phase = Phase::Settle { until_ns: u64::MAX };
        let mut measuring = false;
        let mut send_steering = |bus: &mut AnyBus, counts: i32| -> u64 {
            let raw = SteeringState {
                encoder_count: counts,
                torque_nm: 0.0,
                status: Default::default(),
            }
            .encode(steering.tick());
            let t = monotonic_ns();
            bus.send(&frame(raw)).expect("send SteeringState");
            t
        };
        while s.reaction_us.len() < samples {
            let now = monotonic_ns();
            assert!(
                !measuring || now - last_sample < STUCK_NS,
                "no sample for {} s ({} so far, {} safe-state resets asked for): the rig is stuck",
                STUCK_NS / 1_000_000_000,
                s.reaction_us.len(),
                s.resets
            );
            if children.iter_mut().any(|c| c.try_wait().is_some()) {
                break;
            }
            // Warm-up: 2 s after the first MotorCommand frame, then measure.
            if !measuring
                && let Some(t0) = first_command
                && now > t0 + WARMUP_NS
            {
                measuring = true;
                phase = Phase::Settle {
                    until_ns: now + SETTLE_NS,
                };
                s = Samples::default();
            }
            if let Phase::Settle { until_ns } = phase
                && now >= until_ns
            {
                counts = if counts == 0 { step_counts } else { 0 };
                let t = send_steering(&mut bus, counts);
                pending_sends.push_back(t);
                next_send = t + PERIOD_NS;
                phase = Phase::Wait {
                    t_step_ns: t,
                    duty_before: last_duty,
                    angle: f64::from(counts) * std::f64::consts::TAU / counts_per_rev,
                    plant_tick_ns: None,
                };
            }
            if now >= next_send {
                let t = send_steering(&mut bus, counts);
                pending_sends.push_back(t);
                // The motor node: it applies what it was commanded (no physics here).
                let applied = if last_mode == MotorMode::Duty {
                    last_duty
                } else {
                    0.0
                };
                let raw = MotorState {
                    mode: last_mode,
                    applied_duty: applied,
                    current_a: 0.0,
                    bus_voltage_v: 24.0,
                    faults: MotorFaults::default(),
                }
                .encode(motor_node.tick());
                bus.send(&frame(raw)).expect("send MotorState");
                next_send = (next_send + PERIOD_NS).max(t + PERIOD_NS / 2);
            }
            if now >= next_grip {
                let raw = GripForce {
                    raw_count: 100_000,
                    force_n: 10.0,
                    status: Default::default(),
                }
                .encode(grip.tick());
                bus.send(&frame(raw)).expect("send GripForce");
                next_grip += GRIP_PERIOD_NS;
            }
            drain_states(&mut states, &mut phase, &mut s).expect("read rig states");
            let wake = match phase {
                Phase::Settle { until_ns } => next_send.min(until_ns),
                Phase::Wait { .. } => next_send,
            }
            .min(next_grip);
            let timeout = Duration::from_nanos(wake.saturating_sub(monotonic_ns()));
            let Some(f) = bus.recv_timeout(timeout).expect("receive") else {
                continue;
            };
            let rx = monotonic_ns();
            let Ok((Message::MotorCommand(cmd), _)) = decode_any(f.id(), f.data()) else {
                continue;
            };
            let ts = f.timestamp_ns;
            first_command.get_or_insert(ts);
            last_mode = cmd.mode;
            if measuring && cmd.mode != MotorMode::Duty && rx - last_reset > RESET_EVERY_NS {
                last_reset = rx;
                s.resets += 1;
                safety
                    .publish(SafetyCommand {
                        stamp: Stamp { seq: 0, t_ns: rx },
                        command: SafetyCommandCode::Reset as u8,
                        reserved: [0; 7],
                        requester_pid: u64::from(std::process::id()),
                    })
                    .expect("publish reset");
            }
            if measuring {
                s.hop_us.push(rx.saturating_sub(ts) as f64 * 1e-3);
                if let Some(prev) = last_frame_ts {
                    s.frame_gap_us.push(ts.saturating_sub(prev) as f64 * 1e-3);
                }
                while pending_sends.front().is_some_and(|&t| t < ts) {
                    let t = pending_sends.pop_front().unwrap_or(ts);
                    s.next_frame_us.push((ts - t) as f64 * 1e-3);
                }
            } else {
                pending_sends.clear();
            }
            last_frame_ts = Some(ts);
            // The plant published its state before its request: take it before judging.
            drain_states(&mut states, &mut phase, &mut s).expect("read rig states");
            if let Phase::Wait {
                t_step_ns,
                duty_before,
                plant_tick_ns,
                ..
            } = phase
                && ts > t_step_ns
            {
                let moved = (cmd.duty - duty_before).abs();
                if moved > THRESHOLD {
                    s.reaction_us.push((ts - t_step_ns) as f64 * 1e-3);
                    s.reaction_rx_us.push((rx - t_step_ns) as f64 * 1e-3);
                    s.jumps.push(moved);
                    last_sample = rx;
                    if let Some(p) = plant_tick_ns.filter(|&p| p <= ts) {
                        s.to_plant_us.push((p - t_step_ns) as f64 * 1e-3);
                        s.plant_to_frame_us.push((ts - p) as f64 * 1e-3);
                    }
                    phase = Phase::Settle {
                        until_ns: rx + SETTLE_NS + rng.below(SETTLE_JITTER_NS),
                    };
                } else if ts - t_step_ns > GIVE_UP_NS {
                    s.gave_up += 1;
                    phase = Phase::Settle {
                        until_ns: rx + SETTLE_NS + rng.below(SETTLE_JITTER_NS),
                    };
                }
            }
            last_duty = cmd.duty;
        }
        let statuses: Vec<_> = children
            .iter_mut()
            .map(|c| (c.name().to_string(), c.stop(Duration::from_secs(5))))
            .collect();
        drop(states);
        drop(safety);
        drop(ipc);
        drop(bus);
        let mut out = Vec::new();
        for rx in &lines {
            while let Ok((_, l)) = rx.recv_timeout(Duration::from_millis(200)) {
                out.push(l);
            }
        }
        (s, statuses, out, step_rad)
    };
    drop(files);
    let (s, statuses, out, step_rad) = result;
    for l in &out {
        println!("  | {l}");
    }
    let failed: Vec<String> = statuses
        .iter()
        .filter(|(_, st)| !st.is_some_and(|st| st.success()))
        .map(|(n, st)| format!("{n} ({st:?})"))
        .collect();
    assert!(
        failed.is_empty() && s.reaction_us.len() >= samples,
        "services ended badly or early: {failed:?}; {} samples",
        s.reaction_us.len()
    );
    println!(
        "plant cycles while measuring: {}, with stale sensors (a SteeringState > 3 ms late): {}",
        s.states, s.stale_cycles
    );
    println!(
        "step {step_rad:.4} rad, duty threshold {THRESHOLD}; mean duty jump seen {:.4}; {} steps without a reaction within {} ms; {} safe-state resets asked for",
        s.jumps.iter().sum::<f64>() / s.jumps.len().max(1) as f64,
        s.gave_up,
        GIVE_UP_NS / 1_000_000,
        s.resets
    );
    show(
        "reaction: step sent -> MotorCommand with it (bus ts)",
        &s.reaction_us,
    );
    show(
        "  of it: step sent -> plant tick that took it",
        &s.to_plant_us,
    );
    show(
        "  of it: plant tick -> MotorCommand frame",
        &s.plant_to_frame_us,
    );
    show("reaction, to receipt by this node", &s.reaction_rx_us);
    show(
        "next frame: any SteeringState -> next MotorCommand",
        &s.next_frame_us,
    );
    show(
        "reference: one bus hop (MotorCommand ts -> receipt)",
        &s.hop_us,
    );
    show("MotorCommand frame spacing", &s.frame_gap_us);
    if let (Some(r), Some(h)) = (Stats::of(&s.reaction_us), Stats::of(&s.hop_us)) {
        println!(
            "ratios: reaction / 1 ms period p50 {:.2}, p99 {:.2}; reaction / bus hop (medians) {:.0}",
            r.p50 / 1e3,
            r.p99 / 1e3,
            r.p50 / h.p50
        );
    }
    println!("machine after: {}", machine());
}
