//! The SAC update (Haarnoja et al. 2018, with automatic entropy tuning), generic over the
//! networks: twin critics with Polyak targets, a tanh-squashed reparameterized actor, and the
//! temperature α learned toward a target entropy.
//!
//! The encoder is trained by the critic loss only (or, with `frozen_encoder`, by behaviour
//! cloning only); the actor reads its output detached (the SAC-AE / DrQ choice). An actor
//! gradient through a shared encoder fights the critic's and is known to make pixel SAC
//! unstable, and the critic's TD signal is the denser of the two.

use models::candle_core::{DType, Tensor, Var};
use serde::{Deserialize, Serialize};

use super::nets::{vars_under, SacNets};
use crate::error::{Result, TrainError};
use crate::optim::{Adam, AdamConfig};
use crate::rng::TrainRng;

/// How behaviour cloning fits the actor to the teacher.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BcLoss {
    /// Maximize log π(a_teacher | z) under the squashed Gaussian: fits μ and σ (the shipped
    /// `sac-cnn`'s, and what a checkpoint without the field was cloned with).
    #[default]
    Likelihood,
    /// The PPO trainers' `--bc-standardize` loss: squared error of the deterministic action
    /// tanh(μ), each component weighted by 1 / the variance of its labels. σ keeps its
    /// initial value. A likelihood can explain a badly fitted state by a wide σ there instead
    /// of moving μ; this loss cannot, and the SIL flies tanh(μ) alone.
    StandardizedMse,
}

/// SAC's hyperparameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SacHyper {
    /// Discount γ (0.99).
    pub gamma: f64,
    /// Polyak rate τ of every target network (0.005).
    pub tau: f64,
    /// Target entropy H̄ (−dim A: −6 for the vehicle).
    pub target_entropy: f64,
    /// α at the start.
    pub init_alpha: f64,
    /// Actor learning rate.
    pub lr_actor: f64,
    /// Critic (and encoder) learning rate.
    pub lr_critic: f64,
    /// Temperature learning rate.
    pub lr_alpha: f64,
    /// Behaviour-cloning learning rate (encoder + actor).
    pub lr_bc: f64,
    /// The SAC updates (critic warm-up and online) read the encoder detached, so it keeps the
    /// weights the imitation gave it; only behaviour cloning trains it. Off: the critic's TD
    /// loss trains it (what runs before this field did).
    #[serde(default)]
    pub frozen_encoder: bool,
}

impl SacHyper {
    /// The paper's γ and SAC's usual rest for an action of width `action_dim`.
    pub fn standard(action_dim: usize) -> Self {
        SacHyper {
            gamma: 0.99,
            tau: 0.005,
            target_entropy: -(action_dim as f64),
            init_alpha: 0.1,
            lr_actor: 3e-4,
            lr_critic: 3e-4,
            lr_alpha: 3e-4,
            lr_bc: 1e-3,
            frozen_encoder: false,
        }
    }

    fn validate(&self) -> Result<()> {
        let ok = (0.0..1.0).contains(&self.gamma)
            && (0.0..=1.0).contains(&self.tau)
            && self.target_entropy.is_finite()
            && self.init_alpha.is_finite()
            && self.init_alpha > 0.0;
        if !ok {
            return Err(TrainError::Config(
                "gamma, tau, target_entropy or init_alpha".into(),
            ));
        }
        for (name, lr) in [
            ("lr_critic", self.lr_critic),
            ("lr_actor", self.lr_actor),
            ("lr_alpha", self.lr_alpha),
            ("lr_bc", self.lr_bc),
        ] {
            if !(lr.is_finite() && lr > 0.0) {
                return Err(TrainError::Config(format!(
                    "{name} {lr}: a learning rate is > 0"
                )));
            }
        }
        Ok(())
    }
}

/// One minibatch of transitions.
#[derive(Debug)]
pub struct TransitionBatch<B> {
    /// o.
    pub obs: B,
    /// a `[B, A]`.
    pub action: Tensor,
    /// r `[B]`.
    pub reward: Tensor,
    /// 1 − terminated `[B]` (a truncated step still bootstraps).
    pub not_done: Tensor,
    /// o′.
    pub next_obs: B,
}

/// What one update measured.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UpdateStats {
    /// Actor loss E[α log π − min Q].
    pub actor_loss: f32,
    /// Mean of the two critics' TD losses.
    pub q_loss: f32,
    /// The policy's entropy estimate −E[log π].
    pub entropy: f32,
    /// α after the update.
    pub alpha: f32,
    /// The TD3+BC cloning term of the actor loss (none without [`ActorBc`]).
    pub actor_bc_loss: Option<f32>,
}

/// The TD3+BC term of an actor update (Fujimoto & Gu 2021, with SAC's objective in place of
/// TD3's): the actor minimizes λ E[α log π − min Q] + E[Σ w (tanh μ(z_t) − a_t)²] / A over a
/// minibatch of the teacher's transitions, with λ = κ / E|min Q|. Dividing by E|min Q| makes
/// κ independent of the reward's scale (Q is in the hundreds here, the cloning loss near 1).
/// Both encoder outputs are detached, as in every actor update: the term keeps the actor's
/// head mapping the teacher's states to the teacher's actions under the encoder the critic
/// keeps training.
#[derive(Debug)]
pub struct ActorBc<B> {
    /// The teacher's observations.
    pub obs: B,
    /// The teacher's actions `[B, A]`.
    pub action: Tensor,
    /// Per-component weights `[1, A]` (1 / label variance, as [`BcLoss::StandardizedMse`]).
    pub weights: Tensor,
    /// κ: the SAC term's weight relative to the cloning term (2.5 in TD3+BC).
    pub kappa: f64,
}

/// Advantage-weighted regression of the actor onto the minibatch's own actions (AWAC, Nair
/// et al. 2020; CRR, Wang et al. 2020), in place of SAC's objective: the actor fits tanh μ(z)
/// to each transition's action a by the standardized squared error, weighted
/// min(exp(A/λ), 20) with A = min Q(z, a) − min Q(z, tanh μ(z)). It can only move toward
/// actions the buffer holds, and toward those the critic values above the actor's own, so a
/// critic that overrates actions nobody flew cannot pull it away. α and the log-std head's
/// weights do not move (σ follows the trunk the mean shares).
#[derive(Debug, Clone)]
pub struct Awr {
    /// λ: the advantage's temperature (small: only the best actions count).
    pub lambda: f64,
    /// Per-component weights `[1, A]` (1 / label variance, as [`BcLoss::StandardizedMse`]).
    pub weights: Tensor,
}

/// The actor's objective in an update that trains it.
#[derive(Debug)]
pub enum ActorTerm<B> {
    /// SAC's E[α log π − min Q].
    Sac,
    /// SAC's with the TD3+BC term.
    Td3Bc(ActorBc<B>),
    /// Advantage-weighted regression.
    Awr(Awr),
}

/// Weight of a transition in [`Awr`] at most (AWAC's and CRR's clip).
pub const AWR_MAX_WEIGHT: f64 = 20.0;

/// [`ActorBc`] less its observations, once the update knows how to get their z.
struct BcTerm {
    action: Tensor,
    weights: Tensor,
    kappa: f64,
}

/// [`ActorTerm`] with the teacher states' encoding deferred to `F` (run after the critic step).
enum Term<F> {
    Sac,
    Td3Bc(BcTerm, F),
    Awr(Awr),
}

/// `actor` with its teacher states' z left to `encode`, which the update calls after the
/// critic step.
fn defer<B, N>(
    actor: ActorTerm<B>,
    encode: impl FnOnce(&N, &B) -> Result<Tensor>,
) -> Term<impl FnOnce(&N) -> Result<Tensor>> {
    match actor {
        ActorTerm::Sac => Term::Sac,
        ActorTerm::Awr(a) => Term::Awr(a),
        ActorTerm::Td3Bc(b) => {
            let obs = b.obs;
            Term::Td3Bc(
                BcTerm {
                    action: b.action,
                    weights: b.weights,
                    kappa: b.kappa,
                },
                move |n: &N| encode(n, &obs),
            )
        }
    }
}

/// Which parts an update trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UpdateParts {
    /// Critics, then actor and α (SAC proper).
    All,
    /// Critics only: policy evaluation of a fixed (behaviour-cloned) actor.
    CriticOnly,
}

/// The networks with their optimizers and temperature.
#[derive(Debug)]
pub struct SacLearner<N: SacNets> {
    /// The networks.
    pub nets: N,
    /// log α.
    pub log_alpha: Var,
    /// Encoder + critics.
    pub critic_opt: Adam,
    /// Actor.
    pub actor_opt: Adam,
    /// log α.
    pub alpha_opt: Adam,
    /// Encoder + actor, behaviour cloning.
    pub bc_opt: Adam,
    /// Hyperparameters.
    pub hyper: SacHyper,
}

fn scalar(t: &Tensor) -> Result<f32> {
    Ok(t.to_dtype(DType::F32)?.to_scalar::<f32>()?)
}

impl<N: SacNets> SacLearner<N> {
    /// Optimizers over `nets`' parameter groups and α = `init_alpha`.
    pub fn new(nets: N, hyper: SacHyper) -> Result<Self> {
        hyper.validate()?;
        let s = nets.store();
        let dev = s.device().clone();
        let log_alpha = Var::from_tensor(&Tensor::new(&[hyper.init_alpha.ln() as f32], &dev)?)?;
        let critic_opt = Adam::over(vars_under(s, nets.critic_prefixes()), AdamConfig::SAC)?;
        let actor_opt = Adam::over(vars_under(s, nets.actor_prefixes()), AdamConfig::SAC)?;
        let alpha_opt = Adam::over(
            vec![("log_alpha".into(), log_alpha.clone())],
            AdamConfig::SAC,
        )?;
        let mut bc = nets.encoder_prefixes().to_vec();
        bc.extend_from_slice(nets.actor_prefixes());
        let bc_opt = Adam::over(vars_under(s, &bc), AdamConfig::SAC)?;
        Ok(SacLearner {
            nets,
            log_alpha,
            critic_opt,
            actor_opt,
            alpha_opt,
            bc_opt,
            hyper,
        })
    }

    /// α = exp(log α).
    pub fn alpha(&self) -> Result<f32> {
        scalar(&self.log_alpha.as_tensor().exp()?.squeeze(0)?)
    }

    /// Standard normals `[rows, A]` from `rng`.
    pub fn noise(&self, rng: &mut TrainRng, rows: usize) -> Result<Tensor> {
        let a = self.nets.action_dim();
        Ok(Tensor::from_vec(
            rng.normals(rows * a),
            (rows, a),
            self.nets.store().device(),
        )?)
    }

    /// One exploratory action tanh(μ + σ ε) for a single observation.
    pub fn act(&self, obs: &N::Obs, rng: &mut TrainRng) -> Result<Vec<f32>> {
        self.act_on_features(&self.features(obs)?, rng)
    }

    /// The online encoder's z of one observation. The feature cache keeps exactly these:
    /// an encode of one observation, so a resume that recomputes them gets the same bits.
    pub fn features(&self, obs: &N::Obs) -> Result<Vec<f32>> {
        let z = self.nets.encode(&self.nets.batch(&[obs])?)?;
        Ok(z.flatten_all()?.to_vec1::<f32>()?)
    }

    /// [`Self::act`] on the z of the observation ([`Self::features`]).
    pub fn act_on_features(&self, z: &[f32], rng: &mut TrainRng) -> Result<Vec<f32>> {
        let z = Tensor::from_slice(z, (1, z.len()), self.nets.store().device())?;
        let (a, _) = self.nets.actor().sample(&z, &self.noise(rng, 1)?)?;
        Ok(a.flatten_all()?.to_vec1::<f32>()?)
    }

    /// The deterministic action tanh(μ) for one observation (what the SIL flies, and what a
    /// DAgger round perturbs).
    pub fn mean_action(&self, obs: &N::Obs) -> Result<Vec<f32>> {
        let z = self.nets.encode(&self.nets.batch(&[obs])?)?.detach();
        Ok(self
            .nets
            .actor()
            .mean_action(&z)?
            .flatten_all()?
            .to_vec1::<f32>()?)
    }

    /// One SAC update on `batch` with the minibatch noise drawn from `rng`; `actor` is the
    /// actor's objective (read only when `parts` trains the actor).
    pub fn update(
        &mut self,
        batch: &TransitionBatch<N::Batch>,
        rng: &mut TrainRng,
        parts: UpdateParts,
        actor: ActorTerm<N::Batch>,
    ) -> Result<UpdateStats> {
        // z̄′ comes from the target encoder (one encoder pass fewer than reading the online
        // one too). The two encoder passes share nothing, so they run side by side (the same
        // bits as one after the other: each pass is the same computation on its own thread).
        let nets = &self.nets;
        let (z_next, z) = rayon::join(
            || nets.encode_target(&batch.next_obs),
            || nets.encode(&batch.obs),
        );
        let z_next = z_next?.detach();
        let z = if self.hyper.frozen_encoder {
            z?.detach()
        } else {
            z?
        };
        // The teacher's states are encoded after the critic step, by the encoder it left.
        let term = defer(actor, |n: &N, obs| Ok(n.encode(obs)?.detach()));
        self.update_on_features(z, z_next, batch, rng, parts, term)
    }

    /// [`Self::update`] over a minibatch whose observations are already the frozen encoder's
    /// features (the trainer's feature cache): `batch.obs` is z `[B, Z]`, `batch.next_obs` is
    /// z′, and a TD3+BC term's `obs` the teacher states' z. The bootstrap reads z′ of the online encoder,
    /// which a frozen encoder's Polyak target equals up to rounding. Refused unless the
    /// encoder is frozen: a trained encoder would make the cached features stale.
    pub fn update_cached(
        &mut self,
        batch: &TransitionBatch<Tensor>,
        rng: &mut TrainRng,
        parts: UpdateParts,
        actor: ActorTerm<Tensor>,
    ) -> Result<UpdateStats> {
        if !self.hyper.frozen_encoder {
            return Err(TrainError::Config(
                "cached features need a frozen encoder".into(),
            ));
        }
        let term = defer(actor, |_: &N, z: &Tensor| Ok(z.clone()));
        self.update_on_features(
            batch.obs.clone(),
            batch.next_obs.clone(),
            batch,
            rng,
            parts,
            term,
        )
    }

    /// The update once z (tracked or detached, as the encoder trains or not) and the detached
    /// z̄′ are known; `actor` is the actor's objective (with the TD3+BC term, how to get its
    /// teacher states' z).
    fn update_on_features<B>(
        &mut self,
        z: Tensor,
        z_next: Tensor,
        batch: &TransitionBatch<B>,
        rng: &mut TrainRng,
        parts: UpdateParts,
        actor: Term<impl FnOnce(&N) -> Result<Tensor>>,
    ) -> Result<UpdateStats> {
        let rows = batch.action.dim(0)?;
        let eps_next = self.noise(rng, rows)?;
        let eps_pi = self.noise(rng, rows)?;
        let alpha = self.alpha()? as f64;
        let h = &self.hyper;

        // Critic: y = r + γ (1 − d) (min Q̄(z̄′, a′) − α log π(a′|z̄′)), a′ ~ π(·|z̄′).
        let (a_next, logp_next) = self.nets.actor().sample(&z_next, &eps_next)?;
        let (q1t, q2t) = self.nets.q_target(&z_next, &a_next.detach())?;
        let soft = (q1t.minimum(&q2t)? - (logp_next.detach() * alpha)?)?;
        let y = (&batch.reward + ((&batch.not_done * soft)? * h.gamma)?)?.detach();
        let (q1, q2) = self.nets.q(&z, &batch.action)?;
        let l1 = (q1 - &y)?.sqr()?.mean_all()?;
        let l2 = (q2 - &y)?.sqr()?.mean_all()?;
        let q_loss = (scalar(&l1)? + scalar(&l2)?) * 0.5;
        self.critic_opt
            .step_unclipped(&(l1 + l2)?.backward()?, self.hyper.lr_critic)?;

        let mut stats = UpdateStats {
            q_loss,
            alpha: alpha as f32,
            ..UpdateStats::default()
        };
        let zd = z.detach();
        match (parts, actor) {
            (UpdateParts::All, Term::Awr(awr)) => {
                let mean = self.nets.actor().mean_action(&zd)?;
                let (q1b, q2b) = self.nets.q(&zd, &batch.action)?;
                let (q1m, q2m) = self.nets.q(&zd, &mean.detach())?;
                let adv = (q1b.minimum(&q2b)? - q1m.minimum(&q2m)?)?.detach();
                let w = (adv / awr.lambda)?
                    .exp()?
                    .clamp(0.0, AWR_MAX_WEIGHT)?
                    .unsqueeze(1)?;
                let loss = (mean - &batch.action)?
                    .sqr()?
                    .broadcast_mul(&awr.weights)?
                    .broadcast_mul(&w)?
                    .mean_all()?;
                stats.actor_loss = scalar(&loss)?;
                self.actor_opt
                    .step_unclipped(&loss.backward()?, self.hyper.lr_actor)?;
                let (_, logp) = self.nets.actor().sample(&zd, &eps_pi)?;
                stats.entropy = -scalar(&logp.mean_all()?)?;
            }
            (UpdateParts::All, actor) => {
                // Actor: E[α log π(ã|z) − min Q(z, ã)] over the detached encoder output.
                let (a_pi, logp) = self.nets.actor().sample(&zd, &eps_pi)?;
                let (q1p, q2p) = self.nets.q(&zd, &a_pi)?;
                let q_pi = q1p.minimum(&q2p)?;
                let sac_loss = ((&logp * alpha)? - &q_pi)?.mean_all()?;
                let actor_loss = match actor {
                    Term::Td3Bc(bc, teacher_z) => {
                        // λ is read out as a number, so no gradient flows through it.
                        let lambda =
                            bc.kappa / f64::from(scalar(&q_pi.abs()?.mean_all()?)?).max(1e-6);
                        let zt = teacher_z(&self.nets)?;
                        let l_bc = (self.nets.actor().mean_action(&zt)? - &bc.action)?
                            .sqr()?
                            .broadcast_mul(&bc.weights)?
                            .mean_all()?;
                        stats.actor_bc_loss = Some(scalar(&l_bc)?);
                        ((sac_loss * lambda)? + l_bc)?
                    }
                    Term::Sac | Term::Awr(_) => sac_loss,
                };
                stats.actor_loss = scalar(&actor_loss)?;
                self.actor_opt
                    .step_unclipped(&actor_loss.backward()?, self.hyper.lr_actor)?;
                // α: minimize −log α · (log π + H̄), i.e. raise α while the entropy is below H̄.
                let logp = logp.detach();
                stats.entropy = -scalar(&logp.mean_all()?)?;
                let gap = (logp + h.target_entropy)?.mean_all()?;
                let alpha_loss = (self.log_alpha.as_tensor().squeeze(0)? * gap)?.neg()?;
                self.alpha_opt
                    .step_unclipped(&alpha_loss.backward()?, self.hyper.lr_alpha)?;
                stats.alpha = self.alpha()?;
            }
            (UpdateParts::CriticOnly, _) => {
                let (_, logp) = self.nets.actor().sample(&zd, &eps_pi)?;
                stats.entropy = -scalar(&logp.mean_all()?)?;
            }
        }
        self.nets.update_targets(h.tau)?;
        Ok(stats)
    }

    /// One behaviour-cloning step over encoder and actor by `loss`; `weights` (`[1, A]`) are
    /// the per-component weights of [`BcLoss::StandardizedMse`] (unused by the likelihood).
    /// Returns the loss.
    pub fn bc_update(
        &mut self,
        obs: &N::Batch,
        teacher_action: &Tensor,
        loss: BcLoss,
        weights: &Tensor,
    ) -> Result<f32> {
        let z = self.nets.encode(obs)?;
        let l = match loss {
            BcLoss::Likelihood => self
                .nets
                .actor()
                .log_prob(&z, teacher_action)?
                .mean_all()?
                .neg()?,
            BcLoss::StandardizedMse => (self.nets.actor().mean_action(&z)? - teacher_action)?
                .sqr()?
                .broadcast_mul(weights)?
                .mean_all()?,
        };
        let v = scalar(&l)?;
        self.bc_opt
            .step_unclipped(&l.backward()?, self.hyper.lr_bc)?;
        Ok(v)
    }
}
