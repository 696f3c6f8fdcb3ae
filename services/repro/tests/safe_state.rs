//! The reproduction says when a run ended in the rig's safe state (docs/reproduction.md §4):
//! Fig. 2.9's non-adaptive baseline (Z_A = [0.5, 1] against the weak driver Z_H = [0.1, 0.1])
//! grows the wheel-column torsion oscillation (docs/safety.md, "Finding: the four-modes
//! baseline's torsion oscillation") until the plant's torque range (|τ_T| > 40 N·m) latches the
//! motor driver's zero output; the adaptive run never gets there. Only the first segment
//! (15 s of the 60 s scenario) is run: seed 1's latch falls at ≈ 13.7 s.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_repro::{Case, CaseReport, draws_csv, plot, run_one_case_for, summary_csv};

/// The first segment of `four-modes` (seed 1, no draws), both policies.
fn first_segment() -> CaseReport {
    run_one_case_for(Case::FourModes, 0, None, Some(15.0)).unwrap()
}

/// The column `name` of every data row of a CSV text.
fn column(csv: &str, name: &str) -> Vec<String> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let i = header
        .iter()
        .position(|h| *h == name)
        .unwrap_or_else(|| panic!("no column {name} in {header:?}"));
    lines
        .map(|l| l.split(',').nth(i).unwrap_or("").to_string())
        .collect()
}

#[test]
fn four_modes_baseline_reports_its_torque_range_latch_and_the_adaptive_run_none() {
    let r = first_segment();
    assert_eq!(r.segments.len(), 1);
    let end = r.baseline.trace.samples.last().unwrap().t_s;
    assert!(end > 14.9 && end < 15.0, "{end}");

    // The baseline latches the safe state inside the run, on the plant's torque range.
    let l = r
        .baseline
        .trace
        .latch
        .as_ref()
        .expect("the baseline latched no safe state");
    assert_eq!((l.cause, l.source), ("torque-range", "plant"), "{l:?}");
    assert!(l.t_s > 8.0 && l.t_s < end, "latched at {} s", l.t_s);
    assert_eq!(l.limit, 40.0, "{l:?}");
    assert!(l.value.abs() > l.limit, "{l:?}");
    assert!(l.description.contains("torque-range"), "{l:?}");

    // Every sample from the latch on is flagged, and there the motor is off.
    for s in &r.baseline.trace.samples {
        assert_eq!(s.safe_state, s.t_s >= l.t_s, "t = {}", s.t_s);
        if s.t_s >= l.t_s {
            assert_eq!(s.tau_a, 0.0, "τ_A at {} s after the latch", s.t_s);
        }
    }
    // With the motor off the oscillation decays: below the limit, and < 10 N·m 1 s later.
    let late = r
        .baseline
        .trace
        .samples
        .iter()
        .filter(|s| s.t_s >= l.t_s + 1.0)
        .map(|s| s.tau_t.abs())
        .fold(0.0f64, f64::max);
    assert!(late < 10.0, "|τ_T| {late} N·m 1 s after the latch");

    // The adaptive run reports none.
    assert_eq!(r.adaptive.trace.latch, None);
    assert!(r.adaptive.trace.samples.iter().all(|s| !s.safe_state));
    assert_eq!(r.adaptive.latch_range().0, 0);
    assert_eq!(r.adaptive.latch_line(), None);

    // The outputs say so: summary.csv, draws.csv, the log line and the trace CSV.
    let sum = summary_csv(&r);
    let policy = column(&sum, "policy");
    let at = column(&sum, "latched_at_s");
    let cause = column(&sum, "latch_cause");
    let n = column(&sum, "mc_latched");
    for (k, p) in policy.iter().enumerate() {
        if p == "baseline" {
            assert_eq!(at[k], format!("{:.3}", l.t_s), "{sum}");
            assert_eq!(cause[k], "torque-range from plant", "{sum}");
            assert_eq!(n[k], "1", "{sum}");
        } else {
            assert_eq!(
                (at[k].as_str(), cause[k].as_str(), n[k].as_str()),
                ("", "", "0")
            );
        }
    }
    let draws = draws_csv(&r);
    assert_eq!(
        column(&draws, "latched_at_s"),
        [format!("{:.3}", l.t_s), String::new()],
        "{draws}"
    );
    let lines = r.latch_lines();
    assert_eq!(lines.len(), 1, "{lines:?}");
    assert!(
        lines[0].contains("baseline (seed 1): SAFE STATE latched at t = ")
            && lines[0].contains("torque-range from plant"),
        "{lines:?}"
    );
    let trace = rig_repro::trace_csv(&r.baseline.trace);
    let flags = column(&trace, "safe_state");
    assert_eq!(flags.first().map(String::as_str), Some("0"));
    assert_eq!(flags.last().map(String::as_str), Some("1"));

    // The figure marks it: the latch line's red in the baseline column only.
    let png = std::env::temp_dir().join(format!("rig-repro-latch-{}.png", std::process::id()));
    plot::figure(&r, &png).unwrap();
    let img = image::open(&png).unwrap().to_rgb8();
    let _ = std::fs::remove_file(&png);
    let (w, _) = img.dimensions();
    let red = |x_lo: u32, x_hi: u32| {
        img.enumerate_pixels()
            .filter(|(x, _, p)| *x >= x_lo && *x < x_hi && p.0 == [200, 0, 0])
            .count()
    };
    assert!(red(0, w / 2) > 200, "no latch line in the baseline column");
    assert_eq!(red(w / 2, w), 0, "a latch line in the adaptive column");
}
