//! The recorder's sustained rate at the rig's full topic load: each step is what a
//! lock-step run records per 1 ms step (sample, request, motor status, rig state, six
//! lock-step requests and answers, three CAN frames; an impedance command every 10 steps,
//! loop timing every 100, six heartbeats every 100), written through [`RecordingWriter`]
//! with the default buffer to a file, then read back and checked. Prints steps/s (the rig
//! needs 1,000 in real time), records/s, MB/s and the CPU time per recorded second.
//! Nothing is asserted about time.
//!
//! `cargo bench -p rig-recorder --bench record_rate`

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Instant;

use rig_contract::{
    ImpedanceCommand, LoopTiming, MotorCommandRequest, MotorStatus, RigState, SensorSample,
    ServiceStatus, Stamp, StepDone, StepRequest,
};
use rig_recorder::{CanRecord, Counters, RecordingWriter, Summary};

/// CPU time of this process (user + system), s, from /proc/self/stat.
fn cpu_s() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = s.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = after.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // Fields 14 and 15 of stat (utime, stime) are 11 and 12 after the command name.
    (tick(11) + tick(12)) / 100.0
}

fn main() {
    let steps: u64 = std::env::var("RIG_BENCH_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(60_000);
    let dir = std::env::temp_dir().join(format!("rig-record-rate-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.rigrec");
    let mut header = rig_recorder::Header {
        format_version: rig_recorder::format::FORMAT_VERSION,
        versions: rig_recorder::versions(),
        created_unix_ns: 0,
        domain: "bench".into(),
        clock: "lock-step".into(),
        bus: "virtual:bench/vbus0".into(),
        bus_name: "vbus0".into(),
        step_ns: 1_000_000,
        scenario_name: "bench".into(),
        scenario_toml: String::new(),
        config_toml: String::new(),
        streams: rig_recorder::all_streams(),
    };
    header.config_toml = "x".repeat(20_000);
    let buffer = rig_config::host::RecorderService::default().buffer_bytes as usize;
    let cpu0 = cpu_s();
    let start = Instant::now();
    let mut w = RecordingWriter::create(&path, &header, buffer, false).unwrap();
    for k in 0..steps {
        let t = k * 1_000_000;
        let stamp = Stamp { seq: k, t_ns: t };
        w.step(k, t, false).unwrap();
        let f = k as f64 * 1e-3;
        w.message(
            &SensorSample {
                stamp,
                column_angle_rad: f.sin(),
                sensor_torque_nm: f.cos(),
                ..SensorSample::default()
            },
            t,
        )
        .unwrap();
        w.message(
            &MotorCommandRequest {
                stamp,
                duty: f.sin() * 0.1,
                ..MotorCommandRequest::default()
            },
            t,
        )
        .unwrap();
        w.message(
            &MotorStatus {
                stamp,
                applied_duty: f.sin() * 0.1,
                current_a: f,
                ..MotorStatus::default()
            },
            t,
        )
        .unwrap();
        w.message(
            &RigState {
                stamp,
                column_angle_rad: f.sin(),
                column_rate_rad_per_s: f.cos(),
                duty: f * 1e-3,
                sensor_seq: k,
                ..RigState::default()
            },
            t,
        )
        .unwrap();
        if k.is_multiple_of(10) {
            w.message(
                &ImpedanceCommand {
                    stamp: Stamp {
                        seq: k / 10,
                        t_ns: t,
                    },
                    damping_nms_per_rad: 0.5,
                    ..ImpedanceCommand::default()
                },
                t,
            )
            .unwrap();
        }
        if k.is_multiple_of(100) {
            w.message(
                &LoopTiming {
                    stamp: Stamp {
                        seq: k / 100,
                        t_ns: t,
                    },
                    cycles: k,
                    ..LoopTiming::default()
                },
                t,
            )
            .unwrap();
            for s in 0..6u8 {
                w.message(
                    &ServiceStatus {
                        stamp: Stamp {
                            seq: k / 100,
                            t_ns: t,
                        },
                        service: s,
                        iterations: k,
                        ..ServiceStatus::default()
                    },
                    t,
                )
                .unwrap();
            }
        }
        for phase in 0..6u8 {
            w.message(
                &StepRequest {
                    stamp,
                    phase,
                    ..StepRequest::default()
                },
                t,
            )
            .unwrap();
            w.message(
                &StepDone {
                    stamp,
                    step: k,
                    phase,
                    service: phase,
                    reserved: [0; 6],
                },
                t,
            )
            .unwrap();
        }
        for id in [0x183u32, 0x182, 0x202] {
            w.can(
                &CanRecord {
                    t_ns: t,
                    id,
                    extended: false,
                    error: false,
                    data: vec![k as u8, 1, 2, 3, 4, 5, 6, 7],
                },
                t,
            )
            .unwrap();
        }
    }
    let records = w.records();
    w.finish(&Counters {
        at_ns: steps * 1_000_000,
        records,
        ..Counters::default()
    })
    .unwrap();
    let wall = start.elapsed().as_secs_f64();
    let cpu = cpu_s() - cpu0;
    let bytes = std::fs::metadata(&path).map_or(0, |m| m.len());
    println!(
        "record_rate: {steps} steps ({:.0} s of rig time), {records} records, {:.1} MB in {wall:.3} s",
        steps as f64 / 1000.0,
        bytes as f64 / 1e6
    );
    println!(
        "record_rate: {:.0} steps/s = {:.1}x the rig's 1 kHz; {:.0} records/s; {:.1} MB/s; CPU {:.3} s = {:.1} ms per recorded second ({:.1} % of one core at 1 kHz)",
        steps as f64 / wall,
        steps as f64 / wall / 1000.0,
        records as f64 / wall,
        bytes as f64 / 1e6 / wall,
        cpu,
        cpu * 1e3 / (steps as f64 / 1000.0),
        cpu * 100.0 / (steps as f64 / 1000.0)
    );
    let start = Instant::now();
    let (_, s) = Summary::of_file(&path).unwrap();
    println!(
        "record_rate: read back and checked {} records in {:.3} s ({:.0} records/s)",
        s.records,
        start.elapsed().as_secs_f64(),
        s.records as f64 / start.elapsed().as_secs_f64()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
