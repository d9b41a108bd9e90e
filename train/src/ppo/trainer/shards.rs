//! A minibatch's loss and the rollout's encoding in shards side by side on rayon's threads: the
//! shard count is the run's setting, so the bits do not depend on the machine's thread count.

use super::*;

/// One shard's parts of a minibatch's figures.
pub(super) struct ShardFigures {
    /// Its share of the clipped-surrogate loss (summed over shards: the minibatch's).
    pub(super) policy_loss: f64,
    /// Its share of the value loss.
    pub(super) value_loss: f64,
    pub(super) ratio: Vec<f32>,
    pub(super) log_ratio: Vec<f32>,
    /// Its share of the mean KL toward the PPO start.
    pub(super) kl_to_start: f64,
}

/// Which terms of the loss a gradient is taken of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Terms {
    /// The whole PPO loss (surrogate, value, entropy, KL anchor).
    Full,
    /// The critic's warm-up: the value loss on z detached, so it reaches neither the encoder
    /// nor the actor, and the policy the rollouts fly stays the imitation result.
    CriticWarmup,
    /// The value loss alone, through the same z path as [`Terms::Full`] (the log's split of
    /// the encoder's gradient).
    ValueAlone,
}

/// The loss over sequences `seqs` of `b`, weighted by their share of the minibatch, so that
/// the shards' losses sum to the minibatch's (the entropy bonus is counted by the first
/// shard only), and its figures.
pub(super) fn shard_loss<N: PolicyNet>(
    net: &N,
    cfg: &PpoConfig,
    anchor_log_std: Option<&Tensor>,
    b: &Minibatch<'_, N::Obs>,
    seqs: std::ops::Range<usize>,
    terms: Terms,
    dev: &Device,
) -> Result<(Tensor, ShardFigures)> {
    let (l, k) = (b.seq_len, seqs.len());
    let pos: Vec<usize> = (0..l)
        .flat_map(|t| seqs.clone().map(move |j| t * b.n_seq + j))
        .collect();
    let sample: Vec<usize> = pos.iter().map(|&p| b.idx[p]).collect();
    let pick = |v: &[f32]| sample.iter().map(|&i| v[i]).collect::<Vec<f32>>();
    let acts: Vec<f32> = sample
        .iter()
        .flat_map(|&i| b.ro.actions[i * b.a_dim..(i + 1) * b.a_dim].iter().copied())
        .collect();
    let acts = Tensor::from_vec(acts, (sample.len(), b.a_dim), dev)?;
    let old = Tensor::from_vec(pick(&b.ro.log_prob), sample.len(), dev)?;
    let adv = Tensor::from_vec(
        pos.iter().map(|&p| b.adv[p]).collect::<Vec<f32>>(),
        sample.len(),
        dev,
    )?;
    let ret = Tensor::from_vec(pick(b.ret), sample.len(), dev)?;
    let starts = Tensor::from_vec(pick(&b.ro.start), (l, k), dev)?;
    // The critic state stored at each sequence's first step (the first k samples).
    let first_rows = |v: &[f32]| {
        sample[..k]
            .iter()
            .flat_map(|&i| v[i * b.h_dim..(i + 1) * b.h_dim].iter().copied())
            .collect::<Vec<f32>>()
    };
    let init = LstmState {
        h: Tensor::from_vec(first_rows(&b.ro.h_in), (k, b.h_dim), dev)?,
        c: Tensor::from_vec(first_rows(&b.ro.c_in), (k, b.h_dim), dev)?,
    };
    let training = cfg.encoder_training;
    // z for the actor, and the z the critic reads (detached where the value loss must not
    // reach the encoder).
    let obs: Vec<&N::Obs> = sample.iter().map(|&i| &b.ro.obs[i]).collect();
    let z = if training == EncoderTraining::Frozen {
        let rows: Vec<f32> = sample
            .iter()
            .flat_map(|&i| b.ro.z[i * b.z_dim..(i + 1) * b.z_dim].iter().copied())
            .collect();
        Tensor::from_vec(rows, (sample.len(), b.z_dim), dev)?
    } else {
        net.encode(&obs)?
    };
    let z_critic = if terms == Terms::CriticWarmup || training == EncoderTraining::PolicyOnly {
        z.detach()
    } else {
        z.clone()
    };
    let (value, _) = net.value_sequence(&z_critic, &obs, l, k, &starts, &init)?;
    let z = if terms == Terms::CriticWarmup {
        z.detach()
    } else {
        z
    };
    let log_prob = net.log_prob(&z, &acts)?;
    let entropy = net.entropy()?;
    let pl = clipped_surrogate(&log_prob, &old, &adv, cfg.clip)?;
    let vl = (&value - &ret)?.sqr()?.mean_all()?;
    let share = k as f64 / b.n_seq as f64;
    let full = terms == Terms::Full;
    let mut loss = if full {
        (&pl.loss + (&vl * cfg.vf_coef)?)?
    } else {
        (&vl * cfg.vf_coef)?
    };
    if k != b.n_seq {
        loss = (loss * share)?;
    }
    if seqs.start == 0 && full {
        loss = (loss - (&entropy * cfg.ent_coef)?)?;
    }
    let mut kl_share = 0.0;
    if let (Some(beta), Some(log_std0), true) = (cfg.kl_to_start, anchor_log_std, full) {
        let mut mean0: Vec<f32> = Vec::with_capacity(sample.len() * b.a_dim);
        for &i in &sample {
            let row = b.ro.anchor_mean.get(i * b.a_dim..(i + 1) * b.a_dim);
            mean0.extend_from_slice(row.ok_or_else(|| {
                TrainError::Config("the rollout has no anchor means for the KL term".into())
            })?);
        }
        let mean0 = Tensor::from_vec(mean0, (sample.len(), b.a_dim), dev)?;
        let mean = net.actor().mean(&z)?;
        let log_std = net.actor().log_std();
        let kl = match &cfg.kl_weights {
            None => gaussian_kl(&mean, log_std, &mean0, log_std0)?,
            // One weight per component (`Ppo::new` checked the length).
            Some(w) => {
                let w: Vec<f32> = w.iter().map(|&x| x as f32).collect();
                let w = Tensor::from_vec(w, b.a_dim, dev)?;
                weighted_gaussian_kl(&mean, log_std, &mean0, log_std0, &w)?
            }
        }
        .mean_all()?;
        kl_share = f64::from(kl.to_scalar::<f32>()?) * share;
        loss = (loss + (kl * (beta * share))?)?;
    }
    let figures = ShardFigures {
        policy_loss: f64::from(pl.loss.to_scalar::<f32>()?) * share,
        value_loss: f64::from(vl.to_scalar::<f32>()?) * share,
        ratio: rows_of(&pl.ratio)?,
        log_ratio: rows_of(&pl.log_ratio)?,
        kl_to_start: kl_share,
    };
    Ok((loss, figures))
}

/// z of the observations `obs`, encoded in `shards` groups side by side on rayon's threads and
/// stacked in order, so that the rollout's largest serial step runs on both cores. The rows
/// are those of one batched call within rounding: the GEMM may sum in another order for another
/// batch (the CNN's everywhere, the ViT's on AVX-512 hosts; TRN-029). The count is the run's
/// setting (`grad_shards`), so a run's bits do not depend on the thread count.
pub fn encode_in_shards<N: PolicyNet>(net: &N, obs: &[N::Obs], shards: usize) -> Result<Tensor> {
    let parts = models::shards::shard_ranges(obs.len(), shards)
        .into_par_iter()
        .map(|r| net.encode(&obs[r].iter().collect::<Vec<_>>()))
        .collect::<Vec<Result<Tensor>>>()
        .into_iter()
        .collect::<Result<Vec<Tensor>>>()?;
    Ok(Tensor::cat(&parts, 0)?)
}

/// The shards' figures as the minibatch's: losses summed, ratios in shard order.
pub(super) fn sum_figures(parts: Vec<ShardFigures>) -> ShardFigures {
    let mut total = ShardFigures {
        policy_loss: 0.0,
        value_loss: 0.0,
        ratio: Vec::new(),
        log_ratio: Vec::new(),
        kl_to_start: 0.0,
    };
    for f in parts {
        total.policy_loss += f.policy_loss;
        total.kl_to_start += f.kl_to_start;
        total.value_loss += f.value_loss;
        total.ratio.extend(f.ratio);
        total.log_ratio.extend(f.log_ratio);
    }
    total
}
