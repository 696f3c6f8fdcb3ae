//! The world of seed chapter 3's driving simulator (§3.2, docs/world.md):
//!
//! * [`Course`]: the 850 m course of straights and constant-curvature turns with its road,
//!   shoulders and obstacles, generated from a seed ([`Course::generate`]) under the rules of
//!   `[course]`, projected onto ([`Course::project`], [`Course::project_near`]), saved and
//!   loaded as TOML ([`Course::save`], [`Course::load`]) and drawn as PNG ([`draw_png`]);
//! * [`ReferencePath`]: the centreline with a concave arc around each obstacle on the side
//!   the automation chose (`[pursuit]`);
//! * [`PurePursuit`]: the automation's higher level, producing the road-wheel angle and
//!   θ_A through `vehicle.steering_ratio`; [`KinematicBicycle`] and [`simulate`] drive it in
//!   closed loop;
//! * [`RunPlan`]: the protocol of Table 3.2 (`[protocol]`) shuffled per run from a seed.
//!
//! Everything random comes from [`rng::SplitMix64`]: the same seed gives the same course
//! and plan, bit for bit, on every machine. No IPC, no clock: the processes of issue #15
//! use this library.

pub mod course;
pub mod draw;
pub mod figure;
pub mod file;
pub mod geometry;
pub mod path;
pub mod protocol;
pub mod pursuit;
pub mod rng;
pub mod study;

pub use course::{
    CHECK_STEP_M, Course, CourseError, CourseSpec, GenerateError, Obstacle, Projection, Segment,
    is_visible,
};
pub use draw::{DrawError, DrawOptions, Image, Overlay, draw_png, render};
pub use figure::{FigureError, FigureSummary, figure_options, study_overlays};
pub use file::{COURSE_FORMAT_VERSION, CourseFileError};
pub use geometry::{Pose, Rect, Vec2};
pub use path::{AvoidArc, PathError, ReferencePath};
pub use protocol::{
    F64Bits, PLAN_FORMAT_VERSION, PlanError, PlanFileError, PlannedObstacle, RunPlan,
};
pub use pursuit::{
    KinematicBicycle, PurePursuit, PursuitError, SimOptions, Steering, Trace, TraceSample, simulate,
};
pub use rig_config::{GripRequest, ProtocolCell, Side};
pub use study::{StudyError, StudyFiles};
