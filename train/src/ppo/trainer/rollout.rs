//! The rollout: every environment steps `n_steps` times under the current policy (the LSTM
//! critic's state carried along), with the values and log-probabilities the update needs.

use super::*;

/// Observations per batch of the KL anchor's pass over a rollout: large enough that the
/// encoder's GEMMs run full rows, small enough that its activations stay a few MiB.
pub(super) const ANCHOR_BATCH: usize = 256;

/// Where a rollout's wall time went besides the policy's own forward passes.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct RolloutTimes {
    /// Environment steps and resets, s.
    pub plant_s: f64,
    /// The KL anchor's mean actions, s.
    pub anchor_s: f64,
}

impl<N: PolicyNet, E: TrainEnv<Obs = N::Obs>> Ppo<N, E> {
    /// Collects one rollout; also returns the bootstrap values of the last observations and
    /// where the time went.
    pub(super) fn collect(&mut self) -> Result<(Rollout<N::Obs>, Vec<f32>, RolloutTimes)> {
        let (n, t_len) = (self.cfg.n_envs, self.cfg.n_steps);
        let a_dim = self.net.actor().log_std().dim(0)?;
        let h_dim = self.state.h.dim(D::Minus1)?;
        let cap = n * t_len;
        let mut ro = Rollout {
            obs: Vec::with_capacity(cap),
            actions: Vec::with_capacity(cap * a_dim),
            log_prob: Vec::with_capacity(cap),
            values: Vec::with_capacity(cap),
            rewards: Vec::with_capacity(cap),
            done: Vec::with_capacity(cap),
            start: Vec::with_capacity(cap),
            h_in: Vec::with_capacity(cap * h_dim),
            c_in: Vec::with_capacity(cap * h_dim),
            anchor_mean: Vec::new(),
            z: Vec::new(),
        };
        let frozen = self.cfg.encoder_training == EncoderTraining::Frozen;
        let anchor = match (self.cfg.kl_to_start, &self.anchor) {
            (None, _) => None,
            (Some(_), Some(a)) => Some(a),
            (Some(_), None) => {
                return Err(TrainError::Config(
                    "kl_to_start is set but the run has no anchor (Ppo::with_anchor)".into(),
                ))
            }
        };
        let std: Vec<f32> = rows_of(&self.net.actor().log_std().exp()?)?;
        let mut times = RolloutTimes::default();
        for _ in 0..t_len {
            let z = encode_in_shards(&self.net, &self.obs, self.cfg.grad_shards)?.detach();
            let mean = rows_of(&self.net.actor().mean(&z)?)?;
            if let (Some(a), true) = (anchor, frozen) {
                // A frozen encoder is the anchor's (`with_anchor` checks it): the same z.
                ro.anchor_mean.extend(rows_of(&a.actor().mean(&z)?)?);
            }
            if frozen {
                ro.z.extend(rows_of(&z)?);
            }
            let mut act = vec![0.0f32; n * a_dim];
            for (i, a) in act.iter_mut().enumerate() {
                *a = mean[i] + std[i % a_dim] * self.rng.normal();
            }
            let act_t = Tensor::from_slice(&act, (n, a_dim), z.device())?;
            let logp = rows_of(&self.net.log_prob(&z, &act_t)?)?;
            let start: Vec<f32> = self.start.iter().map(|&s| f32::from(u8::from(s))).collect();
            let st = Tensor::from_slice(&start, (1, n), z.device())?;
            let here: Vec<&N::Obs> = self.obs.iter().collect();
            let (v, next) = self.net.value_sequence(&z, &here, 1, n, &st, &self.state)?;
            ro.obs.extend(self.obs.iter().cloned());
            ro.actions.extend_from_slice(&act);
            ro.log_prob.extend_from_slice(&logp);
            ro.values.extend(rows_of(&v)?);
            ro.start.extend_from_slice(&start);
            ro.h_in.extend(rows_of(&self.state.h)?);
            ro.c_in.extend(rows_of(&self.state.c)?);
            let next = LstmState {
                h: next.h.detach(),
                c: next.c.detach(),
            };

            let t_plant = Instant::now();
            let steps: Vec<Result<EnvStep<N::Obs>>> = self
                .envs
                .par_iter_mut()
                .zip(act.par_chunks(a_dim))
                .map(|(env, a)| env.step(a))
                .collect();
            times.plant_s += t_plant.elapsed().as_secs_f64();
            let mut rewards = Vec::with_capacity(n);
            let mut done = Vec::with_capacity(n);
            let mut finals: Vec<usize> = Vec::new();
            let mut final_obs: Vec<N::Obs> = Vec::new();
            for (e, s) in steps.into_iter().enumerate() {
                let s = s?;
                let tr = &mut self.traces[e];
                tr.actions
                    .extend_from_slice(&act[e * a_dim..(e + 1) * a_dim]);
                tr.ret += f64::from(s.reward);
                rewards.push(s.reward);
                let ended = s.terminated || s.truncated;
                done.push(ended);
                if s.truncated && !s.terminated {
                    finals.push(e);
                    final_obs.push(s.obs.clone());
                }
                if ended {
                    self.episodes += 1;
                    self.recent.push_back((tr.ret as f32, s.success));
                    while self.recent.len() > LOG_WINDOW {
                        self.recent.pop_front();
                    }
                }
                self.obs[e] = s.obs;
            }
            if let Some(scale) = self.return_scale.as_mut() {
                rewards = scale.scale(&rewards, &done, self.cfg.gamma);
            }
            // A time limit is not a terminal state: bootstrap with γ·V(final observation)
            // (V in the scaled units already under `normalize_returns`).
            if !finals.is_empty() {
                let idx = Tensor::from_vec(
                    finals.iter().map(|&e| e as u32).collect::<Vec<_>>(),
                    finals.len(),
                    z.device(),
                )?;
                let st = LstmState {
                    h: next.h.index_select(&idx, 0)?,
                    c: next.c.index_select(&idx, 0)?,
                };
                let refs: Vec<&N::Obs> = final_obs.iter().collect();
                let v = self.batch_values(&refs, &st, &vec![0.0; finals.len()])?;
                for (k, &e) in finals.iter().enumerate() {
                    rewards[e] += self.cfg.gamma * v[k];
                }
            }
            self.timesteps += n as u64;
            let ts = self.timesteps;
            let seed = self.cfg.seed;
            // New episodes start in parallel too (a reset builds a whole debris field).
            let resets: Vec<Option<(u64, u64)>> = done
                .iter()
                .enumerate()
                .map(|(e, &d)| d.then(|| (episode_seed(seed, e, self.traces[e].index + 1), ts)))
                .collect();
            let t_reset = Instant::now();
            let fresh: Vec<Option<Result<N::Obs>>> = self
                .envs
                .par_iter_mut()
                .zip(resets.par_iter())
                .map(|(env, r)| r.map(|(s, t)| env.reset(s, t)))
                .collect();
            times.plant_s += t_reset.elapsed().as_secs_f64();
            for (e, f) in fresh.into_iter().enumerate() {
                if let Some(o) = f {
                    self.obs[e] = o?;
                    let (s, t) = resets[e].unwrap_or_default();
                    let tr = &mut self.traces[e];
                    *tr = EpisodeTrace {
                        seed: s,
                        reset_timesteps: t,
                        index: tr.index + 1,
                        actions: Vec::new(),
                        ret: 0.0,
                    };
                }
            }
            ro.rewards.extend_from_slice(&rewards);
            ro.done.extend_from_slice(&done);
            self.start = done;
            self.state = next;
        }
        if let (Some(a), false) = (anchor, frozen) {
            let t_anchor = Instant::now();
            ro.anchor_mean = anchor_means(a, &ro.obs, self.cfg.grad_shards)?;
            times.anchor_s = t_anchor.elapsed().as_secs_f64();
        }
        let refs: Vec<&N::Obs> = self.obs.iter().collect();
        let start: Vec<f32> = self.start.iter().map(|&s| f32::from(u8::from(s))).collect();
        let last = self.batch_values(&refs, &self.state, &start)?;
        Ok((ro, last, times))
    }
}

/// π₀'s mean action at each of `obs` `[·, A]`, in their order: batches of [`ANCHOR_BATCH`]
/// after the rollout instead of one encode per step inside it. The anchor is frozen, so when
/// its means are taken changes nothing, while a per-step encode of one observation per
/// environment leaves most of each GEMM idle. On an AVX2 host the ViT's z does not depend on
/// the batch (TRN-029), so the means are bit for bit the per-step ones.
fn anchor_means<N: PolicyNet>(anchor: &N, obs: &[N::Obs], shards: usize) -> Result<Vec<f32>> {
    let mut out = Vec::new();
    for batch in obs.chunks(ANCHOR_BATCH) {
        let z0 = encode_in_shards(anchor, batch, shards)?.detach();
        out.extend(rows_of(&anchor.actor().mean(&z0)?)?);
    }
    Ok(out)
}
