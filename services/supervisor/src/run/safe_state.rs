//! The supervisor's part of the safe state on the bus: `EStop_Host` frames until the motor
//! node reports zero applied duty, bounded in time.

use rig_can::{AnyBus, CanBus, CanFrame};
use rig_config::host::SupervisorService;
use rig_protocol::{AliveCounter, EStop, EStopReason, Message, Node, decode_any};
use rig_service::secs;
use std::time::{Duration, Instant};

/// How the safe state went.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafeStateReport {
    /// `EStop_Host` frames sent.
    pub estops_sent: u64,
    /// Time from the first e-stop frame to the motor node's report of zero applied duty
    /// (`None`: not confirmed within `host.supervisor.safe_state_timeout_s`).
    pub confirmed_after: Option<Duration>,
}

/// One e-stop frame of the supervisor (the host node).
pub fn estop_frame(counter: AliveCounter, reason: EStopReason, detail: u8) -> Option<CanFrame> {
    let raw = EStop {
        source: Node::Host,
        reason,
        detail,
    }
    .encode(counter);
    CanFrame::standard(raw.id.as_raw(), raw.payload())
}

/// Drives the safe state on the bus: an `EStop_Host` frame every
/// `host.supervisor.estop_repeat_s` (every e-stop id latches the motor node's e-stop) until a
/// MotorState frame received after the first e-stop reports zero applied duty, bounded by
/// `host.supervisor.safe_state_timeout_s`. `between` runs after every e-stop frame (the
/// supervisor keeps reading the rig's topics meanwhile, so its readers lose nothing).
pub fn drive_safe_state(
    bus: &mut AnyBus,
    sup: &SupervisorService,
    reason: EStopReason,
    detail: u8,
    mut between: impl FnMut(),
) -> SafeStateReport {
    let repeat = secs(sup.estop_repeat_s);
    let bound = secs(sup.safe_state_timeout_s);
    let start = Instant::now();
    let mut counter = 0u8;
    let mut report = SafeStateReport {
        estops_sent: 0,
        confirmed_after: None,
    };
    // Frames already queued were sent before the e-stop: they prove nothing.
    while let Ok(Some(_)) = bus.try_recv() {}
    while start.elapsed() < bound {
        if let Some(f) = estop_frame(AliveCounter::wrapping(counter), reason, detail) {
            match bus.send(&f) {
                Ok(()) => report.estops_sent += 1,
                Err(e) => tracing::warn!("rig: sending EStop_Host: {e}"),
            }
        }
        counter = counter.wrapping_add(1) % AliveCounter::MODULUS;
        between();
        let next = Instant::now() + repeat;
        loop {
            let now = Instant::now();
            if now >= next {
                break;
            }
            match bus.recv_timeout(next - now) {
                Ok(Some(f)) => {
                    if let Ok((Message::MotorState(m), _)) = decode_any(f.id(), f.data())
                        && m.applied_duty == 0.0
                        && report.estops_sent > 0
                    {
                        report.confirmed_after = Some(start.elapsed());
                        return report;
                    }
                }
                Ok(None) => {}
                Err(e) => {
                    tracing::warn!("rig: reading the bus while driving the safe state: {e}");
                    std::thread::sleep(next.saturating_duration_since(Instant::now()));
                }
            }
        }
    }
    report
}
