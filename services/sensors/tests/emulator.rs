//! End to end against the emulated hardware: the steering and grip nodes of rig-emu feed
//! the sensors service frame for frame, as the bus would.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside #[test] fns

use rig_config::{IntentProfile, RigConfig};
use rig_emu::{DriverScenario, Hardware};
use rig_sensors::Sensors;
use std::f64::consts::TAU;

#[test]
fn the_sample_follows_the_emulated_wheel_without_loss_or_corruption() {
    let cfg = RigConfig::preset("seed-ch2-assistive").unwrap();
    let mut hw = Hardware::new(
        &cfg,
        &DriverScenario {
            intent: IntentProfile::Constant { angle_rad: 0.3 },
            seed: 1,
            road_torque_nm: 0.0,
            impedance: Vec::new(),
        },
    )
    .unwrap();
    let mut sensors = Sensors::new(&cfg);
    assert_eq!(sensors.counts_per_rev(), hw.encoder_counts_per_rev());
    let lsb = TAU / sensors.counts_per_rev() as f64;
    let cycles = 5000u64;
    let mut last = None;
    for k in 0..cycles {
        let t = hw.time_ns();
        hw.tick(&mut |f| sensors.on_frame(&f));
        let s = sensors.sample(t);
        if k > 0 {
            // Every cycle has a fresh SteeringState; GripForce comes at 80 Hz.
            assert!(!s.steering_stale, "cycle {k}");
            assert_eq!(s.steering_rx_ns, t);
        }
        if k >= 13 {
            assert!(!s.grip_stale, "cycle {k}");
        }
        s.validate().unwrap();
        last = Some(s);
    }
    let s = last.unwrap();
    let truth = hw.truth().plant.state.column_angle_rad;
    assert!(
        (s.column_angle_rad - 0.3).abs() <= 2.0 * lsb,
        "θ_S from the frames = {} (truth {truth}), lsb {lsb}",
        s.column_angle_rad
    );
    // The sample's angle is the encoder's view of the truth of its cycle.
    assert!((s.column_angle_rad - truth).abs() <= 2.0 * lsb);
    assert_eq!(s.steering.ok, cycles);
    assert_eq!(s.grip.ok, cycles * 80 / 1000);
    for c in [s.steering, s.grip] {
        assert_eq!(
            (
                c.lost,
                c.repeated,
                c.corrupt,
                c.wrong_sequence,
                c.undecodable
            ),
            (0, 0, 0, 0, 0)
        );
    }
    assert!(s.grip_force_n.is_finite());
}
