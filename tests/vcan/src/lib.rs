//! Helpers of the vcan suite's tests in this crate (`tests/vcan/tests/`): the interface from
//! `RIG_VCAN` (set by `tests/vcan/run`, on a host with vcan or in its qemu VM), one lock so the
//! tests of a program never share the interface at the same time, and frame helpers.

use rig_can::socketcan::SocketCanBus;
use rig_can::{CanBus, CanFrame};
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

/// Bounds a wait for something that must happen; never a timing assertion.
pub const HANG: Duration = Duration::from_secs(60);

static VCAN: Mutex<()> = Mutex::new(());

/// The vcan interface of the run (`RIG_VCAN`) with the interface's lock held, or `None` after
/// printing that `test` skipped.
pub fn vcan(test: &str) -> Option<(String, MutexGuard<'static, ()>)> {
    match std::env::var("RIG_VCAN") {
        Ok(iface) if !iface.is_empty() => {
            let guard = VCAN
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            Some((iface, guard))
        }
        _ => {
            println!(
                "SKIPPED {test}: RIG_VCAN is not set (needs a live vcan, e.g. RIG_VCAN=vcan0; tests/vcan/run sets it)"
            );
            None
        }
    }
}

/// Opens `iface`, panicking with the interface and the error.
pub fn open(iface: &str) -> SocketCanBus {
    SocketCanBus::open(iface).unwrap_or_else(|e| panic!("open {iface}: {e}"))
}

/// The next frame on `bus`, which must come within [`HANG`]; `what` names it in the panic.
pub fn recv(bus: &mut SocketCanBus, what: &str) -> CanFrame {
    match bus.recv_timeout(HANG) {
        Ok(Some(f)) => f,
        Ok(None) => panic!("{what}: no frame on {} within {HANG:?}", bus.interface()),
        Err(e) => panic!("{what}: receive on {}: {e}", bus.interface()),
    }
}
