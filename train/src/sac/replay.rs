//! The replay buffer: a FIFO of transitions, the oldest evicted at capacity. Observations are
//! whatever compact form the networks' [`super::nets::SacNets::Obs`] is; consecutive
//! transitions share their frames by reference, so o′ of one step costs nothing as o of the next.
//! With a frozen encoder a transition can also carry the encoder's z of o and o′ (the feature
//! cache), so an update reads z instead of running the encoder twice over its minibatch.

use std::collections::VecDeque;
use std::sync::Arc;

use models::candle_core::{Device, Tensor};

use super::core::TransitionBatch;
use super::nets::SacNets;
use crate::error::{Result, TrainError};
use crate::rng::TrainRng;

/// One transition.
#[derive(Debug, Clone)]
pub struct Transition<O> {
    /// o.
    pub obs: O,
    /// a.
    pub action: Vec<f32>,
    /// r.
    pub reward: f32,
    /// The episode terminated at o′ (no bootstrap).
    pub terminated: bool,
    /// o′.
    pub next_obs: O,
    /// Collected by the teacher (behaviour cloning samples only these).
    pub teacher: bool,
    /// The frozen encoder's z of o and o′, once the trainer has cached them.
    pub features: Option<Features>,
}

/// z of a transition's o and o′ (one encode each, [`super::core::SacLearner::features`]). In
/// an episode flown with the cache on, o′'s is shared by reference as the next step's o's.
#[derive(Debug, Clone, PartialEq)]
pub struct Features {
    /// z of o.
    pub z: Arc<[f32]>,
    /// z of o′.
    pub z_next: Arc<[f32]>,
}

/// The buffer.
#[derive(Debug)]
pub struct Replay<O> {
    capacity: usize,
    buf: VecDeque<Transition<O>>,
}

impl<O: Clone> Replay<O> {
    /// An empty buffer holding at most `capacity` transitions.
    pub fn new(capacity: usize) -> Self {
        Replay {
            capacity: capacity.max(1),
            buf: VecDeque::new(),
        }
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.buf.len()
    }

    /// Nothing held.
    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }

    /// Teacher transitions still held (they come first, so they are `0..teacher_len()`).
    pub fn teacher_len(&self) -> usize {
        self.buf.iter().take_while(|t| t.teacher).count()
    }

    /// Transitions that carry cached features.
    pub fn with_features(&self) -> usize {
        self.buf.iter().filter(|t| t.features.is_some()).count()
    }

    /// Appends, evicting the oldest at capacity.
    pub fn push(&mut self, t: Transition<O>) {
        if self.buf.len() == self.capacity {
            self.buf.pop_front();
        }
        self.buf.push_back(t);
    }

    /// The transition at `i`.
    pub fn get(&self, i: usize) -> Option<&Transition<O>> {
        self.buf.get(i)
    }

    /// `n` indices drawn uniformly (with replacement) from `0..bound`.
    pub fn draw(rng: &mut TrainRng, bound: usize, n: usize) -> Vec<usize> {
        (0..n).map(|_| rng.index(bound)).collect()
    }

    /// Gives every transition without features those `encode` computes for its o and o′, in
    /// buffer order (the teacher's transitions, cached once the imitation has fixed the
    /// encoder, and after a resume has re-flown the log).
    pub fn cache_features(
        &mut self,
        mut encode: impl FnMut(&O) -> Result<Arc<[f32]>>,
    ) -> Result<()> {
        for t in self.buf.iter_mut().filter(|t| t.features.is_none()) {
            t.features = Some(Features {
                z: encode(&t.obs)?,
                z_next: encode(&t.next_obs)?,
            });
        }
        Ok(())
    }

    /// The minibatch of the transitions at `idx` with their cached z in place of the
    /// observations: `obs` is z `[B, Z]`, `next_obs` z′. A transition without features is
    /// an error.
    pub fn feature_batch(
        &self,
        idx: &[usize],
        action_dim: usize,
        dev: &Device,
    ) -> Result<TransitionBatch<Tensor>> {
        let picked = self.picked(idx)?;
        let mut z = Vec::new();
        let mut z_next = Vec::new();
        for t in &picked {
            let f = t.features.as_ref().ok_or_else(|| {
                TrainError::Config("a transition in the minibatch has no cached features".into())
            })?;
            z.extend_from_slice(&f.z);
            z_next.extend_from_slice(&f.z_next);
        }
        let rows = picked.len();
        let width = z.len() / rows.max(1);
        let (action, reward, not_done) = Self::columns(&picked, action_dim, dev)?;
        Ok(TransitionBatch {
            obs: Tensor::from_vec(z, (rows, width), dev)?,
            action,
            reward,
            not_done,
            next_obs: Tensor::from_vec(z_next, (rows, width), dev)?,
        })
    }

    /// a `[B, A]`, r `[B]` and 1 − terminated `[B]` of `picked`.
    fn columns(
        picked: &[&Transition<O>],
        action_dim: usize,
        dev: &Device,
    ) -> Result<(Tensor, Tensor, Tensor)> {
        let rows = picked.len();
        let actions: Vec<f32> = picked
            .iter()
            .flat_map(|t| t.action.iter().copied())
            .collect();
        let not_done = picked
            .iter()
            .map(|t| if t.terminated { 0.0f32 } else { 1.0 })
            .collect();
        Ok((
            Tensor::from_vec(actions, (rows, action_dim), dev)?,
            Tensor::from_vec(picked.iter().map(|t| t.reward).collect(), rows, dev)?,
            Tensor::from_vec(not_done, rows, dev)?,
        ))
    }

    /// The transitions at `idx`; an index past the buffer is an error.
    fn picked(&self, idx: &[usize]) -> Result<Vec<&Transition<O>>> {
        idx.iter()
            .map(|&i| {
                self.buf.get(i).ok_or_else(|| {
                    TrainError::Config(format!("index {i} past the replay's {}", self.buf.len()))
                })
            })
            .collect()
    }

    /// The minibatch of the transitions at `idx`.
    pub fn batch<N: SacNets<Obs = O>>(
        &self,
        nets: &N,
        idx: &[usize],
        dev: &Device,
    ) -> Result<TransitionBatch<N::Batch>> {
        let picked = self.picked(idx)?;
        let obs: Vec<&O> = picked.iter().map(|t| &t.obs).collect();
        let next: Vec<&O> = picked.iter().map(|t| &t.next_obs).collect();
        let (action, reward, not_done) = Self::columns(&picked, nets.action_dim(), dev)?;
        Ok(TransitionBatch {
            obs: nets.batch(&obs)?,
            action,
            reward,
            not_done,
            next_obs: nets.batch(&next)?,
        })
    }
}
