//! Generalized advantage estimation over a rollout stored time-major (`index = t * n_envs + e`).

/// Advantages and returns (advantage + value) of a rollout.
///
/// `done[t][e]` marks that the episode of env `e` ended at step `t` (the next observation
/// starts a new episode, so nothing is bootstrapped across it; time-limit truncations have
/// already had γ·V(final observation) added to their reward). `last_values[e]` is V of the
/// observation after the last step.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    done: &[bool],
    last_values: &[f32],
    gamma: f32,
    lambda: f32,
) -> (Vec<f32>, Vec<f32>) {
    let n_envs = last_values.len().max(1);
    let t_len = rewards.len() / n_envs;
    let mut adv = vec![0.0f32; rewards.len()];
    let mut last_gae = vec![0.0f32; n_envs];
    for t in (0..t_len).rev() {
        for e in 0..n_envs {
            let i = t * n_envs + e;
            let next_v = if t + 1 == t_len {
                last_values[e]
            } else {
                values[i + n_envs]
            };
            let keep = if done[i] { 0.0 } else { 1.0 };
            let delta = rewards[i] + gamma * next_v * keep - values[i];
            last_gae[e] = delta + gamma * lambda * keep * last_gae[e];
            adv[i] = last_gae[e];
        }
    }
    let ret = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    (adv, ret)
}

/// Advantages scaled to zero mean and unit standard deviation (over a minibatch).
pub fn normalize(adv: &[f32]) -> Vec<f32> {
    let n = adv.len().max(1) as f64;
    let mean = adv.iter().map(|&a| f64::from(a)).sum::<f64>() / n;
    let var = adv
        .iter()
        .map(|&a| (f64::from(a) - mean).powi(2))
        .sum::<f64>()
        / n;
    let inv = 1.0 / (var.sqrt() + 1e-8);
    adv.iter()
        .map(|&a| ((f64::from(a) - mean) * inv) as f32)
        .collect()
}
