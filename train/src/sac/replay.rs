//! The replay buffer: a FIFO of transitions, the oldest evicted at capacity. Observations are
//! whatever compact form the networks' [`super::nets::SacNets::Obs`] is; consecutive
//! transitions share their frames by reference, so o′ of one step costs nothing as o of the next.

use std::collections::VecDeque;

use models::candle_core::{Device, Tensor};

use super::core::TransitionBatch;
use super::nets::SacNets;
use crate::error::Result;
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

    /// The minibatch of the transitions at `idx`.
    pub fn batch<N: SacNets<Obs = O>>(
        &self,
        nets: &N,
        idx: &[usize],
        dev: &Device,
    ) -> Result<TransitionBatch<N::Batch>> {
        let picked: Vec<&Transition<O>> = idx.iter().filter_map(|&i| self.buf.get(i)).collect();
        let obs: Vec<&O> = picked.iter().map(|t| &t.obs).collect();
        let next: Vec<&O> = picked.iter().map(|t| &t.next_obs).collect();
        let a_dim = nets.action_dim();
        let actions: Vec<f32> = picked
            .iter()
            .flat_map(|t| t.action.iter().copied())
            .collect();
        let rows = picked.len();
        Ok(TransitionBatch {
            obs: nets.batch(&obs)?,
            action: Tensor::from_vec(actions, (rows, a_dim), dev)?,
            reward: Tensor::from_vec(picked.iter().map(|t| t.reward).collect(), rows, dev)?,
            not_done: Tensor::from_vec(
                picked
                    .iter()
                    .map(|t| if t.terminated { 0.0f32 } else { 1.0 })
                    .collect(),
                rows,
                dev,
            )?,
            next_obs: nets.batch(&next)?,
        })
    }
}
