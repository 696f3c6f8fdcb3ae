//! `rig replay RUN`: a lock-step recording's inputs fed back through the plant's and the
//! modulator's step functions, in one process, in the recorded order.
//!
//! Step k of a lock-step run, as recorded (phase 5 sees every message of the step):
//! the plant got the sensor sample of step k, the impedance command of step k−1 and the
//! motor status of step k−1, and produced the motor request and the rig state of step k;
//! the modulator got that rig state and produced the impedance command of step k (when
//! one was due). Replay does the same with the recorded inputs, for the *complete* steps
//! only: a step is complete when the next step's marker (or the finish marker) follows it.
//! What follows the last complete step of a run that did not finish (a cut file, a killed
//! `rig up`: e.g. the plant's shutdown zero request in a step without a successor) is
//! reported, never compared or replayed.
//!
//! * `--verify`: every output is compared, field by field and bit for bit, with the
//!   recording; the first divergence is reported (topic, sequence number, step, field,
//!   both values) and the exit code is 1. Not compared: `ImpedanceCommand.solve_ns` (the
//!   policy's solve time on the host's clock). Exit code 0 only when the recording is
//!   complete (finish marker, end record, not cut) and every step matches; 2 when every
//!   complete step matches but the recording is incomplete (as `rig export`).
//! * `--modulator-config NEW`: the modulator runs with the recorded configuration with
//!   NEW's tables merged over it, the plant with the recorded one. NEW may only hold what
//!   the modulator reads and the plant does not: `[automation]` (but not
//!   `voltage_feedback_inertia`, the plant's), `[host.modulator]` and `[nmpc]`; anything
//!   else, an empty change and a merged configuration that does not validate (a modulator
//!   period that is not a multiple of the plant's included) are refused. The plant gets
//!   the new modulator's commands (the sensor samples and motor statuses stay the recorded
//!   ones: the hardware's answer is not re-simulated). The result is a new recording
//!   (`--out DIR`, default `RUN-replay` next to RUN) with the recorded inputs and the new
//!   outputs, which `rig export` and `rig replay --verify` read like any other. It is
//!   written to `DIR/run.rigrec.partial-<pid>` and renamed to `DIR/run.rigrec` at the end
//!   (a failed or killed replay leaves no half file under the final name); an existing
//!   `DIR/run.rigrec` is refused unless `--force`, and the recording being replayed is
//!   never overwritten.

use std::path::{Component, Path, PathBuf};
use std::process::ExitCode;

use rig_config::{RigConfig, Scenario};
use rig_contract::{
    ImpedanceCommand, MotorCommandRequest, MotorStatus, Recorded, RigState, SensorSample,
};
use rig_modulator::Modulator;
use rig_plant::PlantLoop;
use rig_recorder::{
    Counters, Header, RECORDING_FILE, ReadError, Record, RecordingReader, RecordingWriter,
    StreamCount, StreamId, Value, WriteError,
};

use crate::SupervisorError;
use crate::offline::recording::recording_path;

/// `rig replay`'s options.
#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// The run: a directory holding run.rigrec, or a recording file (of a lock-step run).
    pub run: PathBuf,
    /// Check that the plant's and the modulator's outputs are bit-identical to the
    /// recording; report the first divergence.
    #[arg(long)]
    pub verify: bool,
    /// A TOML file of `[automation]`, `[host.modulator]` and `[nmpc]` keys merged over the
    /// recorded configuration for the modulator; writes a new recording.
    #[arg(long, value_name = "FILE")]
    pub modulator_config: Option<PathBuf>,
    /// Run directory of the new recording [default: RUN-replay].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Replace an existing run.rigrec in the output directory (never the recording being
    /// replayed).
    #[arg(long)]
    pub force: bool,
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
        "{path}: the recording is of a {clock} run; replay needs a lock-step recording (rig up --clock lock-step --record DIR)"
    )]
    NotLockstep {
        /// The recording.
        path: PathBuf,
        /// Its clock.
        clock: String,
    },
    /// The header's configuration or scenario does not load, a step function cannot be
    /// built from it, or the modulator configuration is refused.
    #[error("{path}: {what}: {reason}")]
    Setup {
        /// The file (recording or modulator configuration).
        path: PathBuf,
        /// What was being loaded.
        what: &'static str,
        /// The cause.
        reason: String,
    },
    /// A configuration (the header's, or the merged one) does not load; the message names
    /// its origin.
    #[error("{0}")]
    Config(String),
    /// The new recording's place is refused (it exists, or it is the recording itself) or
    /// cannot be made.
    #[error("--out {dir}: {reason}")]
    Output {
        /// The output directory.
        dir: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The recording's messages do not form lock-step steps.
    #[error("{path}: record {record} at byte {offset}: {reason}")]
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
    /// Complete steps replayed.
    pub steps: u64,
    /// The simulated time of the last complete step replayed, ns.
    pub last_t_ns: Option<u64>,
    /// Messages compared (with `--verify`).
    pub compared: u64,
    /// The first divergence (with `--verify`).
    pub divergence: Option<Divergence>,
    /// The new recording (with a modulator configuration).
    pub written: Option<PathBuf>,
    /// Why the recording is incomplete (`None`: finish marker, end record, not cut; or
    /// not known because verifying stopped at a divergence).
    pub incomplete: Option<String>,
}

/// Fields never compared: host timing, not a function of the inputs.
const NOT_COMPARED: &[(&str, &str)] = &[("ImpedanceCommand", "solve_ns")];

fn compare<T: Recorded>(
    step: u64,
    recorded: Option<&T>,
    replayed: Option<&T>,
) -> Option<Divergence> {
    let topic = T::TOPIC.spec.name;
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

/// The messages a replay writes, per stream: the streams of [`StepIn`], each listed in the
/// end record (also when none was written), in id order.
struct Written(Vec<(StreamId, u64)>);

impl Written {
    fn new() -> Self {
        let mut ids = [
            SensorSample::STREAM,
            MotorCommandRequest::STREAM,
            MotorStatus::STREAM,
            RigState::STREAM,
            ImpedanceCommand::STREAM,
        ];
        ids.sort_unstable();
        Self(ids.into_iter().map(|s| (s, 0)).collect())
    }

    /// Writes `m` and counts it.
    fn write<T: Recorded>(
        &mut self,
        w: &mut RecordingWriter,
        m: &T,
        rx_ns: u64,
    ) -> Result<(), WriteError> {
        w.message(m, rx_ns)?;
        if let Some((_, n)) = self.0.iter_mut().find(|(s, _)| *s == T::STREAM) {
            *n += 1;
        }
        Ok(())
    }

    /// The end record's counters.
    fn streams(&self) -> Vec<StreamCount> {
        self.0
            .iter()
            .map(|(s, n)| StreamCount {
                stream: *s as u8,
                received: *n,
                lost: 0,
            })
            .collect()
    }
}

/// One recorded step's messages.
#[derive(Debug, Default, Clone)]
struct StepIn {
    step: u64,
    t_ns: u64,
    last: bool,
    /// Records after the marker (messages and frames).
    records: u64,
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

/// What `--modulator-config` may change: the tables the modulator reads and the plant does
/// not (rig-modulator: `host.modulator`, `automation.initial_*`, and with the NMPC policy
/// `nmpc` and the `automation` gains; rig-plant reads `automation.voltage_feedback_inertia`).
pub const MODULATOR_TABLES: &str =
    "[automation] (but not voltage_feedback_inertia, the plant's), [host.modulator], [nmpc]";

/// The dotted keys under `prefix` in `v` (at most a few, for messages).
fn keys_of(prefix: &str, v: &toml::Value, out: &mut Vec<String>) {
    match v {
        toml::Value::Table(t) if !t.is_empty() => {
            for (k, v) in t {
                keys_of(&format!("{prefix}.{k}"), v, out);
            }
        }
        _ => out.push(prefix.to_string()),
    }
}

fn not_the_modulators(table: &str, v: &toml::Value) -> String {
    let mut keys = Vec::new();
    keys_of(table, v, &mut keys);
    let shown: Vec<&str> = keys.iter().take(4).map(String::as_str).collect();
    let more = if keys.len() > shown.len() {
        ", ..."
    } else {
        ""
    };
    let what = if v.is_table() {
        format!("[{table}] ({}{more})", shown.join(", "))
    } else {
        format!("key {table}")
    };
    format!(
        "{what} is not the modulator's: replay runs the plant with the recorded configuration, so only {MODULATOR_TABLES} may change"
    )
}

/// Refuses a change outside the modulator's tables, naming the first table or key.
fn check_modulator_tables(over: &toml::Table) -> Result<(), String> {
    if over.is_empty() {
        return Err(format!(
            "changes nothing (no table, no key): give the keys to change in {MODULATOR_TABLES}"
        ));
    }
    for (k, v) in over {
        match (k.as_str(), v) {
            ("automation", toml::Value::Table(t)) => {
                if let Some(x) = t.get("voltage_feedback_inertia") {
                    return Err(format!(
                        "automation.voltage_feedback_inertia = {x} is the plant's (J_A of its voltage feedback), not the modulator's: replay runs the plant with the recorded configuration, so only {MODULATOR_TABLES} may change"
                    ));
                }
            }
            ("nmpc", toml::Value::Table(_)) => {}
            ("host", toml::Value::Table(h)) => {
                for (hk, hv) in h {
                    if hk != "modulator" || !hv.is_table() {
                        return Err(not_the_modulators(&format!("host.{hk}"), hv));
                    }
                }
            }
            (k, v) => return Err(not_the_modulators(k, v)),
        }
    }
    Ok(())
}

/// A configured period in ns, at least 1 (the one conversion, [`rig_core::secs_to_ns`]).
fn secs_to_ns(s: f64) -> u64 {
    rig_core::secs_to_ns(s).max(1)
}

/// The modulator's configuration: the recorded one with `file`'s tables merged over it,
/// refused unless it changes only the modulator's tables, changes something, and the merged
/// configuration validates (the modulator's period a multiple of the plant's included).
fn modulator_config(recorded: &RigConfig, file: &Path) -> Result<RigConfig, ReplayError> {
    let text = std::fs::read_to_string(file).map_err(|e| setup(file, "reading")(e.to_string()))?;
    let over: toml::Table =
        toml::from_str(&text).map_err(|e| setup(file, "parsing")(e.to_string()))?;
    check_modulator_tables(&over).map_err(setup(file, "refused"))?;
    // The recorded configuration as it was loaded (the header's text, round-tripped), so
    // that an unchanged key compares equal.
    let recorded_text = recorded
        .to_toml_string()
        .map_err(|e| setup(file, "the recorded configuration")(e.to_string()))?;
    let base: toml::Table = toml::from_str(&recorded_text)
        .map_err(|e| setup(file, "the recorded configuration")(e.to_string()))?;
    let mut merged = base.clone();
    merge(&mut merged, over);
    let merged_text =
        toml::to_string(&merged).map_err(|e| setup(file, "merging")(e.to_string()))?;
    let origin = format!("{} merged over the recorded configuration", file.display());
    let cfg = RigConfig::from_toml_str(&merged_text, &origin)
        .map_err(|e| ReplayError::Config(e.to_string().trim_end().to_string()))?;
    if cfg == *recorded {
        return Err(setup(file, "refused")(
            "changes nothing: every value it gives equals the recorded one".into(),
        ));
    }
    let (m, p) = (cfg.host.modulator.period_s, cfg.host.plant.period_s);
    if !secs_to_ns(m).is_multiple_of(secs_to_ns(p)) {
        return Err(setup(file, "the merged configuration")(format!(
            "host.modulator.period_s = {m} is not a multiple of the plant's period host.plant.period_s = {p} (the modulator steps on the plant's lock-step steps)"
        )));
    }
    Ok(cfg)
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
        if let Some(w) = &out.world {
            self.modulator.on_world_state(w, t);
        }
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

/// Where the new recording goes: `dir/run.rigrec`, written as `tmp` first.
#[derive(Debug, Clone)]
pub struct Output {
    /// The output directory.
    pub dir: PathBuf,
    /// `dir/run.rigrec`.
    pub file: PathBuf,
    /// The file written, renamed to `file` at the end.
    pub tmp: PathBuf,
}

/// Whether `a` and `b` are the same file (device and inode; canonical paths if the
/// metadata cannot be read).
fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
            (Ok(x), Ok(y)) => x == y,
            _ => false,
        },
    }
}

impl Output {
    /// Checks the output directory `dir` for a replay of `recording`: its run.rigrec must
    /// not exist (with `force` it may, unless it is `recording` itself). Creates nothing.
    pub fn plan(recording: &Path, dir: &Path, force: bool) -> Result<Self, ReplayError> {
        let file = dir.join(RECORDING_FILE);
        let refuse = |reason: String| ReplayError::Output {
            dir: dir.into(),
            reason,
        };
        if file.exists() || file.is_symlink() {
            if same_file(recording, &file) {
                let input = if file == recording {
                    String::new()
                } else {
                    format!(" ({})", recording.display())
                };
                return Err(refuse(format!(
                    "{} is the recording being replayed{input}; writing it would destroy the input: give another --out",
                    file.display(),
                )));
            }
            if !force {
                return Err(refuse(format!(
                    "{} exists; give another --out, or --force to replace it",
                    file.display()
                )));
            }
        }
        if dir.exists() && !dir.is_dir() {
            return Err(refuse("exists and is not a directory".into()));
        }
        let tmp = dir.join(format!("{RECORDING_FILE}.partial-{}", std::process::id()));
        Ok(Self {
            dir: dir.into(),
            file,
            tmp,
        })
    }
}

/// Removes the temporary file when dropped, unless it was renamed into place.
struct TmpFile<'a>(Option<&'a Path>);

impl Drop for TmpFile<'_> {
    fn drop(&mut self) {
        if let Some(p) = self.0 {
            let _ = std::fs::remove_file(p);
        }
    }
}

fn secs(t_ns: u64) -> String {
    format!("{:.3}", t_ns as f64 * 1e-9)
}

/// Replays `recording`; with `modulator` a merged configuration file, writes a new
/// recording to `out` (checked by [`Output::plan`]).
pub fn run(
    recording: &Path,
    verify: bool,
    modulator: Option<&Path>,
    out: Option<&Output>,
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
    let cfg = RigConfig::from_recorded_toml(&header.config_toml, &origin)
        .map_err(|e| ReplayError::Config(e.to_string().trim_end().to_string()))?;
    let scenario = Scenario::from_toml_str(&header.scenario_toml, &origin)
        .map_err(|e| ReplayError::Config(e.to_string().trim_end().to_string()))?;
    let mod_cfg = match modulator {
        Some(f) => modulator_config(&cfg, f)?,
        None => cfg.clone(),
    };
    let mut plant =
        PlantLoop::new(&cfg).map_err(|e| setup(recording, "building the plant")(e.to_string()))?;
    // A study run's world: the plant's phase again, from the same course and plan.
    if let Some(w) = rig_plant::world::StudyWorld::for_scenario(&cfg, &scenario)
        .map_err(|e| setup(recording, "building the study's world")(e.to_string()))?
    {
        plant.set_world(w);
    }
    let mut m = Modulator::for_scenario(&mod_cfg, &scenario).map_err(|e| {
        setup(modulator.unwrap_or(recording), "building the modulator")(e.to_string())
    })?;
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
    let out = modulator.and(out);
    let mut tmp_guard = TmpFile(None);
    let mut writer = match (modulator, out) {
        (Some(f), Some(o)) => {
            std::fs::create_dir_all(&o.dir).map_err(|e| ReplayError::Output {
                dir: o.dir.clone(),
                reason: format!("cannot create the directory: {e}"),
            })?;
            let mut h: Header = header.clone();
            h.config_toml = mod_cfg
                .to_toml_string()
                .map_err(|e| setup(f, "writing the merged configuration")(e.to_string()))?;
            h.versions
                .push(("replayed-from".into(), recording.display().to_string()));
            h.versions
                .push(("modulator-config".into(), f.display().to_string()));
            tmp_guard.0 = Some(&o.tmp);
            Some(RecordingWriter::create(&o.tmp, &h, 1 << 20, false)?)
        }
        _ => None,
    };
    let mut report = ReplayReport::default();
    let mut cur: Option<StepIn> = None;
    let mut finish: Option<(u64, u64)> = None;
    let mut ended = false;
    let mut source_end: Option<rig_recorder::RunEnd> = None;
    let mut counts = Written::new();
    let mut stopped = false;
    while let Some(rec) = r.next_record()? {
        if !r.damages().is_empty() {
            // A damaged range: the step around it lost records, and the replayed loop would
            // miss its inputs from here on. Stop as at a cut: the step being read is not
            // replayed, and the recording is reported incomplete.
            cur = None;
            break;
        }
        match rec {
            Record::Step { step, t_ns, last } => {
                // The marker completes the step before it.
                if let Some(s) = cur.take()
                    && !s.last
                {
                    let o = rp.step(&s);
                    report.steps += 1;
                    report.last_t_ns = Some(s.t_ns);
                    if verify && report.divergence.is_none() {
                        report.divergence = compare(s.step, s.request.as_ref(), Some(&o.request))
                            .or_else(|| compare(s.step, s.state.as_ref(), Some(&o.state)))
                            .or_else(|| {
                                compare(s.step, s.impedance.as_ref(), o.impedance.as_ref())
                            });
                        report.compared += 2 + u64::from(s.impedance.is_some());
                    }
                    if let Some(w) = writer.as_mut() {
                        w.step(s.step, s.t_ns, false)?;
                        if let Some(x) = &s.sample {
                            counts.write(w, x, s.t_ns)?;
                        }
                        counts.write(w, &o.request, s.t_ns)?;
                        if let Some(x) = &s.motor {
                            counts.write(w, x, s.t_ns)?;
                        }
                        counts.write(w, &o.state, s.t_ns)?;
                        if let Some(c) = &o.impedance {
                            counts.write(w, c, s.t_ns)?;
                        }
                    }
                }
                if last {
                    finish = Some((step, t_ns));
                }
                cur = Some(StepIn {
                    step,
                    t_ns,
                    last,
                    ..StepIn::default()
                });
                // Verifying only: stop at the first divergence; writing: go on to the end.
                if verify && writer.is_none() && report.divergence.is_some() {
                    stopped = true;
                    break;
                }
            }
            Record::Message { stream, values, .. } => {
                let Some(s) = cur.as_mut() else {
                    if stream == SensorSample::STREAM as u8 || stream == RigState::STREAM as u8 {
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
                s.records += 1;
                if let Some(m) = r.decode_as(stream, &values)? {
                    s.sample = Some(m);
                } else if let Some(m) = r.decode_as(stream, &values)? {
                    s.request = Some(m);
                } else if let Some(m) = r.decode_as(stream, &values)? {
                    s.motor = Some(m);
                } else if let Some(m) = r.decode_as(stream, &values)? {
                    s.state = Some(m);
                } else if let Some(m) = r.decode_as(stream, &values)? {
                    s.impedance = Some(m);
                }
            }
            Record::Can { .. } => {
                if let Some(s) = cur.as_mut() {
                    s.records += 1;
                }
            }
            Record::End(_) => ended = true,
            Record::RunEnd(e) => source_end = Some(e),
            Record::Header(_) | Record::Counters(_) => {}
        }
    }
    if !stopped {
        report.incomplete = incompleteness(&r, cur.as_ref(), finish, ended);
    }
    if let (Some(mut w), Some(o)) = (writer, out) {
        // The finish marker closes the last step written: the source's, or (a source that
        // did not finish) the marker of the step after its last complete one. The new
        // recording holds every complete step and is complete itself.
        let close = finish.or(cur.as_ref().filter(|s| !s.last).map(|s| (s.step, s.t_ns)));
        if let Some((step, t_ns)) = close.filter(|_| report.steps > 0) {
            w.step(step, t_ns, true)?;
        }
        let records = w.records();
        w.finish(&Counters {
            at_ns: finish.map_or(report.last_t_ns.unwrap_or(0), |f| f.1),
            streams: counts.streams(),
            can_received: 0,
            can_lost: 0,
            records,
        })?;
        // The replayed run ended as its source did (a source without a run-end record gives a
        // replay without one: how that run ended is not known).
        if let Some(e) = &source_end {
            let end = rig_recorder::RunEnd {
                how: e.how,
                detail: format!("replay of {}: {}", recording.display(), e.detail),
            };
            RecordingWriter::append_run_end(&o.tmp, &end)?;
        }
        std::fs::rename(&o.tmp, &o.file).map_err(|e| ReplayError::Output {
            dir: o.dir.clone(),
            reason: format!(
                "cannot rename {} to {}: {e}",
                o.tmp.display(),
                o.file.display()
            ),
        })?;
        tmp_guard.0 = None;
        // The rename itself survives a crash once the directory is synced.
        if let Ok(d) = std::fs::File::open(&o.dir) {
            let _ = d.sync_all();
        }
        report.written = Some(o.file.clone());
    }
    Ok(report)
}

/// Why a recording read to its end is incomplete: cut, no finish marker (the data after the
/// last complete step is named), no end record. `None`: complete.
fn incompleteness(
    r: &RecordingReader,
    cur: Option<&StepIn>,
    finish: Option<(u64, u64)>,
    ended: bool,
) -> Option<String> {
    let mut why = Vec::new();
    if let Some(t) = r.truncation() {
        why.push(format!("the file is cut ({t})"));
    }
    for d in r.damages() {
        why.push(format!(
            "the file is damaged ({d}): the steps around it are not complete"
        ));
    }
    if finish.is_none() && r.damages().is_empty() {
        let rest = match cur {
            Some(s) => format!(
                "step {} (t = {} s) has no marker after it: its {} records are not replayed or compared",
                s.step,
                secs(s.t_ns),
                s.records
            ),
            None => "it has no step marker".into(),
        };
        if r.truncation().is_some() {
            why.push(rest);
        } else {
            why.push(format!(
                "the run did not finish (no finish marker: rig up was stopped before the end of its run, or killed); {rest}"
            ));
        }
    }
    if !ended && r.truncation().is_none() && r.damages().is_empty() {
        why.push("it has no end record (the recorder did not finish it)".into());
    }
    (!why.is_empty()).then(|| why.join("; "))
}

/// The default output directory of a replay of `run`: `RUN-replay` beside it (by the path's
/// components: `runs/a/` gives `runs/a-replay`).
pub fn default_out(run: &Path) -> Result<PathBuf, String> {
    let named = |p: &Path| match p.components().next_back() {
        Some(Component::Normal(n)) => {
            let mut s = n.to_os_string();
            s.push("-replay");
            Some(p.with_file_name(s))
        }
        _ => None,
    };
    if let Some(p) = named(run) {
        return Ok(p);
    }
    let canon = std::fs::canonicalize(run).map_err(|e| format!("{}: {e}", run.display()))?;
    named(&canon).ok_or_else(|| {
        format!(
            "{} has no name to derive the default output from: give --out DIR",
            run.display()
        )
    })
}

fn replay_err(reason: impl std::fmt::Display) -> ExitCode {
    eprintln!("rig replay: {reason}");
    ExitCode::FAILURE
}

/// `rig replay`. Exit code 0: the recording is complete and (with `--verify`) every step
/// matched; 1: a divergence or an error; 2: every complete step matched (or was replayed)
/// but the recording is incomplete.
pub fn replay(args: &ReplayArgs) -> Result<ExitCode, SupervisorError> {
    if !args.verify && args.modulator_config.is_none() {
        return Ok(replay_err(
            "nothing to do: give --verify and/or --modulator-config FILE",
        ));
    }
    if args.modulator_config.is_none() && (args.out.is_some() || args.force) {
        return Ok(replay_err(
            "--out and --force name where --modulator-config writes its new recording: give --modulator-config FILE",
        ));
    }
    let rec = recording_path(&args.run);
    let out = match &args.modulator_config {
        None => None,
        Some(_) => {
            let dir = match &args.out {
                Some(d) => d.clone(),
                None => match default_out(&args.run) {
                    Ok(d) => d,
                    Err(e) => return Ok(replay_err(e)),
                },
            };
            match Output::plan(&rec, &dir, args.force) {
                Ok(o) => Some(o),
                Err(e) => return Ok(replay_err(e)),
            }
        }
    };
    let report = match run(
        &rec,
        args.verify,
        args.modulator_config.as_deref(),
        out.as_ref(),
    ) {
        Ok(r) => r,
        Err(e) => return Ok(replay_err(e)),
    };
    if let Some(p) = &report.written {
        println!(
            "rig replay: {} steps; new recording {}",
            report.steps,
            p.display()
        );
    }
    if let Some(d) = &report.divergence {
        println!("rig replay: {} steps replayed; {d}", report.steps);
        return Ok(ExitCode::FAILURE);
    }
    let t = secs(report.last_t_ns.unwrap_or(0));
    match (&report.incomplete, args.verify) {
        (None, true) => println!(
            "rig replay: verified: {} steps, {} messages bit-identical to {}",
            report.steps,
            report.compared,
            rec.display()
        ),
        (None, false) => {}
        (Some(why), true) => {
            println!(
                "rig replay: verified {} complete steps (t = {t} s); the recording is incomplete: {why}",
                report.steps
            );
            return Ok(ExitCode::from(2));
        }
        (Some(why), false) => {
            println!(
                "rig replay: replayed {} complete steps (t = {t} s); the recording {} is incomplete: {why}",
                report.steps,
                rec.display()
            );
            return Ok(ExitCode::from(2));
        }
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    #[test]
    fn the_default_output_is_beside_the_run_whatever_the_spelling() {
        for run in ["/tmp/x", "/tmp/x/", "/tmp/x//", "/tmp/x/."] {
            assert_eq!(
                default_out(Path::new(run)).unwrap(),
                PathBuf::from("/tmp/x-replay"),
                "{run}"
            );
        }
        assert_eq!(
            default_out(Path::new("runs/a/")).unwrap(),
            PathBuf::from("runs/a-replay")
        );
        assert_eq!(
            default_out(Path::new("/tmp/x/run.rigrec")).unwrap(),
            PathBuf::from("/tmp/x/run.rigrec-replay")
        );
        let here = std::env::current_dir().unwrap();
        let mut name = here.file_name().unwrap().to_os_string();
        name.push("-replay");
        assert_eq!(
            default_out(Path::new(".")).unwrap(),
            here.with_file_name(name)
        );
    }

    #[test]
    fn only_the_modulators_tables_may_change() {
        let t = |s: &str| -> toml::Table { toml::from_str(s).unwrap() };
        assert!(
            check_modulator_tables(&t("[automation]\ninitial_stiffness_nm_per_rad = 2.0")).is_ok()
        );
        assert!(check_modulator_tables(&t("[host.modulator]\nperiod_s = 0.02")).is_ok());
        assert!(check_modulator_tables(&t("[nmpc]\nsample_time_s = 0.02")).is_ok());
        for (text, names) in [
            ("", "changes nothing"),
            (
                "[host.plant]\nperiod_s = 0.002",
                "[host.plant] (host.plant.period_s)",
            ),
            ("[host]\nmodulator = 1", "key host.modulator"),
            ("[sensors]\na = 1", "[sensors] (sensors.a)"),
            ("[rig]\nname = \"x\"", "[rig] (rig.name)"),
            ("preset = \"x\"", "key preset"),
            (
                "[automation]\nvoltage_feedback_inertia = 0.1",
                "automation.voltage_feedback_inertia",
            ),
        ] {
            let e = check_modulator_tables(&t(text)).unwrap_err();
            assert!(e.contains(names), "{text:?}: {e}");
        }
    }
}
