//! `rig replay RUN`: a lock-step recording's inputs fed back through the plant's and the
//! modulator's step functions, in one process, in the recorded order.
//!
//! Step k of a lock-step run, as recorded (phase 5 sees every message of the step):
//! the plant got the sensor sample of step k, the impedance command of step k−1 and the
//! motor status of step k−1, and produced the motor request and the rig state of step k;
//! the modulator got that rig state and produced the impedance command of step k (when
//! one was due). Replay does the same with the recorded inputs:
//!
//! * `--verify`: every output is compared, field by field and bit for bit, with the
//!   recording; the first divergence is reported (topic, sequence number, step, field,
//!   both values) and the exit code is 1. Not compared: `ImpedanceCommand.solve_ns` (the
//!   policy's solve time on the host's clock).
//! * `--modulator-config NEW`: the modulator runs with the recorded configuration with
//!   NEW's tables merged over it (e.g. a `[host.modulator]` or `[nmpc]` table), the plant
//!   with the recorded one; the plant gets the new modulator's commands (the sensor
//!   samples and motor statuses stay the recorded ones: the hardware's answer is not
//!   re-simulated). The result is a new recording (`--out DIR`, default `RUN-replay`) with
//!   the recorded inputs and the new outputs, which `rig export` and `rig replay --verify`
//!   read like any other.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use rig_config::{RigConfig, Scenario};
use rig_contract::{ImpedanceCommand, MotorCommandRequest, MotorStatus, RigState, SensorSample};
use rig_modulator::Modulator;
use rig_plant::PlantLoop;
use rig_recorder::{
    Counters, Fields, Header, ReadError, Record, RecordingReader, RecordingWriter, StreamCount,
    StreamId, Value, WriteError,
};

use crate::SupervisorError;
use crate::recording::recording_path;

/// `rig replay`'s options.
#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// The run: a directory holding run.rigrec, or a recording file (of a lock-step run).
    pub run: PathBuf,
    /// Check that the plant's and the modulator's outputs are bit-identical to the
    /// recording; report the first divergence.
    #[arg(long)]
    pub verify: bool,
    /// A TOML file whose tables are merged over the recorded configuration for the
    /// modulator (e.g. `[host.modulator]`); writes a new recording.
    #[arg(long, value_name = "FILE")]
    pub modulator_config: Option<PathBuf>,
    /// Run directory of the new recording [default: RUN-replay].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Why a replay could not run. Names the file and what in it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// The recording could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The new recording could not be written.
    #[error(transparent)]
    Write(#[from] WriteError),
    /// Not a lock-step recording.
    #[error(
        "replay {path}: the recording is of a {clock} run; replay needs a lock-step recording (rig up --clock lock-step --record DIR)"
    )]
    NotLockstep {
        /// The recording.
        path: PathBuf,
        /// Its clock.
        clock: String,
    },
    /// The header's configuration or scenario does not load, or a step function cannot
    /// be built from it.
    #[error("replay {path}: {what}: {reason}")]
    Setup {
        /// The file (recording or modulator configuration).
        path: PathBuf,
        /// What was being loaded.
        what: &'static str,
        /// The cause.
        reason: String,
    },
    /// The recording's messages do not form lock-step steps.
    #[error("replay {path}: record {record} at byte {offset}: {reason}")]
    Inconsistent {
        /// The recording.
        path: PathBuf,
        /// Record index.
        record: u64,
        /// Byte offset.
        offset: u64,
        /// What is wrong.
        reason: String,
    },
}

/// The first output that differs from the recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Divergence {
    /// The topic.
    pub topic: &'static str,
    /// The recorded message's sequence number (the replayed one's if none was recorded).
    pub seq: u64,
    /// The step.
    pub step: u64,
    /// The field (`(message)` when one side has a message and the other none).
    pub field: String,
    /// The recorded value (`None`: no message recorded).
    pub recorded: Option<Value>,
    /// The replayed value (`None`: no message produced).
    pub replayed: Option<Value>,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let show = |v: Option<Value>| {
            v.map_or("(none)".to_string(), |v| {
                let mut s = String::new();
                v.write_csv(&mut s);
                s
            })
        };
        write!(
            f,
            "first divergence: {} seq {} (step {}) field {}: recorded {}, replayed {}",
            self.topic,
            self.seq,
            self.step,
            self.field,
            show(self.recorded),
            show(self.replayed)
        )
    }
}

/// What a replay did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReplayReport {
    /// Steps replayed.
    pub steps: u64,
    /// Messages compared (with `--verify`).
    pub compared: u64,
    /// The first divergence (with `--verify`).
    pub divergence: Option<Divergence>,
    /// The new recording (with a modulator configuration).
    pub written: Option<PathBuf>,
}

/// Fields never compared: host timing, not a function of the inputs.
const NOT_COMPARED: &[(&str, &str)] = &[("ImpedanceCommand", "solve_ns")];

fn compare<T: Fields>(
    topic: &'static str,
    step: u64,
    recorded: Option<&T>,
    replayed: Option<&T>,
) -> Option<Divergence> {
    let seq_of = |m: &T| {
        let mut v = Vec::new();
        m.values(&mut v);
        match v.first() {
            Some(Value::U64(s)) => *s,
            _ => 0,
        }
    };
    match (recorded, replayed) {
        (None, None) => None,
        (Some(r), None) | (None, Some(r)) => Some(Divergence {
            topic,
            seq: seq_of(r),
            step,
            field: "(message)".into(),
            recorded: recorded.map(|_| Value::Bool(true)),
            replayed: replayed.map(|_| Value::Bool(true)),
        }),
        (Some(a), Some(b)) => {
            let (mut va, mut vb) = (Vec::new(), Vec::new());
            a.values(&mut va);
            b.values(&mut vb);
            T::schema()
                .iter()
                .zip(va.iter().zip(&vb))
                .find(|((name, _), (x, y))| {
                    !x.bits_eq(**y) && !NOT_COMPARED.contains(&(T::TYPE_NAME, *name))
                })
                .map(|((name, _), (x, y))| Divergence {
                    topic,
                    seq: seq_of(a),
                    step,
                    field: (*name).into(),
                    recorded: Some(*x),
                    replayed: Some(*y),
                })
        }
    }
}

/// One recorded step's messages.
#[derive(Debug, Default, Clone)]
struct StepIn {
    step: u64,
    t_ns: u64,
    last: bool,
    sample: Option<SensorSample>,
    request: Option<MotorCommandRequest>,
    motor: Option<MotorStatus>,
    state: Option<RigState>,
    impedance: Option<ImpedanceCommand>,
}

fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

fn setup<'a>(path: &'a Path, what: &'static str) -> impl Fn(String) -> ReplayError + 'a {
    move |reason| ReplayError::Setup {
        path: path.into(),
        what,
        reason,
    }
}

/// The modulator's configuration: the recorded one with `file`'s tables merged over it.
fn modulator_config(recorded: &str, file: &Path) -> Result<RigConfig, ReplayError> {
    let text = std::fs::read_to_string(file).map_err(|e| setup(file, "reading")(e.to_string()))?;
    let over: toml::Table =
        toml::from_str(&text).map_err(|e| setup(file, "parsing")(e.to_string()))?;
    let mut base: toml::Table = toml::from_str(recorded)
        .map_err(|e| setup(file, "the recorded configuration")(e.to_string()))?;
    merge(&mut base, over);
    let merged = toml::to_string(&base).map_err(|e| setup(file, "merging")(e.to_string()))?;
    let origin = file.display().to_string();
    RigConfig::from_toml_str(&merged, &origin)
        .map_err(|e| setup(file, "the merged configuration")(e.to_string()))
}

struct Replayer {
    plant: PlantLoop,
    modulator: Modulator,
    seq_request: u64,
    seq_state: u64,
    seq_impedance: u64,
    prev_impedance: Option<ImpedanceCommand>,
    prev_motor: Option<MotorStatus>,
    closed_loop: bool,
}

struct StepOut {
    request: MotorCommandRequest,
    state: RigState,
    impedance: Option<ImpedanceCommand>,
}

impl Replayer {
    fn step(&mut self, s: &StepIn) -> StepOut {
        let t = s.t_ns;
        if let Some(x) = &s.sample {
            let _ = self.plant.on_sensor_sample(x, t);
        }
        if let Some(c) = self.prev_impedance.take() {
            let _ = self.plant.on_impedance(&c, t);
        }
        if let Some(m) = self.prev_motor.take() {
            self.plant.on_motor_status(&m, t);
        }
        let out = self.plant.step(t);
        self.plant.drain_faults(|_| {});
        let mut request = out.request;
        request.stamp.seq = self.seq_request;
        self.seq_request += 1;
        let mut state = out.state;
        state.stamp.seq = self.seq_state;
        self.seq_state += 1;
        // The modulator sees the replayed state in closed loop, the recorded one when
        // verifying (the same, unless the plant diverged: then the modulator is still
        // checked on its own).
        let input = if self.closed_loop {
            state
        } else {
            s.state.unwrap_or(state)
        };
        self.modulator.on_rig_state(&input, t);
        let impedance = self.modulator.step(t).map(|mut c| {
            c.stamp.seq = self.seq_impedance;
            self.seq_impedance += 1;
            c
        });
        self.prev_impedance = if self.closed_loop {
            impedance
        } else {
            s.impedance
        };
        self.prev_motor = s.motor;
        StepOut {
            request,
            state,
            impedance,
        }
    }
}

/// Replays `recording`; with `modulator` a merged configuration file, writes a new
/// recording into `out`.
pub fn run(
    recording: &Path,
    verify: bool,
    modulator: Option<&Path>,
    out: Option<&Path>,
) -> Result<ReplayReport, ReplayError> {
    let mut r = RecordingReader::open(recording)?;
    let header = r.header()?;
    if header.clock != "lock-step" {
        return Err(ReplayError::NotLockstep {
            path: recording.into(),
            clock: header.clock,
        });
    }
    let origin = format!("{} (header)", recording.display());
    let cfg = RigConfig::from_toml_str(&header.config_toml, &origin)
        .map_err(|e| setup(recording, "the recorded configuration")(e.to_string()))?;
    let scenario = Scenario::from_toml_str(&header.scenario_toml, &origin)
        .map_err(|e| setup(recording, "the recorded scenario")(e.to_string()))?;
    let mod_cfg = match modulator {
        Some(f) => modulator_config(&header.config_toml, f)?,
        None => cfg.clone(),
    };
    let plant =
        PlantLoop::new(&cfg).map_err(|e| setup(recording, "building the plant")(e.to_string()))?;
    let mut m = Modulator::for_scenario(&mod_cfg, &scenario)
        .map_err(|e| setup(recording, "building the modulator")(e.to_string()))?;
    m.set_start_ns(0);
    let mut rp = Replayer {
        plant,
        modulator: m,
        seq_request: 0,
        seq_state: 0,
        seq_impedance: 0,
        prev_impedance: None,
        prev_motor: None,
        closed_loop: modulator.is_some(),
    };
    let mut writer = match (modulator, out) {
        (Some(f), Some(dir)) => {
            std::fs::create_dir_all(dir)
                .map_err(|e| setup(dir, "creating the output directory")(e.to_string()))?;
            let mut h: Header = header.clone();
            h.config_toml = mod_cfg
                .to_toml_string()
                .map_err(|e| setup(f, "writing the merged configuration")(e.to_string()))?;
            h.versions
                .push(("replayed-from".into(), recording.display().to_string()));
            h.versions
                .push(("modulator-config".into(), f.display().to_string()));
            let path = dir.join(rig_recorder::RECORDING_FILE);
            Some(RecordingWriter::create(&path, &h, 1 << 20, false)?)
        }
        _ => None,
    };
    let mut report = ReplayReport::default();
    let mut cur: Option<StepIn> = None;
    let mut counts = [0u64; 5];
    loop {
        let rec = r.next_record()?;
        let boundary = matches!(rec, None | Some(Record::Step { .. }));
        if boundary
            && let Some(s) = cur.take()
            && !s.last
        {
            let o = rp.step(&s);
            report.steps += 1;
            if verify && report.divergence.is_none() {
                report.divergence = compare(
                    StreamId::MotorRequest.topic(),
                    s.step,
                    s.request.as_ref(),
                    Some(&o.request),
                )
                .or_else(|| {
                    compare(
                        StreamId::RigState.topic(),
                        s.step,
                        s.state.as_ref(),
                        Some(&o.state),
                    )
                })
                .or_else(|| {
                    compare(
                        StreamId::Impedance.topic(),
                        s.step,
                        s.impedance.as_ref(),
                        o.impedance.as_ref(),
                    )
                });
                report.compared += 2 + u64::from(s.impedance.is_some());
            }
            if let Some(w) = writer.as_mut() {
                w.step(s.step, s.t_ns, false)?;
                if let Some(x) = &s.sample {
                    w.message(x, s.t_ns)?;
                    counts[0] += 1;
                }
                w.message(&o.request, s.t_ns)?;
                counts[1] += 1;
                if let Some(x) = &s.motor {
                    w.message(x, s.t_ns)?;
                    counts[2] += 1;
                }
                w.message(&o.state, s.t_ns)?;
                counts[3] += 1;
                if let Some(c) = &o.impedance {
                    w.message(c, s.t_ns)?;
                    counts[4] += 1;
                }
            }
        }
        let Some(rec) = rec else { break };
        match rec {
            Record::Step { step, t_ns, last } => {
                cur = Some(StepIn {
                    step,
                    t_ns,
                    last,
                    ..StepIn::default()
                });
            }
            Record::Message { stream, values, .. } => {
                let Some(s) = cur.as_mut() else {
                    if matches!(
                        StreamId::from_id(stream),
                        Some(StreamId::SensorSample | StreamId::RigState)
                    ) {
                        return Err(ReplayError::Inconsistent {
                            path: recording.into(),
                            record: r.records().saturating_sub(1),
                            offset: r.record_offset(),
                            reason: "a message of the rig's loop before the first step marker"
                                .into(),
                        });
                    }
                    continue;
                };
                match StreamId::from_id(stream) {
                    Some(StreamId::SensorSample) => s.sample = Some(r.decode(stream, &values)?),
                    Some(StreamId::MotorRequest) => s.request = Some(r.decode(stream, &values)?),
                    Some(StreamId::MotorStatus) => s.motor = Some(r.decode(stream, &values)?),
                    Some(StreamId::RigState) => s.state = Some(r.decode(stream, &values)?),
                    Some(StreamId::Impedance) => s.impedance = Some(r.decode(stream, &values)?),
                    _ => {}
                }
            }
            _ => {}
        }
        // Verifying only: stop at the first divergence; writing: go on to the end.
        if verify && writer.is_none() && report.divergence.is_some() {
            break;
        }
    }
    if let Some(w) = writer {
        let path = w.path().to_path_buf();
        let ids = [
            StreamId::SensorSample,
            StreamId::MotorRequest,
            StreamId::MotorStatus,
            StreamId::RigState,
            StreamId::Impedance,
        ];
        let records = w.records();
        w.finish(&Counters {
            at_ns: 0,
            streams: ids
                .iter()
                .zip(counts)
                .map(|(s, n)| StreamCount {
                    stream: *s as u8,
                    received: n,
                    lost: 0,
                })
                .collect(),
            can_received: 0,
            can_lost: 0,
            records,
        })?;
        report.written = Some(path);
    }
    if let Some(t) = r.truncation() {
        tracing::warn!(
            "rig replay: {}: {t}; replayed the complete steps before it",
            recording.display()
        );
    }
    Ok(report)
}

/// `rig replay`.
pub fn replay(args: &ReplayArgs) -> Result<ExitCode, SupervisorError> {
    let rec = recording_path(&args.run);
    let out = args.modulator_config.as_ref().map(|_| {
        args.out.clone().unwrap_or_else(|| {
            let mut s = args.run.as_os_str().to_owned();
            s.push("-replay");
            PathBuf::from(s)
        })
    });
    if !args.verify && args.modulator_config.is_none() {
        return Err(SupervisorError::Setup {
            what: "rig replay".into(),
            reason: "nothing to do: give --verify and/or --modulator-config FILE".into(),
        });
    }
    let report = run(
        &rec,
        args.verify,
        args.modulator_config.as_deref(),
        out.as_deref(),
    )
    .map_err(|e| SupervisorError::Setup {
        what: "rig replay".into(),
        reason: e.to_string(),
    })?;
    if let Some(p) = &report.written {
        println!(
            "rig replay: {} steps; new recording {}",
            report.steps,
            p.display()
        );
    }
    if args.verify {
        match &report.divergence {
            None => println!(
                "rig replay: verified: {} steps, {} messages bit-identical to {}",
                report.steps,
                report.compared,
                rec.display()
            ),
            Some(d) => {
                println!("rig replay: {} steps replayed; {d}", report.steps);
                return Ok(ExitCode::FAILURE);
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
