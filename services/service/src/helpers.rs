//! Helpers of the services' loops: bus description, durations from the configuration,
//! timing, and sending, receiving and publishing with errors that name the service.

use std::time::Duration;

use rig_can::AnyBus;
use rig_config::BusSection;
use rig_contract::ipc::{Reader, Stamped, Writer};

use crate::{ServiceError, Shell};

/// A bus section as `virtual:<domain>/<bus>`, `socketcan:<if>`, `socketcand:<host>:<port>/<bus>`.
pub fn describe_bus(domain: &str, bus: &BusSection) -> String {
    match bus {
        BusSection::Virtual { name, .. } => format!("virtual:{domain}/{name}"),
        BusSection::Socketcan { interface } => format!("socketcan:{interface}"),
        BusSection::Socketcand { host, port, bus } => format!("socketcand:{host}:{port}/{bus}"),
    }
}

/// Seconds from the configuration as a [`Duration`] (at least 1 µs; non-finite or negative
/// values, impossible in a validated configuration, give 1 ms).
pub fn secs(s: f64) -> Duration {
    if s.is_finite() && s > 0.0 {
        Duration::try_from_secs_f64(s)
            .unwrap_or(Duration::from_millis(1))
            .max(Duration::from_micros(1))
    } else {
        Duration::from_millis(1)
    }
}

/// Real-time loop helper: the wall time a closure took, ns.
pub fn timed<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let start = rig_core::monotonic_ns();
    let r = f();
    (r, rig_core::monotonic_ns().saturating_sub(start))
}

/// Sends a frame; a transient failure is counted (returns `false`), a lost bus is an error.
pub fn send_frame(
    shell: &Shell,
    bus: &mut AnyBus,
    frame: &rig_can::CanFrame,
) -> Result<bool, ServiceError> {
    use rig_can::{BusError, CanBus};
    match bus.send(frame) {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == rig_can::BusErrorKind::Disconnected => Err(shell.bus_error(bus, e)),
        Err(e) => {
            tracing::debug!("{}: send failed: {e}", shell.name());
            Ok(false)
        }
    }
}

/// Publishes on `writer` every message `drain` hands out (a step function's drained faults);
/// after the first failure the rest are dropped and the failure is returned. Called every
/// cycle, it also hands the topic's history to readers that joined since the last cycle
/// ([`Writer::update_connections`]: `rig status` sees the faults at once).
pub fn publish_drained<T: Stamped>(
    shell: &Shell,
    writer: &mut Writer<T>,
    drain: impl FnOnce(&mut dyn FnMut(T)),
) -> Result<(), ServiceError> {
    if let Err(e) = writer.update_connections() {
        tracing::debug!("{}: {e}", shell.name());
    }
    let mut result = Ok(());
    drain(&mut |msg| {
        if result.is_ok() {
            result = writer
                .publish(msg)
                .map(|_| ())
                .map_err(|e| shell.ipc_error(e));
        }
    });
    result
}

/// Receives every frame waiting on the bus, handing each to `f`; returns how many.
pub fn drain_bus(
    shell: &Shell,
    bus: &mut AnyBus,
    mut f: impl FnMut(&rig_can::CanFrame),
) -> Result<usize, ServiceError> {
    use rig_can::{BusError, CanBus};
    let mut n = 0;
    loop {
        match bus.try_recv() {
            Ok(Some(frame)) => {
                f(&frame);
                n += 1;
            }
            Ok(None) => return Ok(n),
            Err(e) if e.kind() == rig_can::BusErrorKind::Disconnected => {
                return Err(shell.bus_error(bus, e));
            }
            Err(e) => {
                tracing::debug!("{}: receive failed: {e}", shell.name());
                return Ok(n);
            }
        }
    }
}

/// A cycle's input from `reader`: every message received since the last cycle, oldest first
/// (lock-step), or only the newest (`newest`, real time: the older ones count as received).
pub fn read_inputs<T: Stamped>(
    shell: &Shell,
    reader: &mut Reader<T>,
    newest: bool,
    mut f: impl FnMut(&T),
) -> Result<(), ServiceError> {
    let e = |e| shell.ipc_error(e);
    if newest {
        if let Some(m) = reader.latest().map_err(e)? {
            f(&m);
        }
    } else {
        reader.drain(|m| f(&m)).map_err(e)?;
    }
    Ok(())
}
