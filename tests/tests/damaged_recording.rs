//! A damaged byte must not lose a recording (issue #12): a real lock-step recording with
//! bytes flipped in the middle exports, reports and replays everything outside the damage,
//! names the damaged range and what it cost, and exits 2 as for a cut. A property test
//! damages random bytes and ranges of the same real recording and checks that every record
//! outside the damage is recovered bit for bit, and that every damaged byte lies in a range
//! the reader reports.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;
use std::sync::OnceLock;

use proptest::prelude::*;
use rig_recorder::{Record, RecordingReader};
use rig_tests::{TestDomain, run_rig};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// One real recording for the whole file: its bytes and its records with their byte ranges.
struct Real {
    bytes: Vec<u8>,
    records: Vec<(Record, u64, u64)>,
}

fn real() -> &'static Real {
    static REAL: OnceLock<Real> = OnceLock::new();
    REAL.get_or_init(|| {
        let domain = TestDomain::new("dmg");
        let root = std::env::temp_dir().join(format!("rig-damaged-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let run = root.join("run");
        rig_tests::record_lockstep_run(&domain, "1.0", &run);
        let rec = run.join("run.rigrec");
        let bytes = std::fs::read(&rec).unwrap();
        let mut r = RecordingReader::new(&bytes[..], &rec).unwrap();
        let mut records = Vec::new();
        while let Some(x) = r.next_record().unwrap() {
            let start = r.record_offset();
            records.push((x, start, 0));
        }
        let n = records.len();
        for i in 0..n {
            let end = records.get(i + 1).map_or(bytes.len() as u64, |r| r.1);
            records[i].2 = end;
        }
        assert!(r.damages().is_empty() && r.truncation().is_none());
        let _ = std::fs::remove_dir_all(&root);
        Real { bytes, records }
    })
}

#[test]
fn one_flipped_byte_in_the_middle_costs_one_record_and_exit_2() {
    let real = real();
    let dir = std::env::temp_dir().join(format!("rig-damaged-flip-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut bytes = real.bytes.clone();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x5a;
    std::fs::write(dir.join("run.rigrec"), &bytes).unwrap();
    let (hit, start, end) = real
        .records
        .iter()
        .find(|(_, a, b)| (*a..*b).contains(&(mid as u64)))
        .map(|(r, a, b)| (r.clone(), *a, *b))
        .unwrap();

    let out = run_rig(&["export", s(&dir), "--csv", s(&dir.join("csv"))]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(2), "{text}");
    assert!(
        text.contains(&format!("bytes {start}..{end}")) && text.contains("damaged"),
        "the damaged range is named: {text}"
    );
    assert!(text.contains("lost between step"), "what it cost: {text}");
    // Every record but the damaged one is exported: count the CSV rows of its stream.
    if let Record::Message { stream, .. } = hit {
        let info = rig_recorder::all_streams()
            .into_iter()
            .find(|i| i.id == stream)
            .unwrap();
        let file = dir
            .join("csv")
            .join(rig_recorder::export::csv_name(info.id, &info.topic));
        let rows = std::fs::read_to_string(&file).unwrap().lines().count() - 1;
        let want = real
            .records
            .iter()
            .filter(|(r, _, _)| matches!(r, Record::Message { stream: s, .. } if *s == stream))
            .count();
        assert_eq!(rows, want - 1, "{}", file.display());
    }
    let out = run_rig(&["report", s(&dir)]);
    assert_eq!(out.status.code(), Some(2));
    let md = std::fs::read_to_string(dir.join("report").join("report.md")).unwrap();
    assert!(md.contains("damaged"), "{md}");
    let out = run_rig(&["replay", s(&dir), "--verify"]);
    assert_eq!(out.status.code(), Some(2), "replay of a damaged recording");
    let all = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(all.contains("damaged"), "{all}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Damage: (offset after the header, length, xor byte), one to three ranges.
fn damages() -> impl Strategy<Value = Vec<(f64, usize, u8)>> {
    prop::collection::vec((0.0f64..1.0, 1usize..200, 1u8..=255), 1..4)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn every_record_outside_the_damage_is_recovered_bit_for_bit(ranges in damages()) {
        let real = real();
        let header_end = real.records[0].2 as usize;
        let len = real.bytes.len();
        let mut bytes = real.bytes.clone();
        let mut hit = vec![false; len];
        for (at, n, x) in &ranges {
            let a = header_end + ((len - header_end) as f64 * at) as usize;
            for p in a..(a + n).min(len) {
                bytes[p] ^= x;
                hit[p] = true;
            }
        }
        let mut r = RecordingReader::new(&bytes[..], Path::new("damaged.rigrec")).unwrap();
        let mut got = Vec::new();
        while let Some(x) = r.next_record().unwrap() {
            got.push(x);
        }
        let want: Vec<&Record> = real
            .records
            .iter()
            .filter(|(_, a, b)| !hit[*a as usize..*b as usize].iter().any(|h| *h))
            .map(|(r, _, _)| r)
            .collect();
        let got_refs: Vec<&Record> = got.iter().collect();
        prop_assert_eq!(&got_refs, &want, "records outside the damage");
        for p in (0..len).filter(|p| hit[*p]) {
            let p = p as u64;
            let reported = r.damages().iter().any(|d| (d.offset..d.offset + d.len).contains(&p))
                || r.truncation().is_some_and(|t| p >= t.offset);
            prop_assert!(reported, "damaged byte {} is in no reported range: {:?}", p, r.damages());
        }
    }
}
