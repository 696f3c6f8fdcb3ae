//! The simulated participants of chapter 3 (hal/emu/src/participant.rs,
//! docs/participants.md): population files and draws, a participant driving alone around
//! the obstacles on its instructed side, its reduction to rig-world's pursuit, its grip
//! force against the plant's normalisation, determinism and allocation-free stepping.

// A test crate: its helpers may unwrap (clippy's allow-unwrap-in-tests covers only #[test]s).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use rig_config::{GripRequest, RigConfig, Side};
use rig_emu::participant::{
    Distribution, POPULATION_FORMAT_VERSION, Participant, ParticipantOptions, ParticipantParams,
    ParticipantSample, Population, PopulationError, RunSetup, WorldView,
};
use rig_world::{
    Course, KinematicBicycle, PurePursuit, ReferencePath, RunPlan, SimOptions, simulate,
};

/// What the participant sees at `t`: the car's rear axle projected near the last station
/// (`hint`, updated).
fn view_of(course: &Course, car: &KinematicBicycle, hint: &mut f64, t: f64) -> WorldView {
    let rear = car.rear_axle();
    let proj = course.project_near(rear.position(), *hint, 10.0);
    *hint = proj.station_m;
    WorldView {
        t_s: t,
        rear_axle: rear,
        station_m: proj.station_m,
        lateral_m: proj.lateral_m,
    }
}

fn cfg() -> RigConfig {
    RigConfig::preset("seed-ch2-assistive").unwrap()
}

fn population() -> Population {
    Population::shipped("seed-ch3").unwrap()
}

fn world(cfg: &RigConfig, course_seed: u64, run_seed: u64) -> (Course, RunPlan) {
    let course = Course::generate(&cfg.course, course_seed).unwrap();
    let plan = RunPlan::new(&course, &cfg.protocol, run_seed).unwrap();
    (course, plan)
}

/// Eq. 3.3 as the plant's `grip.rs` computes it (clamped to [0, 1], NaN → 0), with a
/// participant's calibration, and its level: the first level with G ≤ upper.
fn grip_level(cfg: &RigConfig, calibration: (f64, f64), force_n: f64) -> usize {
    let (min, max) = calibration;
    let g = (force_n - min) / (max - min);
    let g = if g.is_nan() { 0.0 } else { g.clamp(0.0, 1.0) };
    cfg.grip
        .levels
        .iter()
        .position(|l| g <= l.upper)
        .unwrap_or(cfg.grip.levels.len() - 1)
}

fn requested_level(cfg: &RigConfig, g: GripRequest) -> usize {
    match g {
        GripRequest::High => cfg.grip.levels.len() - 1,
        GripRequest::Low => 0,
    }
}

/// One run of a participant alone: its θ_H steers the kinematic bicycle directly
/// (δ = θ_H / r_sw, automation off).
struct Run {
    /// Per obstacle: the smallest footprint-to-obstacle gap, m.
    gaps: Vec<f64>,
    /// Per obstacle: the centre of gravity's lateral offset when it passes the station.
    lateral_at: Vec<f64>,
    /// Per obstacle: the grip level (plant's normalisation) when the centre of gravity
    /// passes it, and the level asked.
    grip_at: Vec<(usize, usize)>,
    /// Every step's sample.
    samples: Vec<ParticipantSample>,
    /// Every step's view.
    views: Vec<WorldView>,
    /// Largest |lateral offset| of the centre of gravity off the obstacles' arcs.
    max_lateral_off_arcs_m: f64,
}

fn drive_alone(
    cfg: &RigConfig,
    course: &Course,
    plan: &RunPlan,
    params: &ParticipantParams,
    dt: f64,
) -> Run {
    drive_alone_to(cfg, course, plan, params, dt, false)
}

/// As [`drive_alone`]; `to_end`: to the course's end, else to 40 m past the last obstacle.
fn drive_alone_to(
    cfg: &RigConfig,
    course: &Course,
    plan: &RunPlan,
    params: &ParticipantParams,
    dt: f64,
    to_end: bool,
) -> Run {
    let setup = RunSetup {
        course,
        plan,
        pursuit: &cfg.pursuit,
        vehicle: &cfg.vehicle,
    };
    let mut p = Participant::new(
        params,
        &setup,
        ParticipantOptions {
            min_step_s: dt,
            ..ParticipantOptions::default()
        },
    )
    .unwrap();
    let start = course.pose_at(cfg.vehicle.cg_to_rear_axle_m);
    let mut car = KinematicBicycle::from_config(&cfg.vehicle, start).unwrap();
    let r_sw = cfg.vehicle.steering_ratio;
    let r = course.obstacle_radius_m();
    let (fl, fw) = (
        cfg.pursuit.footprint_length_m,
        cfg.pursuit.footprint_width_m,
    );
    let n = course.obstacles().len();
    let (mut gaps, mut lateral_at) = (vec![f64::INFINITY; n], vec![f64::NAN; n]);
    let mut grip_at = vec![(usize::MAX, usize::MAX); n];
    let (mut hint, mut cg_hint) = (0.0, cfg.vehicle.cg_to_rear_axle_m);
    let mut prev_cg_station = f64::NEG_INFINITY;
    let end = if to_end {
        course.length_m() - 1.0
    } else {
        course.obstacles()[n - 1].station_m + 40.0
    };
    let mut samples = Vec::new();
    let mut views = Vec::new();
    let mut max_off = 0.0f64;
    let arcs = (
        cfg.pursuit.avoid_start_before_m,
        cfg.pursuit.avoid_end_after_m,
    );
    for k in 0..200_000u64 {
        let t = k as f64 * dt;
        let view = view_of(course, &car, &mut hint, t);
        let s = p.step(t, dt, &view);
        let cg = course.project_near(car.pose.position(), cg_hint, 10.0);
        cg_hint = cg.station_m;
        let rect = car.footprint(fl, fw);
        for (i, o) in course.obstacles().iter().enumerate() {
            if (cg.station_m - o.station_m).abs() < 15.0 {
                let gap = rect.distance_to(course.point_at(o.station_m)) - r;
                gaps[i] = gaps[i].min(gap);
            }
            if prev_cg_station < o.station_m && cg.station_m >= o.station_m {
                lateral_at[i] = cg.lateral_m;
                grip_at[i] = (
                    grip_level(cfg, params.calibration_n(), s.grip_force_n),
                    requested_level(cfg, plan.obstacles[i].grip),
                );
            }
        }
        let on_arc = course.obstacles().iter().any(|o| {
            cg.station_m > o.station_m - arcs.0 - 5.0 && cg.station_m < o.station_m + arcs.1 + 25.0
        });
        if !on_arc {
            max_off = max_off.max(cg.lateral_m.abs());
        }
        prev_cg_station = cg.station_m;
        samples.push(s);
        views.push(view);
        if cg.station_m > end {
            break;
        }
        car.step(dt, s.intent.angle_rad / r_sw);
    }
    Run {
        gaps,
        lateral_at,
        grip_at,
        samples,
        views,
        max_lateral_off_arcs_m: max_off,
    }
}

/// The participant at a corner of the population's bounds: the slowest (largest delay and
/// lag) or the quickest, the noisiest, with the shortest or longest look-ahead.
fn corner(pop: &Population, slow: bool, long_look_ahead: bool) -> ParticipantParams {
    let pick = |d: &Distribution| if slow { d.bounds().1 } else { d.bounds().0 };
    let mut p = pop.draw_one(1, 0);
    p.reaction_delay_s = pick(&pop.reaction_delay_s);
    p.neuromuscular_lag_s = pick(&pop.neuromuscular_lag_s);
    p.steering_noise_rad = pop.steering_noise_rad.bounds().1;
    p.look_ahead_m = if long_look_ahead {
        pop.look_ahead_m.bounds().1
    } else {
        pop.look_ahead_m.bounds().0
    };
    p.grip_noise_n = pop.grip_noise_n.bounds().1;
    p
}

// ---------------------------------------------------------------------------------------
// Populations
// ---------------------------------------------------------------------------------------

fn params_as_array(p: &ParticipantParams) -> [f64; 16] {
    [
        p.reaction_delay_s,
        p.neuromuscular_lag_s,
        p.steering_noise_rad,
        p.steering_noise_time_constant_s,
        p.look_ahead_m,
        p.impedance_transition_s,
        p.high_grip_damping_nms_per_rad,
        p.high_grip_stiffness_nm_per_rad,
        p.low_grip_damping_nms_per_rad,
        p.low_grip_stiffness_nm_per_rad,
        p.relaxed_grip_n,
        p.max_grip_n,
        p.high_grip_normalised,
        p.low_grip_normalised,
        p.grip_noise_n,
        p.grip_noise_time_constant_s,
    ]
}

fn dists(pop: &Population) -> [Distribution; 16] {
    [
        pop.reaction_delay_s,
        pop.neuromuscular_lag_s,
        pop.steering_noise_rad,
        pop.steering_noise_time_constant_s,
        pop.look_ahead_m,
        pop.impedance_transition_s,
        pop.high_grip_damping_nms_per_rad,
        pop.high_grip_stiffness_nm_per_rad,
        pop.low_grip_damping_nms_per_rad,
        pop.low_grip_stiffness_nm_per_rad,
        pop.relaxed_grip_n,
        pop.max_grip_n,
        pop.high_grip_normalised,
        pop.low_grip_normalised,
        pop.grip_noise_n,
        pop.grip_noise_time_constant_s,
    ]
}

#[test]
fn population_draws_are_deterministic_and_within_their_bounds() {
    let pop = population();
    assert_eq!(pop.format_version, POPULATION_FORMAT_VERSION);
    pop.check_against_grip(&cfg().grip, "seed-ch3").unwrap();
    let d = dists(&pop);
    let mut n_normal_inside = 0u64;
    let mut n_normal = 0u64;
    for seed in 0..200u64 {
        let a = pop.draw(27, seed).unwrap();
        let b = pop.draw(27, seed).unwrap();
        assert_eq!(a, b, "seed {seed}: same seed, same participants");
        // Prefix-stable: the first 10 of 27 are the 10 of a draw of 10.
        assert_eq!(&a[..10], &pop.draw(10, seed).unwrap()[..]);
        for (i, p) in a.iter().enumerate() {
            assert_eq!(p.id, format!("sim-{:03}", i + 1));
            assert_eq!(p.index, i as u64);
            p.check().unwrap();
            for (j, (x, dist)) in params_as_array(p).iter().zip(d.iter()).enumerate() {
                let (lo, hi) = dist.bounds();
                assert!(
                    x.is_finite() && *x >= lo && *x <= hi,
                    "seed {seed} participant {i} field {} = {x} outside [{lo}, {hi}]",
                    Population::FIELDS[j].0
                );
                if matches!(dist, Distribution::Normal { .. }) {
                    n_normal += 1;
                    n_normal_inside += u64::from(*x > lo && *x < hi);
                }
            }
            assert!(p.max_grip_n > p.relaxed_grip_n);
            assert!(p.high_grip_normalised > p.low_grip_normalised);
        }
    }
    // Truncated normals are drawn, not clamped: (almost) no draw sits on a bound.
    assert!(n_normal > 0);
    assert!(
        n_normal_inside >= n_normal - 5,
        "{n_normal_inside} of {n_normal} inside"
    );
    let a = pop.draw(27, 1).unwrap();
    let b = pop.draw(27, 2).unwrap();
    assert_ne!(a, b, "different seeds differ");
    assert_ne!(a[0], a[1], "participants differ");
}

#[test]
fn population_draws_have_their_distributions_moments() {
    let pop = population();
    let ps = pop.draw(20_000, 7).unwrap();
    let n = ps.len() as f64;
    let mean = |f: fn(&ParticipantParams) -> f64| ps.iter().map(f).sum::<f64>() / n;
    // Uniform [10, 14): mean 12, sd 4/√12 = 1.155 → the mean's sd 0.008.
    assert!((mean(|p| p.look_ahead_m) - 12.0).abs() < 0.05);
    // Normal(0.2, 0.03) truncated symmetrically to [0.14, 0.26]: mean 0.2 (its sd 0.0002).
    assert!((mean(|p| p.reaction_delay_s) - 0.2).abs() < 0.005);
    // §3.2.3's pairs: high [1, 0.1], low [0.1, 0.02] (symmetric truncation keeps the mean).
    assert!((mean(|p| p.high_grip_damping_nms_per_rad) - 1.0).abs() < 0.005);
    assert!((mean(|p| p.high_grip_stiffness_nm_per_rad) - 0.1).abs() < 0.0005);
    assert!((mean(|p| p.low_grip_damping_nms_per_rad) - 0.1).abs() < 0.0005);
    assert!((mean(|p| p.low_grip_stiffness_nm_per_rad) - 0.02).abs() < 0.0001);
}

#[test]
fn population_files_round_trip() {
    let pop = population();
    let dir = std::env::temp_dir().join(format!("rig-participants-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("pop.toml");
    pop.save(&path).unwrap();
    assert_eq!(Population::load(&path).unwrap(), pop);
    std::fs::remove_dir_all(&dir).ok();
}

fn shipped_text() -> &'static str {
    rig_config::populations::population_text("seed-ch3").unwrap()
}

fn load_err(text: &str) -> PopulationError {
    Population::from_toml_str(text, "bad-pop.toml").unwrap_err()
}

#[test]
fn a_bad_population_file_gives_an_error_naming_file_and_field() {
    let base = shipped_text();
    let cases: &[(&str, &str, &str)] = &[
        // (replace, with, the field the error must name)
        (
            "sd = 0.03, min = 0.14",
            "sd = -0.03, min = 0.14",
            "reaction_delay_s.sd",
        ),
        (
            "look_ahead_m = { dist = \"uniform\", min = 10.0, max = 14.0 }",
            "look_ahead_m = { dist = \"uniform\", min = 10.0, max = 1e9 }",
            "look_ahead_m.max",
        ),
        (
            "look_ahead_m = { dist = \"uniform\", min = 10.0, max = 14.0 }",
            "look_ahead_m = { dist = \"uniform\", min = 15.0, max = 14.0 }",
            "look_ahead_m.min",
        ),
        (
            "max_grip_n = { dist = \"uniform\", min = 45.0",
            "max_grip_n = { dist = \"uniform\", min = 6.0",
            "max_grip_n.min",
        ),
        (
            "high_grip_normalised = { dist = \"uniform\", min = 0.85",
            "high_grip_normalised = { dist = \"uniform\", min = 0.1",
            "high_grip_normalised.min",
        ),
        (
            "mean = 0.1, sd = 0.02, min = 0.06",
            "mean = 0.5, sd = 0.02, min = 0.06",
            "neuromuscular_lag_s.mean",
        ),
        // Shape errors: a missing key inside a distribution, an unknown distribution, an
        // unknown top-level field, a missing field.
        (
            "look_ahead_m = { dist = \"uniform\", min = 10.0, max = 14.0 }",
            "look_ahead_m = { dist = \"uniform\", min = 10.0 }",
            "look_ahead_m",
        ),
        (
            "look_ahead_m = { dist = \"uniform\"",
            "look_ahead_m = { dist = \"cauchy\"",
            "look_ahead_m",
        ),
        (
            "look_ahead_m = { dist = \"uniform\", min = 10.0, max = 14.0 }",
            "look_ahead_m = { dist = \"uniform\", min = 10.0, max = 14.0, mean = 3 }",
            "look_ahead_m",
        ),
        (
            "id_prefix = \"sim\"",
            "id_prefix = \"sim\"\nshoe_size = 3",
            "shoe_size",
        ),
        (
            "id_prefix = \"sim\"",
            "id_prefix = \"Sim Ulated\"",
            "id_prefix",
        ),
        (
            "grip_noise_time_constant_s = { dist = \"fixed\", value = 0.2 }",
            "",
            "grip_noise_time_constant_s",
        ),
    ];
    for (from, to, field) in cases {
        assert!(base.contains(from), "the shipped file has {from:?}");
        let text = base.replacen(from, to, 1);
        let e = load_err(&text);
        let msg = e.to_string();
        assert!(
            msg.contains("bad-pop.toml") && msg.contains(field),
            "{field}: {msg}"
        );
        assert!(e.fields().contains(field), "{field}: {:?}", e.fields());
    }
    // The version is checked first.
    let e = load_err(&base.replacen("format_version = 1", "format_version = 2", 1));
    assert!(matches!(e, PopulationError::Version { .. }), "{e}");
    assert!(e.to_string().contains("bad-pop.toml"));
    let e = load_err(&base.replacen("format_version = 1", "", 1));
    assert!(matches!(e, PopulationError::Version { .. }), "{e}");
    // Not TOML.
    let e = load_err("format_version = [");
    assert!(matches!(e, PopulationError::Parse { .. }), "{e}");
    // A file on disk names its path.
    let e = Population::load(std::path::Path::new("/nonexistent/pop.toml")).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/pop.toml"), "{e}");
    // Damaged files never panic.
    for cut in (0..base.len()).step_by(97) {
        if base.is_char_boundary(cut) {
            let _ = Population::from_toml_str(&base[..cut], "cut.toml");
        }
    }
    // A population whose grips cross the grip levels' boundaries is refused against them.
    let mut pop = population();
    pop.high_grip_normalised = Distribution::Uniform { min: 0.7, max: 0.9 };
    let e = pop.check_against_grip(&cfg().grip, "p.toml").unwrap_err();
    assert!(e.fields().contains(&"high_grip_normalised.min"), "{e}");
    pop.low_grip_normalised = Distribution::Uniform { min: 0.1, max: 0.3 };
    let e = pop.check_against_grip(&cfg().grip, "p.toml").unwrap_err();
    assert!(e.fields().contains(&"low_grip_normalised.max"), "{e}");
    // Too many participants.
    assert!(population().draw(1_000_000, 1).is_err());
}

#[test]
fn bad_parameters_and_plans_are_refused() {
    let cfg = cfg();
    let (course, plan) = world(&cfg, 1, 1);
    let setup = RunSetup {
        course: &course,
        plan: &plan,
        pursuit: &cfg.pursuit,
        vehicle: &cfg.vehicle,
    };
    let mut p = population().draw_one(1, 0);
    p.reaction_delay_s = -0.1;
    let e = Participant::new(&p, &setup, ParticipantOptions::default()).unwrap_err();
    assert!(e.to_string().contains("reaction_delay_s"), "{e}");
    let mut p = population().draw_one(1, 0);
    p.max_grip_n = p.relaxed_grip_n;
    let e = Participant::new(&p, &setup, ParticipantOptions::default()).unwrap_err();
    assert!(e.to_string().contains("max_grip_n"), "{e}");
    let p = population().draw_one(1, 0);
    let (other, _) = world(&cfg, 2, 1);
    let wrong = RunSetup {
        course: &other,
        ..setup
    };
    assert!(Participant::new(&p, &wrong, ParticipantOptions::default()).is_err());
    let bad_opts = ParticipantOptions {
        min_step_s: 0.0,
        ..ParticipantOptions::default()
    };
    assert!(Participant::new(&p, &setup, bad_opts).is_err());
}

// ---------------------------------------------------------------------------------------
// Driving alone
// ---------------------------------------------------------------------------------------

fn assert_avoids_on_its_side(run: &Run, plan: &RunPlan, what: &str) {
    for (i, o) in plan.obstacles.iter().enumerate() {
        // docs/participants.md: every corner of the population stays ≥ 0.35 m clear.
        assert!(
            run.gaps[i] >= 0.35,
            "{what}: obstacle {i}: footprint within {:.3} m of the obstacle (< 0.35 m)",
            run.gaps[i]
        );
        let lat = run.lateral_at[i];
        assert!(
            lat.is_finite() && lat.signum() == o.human_side.sign(),
            "{what}: obstacle {i}: lateral {lat:.3} m, asked {:?}",
            o.human_side
        );
    }
}

#[test]
fn a_participant_alone_avoids_every_obstacle_on_its_instructed_side() {
    let cfg = cfg();
    let pop = population();
    let mut least_gap = f64::INFINITY;
    let mut least_pass = f64::INFINITY;
    let mut runs = 0;
    for course_seed in 0..16u64 {
        let (course, plan) = world(&cfg, course_seed, 100 + course_seed);
        for params in pop.draw(3, 1000 + course_seed).unwrap() {
            let run = drive_alone(&cfg, &course, &plan, &params, 0.01);
            assert_avoids_on_its_side(&run, &plan, &format!("course {course_seed} {}", params.id));
            least_gap = least_gap.min(run.gaps.iter().copied().fold(f64::INFINITY, f64::min));
            least_pass = least_pass.min(
                run.lateral_at
                    .iter()
                    .map(|x| x.abs())
                    .fold(f64::INFINITY, f64::min),
            );
            runs += 1;
        }
    }
    println!(
        "{runs} runs: smallest footprint gap {least_gap:.3} m, smallest |lateral| at an obstacle {least_pass:.3} m"
    );
}

#[test]
fn the_populations_corner_participants_still_avoid_every_obstacle() {
    let cfg = cfg();
    let pop = population();
    let mut least_gap = f64::INFINITY;
    for (slow, long) in [(true, false), (true, true), (false, false), (false, true)] {
        let mut p = corner(&pop, slow, long);
        for course_seed in [3u64, 11, 42, 77, 5, 8] {
            p.noise_seed = course_seed;
            let (course, plan) = world(&cfg, course_seed, course_seed);
            let run = drive_alone(&cfg, &course, &plan, &p, 0.01);
            let what = format!("corner slow={slow} long={long} course {course_seed}");
            assert_avoids_on_its_side(&run, &plan, &what);
            least_gap = least_gap.min(run.gaps.iter().copied().fold(f64::INFINITY, f64::min));
        }
    }
    println!("corner participants: smallest footprint gap {least_gap:.3} m");
}

#[test]
fn at_the_rigs_1_khz_a_participant_avoids_and_keeps_the_lane() {
    let cfg = cfg();
    let (course, plan) = world(&cfg, 5, 5);
    let p = population().draw_one(5, 0);
    let run = drive_alone_to(&cfg, &course, &plan, &p, 1e-3, true);
    assert_avoids_on_its_side(&run, &plan, "1 kHz");
    // Away from the arcs it keeps close to the centreline (noise and turns included).
    assert!(
        run.max_lateral_off_arcs_m < 0.5,
        "{}",
        run.max_lateral_off_arcs_m
    );
    println!(
        "1 kHz: smallest gap {:.3} m, largest |lateral| off the arcs {:.3} m",
        run.gaps.iter().copied().fold(f64::INFINITY, f64::min),
        run.max_lateral_off_arcs_m
    );
}

#[test]
fn an_obstacle_enters_the_path_only_once_visible() {
    let cfg = cfg();
    let (course, plan) = world(&cfg, 9, 9);
    let p = population().draw_one(9, 0);
    let run = drive_alone(&cfg, &course, &plan, &p, 0.01);
    let vis = course.spec().visibility_m;
    for (s, v) in run.samples.iter().zip(&run.views) {
        let expected = course
            .obstacles()
            .iter()
            .filter(|o| o.station_m - v.station_m <= vis)
            .count();
        assert_eq!(s.visible, expected);
    }
    // A participant whose look-ahead reaches beyond the visibility does not steer around
    // an obstacle it cannot see: until the first one is visible it steers as on the
    // centreline.
    let mut far = p.clone();
    far.look_ahead_m = 60.0;
    far.reaction_delay_s = 0.0;
    far.neuromuscular_lag_s = 0.0;
    far.steering_noise_rad = 0.0;
    let setup = RunSetup {
        course: &course,
        plan: &plan,
        pursuit: &cfg.pursuit,
        vehicle: &cfg.vehicle,
    };
    let mut part = Participant::new(&far, &setup, ParticipantOptions::default()).unwrap();
    let mut own = cfg.pursuit.clone();
    own.look_ahead_m = 60.0;
    let pp = PurePursuit::from_config(&own, &cfg.vehicle).unwrap();
    let centre = ReferencePath::centreline(&course);
    let full = part.full_path().clone();
    let first = course.obstacles()[0].station_m;
    let mut differs_from_full = false;
    for k in 0..((first - vis) as usize) {
        let s = k as f64;
        let pose = course.pose_at(s);
        let view = WorldView {
            t_s: s,
            rear_axle: pose,
            station_m: s,
            lateral_m: 0.0,
        };
        let out = part.step(s, 1.0, &view);
        let c = pp.steer(&centre, pose, s, 10.0).column_angle_rad;
        assert_eq!(out.intent.angle_rad, c, "station {s}");
        if pp.steer(&full, pose, s, 10.0).column_angle_rad != c {
            differs_from_full = true;
        }
    }
    assert!(
        differs_from_full,
        "the 60 m look-ahead reaches the first arc before the obstacle is visible"
    );
}

// ---------------------------------------------------------------------------------------
// Reduction to rig-world's pursuit, delay and lag
// ---------------------------------------------------------------------------------------

fn ideal(pop: &Population, cfg: &RigConfig) -> ParticipantParams {
    let mut p = pop.draw_one(3, 0);
    p.reaction_delay_s = 0.0;
    p.neuromuscular_lag_s = 0.0;
    p.steering_noise_rad = 0.0;
    p.look_ahead_m = cfg.pursuit.look_ahead_m;
    p
}

#[test]
fn with_no_delay_lag_or_noise_the_participant_is_rig_worlds_pursuit() {
    let cfg = cfg();
    for seed in [1u64, 2, 3] {
        let (course, plan) = world(&cfg, seed, seed);
        let p = ideal(&population(), &cfg);
        let dt = 0.01;
        let run = drive_alone(&cfg, &course, &plan, &p, dt);
        // rig-world's simulate drives the automation's pursuit on the same path (the
        // participant's sides) from the same start: the same trajectory.
        let path =
            ReferencePath::around_obstacles(&course, &plan.human_sides(), &cfg.pursuit).unwrap();
        let pp = PurePursuit::from_config(&cfg.pursuit, &cfg.vehicle).unwrap();
        let trace = simulate(
            &path,
            &pp,
            &cfg.vehicle,
            &cfg.pursuit,
            SimOptions {
                dt_s: dt,
                max_time_s: 200.0,
            },
        )
        .unwrap();
        let r_sw = cfg.vehicle.steering_ratio;
        let mut worst = 0.0f64;
        for (k, (s, v)) in run.samples.iter().zip(&run.views).enumerate() {
            // Open loop on the same pose: θ_H is exactly the pursuit's θ_A.
            let cmd = pp.steer(&path, v.rear_axle, v.station_m, 10.0);
            assert_eq!(s.intent.angle_rad, cmd.column_angle_rad, "step {k}");
            assert_eq!(s.desired_rad, cmd.column_angle_rad);
            // Closed loop: the same trajectory as simulate's.
            let tr = &trace.samples[k];
            worst = worst.max((tr.column_angle_rad - s.intent.angle_rad).abs());
            assert!((tr.road_wheel_angle_rad * r_sw - s.intent.angle_rad).abs() < 1e-9);
        }
        assert!(worst < 1e-9, "seed {seed}: {worst}");
    }
}

/// Views of a vehicle weaving across the centreline of a course (open loop), every `dt`.
fn weaving_views(course: &Course, dt: f64, n: usize) -> Vec<WorldView> {
    (0..n)
        .map(|k| {
            let t = k as f64 * dt;
            let s = 5.0 + 13.0 * t;
            let lat = 0.8 * (1.3 * t).sin();
            let c = course.pose_at(s);
            let p = course.offset_point(s, lat);
            WorldView {
                t_s: t,
                rear_axle: rig_world::Pose {
                    x: p.x,
                    y: p.y,
                    heading: c.heading + 0.05 * (0.7 * t).cos(),
                },
                station_m: s,
                lateral_m: lat,
            }
        })
        .collect()
}

#[test]
fn the_reaction_delay_delays_and_the_lag_is_first_order() {
    let cfg = cfg();
    let (course, plan) = world(&cfg, 4, 4);
    let setup = RunSetup {
        course: &course,
        plan: &plan,
        pursuit: &cfg.pursuit,
        vehicle: &cfg.vehicle,
    };
    let dt = 1e-3;
    let views = weaving_views(&course, dt, 3000);
    // Delay 0.25 s = 250 steps, no lag, no noise: θ_H(t) = u(t − 0.25).
    let mut p = ideal(&population(), &cfg);
    p.reaction_delay_s = 0.25;
    let mut part = Participant::new(&p, &setup, ParticipantOptions::default()).unwrap();
    let out: Vec<ParticipantSample> = views.iter().map(|v| part.step(v.t_s, dt, v)).collect();
    for k in 300..out.len() {
        let want = out[k - 250].desired_rad;
        assert!(
            (out[k].intent.angle_rad - want).abs() < 1e-9,
            "step {k}: {} vs {want}",
            out[k].intent.angle_rad
        );
    }
    // Before the delay has passed, θ_H holds the first command.
    assert_eq!(out[100].intent.angle_rad, out[0].desired_rad);
    // Lag 0.1 s, no delay: θ_H follows τ θ̇ = u − θ (exact step with u held), and θ̇_H is
    // that derivative.
    let mut p = ideal(&population(), &cfg);
    p.neuromuscular_lag_s = 0.1;
    let mut part = Participant::new(&p, &setup, ParticipantOptions::default()).unwrap();
    let out: Vec<ParticipantSample> = views.iter().map(|v| part.step(v.t_s, dt, v)).collect();
    let phi = (-dt / 0.1f64).exp();
    let mut theta = out[0].desired_rad;
    for (k, s) in out.iter().enumerate() {
        assert!((s.intent.angle_rad - theta).abs() < 1e-12, "step {k}");
        assert!((s.intent.rate_rad_per_s - (s.desired_rad - theta) / 0.1).abs() < 1e-9);
        theta = s.desired_rad + (theta - s.desired_rad) * phi;
    }
    // The lag smooths: θ_H's largest step is below the command's.
    let jump = |f: &dyn Fn(&ParticipantSample) -> f64| {
        out.windows(2)
            .map(|w| (f(&w[1]) - f(&w[0])).abs())
            .fold(0.0, f64::max)
    };
    assert!(jump(&|s| s.intent.angle_rad) <= jump(&|s| s.desired_rad));
}

// ---------------------------------------------------------------------------------------
// Grip and impedance
// ---------------------------------------------------------------------------------------

#[test]
fn the_grip_force_maps_to_the_requested_level_through_the_plants_normalisation() {
    let cfg = cfg();
    let pop = population();
    let (mut hits, mut total) = (0u64, 0u64);
    let (mut settled_hits, mut settled_total) = (0u64, 0u64);
    for course_seed in 0..6u64 {
        let (course, plan) = world(&cfg, course_seed, course_seed);
        for p in pop.draw(4, 50 + course_seed).unwrap() {
            // Noise-free and settled: exactly the level's normalised grip.
            for g in [GripRequest::High, GripRequest::Low] {
                assert_eq!(
                    grip_level(&cfg, p.calibration_n(), p.grip_force_n(g)),
                    requested_level(&cfg, g),
                    "{} {g:?}",
                    p.id
                );
            }
            let run = drive_alone(&cfg, &course, &plan, &p, 0.01);
            for (got, want) in &run.grip_at {
                total += 1;
                hits += u64::from(got == want);
            }
            // Every step once the request has settled (5 τ_Z after it took effect), until
            // the next obstacle's sign: the grip's level is the level asked.
            let settle = p.reaction_delay_s + 5.0 * p.impedance_transition_s;
            let mut since: Option<(usize, f64)> = None;
            for (s, v) in run.samples.iter().zip(&run.views) {
                if s.visible > 0 && since.is_none_or(|(n, _)| n != s.visible) {
                    since = Some((s.visible, v.t_s));
                }
                if let Some((n, t0)) = since
                    && v.t_s - t0 > settle
                {
                    let want = requested_level(&cfg, plan.obstacles[n - 1].grip);
                    assert_eq!(s.grip, plan.obstacles[n - 1].grip);
                    settled_total += 1;
                    settled_hits +=
                        u64::from(grip_level(&cfg, p.calibration_n(), s.grip_force_n) == want);
                }
            }
        }
    }
    let at_obstacles = hits as f64 / total as f64;
    let settled = settled_hits as f64 / settled_total as f64;
    println!(
        "grip level = level asked: {hits}/{total} obstacle passes ({:.2} %), {settled_hits}/{settled_total} settled steps ({:.2} %)",
        100.0 * at_obstacles,
        100.0 * settled
    );
    assert!(at_obstacles >= 0.95, "{at_obstacles}");
    assert!(settled >= 0.97, "{settled}");
}

#[test]
fn impedance_and_grip_switch_smoothly_between_the_levels() {
    let cfg = cfg();
    let (course, plan) = world(&cfg, 2, 2);
    let mut p = population().draw_one(2, 0);
    p.grip_noise_n = 0.0;
    let run = drive_alone(&cfg, &course, &plan, &p, 1e-3);
    let lo = p.impedance(GripRequest::Low);
    let hi = p.impedance(GripRequest::High);
    // Z_H and the noise-free grip stay between the levels and move by at most the
    // first-order step dt/τ_Z of the gap per step (no jump).
    let max_step = 1e-3 / p.impedance_transition_s;
    for w in run.samples.windows(2) {
        let (a, b) = (w[0], w[1]);
        assert!((0.0..=1.0).contains(&b.grip_activation));
        assert!((b.grip_activation - a.grip_activation).abs() <= max_step * 1.0001);
        let k = b.impedance.stiffness_nm_per_rad;
        assert!(k >= lo.stiffness_nm_per_rad - 1e-15 && k <= hi.stiffness_nm_per_rad + 1e-15);
        let f_lo = p.grip_force_n(GripRequest::Low);
        let f_hi = p.grip_force_n(GripRequest::High);
        assert!(b.grip_force_n >= f_lo - 1e-9 && b.grip_force_n <= f_hi + 1e-9);
    }
    // Settled at the end of the run: the last request's level exactly.
    let last = run.samples.last().unwrap();
    let want = p.impedance(plan.obstacles.last().unwrap().grip);
    assert!((last.impedance.damping_nms_per_rad - want.damping_nms_per_rad).abs() < 1e-6);
    assert!((last.impedance.stiffness_nm_per_rad - want.stiffness_nm_per_rad).abs() < 1e-7);
    // Before the first obstacle is visible: the initial (low) grip.
    assert_eq!(run.samples[0].grip, GripRequest::Low);
    assert_eq!(run.samples[0].impedance, lo);
    // The request changes at the obstacles' signs only: at most one change per obstacle.
    let changes = run
        .samples
        .windows(2)
        .filter(|w| w[0].grip != w[1].grip)
        .count();
    assert!(changes <= plan.obstacles.len(), "{changes}");
    assert!(changes >= 1);
}

// ---------------------------------------------------------------------------------------
// Determinism and allocation
// ---------------------------------------------------------------------------------------

fn fingerprint(samples: &[ParticipantSample]) -> Vec<[u64; 5]> {
    samples
        .iter()
        .map(|s| {
            [
                s.intent.angle_rad.to_bits(),
                s.intent.rate_rad_per_s.to_bits(),
                s.impedance.damping_nms_per_rad.to_bits(),
                s.impedance.stiffness_nm_per_rad.to_bits(),
                s.grip_force_n.to_bits(),
            ]
        })
        .collect()
}

#[test]
fn same_seed_and_inputs_give_bit_identical_outputs() {
    let cfg = cfg();
    let (course, plan) = world(&cfg, 6, 6);
    let p = population().draw_one(6, 2);
    let a = drive_alone(&cfg, &course, &plan, &p, 0.01);
    let b = drive_alone(&cfg, &course, &plan, &p, 0.01);
    assert_eq!(fingerprint(&a.samples), fingerprint(&b.samples));
    // Another noise seed: other outputs.
    let mut q = p.clone();
    q.noise_seed ^= 1;
    let c = drive_alone(&cfg, &course, &plan, &q, 0.01);
    assert_ne!(fingerprint(&a.samples), fingerprint(&c.samples));
    // Open loop on the same views, twice.
    let setup = RunSetup {
        course: &course,
        plan: &plan,
        pursuit: &cfg.pursuit,
        vehicle: &cfg.vehicle,
    };
    let views = weaving_views(&course, 1e-3, 2000);
    let run = || {
        let mut part = Participant::new(&p, &setup, ParticipantOptions::default()).unwrap();
        views
            .iter()
            .map(|v| part.step(v.t_s, 1e-3, v))
            .collect::<Vec<_>>()
    };
    assert_eq!(fingerprint(&run()), fingerprint(&run()));
}

#[test]
fn side_sign_convention_is_left_positive() {
    assert_eq!(Side::Left.sign(), 1.0);
    assert_eq!(Side::Right.sign(), -1.0);
}

// Counts the calling thread's allocations (the test kit's allocator).
#[global_allocator]
static GLOBAL: rig_testkit::alloc::Counting = rig_testkit::alloc::Counting;

#[test]
fn stepping_a_participant_does_not_allocate() {
    let cfg = cfg();
    let (course, plan) = world(&cfg, 8, 8);
    let p = population().draw_one(8, 0);
    let setup = RunSetup {
        course: &course,
        plan: &plan,
        pursuit: &cfg.pursuit,
        vehicle: &cfg.vehicle,
    };
    let mut part = Participant::new(&p, &setup, ParticipantOptions::default()).unwrap();
    let start = course.pose_at(cfg.vehicle.cg_to_rear_axle_m);
    let mut car = KinematicBicycle::from_config(&cfg.vehicle, start).unwrap();
    let probe = rig_testkit::alloc::allocations();
    std::hint::black_box(vec![1u8; 4]);
    assert_eq!(
        rig_testkit::alloc::allocations(),
        probe + 1,
        "the counter counts"
    );
    let dt = 1e-3;
    let mut hint = 0.0;
    let before = rig_testkit::alloc::allocations();
    // 40 s at 1 kHz: through several obstacles' signs, grip changes and the delay line's
    // wrap-around.
    let mut visible = 0;
    for k in 0..40_000u64 {
        let t = k as f64 * dt;
        let view = view_of(&course, &car, &mut hint, t);
        let s = part.step(t, dt, &view);
        visible = s.visible;
        car.step(dt, s.intent.angle_rad / cfg.vehicle.steering_ratio);
    }
    assert_eq!(rig_testkit::alloc::allocations(), before, "step allocated");
    assert!(visible >= 5, "{visible}");
}
