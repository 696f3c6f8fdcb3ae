//! The convention map's shape (seed Fig. 4.4) and the outcome contrasts of Fig. 4.5-4.7, on a
//! 3 × 3 grid (w ∈ {0, ½, 1}) of the default configuration, and §4.3.1's classification.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::{InteractionMode, RigConfig};
use rig_conventions::map::{MapRequest, convention_map, map_point, write_csv};
use rig_conventions::{Interaction, MapPoint, Weights, classify};
use std::sync::atomic::{AtomicUsize, Ordering};

fn at(points: &[MapPoint], mode: InteractionMode, hr: f64, ar: f64) -> MapPoint {
    *points
        .iter()
        .find(|p| p.mode == mode && p.human_right == hr && p.automation_right == ar)
        .unwrap()
}

#[test]
fn the_map_has_the_seeds_shape_and_the_encounters_its_contrasts() {
    let cfg = RigConfig::preset("seed-ch4-assistive").unwrap();
    let req = MapRequest {
        modes: InteractionMode::ALL.to_vec(),
        points: 3,
        threads: 2,
    };
    let calls = AtomicUsize::new(0);
    let pts = convention_map(&cfg, &req, &|d, t| {
        assert!(d <= t && t == 27);
        calls.fetch_add(1, Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(pts.len(), 27);
    assert_eq!(calls.load(Ordering::Relaxed), 27);
    for p in &pts {
        assert_eq!(p.unconverged_steps, 0, "{p:?}");
    }
    use InteractionMode::*;
    for mode in InteractionMode::ALL {
        let mine: Vec<&MapPoint> = pts.iter().filter(|p| p.mode == mode).collect();
        let agree = [at(&pts, mode, 0.0, 0.0), at(&pts, mode, 1.0, 1.0)];
        let conflict = [at(&pts, mode, 0.0, 1.0), at(&pts, mode, 1.0, 0.0)];
        // V_coop: lowest where both agents pick the same path, highest where they pick
        // opposite ones (the seed's "extrema at [0,0] and [1,1]").
        for p in &mine {
            for a in &agree {
                assert!(a.cooperative <= p.cooperative, "{mode:?}: {a:?} vs {p:?}");
            }
            for c in &conflict {
                assert!(c.cooperative >= p.cooperative, "{mode:?}: {c:?} vs {p:?}");
            }
        }
        // Agreement: the vehicle takes the agreed side and the agents barely fight.
        for a in &agree {
            assert!(!a.hit, "{a:?}");
            assert_eq!(
                a.lateral_at_obstacle_m.signum(),
                if a.human_right == 1.0 { -1.0 } else { 1.0 }
            );
        }
        let max_comp = mine.iter().map(|p| p.competitive.abs()).fold(0.0, f64::max);
        match mode {
            // The competitive surface's extrema at [0,1] and [1,0]: the driver's cost below
            // the automation's in the assistive mode (a minimum), above it in the
            // active-safety mode (a maximum).
            Assistive | ActiveSafety => {
                for c in &conflict {
                    assert!(
                        (c.competitive.abs() - max_comp).abs() < 1e-9,
                        "{mode:?}: {c:?}"
                    );
                    assert_eq!(
                        c.competitive.signum(),
                        if mode == Assistive { -1.0 } else { 1.0 }
                    );
                }
            }
            // Equal impedances: the conflict is symmetric, J_H ≈ J_A there.
            Neutral => {
                for c in &conflict {
                    assert!(
                        c.competitive.abs() < 0.05 * max_comp,
                        "{c:?} max {max_comp}"
                    );
                }
            }
        }
    }
    // Fig. 4.5: neutral + reverse intent: the commands cancel and the vehicle hits.
    let n = at(&pts, Neutral, 1.0, 0.0);
    assert!(n.hit && n.lateral_at_obstacle_m.abs() < 0.5, "{n:?}");
    // Fig. 4.6: assistive: the driver's path (right, y < 0) even against the automation.
    let a = at(&pts, Assistive, 1.0, 0.0);
    assert!(!a.hit && a.lateral_at_obstacle_m < 0.0, "{a:?}");
    // Fig. 4.7: active safety: the automation's path (left), with a high |τ_T|.
    let s = at(&pts, ActiveSafety, 1.0, 0.0);
    assert!(!s.hit && s.lateral_at_obstacle_m > 0.0, "{s:?}");
    assert!(
        s.peak_sensor_torque_nm > 5.0 * a.peak_sensor_torque_nm,
        "{s:?} vs {a:?}"
    );
    let agree = at(&pts, ActiveSafety, 1.0, 1.0);
    assert!(
        agree.peak_sensor_torque_nm < 0.2 * s.peak_sensor_torque_nm,
        "{agree:?}"
    );

    // A point of the parallel map is the point computed alone, bit for bit.
    let alone = map_point(&cfg, Neutral, 0.5, 1.0).unwrap();
    assert_eq!(alone, at(&pts, Neutral, 0.5, 1.0));

    let mut csv = Vec::new();
    write_csv(&pts, &mut csv).unwrap();
    let text = String::from_utf8(csv).unwrap();
    assert_eq!(text.lines().count(), 28);
    assert!(text.lines().nth(1).unwrap().starts_with("assistive,0,0,"));
}

#[test]
fn the_classification_follows_section_4_3_1() {
    let eps = [0.2, 0.2, 0.2];
    let w = |r| Weights::from_right(r, 1.0);
    // The driver goes right (w_HR = 1): the three circles of Fig. 4.5-4.7.
    assert_eq!(classify(&w(1.0), &w(1.0), eps), Interaction::Cooperative);
    assert_eq!(classify(&w(1.0), &w(0.0), eps), Interaction::Uncooperative);
    assert_eq!(classify(&w(1.0), &w(0.5), eps), Interaction::Undecided);
    assert_eq!(classify(&w(0.2), &w(0.8), eps), Interaction::Uncooperative);
    assert_eq!(classify(&w(0.2), &w(0.3), eps), Interaction::Cooperative);
    assert_eq!(classify(&w(1.0), &w(0.7), eps), Interaction::Between);
    assert_eq!(
        classify(&w(0.55), &w(0.0), eps),
        Interaction::DriverUndecided
    );
    // Other thresholds move the boundaries.
    assert_eq!(
        classify(&w(1.0), &w(0.7), [0.2, 0.2, 0.35]),
        Interaction::Cooperative
    );
    assert_eq!(
        classify(&w(1.0), &w(0.65), [0.4, 0.2, 0.2]),
        Interaction::Undecided
    );
}
