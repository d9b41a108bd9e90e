//! The SAC run's gradient steps: their minibatches (uniform, or with the teacher's share),
//! read through the feature cache once the imitation has fixed the encoder, and the online
//! action through the same cache.

use super::*;

/// Minibatch indices over a buffer of `n` transitions whose first `n_teacher` are the
/// teacher's: with `teacher_fraction` f > 0 and both parts non-empty, round(f·`batch`) drawn
/// from the teacher's and the rest from the online ones; otherwise `batch` uniform over all
/// (the same draws as before the option).
pub fn draw_minibatch(
    rng: &mut TrainRng,
    n_teacher: usize,
    n: usize,
    batch: usize,
    teacher_fraction: f64,
) -> Vec<usize> {
    if teacher_fraction <= 0.0 || n_teacher == 0 || n_teacher >= n {
        return Replay::<()>::draw(rng, n, batch);
    }
    let from_teacher = ((teacher_fraction * batch as f64).round() as usize).min(batch);
    let mut idx = Replay::<()>::draw(rng, n_teacher, from_teacher);
    idx.extend(
        Replay::<()>::draw(rng, n - n_teacher, batch - from_teacher)
            .into_iter()
            .map(|i| n_teacher + i),
    );
    idx
}

impl<E: SacEnv, N: SacNets<Obs = E::Obs>> SacTrainer<E, N> {
    /// The feature cache is on and the encoder fixed: the imitation is over.
    pub(super) fn caching(&self) -> bool {
        self.cfg.cache_features && matches!(self.phase, Phase::Warmup | Phase::Online | Phase::Done)
    }

    /// One observation's z, as the cache keeps it.
    pub(super) fn encode_one(&self, obs: &E::Obs) -> Result<Arc<[f32]>> {
        Ok(self.learner.features(obs)?.into())
    }

    /// The exploratory action for the open episode's observation (through its cached z when
    /// the cache is on, which the step then stores).
    pub(super) fn online_action(&mut self) -> Result<Vec<f32>> {
        let Some((obs, _)) = &self.open else {
            return Err(TrainError::Config("no open episode".into()));
        };
        if !self.caching() {
            return self.learner.act(obs, &mut self.rng);
        }
        let z = match self.open_z.take() {
            Some(z) => z,
            None => self.encode_one(obs)?,
        };
        let a = self.learner.act_on_features(&z, &mut self.rng)?;
        self.open_z = Some(z);
        Ok(a)
    }

    /// The actor's objective in an update of `parts`: SAC's, the TD3+BC term over the
    /// teacher minibatch (states, actions, weights) that `teacher` draws, or the
    /// advantage-weighted regression.
    fn actor_term<B>(
        &mut self,
        parts: UpdateParts,
        teacher: impl FnOnce(&mut Self) -> Result<(B, Tensor, Tensor)>,
    ) -> Result<ActorTerm<B>> {
        if parts != UpdateParts::All {
            return Ok(ActorTerm::Sac);
        }
        Ok(match (self.cfg.actor_bc_kappa, self.cfg.actor_awr) {
            (Some(kappa), _) => {
                let (obs, action, weights) = teacher(self)?;
                ActorTerm::Td3Bc(ActorBc {
                    obs,
                    action,
                    weights,
                    kappa,
                })
            }
            (None, Some(lambda)) => ActorTerm::Awr(Awr {
                lambda,
                weights: self.actor_bc_weights()?.1,
            }),
            (None, None) => ActorTerm::Sac,
        })
    }

    pub(super) fn sac_update(&mut self, parts: UpdateParts) -> Result<UpdateStats> {
        let idx = draw_minibatch(
            &mut self.rng,
            self.replay.teacher_len(),
            self.replay.len(),
            self.cfg.batch_size,
            self.cfg.teacher_fraction,
        );
        let dev: Device = self.learner.nets.store().device().clone();
        let s = if self.caching() {
            let batch = self
                .replay
                .feature_batch(&idx, self.learner.nets.action_dim(), &dev)?;
            let actor = self.actor_term(parts, |t| t.actor_bc_features(&dev))?;
            self.learner
                .update_cached(&batch, &mut self.rng, parts, actor)?
        } else {
            let batch = self.replay.batch(&self.learner.nets, &idx, &dev)?;
            let actor = self.actor_term(parts, |t| t.actor_bc_batch(&dev))?;
            self.learner.update(&batch, &mut self.rng, parts, actor)?
        };
        if parts == UpdateParts::All {
            self.acc.pi += f64::from(s.actor_loss);
        }
        self.acc.q += f64::from(s.q_loss);
        self.acc.ent += f64::from(s.entropy);
        self.acc.n += 1;
        Ok(s)
    }
}
