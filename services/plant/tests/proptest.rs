//! Arbitrary (finite or not) inputs never give a non-finite or out-of-range duty, and the
//! published state is always finite.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

mod common;

use common::cfg;
use proptest::prelude::*;
use rig_config::RigConfig;
use rig_config::host::ImpedanceOutput;
use rig_contract::{ImpedanceCommand, MotorStatus, RigState, SensorSample, Stamp};
use rig_plant::PlantLoop;

fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -2.0..2.0f64,
        2 => -150.0..150.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::MAX),
        1 => Just(-f64::MAX),
        1 => Just(1e-300),
        2 => any::<f64>(),
    ]
}

#[derive(Debug, Clone)]
enum Event {
    Sensor {
        theta: f64,
        torque: f64,
        grip: f64,
        steering_stale: bool,
        grip_stale: bool,
        status: u8,
    },
    Impedance {
        b: f64,
        k: f64,
        theta_a: f64,
        rate_a: f64,
        accel_a: f64,
        stamp_offset_ns: i64,
    },
    Motor {
        current: f64,
        duty: f64,
        mode: u8,
    },
    Step,
}

fn event() -> impl Strategy<Value = Event> {
    prop_oneof![
        3 => (wild(), wild(), wild(), any::<bool>(), any::<bool>(), any::<u8>()).prop_map(
            |(theta, torque, grip, steering_stale, grip_stale, status)| Event::Sensor {
                theta,
                torque,
                grip,
                steering_stale: steering_stale && status % 4 == 0,
                grip_stale,
                status: status & 0x0E, // mostly without the encoder-fault bit
            }
        ),
        3 => (wild(), wild(), wild(), wild(), wild(), -200_000_000i64..200_000_000).prop_map(
            |(b, k, theta_a, rate_a, accel_a, stamp_offset_ns)| Event::Impedance {
                b: b.abs(),
                k: k.abs(),
                theta_a,
                rate_a,
                accel_a,
                stamp_offset_ns,
            }
        ),
        1 => (wild(), wild(), 0u8..6).prop_map(|(current, duty, mode)| Event::Motor { current, duty, mode }),
        4 => Just(Event::Step),
    ]
}

fn rig_state_values(s: &RigState) -> [f64; 18] {
    [
        s.column_angle_rad,
        s.column_rate_rad_per_s,
        s.column_accel_rad_per_s2,
        s.sensor_torque_nm,
        s.grip_normalised,
        s.driver_damping_nms_per_rad,
        s.driver_stiffness_nm_per_rad,
        s.automation_damping_nms_per_rad,
        s.automation_stiffness_nm_per_rad,
        s.automation_intent_rad,
        s.automation_intent_rate_rad_per_s,
        s.automation_torque_nm,
        s.duty,
        s.vehicle_lateral_velocity_m_per_s,
        s.vehicle_yaw_rate_rad_per_s,
        s.vehicle_lateral_position_m,
        s.vehicle_yaw_rad,
        s.vehicle_distance_m,
    ]
}

fn config(which: u8) -> RigConfig {
    let mut c = match which % 2 {
        0 => cfg(),
        _ => RigConfig::preset("rig-hardware").unwrap(),
    };
    if which >= 2 {
        c.host.plant.impedance_output = ImpedanceOutput::VoltageEq36;
    }
    c.host.plant.fallback_damping_nms_per_rad = 0.2;
    c
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn duty_is_always_finite_and_in_range(
        which in 0u8..4,
        events in proptest::collection::vec((event(), 0u64..30_000_000, any::<bool>()), 1..120),
    ) {
        let mut lp = PlantLoop::new(&config(which)).unwrap();
        let mut now: u64 = 5_000_000_000;
        for (k, (ev, dt, backwards)) in events.into_iter().enumerate() {
            // Time mostly moves forward (sometimes by 0), occasionally jumps back.
            now = if backwards && dt % 7 == 0 { now.saturating_sub(dt) } else { now + dt };
            let seq = k as u64;
            match ev {
                Event::Sensor { theta, torque, grip, steering_stale, grip_stale, status } => {
                    let s = SensorSample {
                        stamp: Stamp { seq, t_ns: now },
                        column_angle_rad: theta,
                        sensor_torque_nm: torque,
                        grip_force_n: grip,
                        steering_stale,
                        grip_stale,
                        steering_status_bits: status,
                        ..SensorSample::default()
                    };
                    let _ = lp.on_sensor_sample(&s, now);
                }
                Event::Impedance { b, k, theta_a, rate_a, accel_a, stamp_offset_ns } => {
                    let c = ImpedanceCommand {
                        stamp: Stamp { seq, t_ns: now.saturating_add_signed(stamp_offset_ns) },
                        damping_nms_per_rad: b,
                        stiffness_nm_per_rad: k,
                        intent_rad: theta_a,
                        intent_rate_rad_per_s: rate_a,
                        intent_accel_rad_per_s2: accel_a,
                        ..ImpedanceCommand::default()
                    };
                    let _ = lp.on_impedance(&c, now);
                }
                Event::Motor { current, duty, mode } => {
                    let m = MotorStatus {
                        current_a: current,
                        applied_duty: duty,
                        node_mode: mode,
                        ..MotorStatus::default()
                    };
                    lp.on_motor_status(&m, now);
                }
                Event::Step => {}
            }
            let o = lp.step(now);
            prop_assert!(o.request.duty.is_finite());
            prop_assert!((-1.0..=1.0).contains(&o.request.duty), "duty {}", o.request.duty);
            prop_assert!(o.request.column_torque_nm.is_finite());
            prop_assert!(o.request.validate().is_ok());
            prop_assert_eq!(o.request.duty, o.state.duty);
            for v in rig_state_values(&o.state) {
                prop_assert!(v.is_finite(), "non-finite RigState value in {:?}", o.state);
            }
            if o.state.sensors_stale || o.non_finite {
                prop_assert_eq!(o.request.duty, 0.0);
            }
        }
    }
}
