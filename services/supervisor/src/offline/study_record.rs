//! `rig study --keep-recordings`: an in-process run written as a recording in the recorder's
//! format (`OUT/recordings/<run>/run.rigrec`), so that `rig metrics`, `rig export` and
//! `rig report` read it as a `rig up --record` run.
//!
//! What it holds: the header (the run's scenario with absolute paths, its configuration,
//! clock `lock-step`, domain `in-process`), per step a step marker and the messages of the
//! rig's loop that step produced (the sensor sample, the motor request, the motor status,
//! the rig state, the impedance command when one was due, the world state), in stream-id
//! order as the recorder drains them, then the finish marker, the end record with the
//! messages counted, and a run-end record (planned). What it does not hold: the CAN frames,
//! the faults and the safety states (the in-process rig does not hand them over per step),
//! and the recorder's periodic counters.
//!
//! Written to `run.rigrec.partial` and renamed at the end: a run killed half way leaves no
//! file under the final name.

use crate::SupervisorError;
use rig_config::{RigConfig, Scenario};
use rig_contract::{
    ImpedanceCommand, MotorCommandRequest, MotorStatus, Recorded, RigState, SensorSample,
    WorldState,
};
use rig_recorder::{
    Counters, EndHow, Header, RECORDING_FILE, RecordingWriter, RunEnd, StreamCount, WriteError,
};
use rig_runner::StepRecord;
use std::path::{Path, PathBuf};

/// The message kinds of a step, in stream-id order.
#[derive(Debug, Clone, Copy)]
enum Kind {
    Sample,
    Request,
    Motor,
    State,
    Impedance,
    World,
}

/// A run's recording being written.
pub struct StudyRecording {
    w: RecordingWriter,
    tmp: PathBuf,
    file: PathBuf,
    order: Vec<(u8, Kind, u64)>,
    steps: u64,
    last_t_ns: u64,
    step_ns: u64,
    error: Option<WriteError>,
}

fn failed(path: &Path, e: impl std::fmt::Display) -> SupervisorError {
    SupervisorError::Setup {
        what: format!("the recording {}", path.display()),
        reason: e.to_string(),
    }
}

impl StudyRecording {
    /// Starts `dir/run.rigrec` (through a temporary name) for `scenario` run with `cfg`.
    pub fn create(
        dir: &Path,
        cfg: &RigConfig,
        scenario: &Scenario,
    ) -> Result<Self, SupervisorError> {
        std::fs::create_dir_all(dir).map_err(|e| failed(dir, e))?;
        let file = dir.join(RECORDING_FILE);
        let tmp = dir.join(format!("{RECORDING_FILE}.partial"));
        let scenario_toml =
            toml::to_string(&scenario.with_absolute_paths()).map_err(|e| failed(&file, e))?;
        let config_toml = cfg.to_toml_string().map_err(|e| failed(&file, e))?;
        let mut versions = rig_recorder::versions();
        versions.push((
            "writer".into(),
            "rig study --keep-recordings (in-process)".into(),
        ));
        let step_ns = rig_core::secs_to_ns(cfg.host.plant.period_s);
        let header = Header {
            format_version: rig_recorder::format::FORMAT_VERSION,
            versions,
            created_unix_ns: 0,
            domain: "in-process".into(),
            clock: "lock-step".into(),
            bus: "in-process (rig_runner::InProcessRig)".into(),
            bus_name: rig_recorder::process::bus_name(&cfg.bus),
            step_ns,
            scenario_name: scenario.name.clone(),
            scenario_toml,
            config_toml,
            streams: rig_recorder::all_streams(),
        };
        let w =
            RecordingWriter::create(&tmp, &header, 1 << 20, false).map_err(|e| failed(&tmp, e))?;
        let mut order = vec![
            (SensorSample::STREAM as u8, Kind::Sample, 0),
            (MotorCommandRequest::STREAM as u8, Kind::Request, 0),
            (MotorStatus::STREAM as u8, Kind::Motor, 0),
            (RigState::STREAM as u8, Kind::State, 0),
            (ImpedanceCommand::STREAM as u8, Kind::Impedance, 0),
            (WorldState::STREAM as u8, Kind::World, 0),
        ];
        order.sort_by_key(|o| o.0);
        Ok(Self {
            w,
            tmp,
            file,
            order,
            steps: 0,
            last_t_ns: 0,
            step_ns,
            error: None,
        })
    }

    /// Writes one step (the first write error is kept and reported by [`Self::finish`]).
    pub fn step(&mut self, r: &StepRecord) {
        if self.error.is_some() {
            return;
        }
        let t = r.state.stamp.t_ns;
        let (step, w) = (self.steps, &mut self.w);
        let mut result = w.step(step, t, false);
        for (_, kind, n) in &mut self.order {
            if result.is_err() {
                break;
            }
            let written = match kind {
                Kind::Sample => Some(w.message(&r.sample, t)),
                Kind::Request => Some(w.message(&r.request, t)),
                Kind::Motor => Some(w.message(&r.motor, t)),
                Kind::State => Some(w.message(&r.state, t)),
                Kind::Impedance => r.impedance.as_ref().map(|c| w.message(c, t)),
                Kind::World => r.world.as_ref().map(|x| w.message(x, t)),
            };
            if let Some(res) = written {
                *n += 1;
                result = res;
            }
        }
        self.steps += 1;
        self.last_t_ns = t;
        if let Err(e) = result {
            self.error = Some(e);
        }
    }

    /// The finish marker, the end record and the run end; renames the file to its final
    /// name. Returns its path.
    pub fn finish(self) -> Result<PathBuf, SupervisorError> {
        let Self {
            mut w,
            tmp,
            file,
            order,
            steps,
            last_t_ns,
            step_ns,
            error,
        } = self;
        if let Some(e) = error {
            drop(w);
            let _ = std::fs::remove_file(&tmp);
            return Err(failed(&tmp, e));
        }
        let end_ns = last_t_ns + step_ns;
        let streams = order
            .iter()
            .map(|(id, _, n)| StreamCount {
                stream: *id,
                received: *n,
                lost: 0,
            })
            .collect();
        let result = w.step(steps, end_ns, true).and_then(|()| {
            let records = w.records();
            w.finish(&Counters {
                at_ns: end_ns,
                streams,
                can_received: 0,
                can_lost: 0,
                records,
            })?;
            RecordingWriter::append_run_end(
                &tmp,
                &RunEnd {
                    how: EndHow::Planned,
                    detail: "rig study: the in-process run completed".into(),
                },
            )
        });
        if let Err(e) = result {
            let _ = std::fs::remove_file(&tmp);
            return Err(failed(&tmp, e));
        }
        std::fs::rename(&tmp, &file).map_err(|e| failed(&file, e))?;
        Ok(file)
    }
}
