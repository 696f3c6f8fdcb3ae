//! The `rig-emu` process: the emulated hardware of `rig-emu` (the hardware layer's
//! [`rig_emu::Hardware`]) driven in real time or in lock-step on a CAN bus. The hardware
//! layer holds the device emulation; this crate is its process shell.

pub mod nash_driver;
pub mod process;

pub use nash_driver::NashDriver;

use rig_contract::WorldState;
use rig_emu::WorldView;

/// What a simulated participant sees of a world state (as a person sees the display): its
/// time, the rear axle's pose (the vehicle's heading), station and lateral offset.
pub fn world_view(w: &WorldState) -> WorldView {
    WorldView {
        t_s: w.stamp.t_ns as f64 * 1e-9,
        rear_axle: rig_world::Pose {
            x: w.rear_axle_x_m,
            y: w.rear_axle_y_m,
            heading: w.vehicle_heading_rad,
        },
        station_m: w.station_m,
        lateral_m: w.lateral_offset_m,
    }
}
