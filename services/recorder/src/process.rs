//! The `recorder` process: every contract topic and the CAN traffic into one recording
//! (`--out DIR` → `DIR/run.rigrec`). `rig up --record DIR` starts it first, before the rig's
//! services, so its readers exist before anything is published.
//!
//! * Lock-step: a participant in phase 5, after every other service ([`PHASE`]). All
//!   messages and frames of step k are published before phase 5 of step k starts, so
//!   the recorder writes a step marker and then exactly the messages of step k, every
//!   topic drained in stream-id order, then the CAN frames: the recording of a lock-step
//!   run is deterministic (except the wall-clock fields: heartbeats and compute times), and
//!   the barrier means the recorder can never fall behind and lose a sample.
//! * Real time: woken by every CAN frame (the rig's nodes send at 1 kHz; at most every
//!   10 ms otherwise), it drains the bus and every topic (each buffers 1024 samples, a second
//!   of the fastest one). After SIGTERM it goes on reading for `host.recorder.stop_drain_s`
//!   while the services drive their safe state, or until every data writer is gone.
//! * Every `host.recorder.flush_period_s` the buffer goes to the file, every
//!   `host.recorder.stats_period_s` a counters record; at the end the end record with the
//!   final counters (received and lost per topic and for the bus).

use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use rig_can::{AnyBus, BusError, CanBus, CanFrame};
use rig_config::{BusSection, ClockMode};
use rig_contract::ipc::Reader;
use rig_contract::{Recorded, ServiceId, StreamId, StreamVisitor, for_each_stream};
use rig_service::{CommonArgs, LockstepEvent, ServiceError, Shell, secs};

use crate::format::{Counters, Header, RECORDING_FILE, StreamCount};
use crate::writer::{RecordingWriter, WriteError};

/// The recorder's lock-step phase ([`rig_core::PHASES`]): after the modulator, the last.
pub const PHASE: u8 = rig_core::phase::phase_number(rig_core::ServiceId::Recorder);

/// Longest sleep for a CAN frame in real time.
const REAL_TIME_WAIT: Duration = Duration::from_millis(10);

/// The `recorder` command line.
#[derive(Debug, Parser)]
#[command(
    name = "recorder",
    about = "Records every topic and the CAN traffic of a rig run"
)]
pub struct RecorderCli {
    /// The options every service takes.
    #[command(flatten)]
    pub common: CommonArgs,
    /// Run directory: the recording is `DIR/run.rigrec`.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// The `recorder` binary.
pub fn main() -> std::process::ExitCode {
    rig_service::main(|cli: RecorderCli| {
        let shell = Shell::from_args(ServiceId::Recorder, &cli.common)?;
        run(shell, &cli.out)
    })
}

/// The bus's interface name for exports.
pub fn bus_name(bus: &BusSection) -> String {
    match bus {
        BusSection::Virtual { name, .. } => name.clone(),
        BusSection::Socketcan { interface } => interface.clone(),
        BusSection::Socketcand { bus, .. } => bus.clone(),
    }
}

/// The header of a run.
pub fn header_of(resolved: &rig_service::Resolved) -> Result<Header, String> {
    // A study's files with absolute paths: a replay of the recording finds them wherever
    // it runs from.
    let scenario_toml =
        toml::to_string(&resolved.scenario.with_absolute_paths()).map_err(|e| e.to_string())?;
    let config_toml = resolved
        .config
        .to_toml_string()
        .map_err(|e| e.to_string())?;
    let created_unix_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    Ok(Header {
        format_version: crate::format::FORMAT_VERSION,
        versions: crate::versions(),
        created_unix_ns,
        domain: resolved.domain().into(),
        clock: match resolved.clock {
            ClockMode::LockStep => "lock-step",
            ClockMode::RealTime => "real-time",
        }
        .into(),
        bus: rig_service::describe_bus(resolved.domain(), &resolved.config.bus),
        bus_name: bus_name(&resolved.config.bus),
        step_ns: rig_core::secs_to_ns(resolved.config.host.plant.period_s),
        scenario_name: resolved.scenario.name.clone(),
        scenario_toml,
        config_toml,
        streams: crate::all_streams(),
    })
}

/// One recorded topic's reader, whatever its type.
trait Input {
    /// Records every message waiting.
    fn drain_into(
        &mut self,
        w: &mut RecordingWriter,
        rx_ns: u64,
    ) -> Result<Result<(), WriteError>, rig_contract::ipc::IpcError>;
    /// Received and lost so far.
    fn count(&self) -> StreamCount;
    /// Writers of the topic now.
    fn writers(&self) -> usize;
    /// A data topic of the rig's loop ([`rig_contract::StreamRole::stop_drain`]).
    fn stop_drain(&self) -> bool;
}

impl<T: Recorded> Input for Reader<T> {
    fn drain_into(
        &mut self,
        w: &mut RecordingWriter,
        rx_ns: u64,
    ) -> Result<Result<(), WriteError>, rig_contract::ipc::IpcError> {
        while let Some(m) = self.try_take()? {
            if let Err(e) = w.message(&m, rx_ns) {
                return Ok(Err(e));
            }
        }
        Ok(Ok(()))
    }

    fn count(&self) -> StreamCount {
        StreamCount {
            stream: T::STREAM as u8,
            received: self.received(),
            lost: self.lost(),
        }
    }

    fn writers(&self) -> usize {
        Reader::writers(self)
    }

    fn stop_drain(&self) -> bool {
        T::STREAM.role().stop_drain
    }
}

/// Opens a reader of every recorded topic, in stream-id order.
struct Opener<'a> {
    shell: &'a Shell,
    readers: Vec<Box<dyn Input>>,
    error: Option<ServiceError>,
}

impl StreamVisitor for Opener<'_> {
    fn visit<T: Recorded>(&mut self) {
        if self.error.is_none() {
            match self.shell.reader(T::TOPIC) {
                Ok(r) => self.readers.push(Box::new(r)),
                Err(e) => self.error = Some(e),
            }
        }
    }
}

struct Inputs {
    /// One per stream, in id order.
    streams: Vec<Box<dyn Input>>,
    bus: AnyBus,
    frames: Vec<CanFrame>,
    can_received: u64,
}

impl Inputs {
    fn open(shell: &Shell) -> Result<Self, ServiceError> {
        let mut opener = Opener {
            shell,
            readers: Vec::with_capacity(StreamId::ALL.len()),
            error: None,
        };
        for_each_stream(&mut opener);
        if let Some(e) = opener.error {
            return Err(e);
        }
        Ok(Self {
            streams: opener.readers,
            bus: shell.open_bus()?,
            frames: Vec::with_capacity(256),
            can_received: 0,
        })
    }

    /// Records everything waiting: every topic in stream-id order, then the bus.
    fn drain(
        &mut self,
        shell: &Shell,
        w: &mut RecordingWriter,
        rx_ns: u64,
    ) -> Result<(), ServiceError> {
        for r in &mut self.streams {
            r.drain_into(w, rx_ns)
                .map_err(|e| shell.ipc_error(e))?
                .map_err(|e| write_error(shell, e))?;
        }
        self.frames.clear();
        let frames = &mut self.frames;
        rig_service::drain_bus(shell, &mut self.bus, |f| frames.push(*f))?;
        self.record_frames(shell, w, rx_ns)
    }

    fn record_frames(
        &mut self,
        shell: &Shell,
        w: &mut RecordingWriter,
        rx_ns: u64,
    ) -> Result<(), ServiceError> {
        for f in &self.frames {
            // Error frames keep their error class in `id`.
            let rec = crate::candump::record_of(f);
            w.can(&rec, rx_ns).map_err(|e| write_error(shell, e))?;
            self.can_received += 1;
        }
        shell.stats().published(self.frames.len() as u64);
        Ok(())
    }

    /// Waits for the next frame (real time) and records it with everything else waiting.
    fn wait_and_drain(
        &mut self,
        shell: &Shell,
        w: &mut RecordingWriter,
        timeout: Duration,
    ) -> Result<(), ServiceError> {
        self.frames.clear();
        match self.bus.recv_timeout(timeout) {
            Ok(Some(f)) => self.frames.push(f),
            Ok(None) => {}
            Err(e) if e.kind() == rig_can::BusErrorKind::Disconnected => {
                return Err(shell.bus_error(&self.bus, e));
            }
            Err(e) => tracing::debug!("recorder: receive failed: {e}"),
        }
        let now = rig_core::monotonic_ns();
        self.record_frames(shell, w, now)?;
        self.drain(shell, w, now)
    }

    fn counters(&self, at_ns: u64, records: u64) -> Counters {
        Counters {
            at_ns,
            streams: self.streams.iter().map(|r| r.count()).collect(),
            can_received: self.can_received,
            can_lost: self.bus.stats().rx_lost,
            records,
        }
    }

    /// Every data topic's writer is gone (real-time stop).
    fn writers_gone(&self) -> bool {
        self.streams
            .iter()
            .filter(|r| r.stop_drain())
            .all(|r| r.writers() == 0)
    }
}

fn write_error(shell: &Shell, e: WriteError) -> ServiceError {
    ServiceError::Build {
        service: shell.name(),
        what: "the recording",
        source: rig_core::cause(e),
    }
}

/// Periodic flush and counters, on the run's clock.
struct Schedule {
    flush_ns: u64,
    stats_ns: u64,
    next_flush: u64,
    next_stats: u64,
}

impl Schedule {
    fn new(cfg: &rig_config::host::RecorderService, now: u64) -> Self {
        let flush_ns = secs(cfg.flush_period_s).as_nanos() as u64;
        let stats_ns = secs(cfg.stats_period_s).as_nanos() as u64;
        Self {
            flush_ns,
            stats_ns,
            next_flush: now + flush_ns,
            next_stats: now + stats_ns,
        }
    }

    fn tick(
        &mut self,
        shell: &Shell,
        inputs: &Inputs,
        w: &mut RecordingWriter,
        now: u64,
    ) -> Result<(), ServiceError> {
        if now >= self.next_stats {
            self.next_stats = now + self.stats_ns;
            w.counters(&inputs.counters(now, w.records()))
                .map_err(|e| write_error(shell, e))?;
        }
        if now >= self.next_flush {
            self.next_flush = now + self.flush_ns;
            w.flush().map_err(|e| write_error(shell, e))?;
        }
        Ok(())
    }
}

/// Runs the recorder until the end of the lock-step run or SIGTERM.
pub fn run(shell: Shell, dir: &std::path::Path) -> Result<(), ServiceError> {
    let cfg = shell.config().host.recorder.clone();
    std::fs::create_dir_all(dir).map_err(|e| ServiceError::Arg {
        service: shell.name(),
        arg: "--out",
        value: dir.display().to_string(),
        reason: format!("cannot create the directory: {e}"),
    })?;
    let path = dir.join(RECORDING_FILE);
    let header = header_of(shell.resolved()).map_err(|reason| ServiceError::Build {
        service: shell.name(),
        what: "the recording's header",
        source: reason.into(),
    })?;
    let buffer = usize::try_from(cfg.buffer_bytes).unwrap_or(usize::MAX);
    let mut w = RecordingWriter::create(&path, &header, buffer, cfg.fsync)
        .map_err(|e| write_error(&shell, e))?;
    let mut inputs = Inputs::open(&shell)?;
    tracing::info!("recorder: writing {}", path.display());
    if shell.lockstep() {
        let mut sched = Schedule::new(&cfg, 0);
        let mut next_step = 0u64;
        shell.run_lockstep(PHASE, |ev| match ev {
            LockstepEvent::Step { step, t_ns } => {
                next_step = step + 1;
                w.step(step, t_ns, false)
                    .map_err(|e| write_error(&shell, e))?;
                inputs.drain(&shell, &mut w, t_ns)?;
                sched.tick(&shell, &inputs, &mut w, t_ns)
            }
            LockstepEvent::Finish { t_ns } => {
                w.step(next_step, t_ns, true)
                    .map_err(|e| write_error(&shell, e))?;
                inputs.drain(&shell, &mut w, t_ns)
            }
            LockstepEvent::Stop { t_ns } => inputs.drain(&shell, &mut w, t_ns),
        })?;
    } else {
        let mut sched = Schedule::new(&cfg, rig_core::monotonic_ns());
        shell.running();
        while !shell.stopping() {
            inputs.wait_and_drain(&shell, &mut w, REAL_TIME_WAIT)?;
            sched.tick(&shell, &inputs, &mut w, rig_core::monotonic_ns())?;
            shell.stats().iteration();
        }
        shell.stopping_state();
        let drain_until = rig_core::monotonic_ns() + secs(cfg.stop_drain_s).as_nanos() as u64;
        while rig_core::monotonic_ns() < drain_until && !inputs.writers_gone() {
            inputs.wait_and_drain(&shell, &mut w, Duration::from_millis(5))?;
        }
        inputs.drain(&shell, &mut w, rig_core::monotonic_ns())?;
    }
    let end = inputs.counters(shell.now_ns(), w.records());
    let bytes = w.bytes();
    let records = w.finish(&end).map_err(|e| write_error(&shell, e))?;
    let lost: u64 = end.can_lost + end.streams.iter().map(|s| s.lost).sum::<u64>();
    println!(
        "recorder: {} records ({bytes} bytes) in {}; {} CAN frames; lost {lost}",
        records,
        path.display(),
        end.can_received
    );
    shell.finish();
    Ok(())
}
