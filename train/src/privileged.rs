//! The privileged simulator state an asymmetric critic reads beside z (Pinto et al. 2018,
//! "Asymmetric Actor Critic for Image-Based Robot Learning"; `aeronav train
//! --asymmetric-critic`).
//!
//! Why: on the sensors' features the critic explains 40–70 % of the return's variance at best
//! (docs/training_experiments.md), so the advantages that move the actor are mostly noise. The value of a
//! state is a function of the truth (where the goal and the fragments are, how fast the vehicle
//! closes on them, how much time is left), which the simulator knows exactly. Only the critic
//! reads it, and the critic never flies: the actor, and so the flight software, still sees the
//! sensors alone.

use sim_harness::env::Env;

/// Fragments described, nearest first (by the gap between the vehicle's centre and the
/// fragment's bounding sphere).
pub const NEAR_FRAGMENTS: usize = 3;

/// Features per fragment: its centre relative to the vehicle / 10 m (3), the gap / 10 m (1),
/// its velocity relative to the vehicle / 2 m/s (3).
const PER_FRAGMENT: usize = 7;

/// Features of the vehicle and the episode: the goal relative to the vehicle as `r / 100 m` and
/// `r / (|r| + 3 m)` (the actor's near-field scaling, `models::features`), the velocity as
/// `v / 2 m/s` and `v / (|v| + 0.25 m/s)`, the body rate (rad/s), the attitude quaternion
/// (w ≥ 0), the position over the workspace's half extent, the fraction of the episode's time
/// gone.
const VEHICLE: usize = 6 + 6 + 3 + 4 + 3 + 1;

/// Width of [`privileged_state`].
pub const PRIVILEGED_FEATURES: usize = VEHICLE + NEAR_FRAGMENTS * PER_FRAGMENT;

/// What a fragment slot holds when fewer fragments exist: nothing nearby (a 50 m gap).
const ABSENT_GAP: f32 = 5.0;

/// The privileged state of `env` at flight time `stamp_us`; zeros before the first reset.
pub fn privileged_state(env: &Env, stamp_us: u64) -> [f32; PRIVILEGED_FEATURES] {
    let mut out = [0.0f32; PRIVILEGED_FEATURES];
    let (Some(plant), Some(goal)) = (env.plant(), env.goal_m()) else {
        return out;
    };
    let cfg = env.config();
    let s = plant.vehicle_state();
    let p = s.position_m;
    let v = s.velocity_mps;
    let r = sub(goal, p);
    let mut f = Features::new(&mut out);
    f.push3(scale(r, 0.01));
    f.push3(scale(r, 1.0 / (norm(r) + 3.0)));
    f.push3(scale(v, 0.5));
    f.push3(scale(v, 1.0 / (norm(v) + 0.25)));
    f.push3(s.omega_body_radps);
    // q and −q are one attitude: the sign is fixed so the critic sees one value for it.
    let sign = if s.att_q_ib[0] < 0.0 { -1.0 } else { 1.0 };
    for q in s.att_q_ib {
        f.push(sign * q);
    }
    f.push3(scale(p, 1.0 / cfg.world.half_extent_m));
    let episode_us = f64::from(cfg.max_steps) * 1e6 / f64::from(fsw::icd::GNC_RATE_HZ);
    f.push((stamp_us as f64 / episode_us).clamp(0.0, 1.0) as f32);

    let mut views = Vec::new();
    plant.debris_views(&mut views);
    let mut near: Vec<(f32, usize)> = views
        .iter()
        .enumerate()
        .map(|(k, d)| {
            let c = [
                d.pose.translation.x,
                d.pose.translation.y,
                d.pose.translation.z,
            ];
            (norm(sub(c, p)) - d.radius, k)
        })
        .collect();
    // Ties go to the lower index, so the order (and the features) are one per state.
    near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    for slot in 0..NEAR_FRAGMENTS {
        match near.get(slot) {
            Some(&(gap, k)) => {
                let d = &views[k];
                let c = [
                    d.pose.translation.x,
                    d.pose.translation.y,
                    d.pose.translation.z,
                ];
                let vd = plant.debris_velocity(d.index).unwrap_or_default();
                f.push3(scale(sub(c, p), 0.1));
                f.push(gap * 0.1);
                f.push3(scale(sub(vd, v), 0.5));
            }
            None => {
                f.push3([0.0; 3]);
                f.push(ABSENT_GAP);
                f.push3([0.0; 3]);
            }
        }
    }
    debug_assert_eq!(f.at, PRIVILEGED_FEATURES);
    out
}

/// Fills a feature array in order.
struct Features<'a> {
    out: &'a mut [f32; PRIVILEGED_FEATURES],
    at: usize,
}

impl<'a> Features<'a> {
    fn new(out: &'a mut [f32; PRIVILEGED_FEATURES]) -> Self {
        Features { out, at: 0 }
    }

    fn push(&mut self, x: f32) {
        // The layout above has exactly PRIVILEGED_FEATURES pushes; one more is dropped.
        if let Some(slot) = self.out.get_mut(self.at) {
            *slot = x;
        }
        self.at += 1;
    }

    fn push3(&mut self, v: [f32; 3]) {
        for x in v {
            self.push(x);
        }
    }
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn scale(a: [f32; 3], k: f32) -> [f32; 3] {
    [a[0] * k, a[1] * k, a[2] * k]
}

fn norm(a: [f32; 3]) -> f32 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim_harness::config::EnvConfig;

    /// TRN-080: the features are finite, deterministic per seed, describe the goal and the
    /// nearest fragment as the plant's truth has them, and are zeros before a reset.
    #[test]
    fn trn_080_privileged_state_is_the_truth() {
        let mut env = Env::new(EnvConfig::train()).unwrap();
        assert_eq!(privileged_state(&env, 0), [0.0; PRIVILEGED_FEATURES]);
        env.reset(4_611_686_018_427_387_904 + 5);
        let a = privileged_state(&env, 0);
        assert!(a.iter().all(|x| x.is_finite()));
        let s = env.plant().unwrap().vehicle_state();
        let goal = env.goal_m().unwrap();
        for k in 0..3 {
            assert!((a[k] - (goal[k] - s.position_m[k]) * 0.01).abs() < 1e-6);
        }
        // The first fragment slot is the nearest bounding sphere.
        let mut views = Vec::new();
        env.plant().unwrap().debris_views(&mut views);
        let gaps: Vec<f32> = views
            .iter()
            .map(|d| {
                let c = [
                    d.pose.translation.x,
                    d.pose.translation.y,
                    d.pose.translation.z,
                ];
                norm(sub(c, s.position_m)) - d.radius
            })
            .collect();
        let nearest = gaps.iter().copied().fold(f32::INFINITY, f32::min);
        assert!((a[VEHICLE + 3] - nearest * 0.1).abs() < 1e-5);
        assert!(a[VEHICLE + 3] <= a[VEHICLE + PER_FRAGMENT + 3]);
        // Half the episode gone reads 0.5.
        let half_us = u64::from(EnvConfig::train().max_steps) * 25_000;
        let b = privileged_state(&env, half_us);
        assert!((b[VEHICLE - 1] - 0.5).abs() < 1e-6);
        // Same seed, same features.
        let mut again = Env::new(EnvConfig::train()).unwrap();
        again.reset(4_611_686_018_427_387_904 + 5);
        assert_eq!(privileged_state(&again, 0), a);
    }
}
