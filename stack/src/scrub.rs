//! Scrubbing the learned pilot's weights against radiation upsets (single-event upsets: a bit
//! of memory flipped by a particle).
//!
//! When the weights load, every tensor the network reads (the parameters and, in inference
//! mode, their transposed copies) is cut into chunks of [`CHUNK_VALUES`] values and each chunk's
//! FNV-1a 64 is kept. FNV-1a changes its state bijectively on every byte, so any change confined
//! to one byte changes the digest with certainty; more scattered damage escapes with odds of
//! 2⁻⁶⁴. The housekeeping group (1 Hz) re-digests the next chunks, at most [`VALUES_PER_TICK`]
//! values per tick, round-robin: the work per tick is bounded and one pass covers the network
//! in [`Scrubber::ticks_per_pass`] ticks. What a mismatch does is the flight stack's
//! (`FlightStack::step`): the pilot is unavailable, which the mode table answers (SafeHold, then
//! MpcFallback), until the weights are reloaded from their file.

use models::candle_core::{Tensor, Var};
use models::params::ParamStore;

use crate::manifest::fnv1a64_f32;

/// Values per chunk (16 KiB of f32): the unit of detection and of work.
pub const CHUNK_VALUES: usize = 4096;

/// Most values checked per housekeeping tick (1 MiB of f32), within the group's 4 ms budget.
pub const VALUES_PER_TICK: usize = 1 << 18;

/// A chunk whose digest differs from the one taken at load.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Upset {
    /// The tensor (`<parameter>` or `<parameter>ᵀ` for a transposed copy).
    pub tensor: String,
    /// First value of the chunk.
    pub first_value: usize,
}

#[derive(Debug, Clone)]
struct Chunk {
    tensor: usize,
    start: usize,
    len: usize,
    digest: u64,
}

/// The digests taken at load and the round-robin position.
#[derive(Debug, Clone)]
pub struct Scrubber {
    names: Vec<String>,
    tensors: Vec<Tensor>,
    chunks: Vec<Chunk>,
    cursor: usize,
}

/// Which of a store's tensors the flight reads, and so the scrub covers and an upset can hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlightTensors {
    /// Every tensor: the on-policy agents run encoder, actor, critic and detector each decision.
    All,
    /// Those whose names start with one of these prefixes: SAC flies its encoder and actor; its
    /// critics and target networks only train, and an upset there would ground the pilot for
    /// nothing.
    Prefixed(&'static [&'static str]),
}

impl FlightTensors {
    fn covers(self, name: &str) -> bool {
        match self {
            FlightTensors::All => true,
            FlightTensors::Prefixed(p) => p.iter().any(|p| name.starts_with(p)),
        }
    }
}

/// Every tensor the flight reads, by name: the parameters, then the transposed copies.
fn resident(store: &ParamStore, flight: FlightTensors) -> Vec<(String, &Var)> {
    let params = store.vars().iter().map(|(n, v)| (n, n.clone(), v));
    let copies = store
        .transposed()
        .iter()
        .map(|(n, v)| (n, format!("{n}ᵀ"), v));
    params
        .chain(copies)
        .filter(|(n, _, _)| flight.covers(n))
        .map(|(_, name, v)| (name, v))
        .collect()
}

fn digest(t: &Tensor, start: usize, len: usize) -> Result<u64, String> {
    models::kernels::with_f32("scrub", t, |v| Ok(fnv1a64_f32(&v[start..start + len])))
        .map_err(|e| e.to_string())
}

impl Scrubber {
    /// Digests every chunk of `store` the flight reads as it is now (call right after loading
    /// the file).
    pub fn new(store: &ParamStore, flight: FlightTensors) -> Result<Self, String> {
        let mut names = Vec::new();
        let mut tensors = Vec::new();
        let mut chunks = Vec::new();
        for (i, (name, var)) in resident(store, flight).into_iter().enumerate() {
            let t = var.as_tensor().clone();
            let n = t.elem_count();
            for start in (0..n).step_by(CHUNK_VALUES) {
                let len = CHUNK_VALUES.min(n - start);
                chunks.push(Chunk {
                    tensor: i,
                    start,
                    len,
                    digest: digest(&t, start, len)?,
                });
            }
            names.push(name);
            tensors.push(t);
        }
        Ok(Scrubber {
            names,
            tensors,
            chunks,
            cursor: 0,
        })
    }

    /// Whether `other` digests the same tensors to the same chunk digests: a reload is the
    /// network that was loaded at first, not whatever file is there now.
    pub fn same_digests(&self, other: &Scrubber) -> bool {
        self.names == other.names
            && self.chunks.len() == other.chunks.len()
            && self.chunks.iter().zip(&other.chunks).all(|(a, b)| {
                (a.tensor, a.start, a.len, a.digest) == (b.tensor, b.start, b.len, b.digest)
            })
    }

    /// Values covered.
    pub fn values(&self) -> usize {
        self.chunks.iter().map(|c| c.len).sum()
    }

    /// Housekeeping ticks one pass over every chunk takes (a tick checks whole chunks while
    /// they fit its budget, as [`Scrubber::tick`] does).
    pub fn ticks_per_pass(&self) -> usize {
        let mut ticks = 1;
        let mut budget = VALUES_PER_TICK;
        for c in &self.chunks {
            if c.len > budget {
                ticks += 1;
                budget = VALUES_PER_TICK;
            }
            budget -= c.len;
        }
        ticks
    }

    /// One housekeeping tick: re-digests the next chunks, up to [`VALUES_PER_TICK`] values, and
    /// returns the first that differs.
    pub fn tick(&mut self) -> Result<Option<Upset>, String> {
        let mut budget = VALUES_PER_TICK;
        // Bounded: each step spends at least one value of the budget or ends the tick.
        for _ in 0..self.chunks.len() {
            let Some(c) = self.chunks.get(self.cursor) else {
                break;
            };
            if c.len > budget {
                break;
            }
            budget -= c.len;
            self.cursor = (self.cursor + 1) % self.chunks.len();
            if digest(&self.tensors[c.tensor], c.start, c.len)? != c.digest {
                return Ok(Some(Upset {
                    tensor: self.names[c.tensor].clone(),
                    first_value: c.start,
                }));
            }
        }
        Ok(None)
    }
}

/// What [`flip_bit`] changed.
#[derive(Debug, Clone, PartialEq)]
pub struct Flip {
    /// The tensor hit (named as in [`Upset`]).
    pub tensor: String,
    /// The value's index in it.
    pub index: usize,
    /// The bit, 0 (mantissa LSB) to 31 (sign).
    pub bit: u32,
    /// The value before the flip.
    pub before: f32,
    /// The value after it.
    pub after: f32,
}

/// Flips one bit of the network's memory, chosen by `pick` uniformly over every value the
/// scrubber covers and its 32 bits: the SIL's radiation upset. Not a flight function: the plant
/// side of a simulation calls it. The storage is shared with every fork of the pilot, so a
/// fork sees the flip too.
pub fn flip_bit(store: &ParamStore, flight: FlightTensors, pick: u64) -> Result<Flip, String> {
    let all = resident(store, flight);
    let total: usize = all.iter().map(|(_, v)| v.elem_count()).sum();
    if total == 0 {
        return Err("the network holds no values".into());
    }
    let bit = (pick % 32) as u32;
    let mut index = ((pick / 32) % total as u64) as usize;
    for (name, var) in all {
        let n = var.elem_count();
        if index >= n {
            index -= n;
            continue;
        }
        let t = var.as_tensor();
        let mut values = t
            .flatten_all()
            .and_then(|f| f.to_vec1::<f32>())
            .map_err(|e| e.to_string())?;
        let before = values[index];
        let after = f32::from_bits(before.to_bits() ^ (1 << bit));
        values[index] = after;
        let new = Tensor::from_vec(values, t.shape(), t.device()).map_err(|e| e.to_string())?;
        // In place: every layer holding this storage sees the flipped value.
        var.set(&new).map_err(|e| e.to_string())?;
        return Ok(Flip {
            tensor: name,
            index,
            bit,
            before,
            after,
        });
    }
    Err("index past the network's values".into())
}
