#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Fuzzing the scenario loader's `[[faults]]` (issue #3): whatever keys and values an entry
//! holds, loading never panics, and an accepted entry satisfies its documented invariants.
//! More cases: `PROPTEST_CASES=100000 cargo test -p rig-config --test faults_prop`.

use proptest::prelude::*;
use rig_config::Scenario;
use rig_config::faults::FaultKind;

const BASE: &str = include_str!("../scenarios/uncooperative-assistive.toml");

fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|v| if v.is_nan() {
            "nan".to_string()
        } else if v.is_infinite() {
            if v > 0.0 { "inf".into() } else { "-inf".into() }
        } else {
            format!("{v:?}")
        }),
        any::<i64>().prop_map(|v| v.to_string()),
        "[a-z-]{0,12}".prop_map(|s| format!("{s:?}")),
        proptest::collection::vec(0u32..0x4000_0000, 0..20).prop_map(|v| format!("{v:?}")),
        Just("true".to_string()),
        Just("\"bus-off\"".to_string()),
        Just("\"error-passive\"".to_string()),
        Just("\"plant\"".to_string()),
    ]
}

fn key() -> impl Strategy<Value = &'static str> {
    prop::sample::select(vec![
        "probability",
        "ids",
        "bits",
        "delay_s",
        "node",
        "rate_hz",
        "frame_id",
        "service",
        "topic",
        "field",
        "value",
        "seed",
        "error",
        "bogus",
    ])
}

fn kind() -> impl Strategy<Value = &'static str> {
    prop::sample::select(vec![
        "drop",
        "corrupt",
        "delay",
        "silence",
        "babble",
        "bus-off",
        "kill",
        "pause",
        "stall",
        "topic-value",
        "error-frame",
        "hang",
        "explode",
    ])
}

proptest! {
    #[test]
    fn the_loader_never_panics_and_accepted_faults_are_sane(
        entries in proptest::collection::vec(
            (kind(), any::<f64>(), any::<f64>(), proptest::collection::vec((key(), value()), 0..5)),
            0..4,
        ),
    ) {
        let mut text = BASE.to_string();
        for (i, (k, from, until, kv)) in entries.iter().enumerate() {
            text.push_str(&format!(
                "\n[[faults]]\nname = \"f{i}\"\nkind = \"{k}\"\nfrom_s = {}\nuntil_s = {}\n",
                if from.is_finite() { format!("{from:?}") } else { "nan".into() },
                if until.is_finite() { format!("{until:?}") } else { "nan".into() },
            ));
            let mut seen = std::collections::BTreeSet::new();
            for (key, v) in kv {
                if seen.insert(*key) {
                    text.push_str(&format!("{key} = {v}\n"));
                }
            }
        }
        if let Ok(s) = Scenario::from_toml_str(&text, "fuzz") {
            for f in &s.faults {
                prop_assert!(f.from_s.is_finite() && f.from_s >= 0.0 && f.until_s > f.from_s);
                if let Some(p) = f.probability {
                    prop_assert!((0.0..=1.0).contains(&p));
                }
                if matches!(f.kind, FaultKind::Drop | FaultKind::Corrupt) {
                    prop_assert!(f.probability.is_some());
                }
                prop_assert_eq!(f.error.is_some(), f.kind == FaultKind::ErrorFrame);
                if f.kind == FaultKind::Hang {
                    prop_assert!(f.service.is_some());
                }
                prop_assert!(f.ids.len() <= 16 && f.ids.iter().all(|&id| id <= 0x1FFF_FFFF));
            }
        }
    }
}
