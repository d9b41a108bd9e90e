//! The configuration a C executive passes to `aeronav_fsw_init`, and its validation (FSW-082).
//!
//! The struct is flat and uses 32-bit fields throughout, so a C caller cannot silently truncate a
//! value on its side: N and M are range-checked here before they narrow to the latch's `u8`.

use fsw::latch::{LatchConfig, LatchConfigError, TauCalibration};
use fsw::modes::ModeConfig;
use fsw::CoreConfig;

use crate::status::Status;

/// Number of sensor channels: the length of `channel_tau` and `AnomalyScores::channel`.
pub const AERONAV_NUM_CHANNELS: usize = 4;
const _: () = assert!(AERONAV_NUM_CHANNELS == fsw::icd::NUM_CHANNELS);
/// Number of rate groups, the length of `TelemetryFrame::slips` and `max_exec_us`.
pub const AERONAV_NUM_RATE_GROUPS: usize = 3;
const _: () = assert!(AERONAV_NUM_RATE_GROUPS == fsw::icd::NUM_RATE_GROUPS);

/// Core configuration: detector calibration, debounce and mode timing. Get the defaults with
/// `aeronav_fsw_default_config`, change what you need, pass it to `aeronav_fsw_init`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FswConfig {
    /// Mean nominal anomaly score μ (calibration on held-out nominal data).
    pub mu: f32,
    /// Standard deviation σ of nominal anomaly scores; ≥ 0.
    pub sigma: f32,
    /// Threshold multiplier k > 0 (the paper's 3.2): τ = μ + k·σ.
    pub k: f32,
    /// Per-channel thresholds for fault attribution, each finite and > 0, in channel-code order.
    pub channel_tau: [f32; AERONAV_NUM_CHANNELS],
    /// N: above-τ samples among the last M that set the latch; 1 ≤ N ≤ M.
    pub n: u32,
    /// M: the debounce window; M ≤ 32.
    pub m: u32,
    /// K: consecutive clean samples that clear the latch; ≥ 1.
    pub k_clear: u32,
    /// GNC cycles spent in Boot before leaving it.
    pub boot_cycles: u32,
    /// Minimum dwell in SafeHold and MpcFallback before an autonomous exit, cycles.
    pub min_dwell_cycles: u32,
    /// Cycles a latch (or inference fault) must persist before SafeHold escalates to MpcFallback.
    pub escalate_after_cycles: u32,
    /// Cycles after an MPC failure during which SafeHold does not escalate again.
    pub mpc_lockout_cycles: u32,
}

impl Default for FswConfig {
    /// The flight core's own defaults ([`CoreConfig::default`]): μ = 0, σ = 1, k = 3.2, 3 of 5 to
    /// latch, 20 clean to clear, and [`ModeConfig::DEFAULT`].
    fn default() -> Self {
        let m = ModeConfig::DEFAULT;
        FswConfig {
            mu: 0.0,
            sigma: 1.0,
            k: TauCalibration::PAPER_K,
            channel_tau: [TauCalibration::PAPER_K; AERONAV_NUM_CHANNELS],
            n: 3,
            m: 5,
            k_clear: 20,
            boot_cycles: m.boot_cycles,
            min_dwell_cycles: m.min_dwell_cycles,
            escalate_after_cycles: m.escalate_after_cycles,
            mpc_lockout_cycles: m.mpc_lockout_cycles,
        }
    }
}

impl FswConfig {
    /// Validates through [`LatchConfig::new`] and builds the core's configuration.
    pub fn to_core(&self) -> Result<CoreConfig, LatchConfigError> {
        let n = u8::try_from(self.n).map_err(|_| LatchConfigError::BadWindow)?;
        let m = u8::try_from(self.m).map_err(|_| LatchConfigError::BadWindow)?;
        let cal = TauCalibration {
            mu: self.mu,
            sigma: self.sigma,
            k: self.k,
        };
        let latch = LatchConfig::new(cal, self.channel_tau, n, m, self.k_clear)?;
        Ok(CoreConfig {
            latch,
            modes: ModeConfig {
                boot_cycles: self.boot_cycles,
                min_dwell_cycles: self.min_dwell_cycles,
                escalate_after_cycles: self.escalate_after_cycles,
                mpc_lockout_cycles: self.mpc_lockout_cycles,
            },
        })
    }
}

impl From<LatchConfigError> for Status {
    fn from(_: LatchConfigError) -> Self {
        Status::BadConfig
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// FSW-082: the C default is the core's default, exactly.
    #[test]
    fn fsw_082_default_matches_core_default() {
        assert_eq!(FswConfig::default().to_core(), Ok(CoreConfig::default()));
    }

    /// FSW-082: every class of bad value is refused, including values that would truncate in u8.
    #[test]
    fn fsw_082_bad_configs_are_refused() {
        type Case = (&'static str, fn(&mut FswConfig), LatchConfigError);
        let cases: [Case; 9] = [
            (
                "nan mu",
                |c| c.mu = f32::NAN,
                LatchConfigError::BadThreshold,
            ),
            (
                "negative sigma",
                |c| c.sigma = -1.0,
                LatchConfigError::BadThreshold,
            ),
            ("zero k", |c| c.k = 0.0, LatchConfigError::BadThreshold),
            (
                "inf channel tau",
                |c| c.channel_tau[2] = f32::INFINITY,
                LatchConfigError::BadChannelThreshold,
            ),
            ("n zero", |c| c.n = 0, LatchConfigError::BadWindow),
            ("n above m", |c| c.n = 6, LatchConfigError::BadWindow),
            (
                "m above 32",
                |c| {
                    c.n = 3;
                    c.m = 33
                },
                LatchConfigError::BadWindow,
            ),
            // 259 would read as 3 if narrowed blindly.
            ("m truncates", |c| c.m = 259, LatchConfigError::BadWindow),
            (
                "k_clear zero",
                |c| c.k_clear = 0,
                LatchConfigError::BadClear,
            ),
        ];
        for (name, edit, want) in cases {
            let mut c = FswConfig::default();
            edit(&mut c);
            assert_eq!(c.to_core(), Err(want), "{name}");
        }
    }
}
