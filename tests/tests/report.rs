//! `rig report` and `rig export --mcap` through the rig command (issue #4) on a short
//! lock-step recording: the report folder holds report.md and decodable PNG figures;
//! report.md names the scenario and preset and states the recording's own numbers (messages
//! per stream, loop cycles, faults, the final θ_S); the MCAP file has a channel per stream
//! plus CAN with the recording's message counts.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_recorder::{Record, RecordingReader, StreamId, Summary};
use rig_tests::TestDomain;
use std::process::Output;

fn rig(args: &[&str]) -> Output {
    rig_tests::run_rig(args)
}

fn messages(s: &Summary, id: StreamId) -> u64 {
    s.seqs
        .iter()
        .filter(|((st, _), _)| *st == id as u8)
        .map(|(_, r)| r.messages)
        .sum()
}

#[test]
fn rig_report_writes_markdown_and_figures_with_the_recording_s_numbers_and_mcap_exports() {
    let domain = TestDomain::new("rep");
    let root = std::env::temp_dir().join(format!("rig-report-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let run = root.join("run");
    rig_tests::record_lockstep_run(&domain, "1", &run);

    let rec = run.join("run.rigrec");
    let (header, summary) = Summary::of_file(&rec).unwrap();
    assert!(summary.lossless());
    let n_state = messages(&summary, StreamId::RigState);
    assert_eq!(n_state, 1000);
    // The last loop timing message and the last rig state, read from the recording.
    let mut r = RecordingReader::open(&rec).unwrap();
    r.header().unwrap();
    let (mut cycles, mut theta_s) = (None, None);
    while let Some(rec) = r.next_record().unwrap() {
        if let Record::Message { stream, values, .. } = rec {
            if stream == StreamId::LoopTiming as u8 {
                let t: rig_contract::LoopTiming = r.decode(stream, &values).unwrap();
                cycles = Some(t.cycles);
            } else if stream == StreamId::RigState as u8 {
                let s: rig_contract::RigState = r.decode(stream, &values).unwrap();
                theta_s = Some(s.column_angle_rad);
            }
        }
    }

    let out = root.join("report");
    let rep = rig(&[
        "report",
        run.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(rep.status.success());
    assert!(
        String::from_utf8_lossy(&rep.stderr).contains("100%"),
        "progress shown"
    );
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("# Run report: uncooperative-assistive"));
    assert_eq!(header.scenario_name, "uncooperative-assistive");
    assert!(md.contains("| scenario | uncooperative-assistive |"));
    assert!(md.contains("| preset | seed-ch2-assistive |"));
    assert!(md.contains("| clock | lock-step |"));
    assert!(md.contains("| duration | 1.000 s |"));
    assert!(md.contains("| version rig | 0.1.0 |"));
    assert!(md.contains("complete: no sample or frame lost"));
    assert!(
        md.contains(&format!(
            "| rig_state | `rig/plant/state` | {n_state} | {n_state} | 0 |"
        )),
        "the rig-state count is the recording's"
    );
    assert!(md.contains(&format!(
        "| sensor_sample | `rig/sensors/sample` | {} |",
        messages(&summary, StreamId::SensorSample)
    )));
    assert!(md.contains(&format!("{n_state} rig-state samples.")));
    assert!(md.contains(&format!(
        "CAN frames {} (recorder received {}",
        summary.can_frames, summary.can_frames
    )));
    assert!(md.contains(&format!("| cycles | {} |", cycles.unwrap())));
    assert!(md.contains("| skipped cycles | 0 |"));
    assert!(md.contains("0 fault events."));
    let theta_row = md
        .lines()
        .find(|l| l.starts_with("| θ_S [rad]"))
        .expect("a θ_S row");
    assert!(
        theta_row.ends_with(&format!("| {:.4} |", theta_s.unwrap())),
        "{theta_row}: final θ_S is the last recorded"
    );
    assert!(md.lines().any(|l| l.starts_with("| θ_H [rad]")));

    for png in [
        "intents.png",
        "torques.png",
        "damping.png",
        "stiffness.png",
        "duty.png",
    ] {
        assert!(md.contains(&format!("]({png})")), "report.md shows {png}");
        let img = image::open(out.join(png)).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (1100, 380), "{png}");
        let coloured = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
        assert!(coloured > 1000, "{png} has {coloured} drawn pixels");
    }

    // MCAP: one channel per stream and one of CAN, with the recording's counts.
    let mcap_file = root.join("run.mcap");
    let ex = rig(&[
        "export",
        run.to_str().unwrap(),
        "--mcap",
        mcap_file.to_str().unwrap(),
    ]);
    assert!(ex.status.success());
    let bytes = std::fs::read(&mcap_file).unwrap();
    let s = mcap::Summary::read(&bytes).unwrap().unwrap();
    let stats = s.stats.unwrap();
    assert_eq!(s.channels.len(), header.streams.len() + 1);
    for (id, ch) in &s.channels {
        let n = stats.channel_message_counts.get(id).copied().unwrap_or(0);
        let expected = if ch.topic == "/can/vbus0" {
            summary.can_frames
        } else {
            let sid = StreamId::ALL
                .into_iter()
                .find(|s| format!("/{}", s.topic()) == ch.topic)
                .expect("a recorded topic");
            messages(&summary, sid)
        };
        assert_eq!(n, expected, "{}", ch.topic);
    }
    let _ = std::fs::remove_dir_all(&root);
}
