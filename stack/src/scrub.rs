//! Scrubbing the learned pilot's weights against radiation upsets (single-event upsets: a bit
//! of memory flipped by a particle).
//!
//! When the weights load, every tensor the network reads (the parameters and, in inference
//! mode, their transposed copies; on the fixed-memory runtime, its own buffers, the dense
//! weights packed as `<parameter>.weight_packed` or, in int8, `.weight_int8` words with their
//! scales and sums, walked in a fixed order without allocating) is cut into chunks of
//! [`CHUNK_VALUES`] values and each chunk's FNV-1a 64 is kept. FNV-1a changes its state bijectively on every byte, so any change confined
//! to one byte changes the digest with certainty; more scattered damage escapes with odds of
//! 2⁻⁶⁴. The housekeeping group (1 Hz) re-digests the next chunks, at most [`VALUES_PER_TICK`]
//! values per tick, round-robin: the work per tick is bounded and one pass covers the network
//! in [`Scrubber::ticks_per_pass`] ticks. What a mismatch does is the flight stack's
//! (`FlightStack::step`): the pilot is unavailable, which the mode table answers (SafeHold, then
//! MpcFallback), until the weights are reloaded from their file.

use models::candle_core::{Tensor, Var};
use models::params::ParamStore;
use models::FixedRuntime;

use crate::manifest::fnv1a64_f32;

/// Values per chunk (16 KiB of f32): the unit of detection and of work.
pub const CHUNK_VALUES: usize = 4096;

/// Most values checked per housekeeping tick (1 MiB of f32), within the group's 4 ms budget.
pub const VALUES_PER_TICK: usize = 1 << 18;

/// A chunk whose digest differs from the one taken at load.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Upset {
    /// The tensor (`<parameter>`, `<parameter>ᵀ` for a transposed copy, `<parameter>_packed`
    /// for a fixed-memory runtime's packed weight).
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
    chunks: Vec<Chunk>,
    cursor: usize,
    /// A candle store's tensors, looked up once at load (they share the store's storage, so a
    /// tick reads what the layers read without resolving names again); empty for buffers.
    tensors: Vec<Tensor>,
}

/// The memory a pilot flies from, as the scrub reads it and an upset hits it.
pub enum Memory<'a> {
    /// A candle runtime's parameter store (its tensors share storage with every layer and every
    /// fork of the pilot), the tensors the flight reads.
    Store(&'a ParamStore, FlightTensors),
    /// The fixed-memory runtime, whose parameter buffers are walked in their fixed order
    /// (`FixedRuntime::visit_regions`) without allocating.
    Fixed(&'a mut FixedRuntime),
}

impl Memory<'_> {
    /// The regions resolved once (a store's tensors looked up by name), for a pass over many
    /// chunks.
    fn view(&mut self) -> View<'_> {
        match self {
            Memory::Store(store, flight) => View::Vars(resident(store, *flight)),
            Memory::Fixed(rt) => View::Fixed(rt),
        }
    }
}

/// [`Memory`]'s regions, resolved.
enum View<'a> {
    Vars(Vec<(String, &'a Var)>),
    Tensors(&'a [Tensor]),
    Fixed(&'a mut FixedRuntime),
}

impl View<'_> {
    /// Regions.
    fn len(&mut self) -> usize {
        match self {
            View::Vars(v) => v.len(),
            View::Tensors(t) => t.len(),
            View::Fixed(rt) => {
                let mut n = 0;
                rt.visit_regions(&mut |_, _| n += 1);
                n
            }
        }
    }

    /// Each region's name and length, in the order the scrub walks them.
    fn regions(&mut self) -> Vec<(String, usize)> {
        match self {
            View::Vars(v) => v.iter().map(|(n, v)| (n.clone(), v.elem_count())).collect(),
            View::Tensors(t) => t.iter().map(|t| (String::new(), t.elem_count())).collect(),
            View::Fixed(rt) => {
                let mut out = Vec::new();
                rt.visit_regions(&mut |name, r| out.push((name.to_string(), r.len())));
                out
            }
        }
    }

    /// FNV-1a 64 of values `start .. start + len` of region `i`.
    fn digest(&mut self, i: usize, start: usize, len: usize) -> Result<u64, String> {
        let range = start..start + len;
        let short = || "a chunk past the network's memory".to_string();
        match self {
            View::Vars(v) => {
                let (_, var) = v.get(i).ok_or_else(short)?;
                digest_tensor(var.as_tensor(), range)
            }
            View::Tensors(t) => digest_tensor(t.get(i).ok_or_else(short)?, range),
            View::Fixed(rt) => {
                // A walk to region `i`: a few hundred steps, no allocation.
                let (mut k, mut digest) = (0, None);
                rt.visit_regions(&mut |_, r| {
                    if k == i {
                        digest = r.get(range.clone()).map(fnv1a64_f32);
                    }
                    k += 1;
                });
                digest.ok_or_else(short)
            }
        }
    }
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

fn digest_tensor(t: &Tensor, range: std::ops::Range<usize>) -> Result<u64, String> {
    models::kernels::with_f32("scrub", t, |v| {
        v.get(range).map(fnv1a64_f32).ok_or_else(|| {
            models::candle_core::Error::Msg("a chunk past the network's memory".into())
        })
    })
    .map_err(|e| e.to_string())
}

impl Scrubber {
    /// Digests every chunk of the memory the flight reads as it is now (call right after
    /// loading the file).
    pub fn new(memory: &mut Memory<'_>) -> Result<Self, String> {
        let mut memory = memory.view();
        let tensors = match &memory {
            View::Vars(v) => v.iter().map(|(_, var)| var.as_tensor().clone()).collect(),
            View::Tensors(_) | View::Fixed(_) => Vec::new(),
        };
        let mut names = Vec::new();
        let mut chunks = Vec::new();
        for (i, (name, n)) in memory.regions().into_iter().enumerate() {
            for start in (0..n).step_by(CHUNK_VALUES) {
                let len = CHUNK_VALUES.min(n - start);
                chunks.push(Chunk {
                    tensor: i,
                    start,
                    len,
                    digest: memory.digest(i, start, len)?,
                });
            }
            names.push(name);
        }
        Ok(Scrubber {
            names,
            chunks,
            cursor: 0,
            tensors,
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

    /// One housekeeping tick: re-digests the next chunks of `memory` (the one this scrubber was
    /// made from), up to [`VALUES_PER_TICK`] values, and returns the first that differs.
    pub fn tick(&mut self, memory: &mut Memory<'_>) -> Result<Option<Upset>, String> {
        let mut memory = match memory {
            Memory::Store(..) => View::Tensors(&self.tensors),
            Memory::Fixed(rt) => View::Fixed(rt),
        };
        if memory.len() != self.names.len() {
            return Err(format!(
                "{} regions where {} were digested",
                memory.len(),
                self.names.len()
            ));
        }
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
            if memory.digest(c.tensor, c.start, c.len)? != c.digest {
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
/// side of a simulation calls it. A candle store's storage is shared with every fork of the
/// pilot, so a fork sees the flip too; a fixed-memory runtime's fork holds its own copy.
pub fn flip_bit(mut memory: Memory<'_>, pick: u64) -> Result<Flip, String> {
    let regions = memory.view().regions();
    let total: usize = regions.iter().map(|(_, n)| n).sum();
    if total == 0 {
        return Err("the network holds no values".into());
    }
    let bit = (pick % 32) as u32;
    let mut index = ((pick / 32) % total as u64) as usize;
    let Some(region) = regions.iter().position(|(_, n)| {
        let here = index < *n;
        if !here {
            index -= n;
        }
        here
    }) else {
        return Err("index past the network's values".into());
    };
    let flipped = |v: f32| f32::from_bits(v.to_bits() ^ (1 << bit));
    let (tensor, before, after) = match memory {
        Memory::Store(store, flight) => {
            let all = resident(store, flight);
            let (name, var) = all.get(region).ok_or("a region past the network")?;
            let t = var.as_tensor();
            let mut values = t
                .flatten_all()
                .and_then(|f| f.to_vec1::<f32>())
                .map_err(|e| e.to_string())?;
            let before = values[index];
            values[index] = flipped(before);
            let new = Tensor::from_vec(values, t.shape(), t.device()).map_err(|e| e.to_string())?;
            // In place: every layer holding this storage sees the flipped value.
            var.set(&new).map_err(|e| e.to_string())?;
            (name.clone(), before, flipped(before))
        }
        Memory::Fixed(rt) => {
            let mut b = rt.regions_mut();
            let (name, r) = b.get_mut(region).ok_or("a region past the network")?;
            let before = r[index];
            r[index] = flipped(before);
            (name.clone(), before, r[index])
        }
    };
    Ok(Flip {
        tensor,
        index,
        bit,
        before,
        after,
    })
}
