//! Static configuration of the flight stack: the sensor suite it expects, the flight core, the
//! navigation filter, π_safe, the MPC, where the weights are, and the scripted failure hooks.

use std::path::PathBuf;

use fsw::icd::{CAMERA_TOKEN_RES_PAPER, MAJOR_FRAME_US};
use fsw::CoreConfig;
use gnc::mpc::MpcConfig;
use gnc::nav::NavConfig;
use gnc::safe::SafeConfig;
pub use models::fixed_memory::Precision;
use thiserror::Error;

/// The camera resolution the `train` sensors render at (W, H), pixels (SPEC §4: `small` keeps
/// every part at a size that trains on this CPU).
pub const CAMERA_RES_TRAIN: [usize; 2] = [96, 80];

/// The MPC time limit under the simulated clock, s: far above any solve, so only the iteration
/// limit binds and a flight does not depend on machine load (decision latency is measured
/// instead).
pub const SIMULATED_MPC_TIME_LIMIT_S: f64 = 10.0;

/// The two sensor suites a network is trained for (SPEC §4: matching `paper` and `train`
/// resolutions). The one parser of a preset name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SensorPreset {
    /// The sensors the `small` networks train on (camera 96×80).
    Train,
    /// SPEC §3 exactly (camera 192×160 for tokenizing).
    Paper,
}

/// A preset name that is not one.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("sensor preset `{0}` is not `train` or `paper`")]
pub struct UnknownPreset(pub String);

impl SensorPreset {
    /// Both presets.
    pub const ALL: [SensorPreset; 2] = [SensorPreset::Train, SensorPreset::Paper];

    /// Parses `train` or `paper`.
    pub fn parse(name: &str) -> Result<Self, UnknownPreset> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| UnknownPreset(name.to_string()))
    }

    /// The name on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            SensorPreset::Train => "train",
            SensorPreset::Paper => "paper",
        }
    }

    /// Camera resolution (W, H), pixels.
    pub const fn camera_size(self) -> (usize, usize) {
        let r = match self {
            SensorPreset::Train => CAMERA_RES_TRAIN,
            SensorPreset::Paper => CAMERA_TOKEN_RES_PAPER,
        };
        (r[0], r[1])
    }

    /// The preset whose camera gives `values` RGB-D values per frame (how a weights file tells
    /// which sensors it was trained on).
    pub fn from_camera_len(values: usize) -> Option<Self> {
        Self::ALL.into_iter().find(|p| {
            let (w, h) = p.camera_size();
            w * h * 4 == values
        })
    }
}

/// Scripted failures of the flight software itself (not of the sensors), for tests and what-if
/// runs: intervals `[start, end)` in seconds of flight time.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FaultHooks {
    /// The policy's decision overruns its deadline (status Overrun, action not flown).
    pub overrun_s: Vec<(f32, f32)>,
    /// The MPC solve runs out of time (status OutOfTime).
    pub mpc_failure_s: Vec<(f32, f32)>,
    /// The perception group burns real time, as a network too heavy for its frame would.
    pub slow_perception: Option<SlowPerception>,
}

/// The slow-perception hook: on the cycles of `interval_s` the perception group spins `burn_us`
/// of wall time before its work. Under [`ExecClock::Wall`] that is a measured slip (and, past the
/// budget, an inference overrun); under [`ExecClock::Simulated`] it changes nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlowPerception {
    /// `[start, end)`, s of flight time.
    pub interval_s: (f32, f32),
    /// Wall time burned per cycle, µs.
    pub burn_us: u32,
}

/// The clock the flight core times its rate groups by (`fsw::rate_groups::Clock`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ExecClock {
    /// The frame's flight time, constant within the frame: every group takes 0 µs and nothing
    /// slips, so a flight is a pure function of its inputs, bit for bit (SIL campaigns, replay,
    /// the C ABI, the Python package).
    #[default]
    Simulated,
    /// Wall time since the stack was built: execution times measured, budgets enforced, slips
    /// counted and handled by the mode table (real-time runs, `aeronav sil --realtime`).
    Wall,
}

impl FaultHooks {
    /// Whether `t` falls in one of `intervals`.
    pub fn hit(intervals: &[(f32, f32)], t: f32) -> bool {
        intervals.iter().any(|&(a, b)| t >= a && t < b)
    }
}

/// The runtime a learned pilot decides on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PilotRuntime {
    /// candle (`models::InferenceRuntime`, `SacRuntime`): the reference the trainers and the
    /// campaigns of the results page fly.
    #[default]
    Candle,
    /// A ViT agent on `models::FixedRuntime`, its encoder at this precision: buffers sized at
    /// init, no allocation per decision; in f32 within 1e-5 of candle (not its bits), in int8
    /// within its measured error (docs/latency.md). The CNN agents and SAC stay on candle.
    FixedMemory(Precision),
}

/// Everything the stack needs besides the method and the release facts.
#[derive(Debug, Clone, PartialEq)]
pub struct StackConfig {
    /// Camera resolution (W, H) the frames carry, pixels; a network trained on another is refused.
    pub camera_size: (usize, usize),
    /// Length of one cycle, s, for the hooks' schedule (the plant's step, 0.05 s).
    pub cycle_s: f32,
    /// The flight core (latch calibration, mode timing).
    pub core: CoreConfig,
    /// Navigation filter.
    pub nav: NavConfig,
    /// MPC (π_θ of the MPC methods and the MpcFallback controller).
    pub mpc: MpcConfig,
    /// π_safe.
    pub safe: SafeConfig,
    /// Flight-software failures to inject.
    pub hooks: FaultHooks,
    /// Directory of the learned methods' weight files.
    pub weights_dir: PathBuf,
    /// Scrub the learned pilot's weights in the housekeeping group (`crate::scrub`); off only to
    /// measure what an upset does unscrubbed.
    pub scrub_weights: bool,
    /// The runtime a learned pilot decides on.
    pub pilot_runtime: PilotRuntime,
    /// What the rate groups are timed by.
    pub clock: ExecClock,
}

impl StackConfig {
    /// The evaluation configuration for `sensors`: default core, filter and π_safe; the MPC under
    /// its iteration limit only ([`SIMULATED_MPC_TIME_LIMIT_S`]).
    pub fn evaluation(sensors: SensorPreset, weights_dir: impl Into<PathBuf>) -> Self {
        StackConfig {
            camera_size: sensors.camera_size(),
            // Correctly rounded: exactly the plant's 0.05_f32 step.
            cycle_s: MAJOR_FRAME_US as f32 / 1e6,
            core: CoreConfig::default(),
            nav: NavConfig::default(),
            mpc: MpcConfig {
                time_limit_s: SIMULATED_MPC_TIME_LIMIT_S,
                ..MpcConfig::default()
            },
            safe: SafeConfig::default(),
            hooks: FaultHooks::default(),
            weights_dir: weights_dir.into(),
            scrub_weights: true,
            pilot_runtime: PilotRuntime::Candle,
            clock: ExecClock::Simulated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// STK-002: the one preset parser: names round-trip, a camera size names its preset, the
    /// evaluation cycle is exactly the plant's 0.05 s.
    #[test]
    fn stk_002_one_preset_parser_by_name_and_by_camera_size() {
        for p in SensorPreset::ALL {
            assert_eq!(SensorPreset::parse(p.name()), Ok(p));
            let (w, h) = p.camera_size();
            assert_eq!(SensorPreset::from_camera_len(w * h * 4), Some(p));
        }
        assert!(SensorPreset::parse("Paper").is_err());
        assert_eq!(SensorPreset::from_camera_len(7), None);
        assert_eq!(
            StackConfig::evaluation(SensorPreset::Train, "w").cycle_s,
            0.05
        );
    }
}
