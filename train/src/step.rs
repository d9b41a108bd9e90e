//! What one environment step returns to a trainer: the one type PPO and SAC share.

/// One step's outcome.
#[derive(Debug, Clone)]
pub struct EnvStep<O> {
    /// Observation after the step.
    pub obs: O,
    /// Reward.
    pub reward: f32,
    /// The episode ended on its own (goal, collision, workspace).
    pub terminated: bool,
    /// The episode hit its time limit.
    pub truncated: bool,
    /// The episode ended in success.
    pub success: bool,
}
