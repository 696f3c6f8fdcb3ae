//! The MCAP export: the file reads back with the mcap crate's reader; every stream of the
//! recording and the CAN traffic is a channel with a JSON schema, and each channel holds
//! as many messages as the recording's Summary counts; messages are JSON whose values are
//! the recorded ones, with the recorder's receive time (the run's clock) as log time and
//! the message's own stamp as publish time.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::BTreeMap;

use rig_contract::{Fault, ImpedanceCommand, LoopTiming, RigState, SensorSample, Stamp};
use rig_recorder::mcap::{CAN_SCHEMA, export_mcap};
use rig_recorder::{CanRecord, Counters, RecordingWriter, StreamCount, StreamId, Summary};

mod common;
use common::{header, temp_dir};

const STEPS: u64 = 300;

/// A recording of STEPS steps: a sensor sample, a rig state and a frame every step, an
/// impedance command every 10th, loop timing every 100th, one fault.
fn write_recording(path: &std::path::Path) {
    let mut w = RecordingWriter::create(path, &header(), 1 << 16, false).unwrap();
    let mut counts = [0u64; StreamId::ALL.len()];
    let mut frames = 0u64;
    for k in 0..STEPS {
        let t = k * 1_000_000;
        w.step(k, t, k + 1 == STEPS).unwrap();
        let stamp = |seq| Stamp { seq, t_ns: t };
        w.message(
            &SensorSample {
                stamp: stamp(k),
                encoder_count: -(k as i64),
                ..SensorSample::default()
            },
            t,
        )
        .unwrap();
        counts[StreamId::SensorSample as usize] += 1;
        w.message(
            &RigState {
                stamp: stamp(k),
                column_angle_rad: 0.001 * k as f64,
                duty: if k == 7 { f64::NAN } else { 0.5 },
                ..RigState::default()
            },
            t + 5,
        )
        .unwrap();
        counts[StreamId::RigState as usize] += 1;
        if k % 10 == 0 {
            w.message(
                &ImpedanceCommand {
                    stamp: stamp(k / 10),
                    gamma: [0.25, -(k as f64)],
                    ..ImpedanceCommand::default()
                },
                t,
            )
            .unwrap();
            counts[StreamId::Impedance as usize] += 1;
        }
        if k % 100 == 99 {
            let mut lt = LoopTiming {
                stamp: stamp(k / 100),
                cycles: k + 1,
                ..LoopTiming::default()
            };
            lt.lateness_us_log2[3] = k;
            w.message(&lt, t).unwrap();
            counts[StreamId::LoopTiming as usize] += 1;
        }
        if k == 150 {
            w.message(
                &Fault {
                    stamp: stamp(0),
                    source: 2,
                    code: 3,
                    severity: 2,
                    active: true,
                    ..Fault::default()
                },
                t,
            )
            .unwrap();
            counts[StreamId::Fault as usize] += 1;
        }
        w.can(
            &CanRecord {
                t_ns: t + 100,
                id: 0x183,
                extended: false,
                error: false,
                data: vec![k as u8, 2, 3],
            },
            t + 200,
        )
        .unwrap();
        frames += 1;
    }
    let c = Counters {
        at_ns: STEPS * 1_000_000,
        streams: StreamId::ALL
            .iter()
            .map(|s| StreamCount {
                stream: *s as u8,
                received: counts[*s as usize],
                lost: 0,
            })
            .collect(),
        can_received: frames,
        can_lost: 0,
        records: 0,
    };
    w.finish(&c).unwrap();
}

#[test]
fn mcap_export_reads_back_with_every_channel_and_the_summary_s_message_counts() {
    let dir = temp_dir("mcap");
    let rec = dir.join("run.rigrec");
    write_recording(&rec);
    let (header, summary) = Summary::of_file(&rec).unwrap();
    assert!(summary.lossless());
    let out = dir.join("out").join("run.mcap");
    let report = export_mcap(&rec, &out).unwrap();
    assert!(report.truncation.is_none());

    let bytes = std::fs::read(&out).unwrap();
    let s = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    let stats = s.stats.as_ref().expect("statistics");

    // Expected: one channel per stream of the header, with the Summary's count; the CAN
    // channel with the frames.
    let mut expected: BTreeMap<String, (String, u64)> = header
        .streams
        .iter()
        .map(|info| {
            let n: u64 = summary
                .seqs
                .iter()
                .filter(|((st, _), _)| *st == info.id)
                .map(|(_, r)| r.messages)
                .sum();
            (format!("/{}", info.topic), (info.type_name.clone(), n))
        })
        .collect();
    expected.insert("/can/vbus0".into(), (CAN_SCHEMA.into(), summary.can_frames));
    assert_eq!(s.channels.len(), header.streams.len() + 1);
    let mut found: BTreeMap<String, (String, u64)> = BTreeMap::new();
    for (id, ch) in &s.channels {
        let schema = ch.schema.as_ref().expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema", "{}", ch.topic);
        assert_eq!(ch.message_encoding, "json", "{}", ch.topic);
        let js: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
        assert_eq!(js["type"], "object", "{}", ch.topic);
        let n = stats.channel_message_counts.get(id).copied().unwrap_or(0);
        found.insert(ch.topic.clone(), (schema.name.clone(), n));
    }
    assert_eq!(found, expected);
    assert_eq!(found["/rig/plant/state"].1, STEPS);
    assert_eq!(found["/rig/safety/fault"].1, 1);

    // Every field of the schema is in the messages; values and log times are the recorded.
    let mut per_topic: BTreeMap<String, u64> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.clone();
        let k = per_topic.entry(topic.clone()).or_default();
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        match topic.as_str() {
            "/rig/plant/state" => {
                assert_eq!(m.log_time, *k * 1_000_000 + 5, "log time = rx_ns");
                assert_eq!(m.publish_time, *k * 1_000_000, "publish time = the stamp");
                assert_eq!(v["seq"], *k);
                assert_eq!(v["column_angle_rad"].as_f64(), Some(0.001 * *k as f64));
                if *k == 7 {
                    assert!(v["duty"].is_null(), "NaN is null");
                } else {
                    assert_eq!(v["duty"].as_f64(), Some(0.5));
                }
                let schema: serde_json::Value =
                    serde_json::from_slice(&m.channel.schema.as_ref().unwrap().data).unwrap();
                let props = schema["properties"].as_object().unwrap();
                assert_eq!(props.len(), v.as_object().unwrap().len());
                assert_eq!(props["grip_level"]["type"], "integer");
                assert_eq!(props["motor_stale"]["type"], "boolean");
            }
            "/rig/modulator/impedance" => {
                assert_eq!(v["gamma"][0].as_f64(), Some(0.25));
                assert_eq!(v["gamma"][1].as_f64(), Some(-(*k as f64 * 10.0)));
            }
            "/rig/sensors/sample" => {
                assert_eq!(v["encoder_count"], -(*k as i64));
                assert!(v["steering"]["lost"].is_u64(), "nested: {v}");
            }
            "/rig/plant/timing" => {
                assert_eq!(v["lateness_us_log2"].as_array().unwrap().len(), 24);
                assert_eq!(v["lateness_us_log2"][3], *k * 100 + 99);
            }
            "/can/vbus0" => {
                assert_eq!(m.log_time, *k * 1_000_000 + 200, "log time = rx_ns");
                assert_eq!(
                    m.publish_time,
                    *k * 1_000_000 + 100,
                    "publish time = frame stamp"
                );
                assert_eq!(v["id"], 0x183);
                assert_eq!(v["data"], serde_json::json!([*k as u8, 2, 3]));
            }
            _ => {}
        }
        *k += 1;
    }
    for (topic, (_, n)) in &expected {
        assert_eq!(per_topic.get(topic).copied().unwrap_or(0), *n, "{topic}");
    }

    // The header: metadata and the scenario and configuration as attachments.
    assert_eq!(s.metadata_indexes.len(), 1);
    assert_eq!(s.metadata_indexes[0].name, "rig.recording");
    let names: Vec<&str> = s
        .attachment_indexes
        .iter()
        .map(|a| a.name.as_str())
        .collect();
    assert_eq!(names, ["scenario.toml", "config.toml"]);
    // The report lists the same channels and counts.
    let reported: BTreeMap<String, (String, u64)> = report
        .channels
        .iter()
        .map(|c| (c.topic.clone(), (c.schema.clone(), c.messages)))
        .collect();
    assert_eq!(reported, expected);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mcap_export_of_a_missing_recording_names_the_file() {
    let dir = temp_dir("mcap-missing");
    let e = export_mcap(&dir.join("nope.rigrec"), &dir.join("x.mcap")).unwrap_err();
    assert!(e.to_string().contains("nope.rigrec"), "{e}");
}
