//! `rig metrics RUN...`: the five per-obstacle metrics of seed §3.2.5 (rig-study) from the
//! recordings of study runs alone: the course and plan from the header's scenario, the track
//! from the `rig/world/state` and `rig/plant/state` streams, the scheme from
//! `rig/modulator/impedance`. One CSV row per obstacle and run (docs/study.md).

use crate::SupervisorError;
use crate::offline::recording::recording_path;
use rig_config::{RigConfig, Scenario};
use rig_contract::{ImpedanceCommand, RigState, SchemeCode, SensorSample, WorldState};
use rig_recorder::{Record, RecordingReader};
use rig_study::{CSV_HEADER, MetricsGeometry, ObstacleMetrics, TrackSample, csv_row};
use std::collections::{BTreeSet, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// `rig metrics`' options.
#[derive(Debug, clap::Args)]
pub struct MetricsArgs {
    /// Study runs: directories holding run.rigrec, or recording files (lock-step or real
    /// time).
    #[arg(required = true, value_name = "RUN")]
    pub runs: Vec<PathBuf>,
    /// Write the CSV here [default: standard output].
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

fn failed(run: &Path, reason: impl std::fmt::Display) -> SupervisorError {
    SupervisorError::Setup {
        what: format!("rig metrics {}", run.display()),
        reason: reason.to_string(),
    }
}

/// The metrics' sample of one cycle: its world state, the rig state's τ_T and the grip
/// force of the sensor sample that rig state used (`RigState::sensor_seq`; the rig state
/// itself carries only the normalised grip).
pub fn track_sample(w: &WorldState, differential_torque_nm: f64, grip_force_n: f64) -> TrackSample {
    TrackSample {
        t_s: w.stamp.t_ns as f64 * 1e-9,
        pose: rig_world::Pose {
            x: w.vehicle_x_m,
            y: w.vehicle_y_m,
            heading: w.vehicle_heading_rad,
        },
        station_m: w.station_m,
        lateral_m: w.lateral_offset_m,
        differential_torque_nm,
        grip_force_n,
    }
}

/// One run's metrics, its participant and the schemes in force.
#[derive(Debug, Clone)]
pub struct RunMetrics {
    /// The participant's id.
    pub participant: String,
    /// The schemes the impedance commands carried, `+`-joined (`assistive`).
    pub scheme: String,
    /// Per obstacle.
    pub obstacles: Vec<ObstacleMetrics>,
}

/// The metrics of one recording.
pub fn run_metrics(run: &Path) -> Result<RunMetrics, SupervisorError> {
    let file = recording_path(run);
    let mut r = RecordingReader::open(&file).map_err(|e| failed(run, e))?;
    let header = r.header().map_err(|e| failed(run, e))?;
    let origin = format!("{} (header)", file.display());
    let cfg =
        RigConfig::from_recorded_toml(&header.config_toml, &origin).map_err(|e| failed(run, e))?;
    let scenario =
        Scenario::from_toml_str(&header.scenario_toml, &origin).map_err(|e| failed(run, e))?;
    let study = scenario.study.as_ref().ok_or_else(|| {
        failed(
            run,
            format!(
                "scenario {} is no study run (no [study] section): no course to measure on",
                scenario.name
            ),
        )
    })?;
    let files = rig_world::StudyFiles::of(&cfg, study, None).map_err(|e| failed(run, e))?;
    let mut worlds: Vec<WorldState> = Vec::new();
    // Per cycle time: τ_T and the sequence number of the sensor sample used.
    let mut torque: HashMap<u64, (f64, u64)> = HashMap::new();
    let mut grip: HashMap<u64, f64> = HashMap::new();
    let mut schemes = BTreeSet::new();
    while let Some(rec) = r.next_record().map_err(|e| failed(run, e))? {
        if let Record::Message { stream, values, .. } = rec {
            if let Some(w) = r
                .decode_as::<WorldState>(stream, &values)
                .map_err(|e| failed(run, e))?
            {
                worlds.push(w);
            } else if let Some(s) = r
                .decode_as::<RigState>(stream, &values)
                .map_err(|e| failed(run, e))?
            {
                torque.insert(s.stamp.t_ns, (s.sensor_torque_nm, s.sensor_seq));
            } else if let Some(s) = r
                .decode_as::<SensorSample>(stream, &values)
                .map_err(|e| failed(run, e))?
            {
                grip.insert(s.stamp.seq, s.grip_force_n);
            } else if let Some(c) = r
                .decode_as::<ImpedanceCommand>(stream, &values)
                .map_err(|e| failed(run, e))?
            {
                schemes.insert(c.scheme);
            }
        }
    }
    if worlds.is_empty() {
        return Err(failed(run, "the recording has no world states (stream 12)"));
    }
    let mut track = Vec::with_capacity(worlds.len());
    for w in &worlds {
        // The plant publishes the state and the world of a cycle together, with its time.
        let (tau, sensor_seq) = torque.get(&w.stamp.t_ns).copied().ok_or_else(|| {
            failed(
                run,
                format!(
                    "world state seq {} (t = {} ns) has no rig state of its cycle",
                    w.stamp.seq, w.stamp.t_ns
                ),
            )
        })?;
        // A cycle before any sensor sample used none (the plant's sequence 0): no grip.
        let force = match grip.get(&sensor_seq) {
            Some(f) => *f,
            None if sensor_seq == 0 => 0.0,
            None => {
                return Err(failed(
                    run,
                    format!(
                        "world state seq {}: its cycle's rig state used sensor sample seq {sensor_seq}, which the recording does not hold",
                        w.stamp.seq
                    ),
                ));
            }
        };
        track.push(track_sample(w, tau, force));
    }
    let obstacles = rig_study::obstacle_metrics(
        &files.course,
        &files.plan,
        &MetricsGeometry::from_config(&cfg),
        &track,
    )
    .map_err(|e| failed(run, e))?;
    let scheme = schemes
        .iter()
        .map(|c| SchemeCode::from_code(*c).map_or("unknown", SchemeCode::name))
        .collect::<Vec<_>>()
        .join("+");
    Ok(RunMetrics {
        participant: study.participant.clone(),
        scheme,
        obstacles,
    })
}

/// `rig metrics`.
pub fn metrics(args: &MetricsArgs) -> Result<ExitCode, SupervisorError> {
    let mut text = String::from(CSV_HEADER);
    text.push('\n');
    let mut rows = 0usize;
    for run in &args.runs {
        let m = run_metrics(run)?;
        let name = run.display().to_string();
        for o in &m.obstacles {
            text.push_str(&csv_row(&name, &m.participant, &m.scheme, o));
            text.push('\n');
            rows += 1;
        }
        let hits = m.obstacles.iter().filter(|o| o.hit).count();
        eprintln!(
            "rig metrics: {name}: participant {}, scheme {}, {} obstacles measured, {hits} hit",
            m.participant,
            m.scheme,
            m.obstacles.len()
        );
    }
    match &args.out {
        Some(path) => std::fs::write(path, &text).map_err(|e| failed(path, e))?,
        None => std::io::stdout()
            .write_all(text.as_bytes())
            .map_err(|e| failed(Path::new("-"), e))?,
    }
    if let Some(path) = &args.out {
        eprintln!("rig metrics: {rows} rows in {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}
