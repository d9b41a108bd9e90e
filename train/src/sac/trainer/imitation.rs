//! The SAC run's imitation steps: behaviour-cloning minibatches (teacher transitions and DAgger
//! labels, weighted), the actor's BC term during online SAC, and the DAgger rounds.

use super::*;

impl<E: SacEnv, N: SacNets<Obs = E::Obs>> SacTrainer<E, N> {
    /// A minibatch (observations, teacher actions) of the TD3+BC term's data: the teacher's
    /// transitions still in the replay, and DAgger's labels with `actor_bc_labels`. The weights
    /// are 1 / label variance over all of it, recomputed only once eviction has shortened the
    /// teacher's prefix.
    pub(super) fn actor_bc_batch(&mut self, dev: &Device) -> Result<(N::Batch, Tensor, Tensor)> {
        let (n_teacher, w) = self.actor_bc_weights()?;
        let (obs, action) = self.cloning_minibatch(n_teacher, dev)?;
        Ok((obs, action, w))
    }

    /// How many of the teacher's transitions the replay still holds, and the per-component
    /// weights over them and DAgger's labels (1 / label variance, recomputed only when that
    /// data changes); an error once eviction has taken every teacher transition.
    pub(super) fn actor_bc_weights(&mut self) -> Result<(usize, Tensor)> {
        let n_teacher = self.replay.teacher_len();
        let n = n_teacher + self.labelled.len();
        if n_teacher == 0 {
            return Err(TrainError::Config(
                "the TD3+BC term has no teacher transitions left in the replay (raise \
                 --replay-capacity)"
                    .into(),
            ));
        }
        let w = match &self.actor_bc_weights {
            Some((m, w)) if *m == n => w.clone(),
            _ => {
                let w = self.inverse_variance_weights(n_teacher)?;
                self.actor_bc_weights = Some((n, w.clone()));
                w
            }
        };
        Ok((n_teacher, w))
    }

    /// [`Self::actor_bc_batch`] from the feature cache: the teacher states' z in place of the
    /// observations (the cache holds no DAgger labels; the config refuses them together).
    pub(super) fn actor_bc_features(&mut self, dev: &Device) -> Result<(Tensor, Tensor, Tensor)> {
        let (n_teacher, w) = self.actor_bc_weights()?;
        let idx = Replay::<E::Obs>::draw(&mut self.rng, n_teacher, self.cfg.bc_batch);
        let b = self
            .replay
            .feature_batch(&idx, self.learner.nets.action_dim(), dev)?;
        Ok((b.obs, b.action, w))
    }

    /// A minibatch (observations, teacher actions) drawn from the cloning set: the replay's
    /// first `n_teacher` transitions and DAgger's labels.
    pub(super) fn cloning_minibatch(
        &mut self,
        n_teacher: usize,
        dev: &Device,
    ) -> Result<(N::Batch, Tensor)> {
        let n = n_teacher + self.labelled.len();
        let idx = Replay::<E::Obs>::draw(&mut self.rng, n, self.cfg.bc_batch);
        let (obs, action) = aggregate_batch(
            &self.learner.nets,
            &idx,
            &self.replay,
            n_teacher,
            &self.labelled,
        )?;
        Ok((obs, action.to_device(dev)?))
    }

    pub(super) fn bc_step(&mut self) -> Result<f32> {
        let n = self.replay.teacher_len();
        if n == 0 {
            return Err(TrainError::Config("no teacher transitions to clone".into()));
        }
        // Over the teacher's transitions, which do not change while cloning: computed once.
        let w = match &self.bc_weights {
            Some(w) => w.clone(),
            None => {
                let w = self.label_weights(n)?;
                self.bc_weights = Some(w.clone());
                w
            }
        };
        let idx = Replay::<E::Obs>::draw(&mut self.rng, n, self.cfg.bc_batch);
        let dev: Device = self.learner.nets.store().device().clone();
        let b = self.replay.batch(&self.learner.nets, &idx, &dev)?;
        let loss = self
            .learner
            .bc_update(&b.obs, &b.action, self.cfg.bc_loss, &w)?;
        self.last_bc_loss = Some(loss);
        Ok(loss)
    }

    /// `[1, A]`: 1 / the label variance per component over the cloning set (the replay's
    /// first `n_teacher` transitions and DAgger's labels) for the standardized loss; all 1
    /// for the likelihood, which does not read them.
    pub(super) fn label_weights(&self, n_teacher: usize) -> Result<Tensor> {
        match self.cfg.bc_loss {
            BcLoss::Likelihood => {
                let a = self.learner.nets.action_dim();
                Ok(Tensor::ones(
                    (1, a),
                    DType::F32,
                    self.learner.nets.store().device(),
                )?)
            }
            BcLoss::StandardizedMse => self.inverse_variance_weights(n_teacher),
        }
    }

    /// `[1, A]`: 1 / the label variance per component over the cloning set (the replay's
    /// first `n_teacher` transitions and DAgger's labels).
    pub(super) fn inverse_variance_weights(&self, n_teacher: usize) -> Result<Tensor> {
        let a = self.learner.nets.action_dim();
        let w = crate::teacher::inverse_label_variance(
            (0..n_teacher)
                .filter_map(|i| self.replay.get(i).map(|t| t.action.as_slice()))
                .chain(self.labelled.iter().map(|(_, l)| l.as_slice())),
            a,
        );
        Ok(Tensor::from_vec(
            w,
            (1, a),
            self.learner.nets.store().device(),
        )?)
    }

    /// One DAgger round: the actor flies, the teacher labels, then behaviour cloning over
    /// the teacher's transitions and every label so far.
    pub(super) fn dagger_round(&mut self) -> Result<()> {
        let round = self.dagger_log.len() as u64;
        let mut stats = fly_round(
            &mut self.env,
            &self.learner,
            &self.cfg.dagger,
            self.cfg.seed,
            round,
            &mut self.rng,
            &mut self.labelled,
        )?;
        let n_teacher = self.replay.teacher_len();
        let n = n_teacher + self.labelled.len();
        let updates = self.cfg.dagger.bc_updates(n, self.cfg.bc_batch);
        let dev: Device = self.learner.nets.store().device().clone();
        let w = self.label_weights(n_teacher)?;
        let mut loss_sum = 0.0f64;
        for _ in 0..updates {
            let (obs, action) = self.cloning_minibatch(n_teacher, &dev)?;
            let loss = self
                .learner
                .bc_update(&obs, &action, self.cfg.bc_loss, &w)?;
            loss_sum += f64::from(loss);
            self.last_bc_loss = Some(loss);
        }
        stats.bc_updates = updates;
        stats.bc_mean_loss = (loss_sum / updates.max(1) as f64) as f32;
        self.dagger_log.push(stats);
        Ok(())
    }

    /// The end of imitation: the targets (encoder included) start from the cloned networks.
    pub(super) fn finish_imitation(&mut self) -> Result<()> {
        if self.cfg.bc_updates > 0 {
            self.learner.nets.update_targets(1.0)?;
        }
        if !self.cfg.actor_bc_labels {
            self.labelled = Vec::new();
        }
        self.phase = Phase::Warmup;
        self.cache_replay_features()
    }

    /// With the feature cache on, gives every transition still without z (the teacher's,
    /// flown while the imitation trained the encoder) its z under the encoder it left.
    pub(super) fn cache_replay_features(&mut self) -> Result<()> {
        if !self.caching() {
            return Ok(());
        }
        let learner = &self.learner;
        self.replay
            .cache_features(|o| Ok(learner.features(o)?.into()))
    }
}
