//! What the agent trains on.

/// One step's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The observation after the step (`observation_dim` values).
    pub observation: Vec<f32>,
    /// The step's reward (seed Eq. 4.21 for the chapter-4 automation).
    pub reward: f32,
    /// The episode ended for good (a crash, a goal): the next state's value is not
    /// bootstrapped (`y = r`).
    pub terminal: bool,
    /// The episode was cut off (a time limit) although it could go on: it ends here, but
    /// the next state's value is still bootstrapped (`y = r + γ Q'(s', π'(s'))`).
    pub truncated: bool,
}

/// An episodic environment with continuous observations and actions.
///
/// **Actions are in [-1, 1]** per component: the actor's output goes through `tanh`, and the
/// exploration noise is clipped to the same box. The environment maps them to its own range;
/// the chapter-4 automation maps each to a cost weight in [0, 1] by `w = (a + 1) / 2`. An
/// environment that holds one action for several inner steps (seed Table 4.1: M_sub = 200
/// MPC steps per set of weights, `DdpgConfig::steps_per_action`) does so inside one
/// [`Environment::step`] and returns the aggregated reward (Eq. 4.21).
pub trait Environment {
    /// What a failing environment reports (passed through as `TrainError::Environment`).
    type Error: std::error::Error + Send + Sync + 'static;

    /// Values in an observation.
    fn observation_dim(&self) -> usize;

    /// Values in an action.
    fn action_dim(&self) -> usize;

    /// Starts an episode; `seed` decides its random initial state (the trainer derives one
    /// per episode from its own seed). Returns the first observation.
    fn reset(&mut self, seed: u64) -> Result<Vec<f32>, Self::Error>;

    /// Applies `action` (`action_dim` values in [-1, 1]).
    fn step(&mut self, action: &[f32]) -> Result<Step, Self::Error>;
}
