//! The SIL's `seu` fault: one radiation upset per episode, a bit flipped in the flight
//! software's memory during flight (docs/reliability.md).
//!
//! The episode flies the evaluation plant without sensor faults, so whatever the flight does
//! after the upset is the upset's doing. At a time drawn uniformly from the arm's window
//! ([`UPSET_WINDOW_S`] by default) from the episode seed, one bit flips in the memory [`UpsetTarget`] names. What meets it:
//!
//! | target | covered by | on a mismatch |
//! |---|---|---|
//! | the pilot's weights | `stack::scrub`, 1 Hz, one pass in a known number of ticks | pilot unavailable, reload from file |
//! | the core's configuration, shadow, CRC | `fsw::integrity`, every 1 Hz tick | outvoted and rewritten |
//! | the navigation estimate | no scrub (it changes every cycle) | the filter's innovation gate and beacon reset |

use fsw::integrity::Region;
use fsw::Mode;
use models::rng::SplitMix64;
use stack::{FlightStack, Method, ScrubEvent, StackInit};

use super::error::SilError;
use super::executive::{Outcome, SilConfig};
use crate::config::FaultConfig;
use crate::env::Env;

/// The window the upset's time is drawn from by default, seconds after reset.
pub const UPSET_WINDOW_S: (f32, f32) = (10.0, 40.0);

/// Where the upset lands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UpsetTarget {
    /// Any bit of any value the learned pilot's network reads.
    Weights,
    /// Bit 30 of such a value, the exponent's top bit: a weight of ~0.1 becomes ~10³⁷.
    WeightExponent,
    /// Any bit of the flight core's RAM: its configuration (latch and mode timing), the shadow
    /// copy or the CRC, by their share of the words.
    CoreMemory,
    /// Any bit of the navigation filter's position, velocity or gyro-bias estimate.
    NavState,
}

impl UpsetTarget {
    /// Every target, in table order.
    pub const ALL: [UpsetTarget; 4] = [
        UpsetTarget::Weights,
        UpsetTarget::WeightExponent,
        UpsetTarget::CoreMemory,
        UpsetTarget::NavState,
    ];

    /// Name in tables.
    pub const fn name(self) -> &'static str {
        match self {
            UpsetTarget::Weights => "weights, any bit",
            UpsetTarget::WeightExponent => "weights, bit 30",
            UpsetTarget::CoreMemory => "core configuration",
            UpsetTarget::NavState => "navigation state",
        }
    }
}

/// One arm of an upset campaign: where the upset lands (none: the control arm) and whether the
/// weights scrub runs. The core's own scrub always runs: it is part of the flight core.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpsetArm {
    /// Where the upset lands; `None` flies the same seeds without one.
    pub target: Option<UpsetTarget>,
    /// The pilot's weights are scrubbed (`StackConfig::scrub_weights`).
    pub scrub_weights: bool,
    /// The window the upset's time is drawn from, seconds after reset ([`UPSET_WINDOW_S`]).
    pub window_s: (f32, f32),
}

/// What one upset episode did.
#[derive(Debug, Clone, PartialEq)]
pub struct UpsetEpisode {
    /// How it ended.
    pub outcome: Outcome,
    /// Cycle the bit flipped in (drawn for the control arm too, which flips nothing).
    pub onset_cycle: u32,
    /// The episode ended before the upset, so it says nothing about it.
    pub ended_before: bool,
    /// The flip changed what is stored (a spare bit of the core's flag words changes nothing).
    pub effective: bool,
    /// The flip left a non-finite value (NaN or infinite).
    pub non_finite: bool,
    /// Seconds from the flip to its first report: the weights scrub's `Detected`, the core's
    /// repair or memory fault, or the filter's beacon reset.
    pub detect_s: Option<f32>,
    /// Cycles the pilot was grounded by a detected weights upset.
    pub grounded_cycles: u32,
    /// Cycles from the flip on, and those among them outside Nominal.
    pub cycles_after: u32,
    /// See `cycles_after`.
    pub off_nominal_after: u32,
}

/// Flips the upset's bit; returns (effective, non-finite).
fn flip(
    stack: &mut FlightStack,
    target: UpsetTarget,
    rng: &mut SplitMix64,
) -> Result<(bool, bool), SilError> {
    let method = stack.method();
    let no_pilot = || SilError::InvalidParameter {
        field: "upset",
        reason: format!("{} has no learned pilot to upset", method.name()),
    };
    match target {
        UpsetTarget::Weights | UpsetTarget::WeightExponent => {
            let pick = match target {
                UpsetTarget::WeightExponent => (rng.next_u64() & !31) | 30,
                _ => rng.next_u64(),
            };
            let f = stack
                .flip_weight_bit(pick)
                .ok_or_else(no_pilot)?
                .map_err(|reason| SilError::InvalidParameter {
                    field: "upset",
                    reason,
                })?;
            Ok((
                f.before.to_bits() != f.after.to_bits(),
                !f.after.is_finite(),
            ))
        }
        UpsetTarget::CoreMemory => {
            // Configuration and shadow are CONFIG_WORDS each, the CRC one word.
            let words = fsw::fdir::CONFIG_WORDS;
            let k = (rng.next_u64() % (2 * words as u64 + 1)) as usize;
            let (region, word) = match k {
                k if k < words => (Region::Config, k),
                k if k < 2 * words => (Region::ConfigShadow, k - words),
                _ => (Region::ConfigCrc, 0),
            };
            let bit = (rng.next_u64() % 32) as u32;
            let changed = stack.flip_core_bit(region, word, bit);
            let tau = stack.core().config().latch.tau();
            Ok((changed, !tau.is_finite()))
        }
        UpsetTarget::NavState => {
            let f = stack.flip_nav_bit(rng.next_u64());
            Ok((true, !f.after.is_finite()))
        }
    }
}

/// Flies `method` on episode `seed` with the upset of `arm`.
pub fn fly_upset_episode(
    method: Method,
    cfg: &SilConfig,
    arm: UpsetArm,
    seed: u64,
) -> Result<UpsetEpisode, SilError> {
    let mut cfg = cfg.clone();
    cfg.env.faults = FaultConfig::none();
    cfg.stack.scrub_weights = arm.scrub_weights;
    let mut env = Env::new(cfg.env.clone())?;
    let (mut obs, _) = env.reset(seed);
    let truth0 = env
        .plant()
        .map(|p| p.vehicle_state())
        .ok_or(SilError::Sim(crate::error::SimError::NotReset))?;
    let mut stack = FlightStack::new(
        method,
        &cfg.stack,
        &StackInit {
            initial_att_q_ib: truth0.att_q_ib,
        },
    )?;
    let dt = cfg.env.dt_s;
    // The upset's own stream, apart from the plant's: every arm flips at the same time.
    let mut rng = SplitMix64::new(seed ^ 0x5e0_5e0);
    let (lo, hi) = arm.window_s;
    let onset_cycle = ((lo + (hi - lo) * rng.next_f32()) / dt) as u32;
    let mut ep = UpsetEpisode {
        outcome: Outcome::Truncated,
        onset_cycle,
        ended_before: false,
        effective: false,
        non_finite: false,
        detect_s: None,
        grounded_cycles: 0,
        cycles_after: 0,
        off_nominal_after: 0,
    };
    let (mut resets_before, mut repaired_before) = (0, 0);
    let mut cycle = 0u32;
    loop {
        if cycle == onset_cycle {
            if let Some(target) = arm.target {
                resets_before = stack.nav_counters().beacon_resets;
                repaired_before = stack.core().upsets_repaired();
                (ep.effective, ep.non_finite) = flip(&mut stack, target, &mut rng)?;
            }
        }
        let time_us = u64::from(cycle) * u64::from(fsw::icd::MAJOR_FRAME_US);
        let out = stack.step(&obs, time_us);
        if cycle >= onset_cycle {
            ep.cycles_after += 1;
            ep.off_nominal_after += u32::from(out.mode != Mode::Nominal);
            ep.grounded_cycles += u32::from(out.weights_upset);
            let reported = match arm.target {
                Some(UpsetTarget::Weights | UpsetTarget::WeightExponent) => {
                    out.scrub == ScrubEvent::Detected
                }
                Some(UpsetTarget::CoreMemory) => {
                    stack.core().upsets_repaired() > repaired_before
                        || stack.core().memory_fault().is_some()
                }
                Some(UpsetTarget::NavState) => stack.nav_counters().beacon_resets > resets_before,
                None => false,
            };
            if reported && ep.detect_s.is_none() {
                ep.detect_s = Some((cycle - onset_cycle) as f32 * dt);
            }
        }
        let step = env.step(&out.command, out.fault_switch())?;
        obs = step.obs;
        cycle += 1;
        if step.terminated || step.truncated {
            let i = &step.info;
            ep.outcome = if i.success {
                Outcome::Success
            } else if i.collided {
                Outcome::Collision
            } else if i.out_of_workspace {
                Outcome::OutOfWorkspace
            } else {
                Outcome::Truncated
            };
            ep.ended_before = cycle <= onset_cycle;
            return Ok(ep);
        }
    }
}
