//! The online agents of docs/conventions.md §11: no heap allocation per update (the Nash
//! solve included; a counting global allocator, per thread), the θ_H estimate against the
//! model's own state, the intent integrator, and bad inputs refused.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_config::RigConfig;
use rig_conventions::model::{
    AUTOMATION_INTENT, COLUMN, CoupledModel, HUMAN_INTENT, LATERAL, NX, YAW,
};
use rig_conventions::online::{IntentObserver, Measured, automation_view, human_intent_estimate};
use rig_conventions::{Agent, OnlineAgent, OnlineError};
use rig_testkit::alloc::{Counting, allocations};

#[global_allocator]
static GLOBAL: Counting = Counting;

fn cfg() -> RigConfig {
    RigConfig::preset("seed-ch4-assistive").unwrap()
}

/// What the rig would measure of the model's state `x` (θ̈_S from the model's derivative).
fn measured(model: &CoupledModel, x: &[f64; NX], u: &[f64; 2], station_m: f64) -> Measured {
    let dx = model.derivative(x, u);
    Measured {
        column_angle_rad: x[COLUMN],
        column_rate_rad_per_s: x[COLUMN + 1],
        column_accel_rad_per_s2: dx[COLUMN + 1],
        sensor_torque_nm: model.sensor_torque_nm(x),
        lateral_velocity_m_per_s: x[4],
        yaw_rate_rad_per_s: x[5],
        lateral_position_m: x[LATERAL],
        yaw_rad: x[YAW],
        station_m,
    }
}

/// Both online agents against the exact model for `steps` T_s (the automation on its
/// measured view with the true θ_H's estimate); returns the final state.
fn closed_loop(
    cfg: &RigConfig,
    a: &mut OnlineAgent,
    h: &mut OnlineAgent,
    steps: usize,
    observe: Option<()>,
    mut on_step: impl FnMut(usize, &[f64; NX], f64),
) -> [f64; NX] {
    let c = &cfg.conventions;
    let model = a.model().clone();
    let map = model.discretise(c.sample_time_s).unwrap();
    let v = model.speed_m_per_s();
    let mut x = [0.0; NX];
    let mut u = [0.0; 2];
    let mut observer = IntentObserver::new(cfg);
    for k in 0..steps {
        let station = v * k as f64 * c.sample_time_s;
        let m = measured(&model, &x, &u, station);
        let th = match observe {
            Some(_) => observer.update(&model, &m, a.predicted_other_rate()),
            None => human_intent_estimate(&model, &m, a.predicted_other_rate(), 0.05),
        };
        on_step(k, &x, th);
        let da = a.update(automation_view(&model, &m, th), station).unwrap();
        let dh = h.update(x, station).unwrap();
        assert_eq!(
            da.intent_rad, x[AUTOMATION_INTENT],
            "θ_A is the automation's integrator"
        );
        assert_eq!(
            dh.intent_rad, x[HUMAN_INTENT],
            "θ_H is the driver's integrator"
        );
        u = [dh.rate_rad_per_s, da.rate_rad_per_s];
        x = map.step(&x, &u);
    }
    x
}

#[test]
fn an_update_does_not_allocate_once_warm() {
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 16]);
    assert!(allocations() > before, "the counter counts");
    drop(v);
    let c = cfg();
    let mut a = OnlineAgent::new(&c, Agent::Automation).unwrap();
    let mut h = OnlineAgent::new(&c, Agent::Human).unwrap();
    // Warm up, then count over the conflict (2-4 s: the paths diverge at 50 m).
    closed_loop(&c, &mut a, &mut h, 1000, Some(()), |_, _, _| {});
    let mut a2 = OnlineAgent::new(&c, Agent::Automation).unwrap();
    let mut h2 = OnlineAgent::new(&c, Agent::Human).unwrap();
    let model = a2.model().clone();
    let map = model.discretise(c.conventions.sample_time_s).unwrap();
    let mut x = [0.0; NX];
    let v = model.speed_m_per_s();
    // The first updates of a fresh agent pair, outside the count.
    for k in 0..2 {
        let s = v * k as f64 * 0.002;
        let da = a2.update(x, s).unwrap();
        let dh = h2.update(x, s).unwrap();
        x = map.step(&x, &[dh.rate_rad_per_s, da.rate_rad_per_s]);
    }
    let before = allocations();
    for k in 2..2000 {
        let s = v * k as f64 * 0.002;
        let da = a2.update(x, s).unwrap();
        let dh = h2.update(x, s).unwrap();
        x = map.step(&x, &[dh.rate_rad_per_s, da.rate_rad_per_s]);
    }
    assert_eq!(allocations() - before, 0, "updates allocated");
}

#[test]
fn the_observed_intent_tracks_the_models_driver_where_the_raw_estimate_diverges() {
    let c = cfg();
    let run = |observe: Option<()>| {
        let mut a = OnlineAgent::new(&c, Agent::Automation).unwrap();
        let mut h = OnlineAgent::new(&c, Agent::Human).unwrap();
        let (mut worst, mut peak, mut err2, mut n) = (0.0f64, 0.0f64, 0.0, 0.0);
        let x = closed_loop(&c, &mut a, &mut h, 3000, observe, |_, x, th| {
            worst = worst.max((th - x[HUMAN_INTENT]).abs());
            peak = peak.max(x[HUMAN_INTENT].abs());
            err2 += (th - x[HUMAN_INTENT]).powi(2);
            n += 1.0;
        });
        (worst, peak, (err2 / n).sqrt(), x)
    };
    let (worst, peak, rms, x) = run(Some(()));
    println!("observer: θ_H peak {peak:.3} rad, estimate error RMS {rms:.4}, worst {worst:.4} rad");
    assert!(
        x.iter().all(|v| v.is_finite() && v.abs() < 1e3),
        "diverged: {x:?}"
    );
    assert!(peak > 0.5, "the driver never steered: {peak}");
    assert!(
        rms < 0.1 * peak,
        "estimate off by {rms} RMS at a peak of {peak}"
    );
    // The raw measurement in the loop: the automation's reaction feeds back into θ̂_H.
    let (_, raw_peak, _, raw_x) = run(None);
    println!("raw estimate: θ_H peak {raw_peak:.3e} rad");
    assert!(
        raw_x.iter().any(|v| !v.is_finite() || v.abs() > 1e3),
        "the raw estimate did not diverge: the observer may be unneeded"
    );
}

#[test]
fn bad_inputs_and_a_policy_for_the_driver_are_refused() {
    let c = cfg();
    let mut a = OnlineAgent::new(&c, Agent::Automation).unwrap();
    let mut x = [0.0; NX];
    x[3] = f64::NAN;
    assert!(matches!(
        a.update(x, 0.0),
        Err(OnlineError::NonFinite { what: "state", .. })
    ));
    assert!(matches!(
        a.update([0.0; NX], f64::INFINITY),
        Err(OnlineError::NonFinite {
            what: "station",
            ..
        })
    ));
    assert_eq!(a.updates(), 0, "a refused update changes nothing");
    let mut h = OnlineAgent::new(&c, Agent::Human).unwrap();
    assert!(matches!(
        h.load_policy("fig4-9"),
        Err(OnlineError::PolicyForDriver)
    ));
    let e = a.load_policy("/nonexistent/p.safetensors").unwrap_err();
    assert!(e.to_string().contains("/nonexistent/p.safetensors"), "{e}");
    a.load_policy("fig4-9").unwrap();
    assert!(a.adapts());
}
