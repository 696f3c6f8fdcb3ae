//! Pure pursuit (seed §3.2.3, its reference [34]) on a [`ReferencePath`], the kinematic
//! bicycle of the seed's reference [23] (§3.2.3: "we adopt the kinematic bicycle model"),
//! and a closed-loop simulation of the automation driving alone.
//!
//! # The law
//!
//! The goal point g is the first point of the reference path ahead of the rear axle's
//! station at the straight-line distance L_d = `pursuit.look_ahead_m` from the rear axle r.
//! With α the angle from the vehicle's heading to g − r:
//!
//! ```text
//! κ = 2 sin α / |g − r|          (the arc through r, tangent to the heading, through g)
//! δ = atan(κ · (l_f + l_r))      (road-wheel angle of a kinematic bicycle on that arc)
//! θ_A = r_sw · δ                 (steering-wheel / column angle)
//! ```
//!
//! Conventions as the plant's vehicle model (services/plant/src/vehicle.rs): angles in rad,
//! positive counterclockwise, so a positive δ (and θ_A) turns **left**; its B_V acts on the
//! column angle θ_S with δ = θ_S / r_sw (`vehicle.steering_ratio`), hence θ_A = r_sw · δ.
//!
//! # The vehicle
//!
//! The kinematic bicycle at the centre of gravity, speed v constant (§3.2.2):
//!
//! ```text
//! β = atan(l_r tan δ / (l_f + l_r)),  ẋ = v cos(ψ + β),  ẏ = v sin(ψ + β),  ψ̇ = v sin β / l_r
//! ```
//!
//! integrated by RK4 with δ held over the step. rig-world may not depend on the plant (a
//! service crate), so it keeps this small model of its own; the plant's linear dynamic
//! bicycle (Eq. 4.4-4.6) is what the rig runs.

use crate::course::{Course, wrap_angle};
use crate::geometry::{Pose, Rect, Vec2};
use crate::path::{PathCursor, ReferencePath};
use rig_config::{PursuitSection, Vehicle};

/// Why a pursuit controller, a vehicle or a simulation cannot be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PursuitError {
    /// A parameter it relies on is out of range.
    #[error("{key} = {value}: {allowed}")]
    Invalid {
        key: &'static str,
        value: String,
        allowed: &'static str,
    },
}

fn positive(key: &'static str, v: f64) -> Result<f64, PursuitError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(PursuitError::Invalid {
            key,
            value: rig_config::fmt_num(v),
            allowed: "finite and > 0",
        })
    }
}

/// What the pursuit law commands in one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Steering {
    /// δ: road-wheel angle (left positive).
    pub road_wheel_angle_rad: f64,
    /// θ_A = r_sw · δ: the automation's steering-wheel (column) angle.
    pub column_angle_rad: f64,
    /// κ: curvature of the pursuit arc.
    pub curvature_per_m: f64,
    /// The goal point.
    pub goal: Vec2,
    /// The goal point's centreline station.
    pub goal_station_m: f64,
    /// The rear axle's centreline station (the tracker's next hint).
    pub station_m: f64,
}

/// The pure-pursuit law with the vehicle's geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PurePursuit {
    look_ahead_m: f64,
    wheelbase_m: f64,
    steering_ratio: f64,
}

impl PurePursuit {
    /// From `[pursuit]` (the look-ahead) and `[vehicle]` (wheelbase l_f + l_r and r_sw).
    pub fn from_config(p: &PursuitSection, v: &Vehicle) -> Result<Self, PursuitError> {
        Ok(Self {
            look_ahead_m: positive("pursuit.look_ahead_m", p.look_ahead_m)?,
            wheelbase_m: positive("vehicle.cg_to_front_axle_m", v.cg_to_front_axle_m)?
                + positive("vehicle.cg_to_rear_axle_m", v.cg_to_rear_axle_m)?,
            steering_ratio: positive("vehicle.steering_ratio", v.steering_ratio)?,
        })
    }

    /// L_d.
    pub fn look_ahead_m(&self) -> f64 {
        self.look_ahead_m
    }

    /// θ_A for the road-wheel angle δ (θ_A = r_sw · δ).
    pub fn column_angle(&self, road_wheel_angle_rad: f64) -> f64 {
        self.steering_ratio * road_wheel_angle_rad
    }

    /// The goal point's station: the first station at or after `from_m` whose path point is
    /// L_d from `rear` (the path point at `from_m` if it already is farther).
    pub fn goal_station(&self, path: &ReferencePath, rear: Vec2, from_m: f64) -> f64 {
        self.goal_search(path, rear, from_m, &mut PathCursor::default())
            .0
    }

    /// [`Self::goal_station`] with the path's lookups through `cursor`, and the last station
    /// of the bracket walk: every station the search looks at lies from `from_m` to it.
    fn goal_search(
        &self,
        path: &ReferencePath,
        rear: Vec2,
        from_m: f64,
        cursor: &mut PathCursor,
    ) -> (f64, f64) {
        let ld = self.look_ahead_m;
        // `|g − r| ≥ L_d` exactly as `hypot(..) >= ld` decides it, without the hypot when
        // the squared distance settles it: with q = dx² + dy² rounded (within 2.001 u of the
        // true square, u = 2⁻⁵³, when q is a normal number far from overflow) and hypot within
        // a few ulps of the true length (glibc: at most 1 ulp), q above ld²·(1 + 10⁻¹²) puts
        // the hypot above ld and q below ld²·(1 − 10⁻¹²) puts it below, with a margin of
        // about 10³ ulps either way. Only q within that band (or not normal) needs the hypot.
        let ld2 = ld * ld;
        let (above, below) = (ld2 * (1.0 + 1e-12), ld2 * (1.0 - 1e-12));
        // The decision at s and the squared distance behind it (NaN when not normal).
        let mut far_enough = |s: f64| {
            let d = path.point_at_cached(s, cursor) - rear;
            let q = d.x * d.x + d.y * d.y;
            if (1e-290..=1e290).contains(&q) {
                if q >= above {
                    return (true, q);
                }
                if q <= below {
                    return (false, q);
                }
                return (d.norm() >= ld, q);
            }
            (d.norm() >= ld, f64::NAN)
        };
        let (far, mut q_a) = far_enough(from_m);
        if far {
            return (from_m, from_m);
        }
        let step = ld / 8.0;
        let (mut lo, mut hi) = (from_m, from_m);
        // The walk needs the decision at each station, not always its path point: from the
        // station `a` last computed (its computed point's squared distance q_a), the computed
        // distance at s ≥ a is at most √q_a + L·(s − a) + ε, with L the path's bound on
        // |dP/ds| ([`ReferencePath::slope_bound`]) and ε = 10⁻⁸ m covering the rounding of
        // the two computed points (≲ 10⁻¹⁰ m on a course within 10 km). While that stays
        // below L_d·(1 − 10⁻⁹) the computed point would be decided near (its squared
        // distance below the hypot band above), so it is not computed.
        const SLACK_M: f64 = 1e-8;
        let slope = path.slope_bound();
        let sure_below = ld * (1.0 - 1e-9);
        let mut a = from_m;
        let (mut b, mut q_b, mut computed_b) = (from_m, f64::NAN, false);
        // The path continues straight beyond the course, so the search ends; it is bounded
        // anyway (a path point is at most `ld + |step|` farther per step).
        for _ in 0..4096 {
            hi += step;
            let near = q_a.is_finite()
                && slope.is_finite()
                && q_a.sqrt() * (1.0 + 1e-12) + slope * (hi - a) + SLACK_M < sure_below;
            if !near {
                let (far, q) = far_enough(hi);
                if far {
                    (b, q_b, computed_b) = (hi, q, true);
                    break;
                }
                (a, q_a) = (hi, q);
            }
            lo = hi;
        }
        let walked = hi;
        // The halving likewise: between the stations last computed on either side (a with
        // its decision near, b far), the computed distance at s is at most
        // √q_a + L·(s − a) + ε and at least √q_b − L·(b − s) − ε, and a midpoint outside
        // L_d·(1 ± 10⁻⁹) by those bounds has the decision the computed point would give.
        let sure_above = ld * (1.0 + 1e-9);
        for _ in 0..48 {
            let mid = 0.5 * (lo + hi);
            let (was_lo, was_hi) = (lo.to_bits(), hi.to_bits());
            let known = if !slope.is_finite() {
                None
            } else if q_a.is_finite()
                && q_a.sqrt() * (1.0 + 1e-12) + slope * (mid - a) + SLACK_M < sure_below
            {
                Some(false)
            } else if computed_b
                && q_b.is_finite()
                && q_b.sqrt() * (1.0 - 1e-12) - slope * (b - mid) - SLACK_M > sure_above
            {
                Some(true)
            } else {
                None
            };
            let far = match known {
                Some(far) => far,
                None => {
                    let (far, q) = far_enough(mid);
                    if far {
                        (b, q_b, computed_b) = (mid, q, true);
                    } else {
                        (a, q_a) = (mid, q);
                    }
                    far
                }
            };
            if far {
                hi = mid;
            } else {
                lo = mid;
            }
            // A halving that changed nothing (the bracket is down to adjacent floats) is a
            // fixed point: every further one would compute the same midpoint and again
            // change nothing, so stopping here gives the same `hi`.
            if lo.to_bits() == was_lo && hi.to_bits() == was_hi {
                break;
            }
        }
        (hi, walked)
    }

    /// One step of the law for the rear axle's pose; `hint_m` is the rear axle's station of
    /// the previous step (the projection searches ±`window_m` around it).
    pub fn steer(&self, path: &ReferencePath, rear: Pose, hint_m: f64, window_m: f64) -> Steering {
        let station = path
            .course()
            .project_near(rear.position(), hint_m, window_m)
            .station_m;
        self.steer_from(path, rear, station).0
    }

    /// [`Self::steer`] from the rear axle's station `station_m` (the projection done), and
    /// the span of stations `[from, to]` whose path points it used: a path with the same
    /// course and the same offset at every station of the span gives the same steering.
    pub fn steer_from(
        &self,
        path: &ReferencePath,
        rear: Pose,
        station_m: f64,
    ) -> (Steering, [f64; 2]) {
        let mut cursor = PathCursor::default();
        let (goal_station, walked) =
            self.goal_search(path, rear.position(), station_m, &mut cursor);
        let goal = path.point_at_cached(goal_station, &mut cursor);
        let d = goal - rear.position();
        let l = d.norm().max(1e-9);
        let alpha = wrap_angle(d.y.atan2(d.x) - rear.heading);
        let kappa = 2.0 * alpha.sin() / l;
        let delta = (kappa * self.wheelbase_m).atan();
        (
            Steering {
                road_wheel_angle_rad: delta,
                column_angle_rad: self.column_angle(delta),
                curvature_per_m: kappa,
                goal,
                goal_station_m: goal_station,
                station_m,
            },
            [station_m, walked],
        )
    }
}

/// The kinematic bicycle at the centre of gravity (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicBicycle {
    lf: f64,
    lr: f64,
    speed: f64,
    /// The pose of the centre of gravity.
    pub pose: Pose,
}

impl KinematicBicycle {
    /// From `[vehicle]` (l_f, l_r, v_x), at `pose`.
    pub fn from_config(v: &Vehicle, pose: Pose) -> Result<Self, PursuitError> {
        Ok(Self {
            lf: positive("vehicle.cg_to_front_axle_m", v.cg_to_front_axle_m)?,
            lr: positive("vehicle.cg_to_rear_axle_m", v.cg_to_rear_axle_m)?,
            speed: positive("vehicle.speed_m_per_s", v.speed_m_per_s)?,
            pose,
        })
    }

    /// The speed.
    pub fn speed_m_per_s(&self) -> f64 {
        self.speed
    }

    /// The rear axle's pose.
    pub fn rear_axle(&self) -> Pose {
        let p = self.pose.position() - self.pose.forward() * self.lr;
        Pose {
            x: p.x,
            y: p.y,
            heading: self.pose.heading,
        }
    }

    /// The footprint (`length_m` × `width_m`) centred on the middle of the wheelbase.
    pub fn footprint(&self, length_m: f64, width_m: f64) -> Rect {
        let c = self.pose.position() + self.pose.forward() * (0.5 * (self.lf - self.lr));
        Rect {
            pose: Pose {
                x: c.x,
                y: c.y,
                heading: self.pose.heading,
            },
            length_m,
            width_m,
        }
    }

    fn derivative(&self, p: [f64; 3], beta: f64) -> [f64; 3] {
        let h = p[2] + beta;
        [
            self.speed * h.cos(),
            self.speed * h.sin(),
            self.speed * beta.sin() / self.lr,
        ]
    }

    /// Advances by `dt_s` with the road-wheel angle δ held (RK4). A non-finite or
    /// non-positive `dt_s` does nothing; a non-finite δ counts as 0.
    pub fn step(&mut self, dt_s: f64, road_wheel_angle_rad: f64) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let delta = if road_wheel_angle_rad.is_finite() {
            road_wheel_angle_rad
        } else {
            0.0
        };
        let beta = (self.lr * delta.tan() / (self.lf + self.lr)).atan();
        let x = [self.pose.x, self.pose.y, self.pose.heading];
        let add =
            |a: [f64; 3], h: f64, d: [f64; 3]| [a[0] + h * d[0], a[1] + h * d[1], a[2] + h * d[2]];
        let k1 = self.derivative(x, beta);
        let k2 = self.derivative(add(x, 0.5 * dt_s, k1), beta);
        let k3 = self.derivative(add(x, 0.5 * dt_s, k2), beta);
        let k4 = self.derivative(add(x, dt_s, k3), beta);
        let mut n = x;
        for j in 0..3 {
            n[j] += dt_s / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
        self.pose = Pose {
            x: n[0],
            y: n[1],
            heading: n[2],
        };
    }
}

/// One sample of a closed-loop run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceSample {
    /// Time since the start.
    pub t_s: f64,
    /// Pose of the centre of gravity.
    pub pose: Pose,
    /// Centreline station of the centre of gravity.
    pub station_m: f64,
    /// Lateral offset of the centre of gravity from the centreline (left positive).
    pub lateral_m: f64,
    /// The reference path's offset at that station.
    pub path_lateral_m: f64,
    /// The commanded road-wheel angle δ.
    pub road_wheel_angle_rad: f64,
    /// The commanded θ_A.
    pub column_angle_rad: f64,
}

/// A closed-loop run of the automation alone.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    /// Every step.
    pub samples: Vec<TraceSample>,
    /// Per obstacle, the smallest distance between the footprint and the obstacle's circle
    /// over the run (negative: they overlapped at some time, by at least that much).
    pub obstacle_gaps_m: Vec<f64>,
    /// Per obstacle, the largest |lateral offset| of the centre of gravity within ±(the
    /// obstacle's radius + half the footprint's length) of its station.
    pub obstacle_passes_m: Vec<f64>,
}

/// Options of [`simulate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimOptions {
    /// Step of the law and the vehicle (the law runs once per step, the command is held).
    pub dt_s: f64,
    /// The run ends at the course's end or after this long, whichever comes first.
    pub max_time_s: f64,
}

/// The automation drives alone: the kinematic bicycle of `vehicle` starts with its rear
/// axle at station 0 on the centreline, heading along it, and `pursuit` steers it along
/// `path` until the centre of gravity reaches the course's end.
pub fn simulate(
    path: &ReferencePath,
    pursuit: &PurePursuit,
    vehicle: &Vehicle,
    footprint: &PursuitSection,
    opts: SimOptions,
) -> Result<Trace, PursuitError> {
    let dt = positive("dt_s", opts.dt_s)?;
    let max_t = positive("max_time_s", opts.max_time_s)?;
    // A trace is kept in memory: at most 10⁷ steps (10⁴ s at 1 ms), and no step shorter
    // than 1 µs.
    if dt < 1e-6 || max_t / dt > 1e7 {
        return Err(PursuitError::Invalid {
            key: "dt_s",
            value: rig_config::fmt_num(dt),
            allowed: "at least 1e-6 s, and max_time_s / dt_s at most 1e7 steps",
        });
    }
    let course: &Course = path.course();
    let start = course.pose_at(vehicle.cg_to_rear_axle_m);
    let mut car = KinematicBicycle::from_config(vehicle, start)?;
    let window = (4.0 * car.speed_m_per_s() * dt).max(5.0);
    let r = course.obstacle_radius_m();
    let reach = r + 0.5 * footprint.footprint_length_m;
    let mut gaps = vec![f64::INFINITY; course.obstacles().len()];
    let mut passes = vec![0.0f64; course.obstacles().len()];
    let mut samples = Vec::with_capacity(
        ((course.length_m() / (car.speed_m_per_s() * dt)).min(1e7) as usize).saturating_add(2),
    );
    let (mut rear_hint, mut cg_hint) = (0.0, vehicle.cg_to_rear_axle_m);
    let mut t = 0.0;
    let steps = (max_t / dt).ceil() as u64;
    for _ in 0..=steps {
        let cmd = pursuit.steer(path, car.rear_axle(), rear_hint, window);
        rear_hint = cmd.station_m;
        let proj = course.project_near(car.pose.position(), cg_hint, window);
        cg_hint = proj.station_m;
        samples.push(TraceSample {
            t_s: t,
            pose: car.pose,
            station_m: proj.station_m,
            lateral_m: proj.lateral_m,
            path_lateral_m: path.offset_at(proj.station_m),
            road_wheel_angle_rad: cmd.road_wheel_angle_rad,
            column_angle_rad: cmd.column_angle_rad,
        });
        let rect = car.footprint(footprint.footprint_length_m, footprint.footprint_width_m);
        for (i, o) in course.obstacles().iter().enumerate() {
            if (proj.station_m - o.station_m).abs() > 3.0 * reach + footprint.footprint_length_m {
                continue;
            }
            let centre = course.point_at(o.station_m);
            gaps[i] = gaps[i].min(rect.distance_to(centre) - r);
            if (proj.station_m - o.station_m).abs() <= reach {
                passes[i] = passes[i].max(proj.lateral_m.abs());
            }
        }
        if proj.station_m >= course.length_m() {
            break;
        }
        car.step(dt, cmd.road_wheel_angle_rad);
        t += dt;
    }
    Ok(Trace {
        samples,
        obstacle_gaps_m: gaps,
        obstacle_passes_m: passes,
    })
}
