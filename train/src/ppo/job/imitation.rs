//! The imitation phase of a PPO job: behaviour cloning on the MPC teacher's replay and the
//! DAgger rounds, or an imitation adopted from another run's file; either way the result is kept
//! in the seed's run folder as the PPO start ([`PPO_START_FILE`]).

use std::path::Path;
use std::time::Instant;

use sim_harness::EnvConfig;

use super::{mkdir, PpoJob, PPO_START_FILE};
use crate::dagger;
use crate::imitation_record::ImitationRecord;
use crate::plant::{sil_nav_config, AgentNet};
use crate::progress::Reporter;
use crate::teacher::{self, Approach, BcConfig, ProximityWeight, TeacherData};
use crate::{Result, TrainError};

/// What the imitation phases of all seeds did, for the manifest.
#[derive(Debug, Default)]
pub(super) struct Imitation {
    /// The teacher's replay, read once for every seed.
    samples: Option<Vec<teacher::Sample>>,
    /// The most samples any seed's cloning saw (the teacher's and DAgger's labels).
    pub bc_samples: usize,
    /// Every DAgger round of every seed, as the manifest records it.
    pub dagger_log: Vec<serde_json::Value>,
    /// The imitation phases' wall time over all seeds, s.
    pub wall_s: f64,
}

/// One seed's facts for its imitation phase.
pub(super) struct SeedContext<'a> {
    pub job: &'a PpoJob,
    pub env: &'a EnvConfig,
    pub seed: u64,
    pub run_dir: &'a Path,
    pub teacher_approach: Approach,
}

/// Behaviour cloning on the teacher's replay, then the DAgger rounds; keeps the result as the
/// PPO start and records what it did in the run folder.
pub(super) fn imitate(
    ctx: &SeedContext<'_>,
    net: &AgentNet,
    data: &TeacherData,
    imitation: &mut Imitation,
    report: &dyn Reporter,
) -> Result<()> {
    let (job, seed, m) = (ctx.job, ctx.seed, ctx.job.method);
    if imitation.samples.is_none() {
        report.line(&format!(
            "replaying {} teacher episodes ({} samples) ...",
            data.episodes.len(),
            data.samples()
        ));
        imitation.samples = Some(teacher::replay(ctx.env, sil_nav_config(), data)?);
    }
    let s = imitation.samples.as_deref().unwrap_or(&[]);
    imitation.bc_samples = imitation.bc_samples.max(s.len());
    let started = Instant::now();
    let seed_log_start = imitation.dagger_log.len();
    let loss = clone_with_progress(net, s, &job.bc_config(seed), report)?;
    report.line(&format!(
        "{} seed {seed}: behaviour cloning on {} samples, final mse {loss:.4}",
        m.name(),
        s.len()
    ));
    // What share of the samples each proximity band (`--bc-near-goal-m`, `--bc-near-obstacle-m`)
    // weighs up.
    let band = |n: ProximityWeight, near: fn(&teacher::Sample, f32) -> bool, what: &str| {
        let k = s.iter().filter(|x| near(x, n.radius_m)).count();
        report.line(&format!(
            "{} seed {seed}: {k} of {} samples within {} m {what} weigh {}",
            m.name(),
            s.len(),
            n.radius_m,
            n.weight
        ));
    };
    if let Some(n) = job.near_goal {
        band(n, teacher::is_near_goal, "of the goal");
    }
    if let Some(n) = job.near_obstacle {
        band(n, teacher::is_near_obstacle, "of a LiDAR return");
    }
    let dcfg = job.dagger_config(seed, ctx.teacher_approach);
    let mut data = s.to_vec();
    for r in 0..dcfg.rounds {
        let t0 = Instant::now();
        let (_, new, st) = dagger::fly_round(ctx.env, sil_nav_config(), net, &dcfg, r)?;
        data.extend(new);
        let bc = BcConfig {
            epochs: dcfg.bc_epochs,
            ..job.bc_config(seed.wrapping_mul(1000).wrapping_add(r as u64 + 1))
        };
        let loss = clone_with_progress(net, &data, &bc, report)?;
        report.line(&format!(
            "{} seed {seed}: DAgger round {r}: policy success {}/{} (collided {}, left {}), final distance {:.1} m, mean return {:.1}, {} decisions, +{} labels -> {} samples, mse {loss:.4}, {:.0} s",
            m.name(),
            st.successes,
            st.episodes,
            st.collisions,
            st.out_of_workspace,
            st.mean_final_distance_m,
            st.mean_return,
            st.decisions,
            st.labels,
            data.len(),
            t0.elapsed().as_secs_f64()
        ));
        imitation.dagger_log.push(serde_json::json!({
            "seed": seed, "round": r, "successes": st.successes, "episodes": st.episodes,
            "mean_return": st.mean_return, "decisions": st.decisions,
            "collisions": st.collisions, "out_of_workspace": st.out_of_workspace,
            "mean_final_distance_m": st.mean_final_distance_m,
            "labels": st.labels, "samples": data.len(), "bc_mse": loss,
            "near_goal_samples": job.near_goal.map(|n| data.iter().filter(|x| teacher::is_near_goal(x, n.radius_m)).count()),
            "near_obstacle_samples": job.near_obstacle.map(|n| data.iter().filter(|x| teacher::is_near_obstacle(x, n.radius_m)).count()),
        }));
    }
    imitation.bc_samples = imitation.bc_samples.max(data.len());
    keep_ppo_start(net, ctx.run_dir, ctx.job.ppo_init_std.as_deref())?;
    let wall_s = started.elapsed().as_secs_f64();
    imitation.wall_s += wall_s;
    ImitationRecord {
        seed,
        bc_samples: data.len(),
        dagger_rounds_log: imitation.dagger_log[seed_log_start..].to_vec(),
        wall_s,
    }
    .save(ctx.run_dir)
}

/// [`teacher::behaviour_clone`] with its epochs as a progress phase.
fn clone_with_progress(
    net: &AgentNet,
    samples: &[teacher::Sample],
    cfg: &BcConfig,
    report: &dyn Reporter,
) -> Result<f32> {
    report.phase("BC epochs", cfg.epochs as u64, 0);
    let loss = teacher::behaviour_clone(net, samples, cfg, &|_, l| {
        report.advance(1, &format!("mse {l:.4}"));
    });
    report.end_phase();
    loss
}

/// Copies the encoder and actor parameters of the imitation result at `path` into `net`; every
/// one must exist there with the same shape (the same encoder family).
pub fn adopt_imitation(net: &AgentNet, path: &Path) -> Result<usize> {
    let src = models::Agent::load(path)?;
    // The statistics are part of what the encoder reads: a clone fitted on normalized inputs
    // flown on raw ones (or the reverse) would see inputs it was never trained on.
    let (want, found) = (net.agent().config().obs_norm, src.config().obs_norm);
    if want != found {
        return Err(TrainError::Config(format!(
            "{}: input normalization {found:?}, this run's is {want:?} (--obs-norm must match the imitation's)",
            path.display()
        )));
    }
    let mut n = 0;
    for (name, var) in net.agent().store().vars() {
        if !["vit.", "cnn.", "actor.", "obs_norm."]
            .iter()
            .any(|p| name.starts_with(p))
        {
            continue;
        }
        let from = src.store().vars().get(name).ok_or_else(|| {
            TrainError::Config(format!(
                "{}: no `{name}` (another encoder family?)",
                path.display()
            ))
        })?;
        if from.as_tensor().dims() != var.as_tensor().dims() {
            return Err(TrainError::Config(format!(
                "{}: `{name}` has shape {:?}, expected {:?}",
                path.display(),
                from.as_tensor().dims(),
                var.as_tensor().dims()
            )));
        }
        var.set(from.as_tensor())?;
        n += 1;
    }
    Ok(n)
}

/// Sets the actor's σ to `init_std` if given (the PPO phase explores with it; the imitation
/// file keeps its own), then keeps `net`, the policy before PPO, in `run_dir`: it shows what
/// fine-tuning changed, and it is a candidate of the selection by flights.
pub(super) fn keep_ppo_start(
    net: &AgentNet,
    run_dir: &Path,
    init_std: Option<&[f32]>,
) -> Result<()> {
    if let Some(std) = init_std {
        set_action_std(net, std)?;
    }
    mkdir(run_dir)?;
    net.agent().save(&run_dir.join(PPO_START_FILE))?;
    Ok(())
}

/// Sets the actor's state-independent σ: one value for every action component, or one each.
pub fn set_action_std(net: &AgentNet, std: &[f32]) -> Result<()> {
    let log_std = net.agent().actor.log_std();
    let dim = log_std.dim(0)?;
    if !(std.len() == 1 || std.len() == dim) || std.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(TrainError::Config(format!(
            "--ppo-init-std {std:?}: one or {dim} finite positive values"
        )));
    }
    let ln: Vec<f32> = (0..dim).map(|j| std[j.min(std.len() - 1)].ln()).collect();
    let var = net
        .agent()
        .store()
        .vars()
        .get("actor.log_std")
        .ok_or_else(|| TrainError::Config("the actor has no `actor.log_std`".into()))?;
    var.set(&candle_core::Tensor::from_vec(ln, dim, log_std.device())?)?;
    Ok(())
}
