//! Reference problems: verification targets for the tests and the benchmark, and templates for
//! writing an [`crate::OcpProblem`] by hand.
//!
//! * [`LinearQuadratic`]: `ẋ = Ax + Bu`, quadratic cost; its discrete optimum is the
//!   finite-horizon Riccati solution, so the solver can be checked against LQR.
//! * [`Pendulum`]: damped pendulum regulated to the upright position (nonlinear).
//! * [`SteeringStandIn`]: a stand-in of the rig's size (8 states; 2 impedance-rate inputs +
//!   2 slacks + 2 multipliers per stage) with the structure of seed Eq. 2.6a and 2.15a.

mod lq;
mod pendulum;
mod steering;

pub use lq::LinearQuadratic;
pub use pendulum::Pendulum;
pub use steering::SteeringStandIn;
