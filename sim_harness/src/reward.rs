//! Reward equation (4): R = α₁·Δd_goal − α₂·c_obs − α₃·E_t − α₄·1_fault, α = (10, 5, 0.1, 2),
//! and (ours, training options, 0 by default) − α_f·1_failure on the step that ends an
//! episode in a collision or outside the workspace and + α_s·1_success on the step that reaches
//! the goal. Equation (4) alone charges a collision only the proximity penalty on the way in and
//! the progress it forgoes, which under γ = 0.99 is the next ~5 s of it, and pays for the last
//! 0.5 m of a success no more than for any other 0.5 m of progress.

use crate::error::SimError;

/// The weights α and the shaping constants of equation (4).
#[derive(Debug, Clone, PartialEq)]
pub struct RewardWeights {
    /// α₁, progress toward the goal.
    pub goal: f32,
    /// α₂, obstacle proximity.
    pub obstacle: f32,
    /// α₃, control energy.
    pub energy: f32,
    /// α₄, policy switch by the fault module.
    pub fault: f32,
    /// α_f (ours), charged once on a collision or on leaving the workspace; 0, the paper's
    /// equation (4), everywhere but in `aeronav train --failure-penalty`.
    pub failure: f32,
    /// α_s (ours), paid once on the step that reaches the goal; 0, the paper's equation (4),
    /// everywhere but in `aeronav train --success-bonus`.
    pub success: f32,
    /// Safety distance d_s of c_obs, metres (5, ours).
    pub safety_distance_m: f32,
    /// c_obs uses max(d, this) so that a touching contact gives a finite penalty, metres (ours).
    pub min_clearance_m: f32,
}

impl Default for RewardWeights {
    fn default() -> Self {
        RewardWeights {
            goal: 10.0,
            obstacle: 5.0,
            energy: 0.1,
            fault: 2.0,
            failure: 0.0,
            success: 0.0,
            safety_distance_m: 5.0,
            min_clearance_m: 0.05,
        }
    }
}

impl RewardWeights {
    /// Checks the constants are finite, non-negative, and d_s > d_min > 0.
    pub fn validate(&self) -> Result<(), SimError> {
        let w = [
            self.goal,
            self.obstacle,
            self.energy,
            self.fault,
            self.failure,
            self.success,
        ];
        let ok = w.iter().all(|x| x.is_finite() && *x >= 0.0)
            && self.min_clearance_m > 0.0
            && self.safety_distance_m.is_finite()
            && self.safety_distance_m > self.min_clearance_m;
        if ok {
            Ok(())
        } else {
            Err(SimError::InvalidConfig("reward"))
        }
    }

    /// c_obs = 1/d − 1/d_s for clearance d < d_s, else 0 (SPEC §4).
    pub fn c_obs(&self, clearance_m: f32) -> f32 {
        if clearance_m >= self.safety_distance_m {
            return 0.0;
        }
        let d = clearance_m.max(self.min_clearance_m);
        1.0 / d - 1.0 / self.safety_distance_m
    }

    /// The terms and total of one step; `end`: whether and how the step ends the episode.
    pub fn terms(
        &self,
        d_goal_prev_m: f32,
        d_goal_m: f32,
        clearance_m: f32,
        action: &[f32; fsw::icd::ACTION_DIM],
        fault_switch: bool,
        end: StepEnd,
    ) -> RewardTerms {
        let delta_d_goal = d_goal_prev_m - d_goal_m;
        let c_obs = self.c_obs(clearance_m);
        let energy = action.iter().map(|a| a * a).sum::<f32>();
        let fault = if fault_switch { 1.0 } else { 0.0 };
        let failure = if end == StepEnd::Failure { 1.0 } else { 0.0 };
        let success = if end == StepEnd::Success { 1.0 } else { 0.0 };
        // With α_f = 0 the failure term subtracts +0.0, which leaves every total's bits as they
        // are; the bonus is added only when paid, since adding +0.0 would turn a −0.0 total
        // into +0.0.
        let total = self.goal * delta_d_goal
            - self.obstacle * c_obs
            - self.energy * energy
            - self.fault * fault
            - self.failure * failure;
        let total = if end == StepEnd::Success && self.success != 0.0 {
            total + self.success
        } else {
            total
        };
        RewardTerms {
            delta_d_goal,
            c_obs,
            energy,
            fault_switch: fault,
            failure,
            success,
            total,
        }
    }
}

/// Whether and how a step ends its episode, for the terminal terms: a step that collides or
/// leaves the workspace is a failure, never a success.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepEnd {
    /// The episode goes on (or is truncated, which is neither).
    Continues,
    /// A collision or leaving the workspace.
    Failure,
    /// Within the success radius of the goal without a collision.
    Success,
}

/// The terms of equation (4) and the terminal terms, unweighted, and the weighted total.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RewardTerms {
    /// Δd_goal = d_{t−1} − d_t, metres (positive when closing).
    pub delta_d_goal: f32,
    /// c_obs of the clearance after the step.
    pub c_obs: f32,
    /// E_t = ‖a‖² of the normalized (clipped) action.
    pub energy: f32,
    /// 1_fault: 1 on the cycle the fault module switched policy.
    pub fault_switch: f32,
    /// 1_failure (ours): 1 on the step that ends the episode in a collision or outside the
    /// workspace.
    pub failure: f32,
    /// 1_success (ours): 1 on the step that reaches the goal.
    pub success: f32,
    /// R, the weighted sum.
    pub total: f32,
}
