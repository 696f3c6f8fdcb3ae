//! Bus faults: the virtual bus's bus-wide fault block for a fault's window, babble frames,
//! and SocketCAN error frames.

use std::time::Duration;

use rig_can::vbus::FaultConfig;
use rig_can::{CanFrame, FrameKind};
use rig_config::faults::{FaultErrorClass, FaultInjection, FaultKind, MAX_STANDARD_ID};
use rig_core::secs_to_ns;

/// The bus-wide fault configuration of a bus fault, its window on the senders' clocks.
pub fn bus_config(f: &FaultInjection, seed: u64, origin_ns: u64) -> FaultConfig {
    let mut c = FaultConfig {
        seed,
        ..FaultConfig::none()
    };
    match f.kind {
        FaultKind::Drop => {
            c.drop_probability = f.probability.unwrap_or(1.0);
            c.target_ids = f.ids.clone();
        }
        FaultKind::Corrupt => {
            c.corrupt_probability = f.probability.unwrap_or(1.0);
            c.corrupt_bits = f.bits.unwrap_or(1);
            c.target_ids = f.ids.clone();
        }
        FaultKind::Delay => {
            c.delay = Duration::from_nanos(secs_to_ns(f.delay_s.unwrap_or(0.0)));
            c.target_ids = f.ids.clone();
        }
        FaultKind::Silence | FaultKind::BusOff => {
            c.silenced_ids = f.node.map(|n| n.ids().to_vec()).unwrap_or_default();
        }
        _ => {}
    }
    c.with_window(
        origin_ns.saturating_add(secs_to_ns(f.from_s)),
        origin_ns.saturating_add(secs_to_ns(f.until_s)),
    )
}

/// The frame a babble fault sends: `frame_id` (default: the node's heartbeat id), a
/// standard frame up to 0x7FF, an extended one above (`None`: above 0x1FFFFFFF).
pub(super) fn babble_frame(f: &FaultInjection) -> Option<CanFrame> {
    let id = f
        .frame_id
        .or_else(|| f.node.map(|n| 0x700 + u32::from(n.node_id())))
        .unwrap_or(MAX_STANDARD_ID);
    CanFrame::from_raw_parts(id, id > MAX_STANDARD_ID, FrameKind::Data, 8, [0xFF; 8], 0)
}

/// The onset and end frames of an `error-frame` fault, as SocketCAN reports the state.
pub fn error_frames(class: FaultErrorClass) -> (CanFrame, CanFrame) {
    use rig_can::error_class as e;
    let crtl = |d1: u8| CanFrame::error_frame(e::CRTL, [0, d1, 0, 0, 0, 0, 0, 0]);
    match class {
        FaultErrorClass::BusOff => (
            CanFrame::error_frame(e::BUSOFF, [0; 8]),
            CanFrame::error_frame(e::RESTARTED, [0; 8]),
        ),
        FaultErrorClass::ErrorPassive => (
            crtl(e::CRTL_RX_PASSIVE | e::CRTL_TX_PASSIVE),
            crtl(e::CRTL_ACTIVE),
        ),
    }
}

pub(super) fn error_class_of(f: &CanFrame) -> u32 {
    match f.kind() {
        FrameKind::Error(class) => class,
        _ => 0,
    }
}
