//! The SAC run's checkpoint: written between phases or during the online phase, and resumed by
//! re-flying the episode log (the plant is deterministic), so the replay buffer and the open
//! episode come back exactly.

use super::*;

impl<E: SacEnv, N: SacNets<Obs = E::Obs>> SacTrainer<E, N> {
    /// Writes the checkpoint. Only between phases or during the online phase: the teacher's
    /// own state (the MPC's references) is not in it, so a run stopped while the teacher flies
    /// restarts that phase.
    pub fn save_checkpoint(&self, path: &Path) -> Result<()> {
        if self.phase == Phase::Teacher && self.teacher_steps > 0 {
            return Err(TrainError::Checkpoint(
                "no checkpoint while the teacher flies".into(),
            ));
        }
        if self.phase == Phase::Dagger {
            // The labelled states are not in it (they are ~46 KB each).
            return Err(TrainError::Checkpoint(
                "no checkpoint during the DAgger rounds".into(),
            ));
        }
        let dev = Device::Cpu;
        let mut t: Vec<(String, Tensor)> = Vec::new();
        for (name, var) in self.learner.nets.store().vars() {
            t.push((format!("net.{name}"), var.as_tensor().detach()));
        }
        t.push((
            "log_alpha".into(),
            self.learner.log_alpha.as_tensor().detach(),
        ));
        let l = &self.learner;
        for (name, o) in [
            ("opt.critic", &l.critic_opt),
            ("opt.actor", &l.actor_opt),
            ("opt.alpha", &l.alpha_opt),
            ("opt.bc", &l.bc_opt),
        ] {
            t.extend(o.state(name));
        }
        let counters: Vec<i64> = [
            self.phase as u64,
            self.teacher_steps,
            self.bc_done,
            self.warmup_done,
            self.timesteps,
            self.episodes,
            self.episodes_started,
            self.rng.state(),
            l.critic_opt.step_count(),
            l.actor_opt.step_count(),
            l.alpha_opt.step_count(),
            l.bc_opt.step_count(),
            u64::from(self.open.is_some()),
            self.timesteps_to_800.map_or(u64::MAX, |v| v),
            self.acc.n,
        ]
        .iter()
        .map(|&v| v as i64)
        .collect();
        t.push(("counters".into(), Tensor::new(counters.as_slice(), &dev)?));
        t.push((
            "acc".into(),
            Tensor::new(&[self.acc.pi, self.acc.q, self.acc.ent], &dev)?,
        ));
        let cfg =
            serde_json::to_vec(&self.cfg).map_err(|e| TrainError::Checkpoint(e.to_string()))?;
        t.push(("config_json".into(), Tensor::new(cfg.as_slice(), &dev)?));
        let dagger = serde_json::to_vec(&self.dagger_log)
            .map_err(|e| TrainError::Checkpoint(e.to_string()))?;
        t.push(("dagger_json".into(), Tensor::new(dagger.as_slice(), &dev)?));
        // A leading marker byte: zero-size tensors do not round-trip, and the identity may be "".
        let mut id = vec![b'#'];
        id.extend_from_slice(self.env.identity().as_bytes());
        t.push(("env_identity".into(), Tensor::new(id.as_slice(), &dev)?));
        let n = self.log.len();
        let mut meta: Vec<i64> = Vec::with_capacity(4 * n + 1);
        let mut actions: Vec<f32> = vec![0.0]; // never empty: zero-size tensors do not round-trip
        for e in &self.log {
            meta.extend([
                e.seed as i64,
                e.reset_timesteps as i64,
                i64::from(e.teacher),
                e.actions.len() as i64,
            ]);
            actions.extend_from_slice(&e.actions);
        }
        meta.push(0);
        t.push(("log.meta".into(), Tensor::new(meta.as_slice(), &dev)?));
        t.push(("log.actions".into(), Tensor::new(actions.as_slice(), &dev)?));
        let mut rows: Vec<f64> = vec![0.0];
        let nan = |v: Option<f32>| v.map_or(f64::NAN, f64::from);
        for r in &self.rows {
            rows.extend([
                r.timesteps as f64,
                r.episodes as f64,
                nan(r.mean_reward_20),
                nan(r.success_rate_20),
                nan(r.policy_loss),
                nan(r.value_loss),
                nan(r.entropy),
                f64::from(r.steps_per_s),
            ]);
        }
        t.push(("rows".into(), Tensor::new(rows.as_slice(), &dev)?));
        let map: std::collections::HashMap<String, Tensor> = t.into_iter().collect();
        let tmp = path.with_extension("tmp");
        models::candle_core::safetensors::save(&map, &tmp).map_err(|e| io_err(&tmp, e))?;
        std::fs::rename(&tmp, path).map_err(|e| io_err(path, e))
    }

    /// Resumes the run saved at `path` over a fresh `env` and `nets` built as the original
    /// were. `cfg` may differ from the saved one only in `timesteps` (extending a run).
    pub fn resume(cfg: SacRunConfig, env: E, nets: N, path: &Path) -> Result<Self> {
        let map = models::candle_core::safetensors::load(path, &Device::Cpu)
            .map_err(|e| io_err(path, e))?;
        let get = |k: &str| map.get(k).cloned();
        let need = |k: &str| get(k).ok_or_else(|| TrainError::Checkpoint(format!("missing `{k}`")));
        let saved: SacRunConfig = serde_json::from_slice(&need("config_json")?.to_vec1::<u8>()?)
            .map_err(|e| TrainError::Checkpoint(format!("config: {e}")))?;
        let same = SacRunConfig {
            timesteps: cfg.timesteps,
            ..saved.clone()
        } == cfg;
        if !same {
            return Err(TrainError::Checkpoint(
                "the run config differs from the checkpoint's (only `timesteps` may change)".into(),
            ));
        }
        let recorded = match get("env_identity") {
            Some(t) => {
                let b = t.to_vec1::<u8>()?;
                String::from_utf8(b.get(1..).unwrap_or_default().to_vec())
                    .map_err(|_| TrainError::Checkpoint("`env_identity` is not UTF-8".into()))?
            }
            None => env.legacy_identity(),
        };
        if recorded != env.identity() {
            return Err(TrainError::Checkpoint(format!(
                "the checkpoint's environment was `{recorded}`, this run's is `{}`",
                env.identity()
            )));
        }
        let mut tr = SacTrainer::new(cfg, env, nets)?;
        for (name, var) in tr.learner.nets.store().vars() {
            let x = need(&format!("net.{name}"))?;
            if x.dims() != var.as_tensor().dims() {
                return Err(TrainError::Checkpoint(format!(
                    "`{name}` has shape {:?}",
                    x.dims()
                )));
            }
            var.set(&x)?;
        }
        tr.learner.log_alpha.set(&need("log_alpha")?)?;
        let c: Vec<i64> = need("counters")?.to_vec1::<i64>()?;
        let [phase, teacher, bc, warm, ts, eps, started, rng, oc, oa, oal, obc, open, t800, acc_n] =
            <[i64; 15]>::try_from(c.as_slice())
                .map_err(|_| TrainError::Checkpoint("counters".into()))?;
        let u = |v: i64| v as u64;
        let l = &mut tr.learner;
        l.critic_opt.restore("opt.critic", u(oc), &get)?;
        l.actor_opt.restore("opt.actor", u(oa), &get)?;
        l.alpha_opt.restore("opt.alpha", u(oal), &get)?;
        l.bc_opt.restore("opt.bc", u(obc), &get)?;
        tr.phase = Phase::from_u8(phase as u8)
            .ok_or_else(|| TrainError::Checkpoint(format!("phase {phase}")))?;
        if tr.cfg.actor_bc_labels && matches!(tr.phase, Phase::Warmup | Phase::Online | Phase::Done)
        {
            return Err(TrainError::Checkpoint(
                "a run whose TD3+BC term reads DAgger's labels cannot resume after its \
                 imitation: the labels are not in the checkpoint (start it again)"
                    .into(),
            ));
        }
        tr.teacher_steps = u(teacher);
        tr.bc_done = u(bc);
        tr.warmup_done = u(warm);
        tr.episodes_started = u(started);
        tr.rng = TrainRng::from_state(u(rng));
        let acc = need("acc")?.to_vec1::<f64>()?;
        tr.acc = Acc {
            pi: acc.first().copied().unwrap_or(0.0),
            q: acc.get(1).copied().unwrap_or(0.0),
            ent: acc.get(2).copied().unwrap_or(0.0),
            n: u(acc_n),
        };
        let rows = need("rows")?.to_vec1::<f64>()?;
        let opt = |v: f64| (!v.is_nan()).then_some(v as f32);
        tr.rows = rows
            .get(1..)
            .unwrap_or(&[])
            .chunks_exact(8)
            .map(|r| LogRow {
                timesteps: r[0] as u64,
                episodes: r[1] as u64,
                mean_reward_20: opt(r[2]),
                success_rate_20: opt(r[3]),
                policy_loss: opt(r[4]),
                value_loss: opt(r[5]),
                entropy: opt(r[6]),
                steps_per_s: r[7] as f32,
            })
            .collect();
        tr.refly(
            &need("log.meta")?.to_vec1::<i64>()?,
            &need("log.actions")?.to_vec1::<f32>()?,
            open != 0,
        )?;
        if tr.timesteps != u(ts) || tr.episodes != u(eps) {
            return Err(TrainError::Checkpoint(format!(
                "re-flying the log gave {} steps / {} episodes, the checkpoint says {ts} / {eps}",
                tr.timesteps, tr.episodes
            )));
        }
        tr.timesteps_to_800 = (t800 != -1).then_some(u(t800));
        // A checkpoint from before DAgger has no record: it flew none.
        if let Some(d) = get("dagger_json") {
            tr.dagger_log = serde_json::from_slice(&d.to_vec1::<u8>()?)
                .map_err(|e| TrainError::Checkpoint(format!("DAgger log: {e}")))?;
        }
        // A finished run resumed with more `timesteps` goes on flying.
        if tr.phase == Phase::Done && tr.timesteps < tr.cfg.timesteps {
            tr.phase = Phase::Online;
        }
        Ok(tr)
    }

    /// Rebuilds the buffer, the online returns and the open episode from the episode log.
    fn refly(&mut self, meta: &[i64], actions: &[f32], last_open: bool) -> Result<()> {
        let a_dim = self.learner.nets.action_dim();
        let mut cursor = 1usize; // skips the padding value
        let entries: Vec<&[i64]> = meta.chunks_exact(4).collect();
        for (i, e) in entries.iter().enumerate() {
            let (seed, reset_ts, teacher, len) =
                (e[0] as u64, e[1] as u64, e[2] != 0, e[3] as usize);
            let acts = actions.get(cursor..cursor + len).ok_or_else(|| {
                TrainError::Checkpoint("episode log shorter than its index".into())
            })?;
            cursor += len;
            self.timesteps = reset_ts;
            let obs = self.env.reset(seed, reset_ts)?;
            self.log.push(EpisodeLog {
                seed,
                reset_timesteps: reset_ts,
                teacher,
                actions: Vec::with_capacity(len),
            });
            self.open = Some((obs, 0.0));
            self.open_z = None;
            for a in acts.chunks_exact(a_dim) {
                if self.open.is_none() {
                    return Err(TrainError::Checkpoint(
                        "episode log runs past an episode's end".into(),
                    ));
                }
                self.env_step(a.to_vec(), teacher)?;
                if !teacher {
                    self.timesteps += 1;
                }
            }
            let is_last = i + 1 == entries.len();
            if !(is_last && last_open) {
                self.open = None;
                self.open_z = None;
            }
        }
        self.cache_replay_features()
    }
}
