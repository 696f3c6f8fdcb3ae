//! The chapter-3 world as the plant's phase (seed §3.2, docs/world.md): the vehicle on the
//! course, the automation's higher level and the run plan's progress, from the column angle.
//!
//! Each cycle, with the cycle's `dt` and its measured θ_S:
//!
//! 1. the kinematic bicycle of §3.2.3 (rig-world's [`KinematicBicycle`], at the constant
//!    `vehicle.speed_m_per_s`) advances with the road-wheel angle δ = θ_S / r_sw;
//! 2. its rear axle is projected onto the course near the last station (no jumps to another
//!    part of the track);
//! 3. pure pursuit on the automation's reference path (the centreline with a concave arc
//!    around each obstacle on the side the plan gives the automation) gives θ_A, and the same
//!    law on the driver's instructed path gives the estimate θ̂_H of §3.2.3 ("a second pursuit
//!    tracking controller ... the only difference ... is their reference trajectories");
//! 4. the next obstacle, whether it is visible yet (`course.visibility_m` along the road), and
//!    what the plan asks there.
//!
//! Pure and deterministic: no clock, no IPC, no allocation in [`StudyWorld::step`]; the same
//! inputs give the same bits. [`crate::PlantLoop`] runs it as the last phase of its cycle in
//! a study run and publishes [`WorldSample::to_message`] on the `WORLD_STATE` topic, which the
//! modulator (θ_A, θ̂_H), the emulator's simulated participant (its view), the recorder and
//! the display read.

use rig_config::{GripRequest, RigConfig, Scenario, Side};
use rig_contract::{GripRequestCode, SideCode, Stamp, WorldState};
use rig_world::{
    Course, KinematicBicycle, PathError, Pose, PurePursuit, PursuitError, ReferencePath, RunPlan,
    is_visible,
};

/// Why a study world could not be built.
#[derive(Debug, thiserror::Error)]
pub enum StudyWorldError {
    /// The run plan is not for this course (or does not match `[protocol]`).
    #[error("run plan: {0}")]
    Plan(#[from] rig_world::PlanError),
    /// A reference path could not be built (an arc that does not fit).
    #[error("reference path: {0}")]
    Path(#[from] PathError),
    /// `[pursuit]` or `[vehicle]` out of range.
    #[error("pursuit: {0}")]
    Pursuit(#[from] PursuitError),
    /// The scenario's course or plan could not be had.
    #[error(transparent)]
    Study(#[from] rig_world::StudyError),
}

fn side_code(s: Side) -> SideCode {
    match s {
        Side::Left => SideCode::Left,
        Side::Right => SideCode::Right,
    }
}

fn grip_code(g: GripRequest) -> GripRequestCode {
    match g {
        GripRequest::Low => GripRequestCode::Low,
        GripRequest::High => GripRequestCode::High,
    }
}

impl WorldSample {
    /// The contract message of this sample: cycle `seq` at `t_ns`, the vehicle having
    /// steered with road-wheel angle `road_wheel_rad`. A non-finite value is sent as 0 (the
    /// world's values are finite for finite inputs; this keeps the message valid regardless).
    pub fn to_message(&self, seq: u64, t_ns: u64, road_wheel_rad: f64) -> WorldState {
        let f = |x: f64| if x.is_finite() { x } else { 0.0 };
        let n = self.next_obstacle;
        WorldState {
            stamp: Stamp { seq, t_ns },
            vehicle_x_m: f(self.pose.x),
            vehicle_y_m: f(self.pose.y),
            vehicle_heading_rad: f(self.pose.heading),
            rear_axle_x_m: f(self.rear_axle.x),
            rear_axle_y_m: f(self.rear_axle.y),
            station_m: f(self.station_m),
            lateral_offset_m: f(self.lateral_m),
            road_wheel_angle_rad: f(road_wheel_rad),
            automation_intent_rad: f(self.theta_a_rad).clamp(-100.0, 100.0),
            driver_intent_estimate_rad: f(self.theta_h_estimate_rad).clamp(-100.0, 100.0),
            next_obstacle_station_m: n.map_or(0.0, |o| f(o.station_m)),
            next_obstacle_distance_m: n.map_or(0.0, |o| f(o.distance_m)),
            next_obstacle_index: n.map_or(0, |o| o.index),
            has_next_obstacle: n.is_some(),
            next_obstacle_visible: n.is_some_and(|o| o.visible),
            automation_side: n.map_or(SideCode::None, |o| side_code(o.automation_side)) as u8,
            driver_side: n.map_or(SideCode::None, |o| side_code(o.human_side)) as u8,
            grip_request: n.map_or(GripRequestCode::None, |o| grip_code(o.grip)) as u8,
            cooperative: n.is_some_and(|o| o.cooperative),
            finished: self.finished,
            reserved: [0; 5],
        }
    }
}

/// What the plan asks at the next obstacle, and where it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NextObstacle {
    /// Its index along the road (0 = first).
    pub index: u32,
    /// Its centre's station, m.
    pub station_m: f64,
    /// Along-road distance from the rear axle's station to the obstacle's centre, m.
    pub distance_m: f64,
    /// Perceptible yet (within `course.visibility_m` before it).
    pub visible: bool,
    /// The automation's side.
    pub automation_side: Side,
    /// The side asked of the driver.
    pub human_side: Side,
    /// The grip asked of the driver.
    pub grip: GripRequest,
    /// Same intent (the two sides agree).
    pub cooperative: bool,
}

/// The world after one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldSample {
    /// The vehicle's centre of gravity: x, y (m), heading (rad, counterclockwise).
    pub pose: Pose,
    /// The rear axle's pose (what pure pursuit and a participant steer from).
    pub rear_axle: Pose,
    /// The rear axle's centreline station, m.
    pub station_m: f64,
    /// The centre of gravity's lateral offset from the centreline, m, left positive.
    pub lateral_m: f64,
    /// θ_A: the automation's pursuit on its reference path, column angle, rad.
    pub theta_a_rad: f64,
    /// θ̂_H: the same law on the driver's instructed path, rad.
    pub theta_h_estimate_rad: f64,
    /// The first obstacle whose centre is at or ahead of the rear axle's station.
    pub next_obstacle: Option<NextObstacle>,
    /// The centre of gravity has passed the course's end.
    pub finished: bool,
}

/// The chapter-3 world of one run (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct StudyWorld {
    course: Course,
    plan: RunPlan,
    automation_path: ReferencePath,
    human_path: ReferencePath,
    pursuit: PurePursuit,
    car: KinematicBicycle,
    steering_ratio: f64,
    /// The rear axle's station of the last projection.
    hint_m: f64,
    /// ± search window of the projection, m.
    window_m: f64,
    /// Per arc (index in both paths), whether the driver's path has the automation's arc
    /// bit for bit (the same side); `None` when the two paths' arcs are not at the same
    /// stations (then the driver's pursuit always runs on its own).
    same_arcs: Option<Vec<bool>>,
    last: WorldSample,
}

/// The bits of an arc.
fn arc_bits(a: &rig_world::AvoidArc) -> [u64; 9] {
    [
        a.obstacle_m.to_bits(),
        a.side.sign().to_bits(),
        a.start_m.to_bits(),
        a.end_m.to_bits(),
        a.shape.before_m.to_bits(),
        a.shape.after_m.to_bits(),
        a.shape.centre_u.to_bits(),
        a.shape.k.to_bits(),
        a.shape.rho2.to_bits(),
    ]
}

/// [`StudyWorld::same_arcs`] of two paths on one course.
fn same_arcs(a: &ReferencePath, b: &ReferencePath) -> Option<Vec<bool>> {
    let (x, y) = (a.arcs(), b.arcs());
    let aligned = a.course() == b.course()
        && x.len() == y.len()
        && x.iter().zip(y).all(|(p, q)| {
            p.start_m.to_bits() == q.start_m.to_bits() && p.end_m.to_bits() == q.end_m.to_bits()
        });
    aligned.then(|| {
        x.iter()
            .zip(y)
            .map(|(p, q)| p == q && arc_bits(p) == arc_bits(q))
            .collect()
    })
}

impl StudyWorld {
    /// The world of `plan` on `course` with `cfg`'s `[pursuit]`, `[protocol]` and
    /// `[vehicle]`: the vehicle's rear axle at station 0 on the centreline, heading along it.
    pub fn new(cfg: &RigConfig, course: Course, plan: RunPlan) -> Result<Self, StudyWorldError> {
        plan.check_against(&course, &cfg.protocol)?;
        let automation_path =
            ReferencePath::around_obstacles(&course, &plan.automation_sides(), &cfg.pursuit)?;
        let human_path =
            ReferencePath::around_obstacles(&course, &plan.human_sides(), &cfg.pursuit)?;
        let pursuit = PurePursuit::from_config(&cfg.pursuit, &cfg.vehicle)?;
        let start = course.pose_at(cfg.vehicle.cg_to_rear_axle_m);
        let car = KinematicBicycle::from_config(&cfg.vehicle, start)?;
        // A cycle moves the vehicle by speed·dt ≪ the window; 5 m covers any loop period
        // the configuration allows (≤ 0.1 s at ≤ 50 m/s).
        let window_m = 5.0_f64.max(2.0 * car.speed_m_per_s() * cfg.host.plant.period_s);
        let same_arcs = same_arcs(&automation_path, &human_path);
        let mut w = Self {
            course,
            plan,
            automation_path,
            human_path,
            pursuit,
            car,
            steering_ratio: cfg.vehicle.steering_ratio,
            hint_m: 0.0,
            window_m,
            same_arcs,
            last: WorldSample {
                pose: start,
                rear_axle: start,
                station_m: 0.0,
                lateral_m: 0.0,
                theta_a_rad: 0.0,
                theta_h_estimate_rad: 0.0,
                next_obstacle: None,
                finished: false,
            },
        };
        w.last = w.sample();
        Ok(w)
    }

    /// The world of `scenario`'s `[study]` (its course and plan, [`rig_world::StudyFiles`]);
    /// `None` for a chapter-2 scenario.
    pub fn for_scenario(
        cfg: &RigConfig,
        scenario: &Scenario,
    ) -> Result<Option<Self>, StudyWorldError> {
        if scenario.study.is_none() {
            return Ok(None);
        }
        let files = rig_world::StudyFiles::load(cfg, scenario)?;
        Ok(Some(Self::new(cfg, files.course, files.plan)?))
    }

    /// The steering ratio r_sw (θ_S = r_sw δ).
    pub fn steering_ratio(&self) -> f64 {
        self.steering_ratio
    }

    /// The course.
    pub fn course(&self) -> &Course {
        &self.course
    }

    /// The run plan.
    pub fn plan(&self) -> &RunPlan {
        &self.plan
    }

    /// The automation's reference path.
    pub fn automation_path(&self) -> &ReferencePath {
        &self.automation_path
    }

    /// The driver's instructed path.
    pub fn human_path(&self) -> &ReferencePath {
        &self.human_path
    }

    /// The world now (after the last [`Self::step`], or the start).
    pub fn last(&self) -> &WorldSample {
        &self.last
    }

    /// One cycle of `dt_s` with the column angle θ_S held (module docs). A non-finite θ_S
    /// counts as straight ahead; a non-finite or non-positive `dt_s` leaves the vehicle where
    /// it is.
    pub fn step(&mut self, dt_s: f64, theta_s_rad: f64) -> WorldSample {
        let theta = if theta_s_rad.is_finite() {
            theta_s_rad
        } else {
            0.0
        };
        self.car.step(dt_s, theta / self.steering_ratio);
        self.last = self.sample();
        self.last
    }

    /// Whether the two paths have the same offset at every station of `[lo, hi]`: their
    /// arcs are at the same stations (so the arc a station falls in is the same index in
    /// both), and every arc that reaches into the span is the same arc.
    fn paths_agree(&self, [lo, hi]: [f64; 2]) -> bool {
        let Some(same) = &self.same_arcs else {
            return false;
        };
        lo <= hi
            && self
                .automation_path
                .arcs()
                .iter()
                .zip(same)
                .all(|(arc, same)| *same || arc.end_m < lo || arc.start_m > hi)
    }

    fn sample(&mut self) -> WorldSample {
        let rear = self.car.rear_axle();
        let (a, span) = self.pursuit.steer_from(
            &self.automation_path,
            rear,
            self.automation_path
                .course()
                .project_near(rear.position(), self.hint_m, self.window_m)
                .station_m,
        );
        self.hint_m = a.station_m;
        let h_station = self
            .human_path
            .course()
            .project_near(rear.position(), self.hint_m, self.window_m)
            .station_m;
        // The driver's pursuit is the automation's when it starts from the same station and
        // its path has the same arcs over every station the automation's search used (the
        // same course, the same points there): then it would compute the same values.
        let h = if h_station.to_bits() == a.station_m.to_bits() && self.paths_agree(span) {
            a
        } else {
            self.pursuit.steer_from(&self.human_path, rear, h_station).0
        };
        let cg = self
            .course
            .project_near(self.car.pose.position(), self.hint_m, self.window_m);
        let vis = self.course.spec().visibility_m;
        let next_obstacle = self.course.next_obstacle(a.station_m).and_then(|(i, o)| {
            let p = self.plan.obstacles.get(i)?;
            Some(NextObstacle {
                index: p.index,
                station_m: o.station_m,
                distance_m: o.station_m - a.station_m,
                visible: is_visible(o.station_m, a.station_m, vis),
                automation_side: p.automation_side,
                human_side: p.human_side,
                grip: p.grip,
                cooperative: p.cooperative,
            })
        });
        WorldSample {
            pose: self.car.pose,
            rear_axle: rear,
            station_m: a.station_m,
            lateral_m: cg.lateral_m,
            theta_a_rad: a.column_angle_rad,
            theta_h_estimate_rad: h.column_angle_rad,
            next_obstacle,
            finished: cg.station_m >= self.course.length_m(),
        }
    }
}
