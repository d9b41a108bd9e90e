//! Fault latch: the detector's anomaly score against τ = μ + k·σ, debounced N-of-M to latch and
//! K consecutive clean samples to clear. Requirements FSW-030..FSW-035.
//!
//! The latch records the cycle of the first above-τ sample of the excursion (onset), of the latch
//! and of the clear, so that detection latency and recovery can be computed from telemetry, and it
//! attributes the fault to the channel whose score stands highest over its own threshold.

use crate::icd::{AnomalyScores, Channel, NUM_CHANNELS};

/// Largest debounce window the latch supports (the window is a bit mask).
pub const MAX_WINDOW: u8 = 32;

/// Words of [`LatchConfig::to_words`].
pub const LATCH_WORDS: usize = 10;

/// Why a latch configuration was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum LatchConfigError {
    /// μ, σ or k is not finite, σ is negative, k is not positive, or τ = μ + kσ is not positive.
    BadThreshold,
    /// A per-channel threshold is not finite and positive.
    BadChannelThreshold,
    /// N or M out of range: need 1 ≤ N ≤ M ≤ [`MAX_WINDOW`].
    BadWindow,
    /// K must be at least 1.
    BadClear,
}

/// The detector's threshold τ_fault = μ + k·σ over held-out nominal scores (SPEC §3): the one
/// calibration type, from `aeronav calibrate` (the VAE's `detector::calibrate`) to the latch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TauCalibration {
    /// Mean nominal anomaly score.
    pub mu: f32,
    /// Standard deviation of nominal anomaly scores.
    pub sigma: f32,
    /// Multiplier k (the paper's 3.2).
    pub k: f32,
}

impl TauCalibration {
    /// The paper's k = 3.2.
    pub const PAPER_K: f32 = 3.2;

    /// τ_fault = μ + k·σ.
    pub fn tau_fault(&self) -> f32 {
        self.mu + self.k * self.sigma
    }
}

/// Which scores a sample is judged on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum DecideOn {
    /// The overall score against τ (the paper's detector: the VAE on z_perct).
    #[default]
    Overall,
    /// Any channel against its own τ; the overall score is reported but decides nothing.
    Channels,
    /// The overall score against τ or any channel against its own τ.
    Either,
}

impl DecideOn {
    /// Every rule, in file order.
    pub const ALL: [DecideOn; 3] = [DecideOn::Overall, DecideOn::Channels, DecideOn::Either];

    /// The rule's name in calibration files.
    pub const fn name(self) -> &'static str {
        match self {
            DecideOn::Overall => "overall",
            DecideOn::Channels => "channels",
            DecideOn::Either => "either",
        }
    }
}

/// A validated latch configuration. Build with [`LatchConfig::new`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatchConfig {
    tau: f32,
    channel_tau: [f32; NUM_CHANNELS],
    n: u8,
    m: u8,
    k_clear: u32,
    decide_on: DecideOn,
    /// Channels whose score may decide and be named (all by default).
    deciding: [bool; NUM_CHANNELS],
}

impl LatchConfig {
    /// Checks and builds a configuration: `n` of the last `m` samples above τ latch, `k_clear`
    /// consecutive clean samples clear. `channel_tau` are the per-channel thresholds used for
    /// attribution (calibrated like τ, on per-channel nominal scores).
    pub fn new(
        cal: TauCalibration,
        channel_tau: [f32; NUM_CHANNELS],
        n: u8,
        m: u8,
        k_clear: u32,
    ) -> Result<Self, LatchConfigError> {
        let finite = cal.mu.is_finite() && cal.sigma.is_finite() && cal.k.is_finite();
        // τ ≤ 0 would count every sample (scores are non-negative) and latch for good.
        let tau = cal.tau_fault();
        if !finite || cal.sigma < 0.0 || cal.k <= 0.0 || !(tau.is_finite() && tau > 0.0) {
            return Err(LatchConfigError::BadThreshold);
        }
        if channel_tau.iter().any(|t| !(t.is_finite() && *t > 0.0)) {
            return Err(LatchConfigError::BadChannelThreshold);
        }
        if n == 0 || n > m || m > MAX_WINDOW {
            return Err(LatchConfigError::BadWindow);
        }
        if k_clear == 0 {
            return Err(LatchConfigError::BadClear);
        }
        Ok(LatchConfig {
            tau: cal.tau_fault(),
            channel_tau,
            n,
            m,
            k_clear,
            decide_on: DecideOn::Overall,
            deciding: [true; NUM_CHANNELS],
        })
    }

    /// This configuration with only the channels marked `true` deciding and named in
    /// attribution; the others are reported but never set the latch. A channel whose events are
    /// the environment rather than a failed sensor (a natural radiation spike) is left out so.
    pub const fn with_deciding_channels(mut self, deciding: [bool; NUM_CHANNELS]) -> Self {
        self.deciding = deciding;
        self
    }

    /// Channels whose score may decide and be named.
    pub fn deciding_channels(&self) -> &[bool; NUM_CHANNELS] {
        &self.deciding
    }

    /// This configuration judging samples by `rule` (the default is [`DecideOn::Overall`]).
    pub const fn deciding_on(mut self, rule: DecideOn) -> Self {
        self.decide_on = rule;
        self
    }

    /// The rule samples are judged by.
    pub fn decide_on(&self) -> DecideOn {
        self.decide_on
    }

    /// Each channel's own threshold.
    pub fn channel_tau(&self) -> &[f32; NUM_CHANNELS] {
        &self.channel_tau
    }

    /// Whether a sample counts against the latch. A non-finite score that decides counts as
    /// above: a detector that cannot say is not evidence of health (FSW-033).
    pub fn is_above(&self, scores: &AnomalyScores) -> bool {
        // Written so that NaN (incomparable) counts as above.
        let overall = scores.overall.is_nan() || scores.overall > self.tau;
        let channels = Channel::ALL.iter().any(|c| {
            let (s, t) = (scores.channel[c.index()], self.channel_tau[c.index()]);
            self.deciding[c.index()] && (s.is_nan() || s > t)
        });
        match self.decide_on {
            DecideOn::Overall => overall,
            DecideOn::Channels => channels,
            DecideOn::Either => overall || channels,
        }
    }

    /// The channel whose score exceeds its own threshold by the largest ratio, if any does.
    pub fn attribute(&self, scores: &AnomalyScores) -> Option<Channel> {
        let mut best: Option<(Channel, f32)> = None;
        for c in Channel::ALL
            .into_iter()
            .filter(|c| self.deciding[c.index()])
        {
            let ratio = scores.channel[c.index()] / self.channel_tau[c.index()];
            // Non-finite channel scores are not attributable evidence; skip them.
            if ratio.is_finite() && ratio > 1.0 && best.is_none_or(|(_, r)| ratio > r) {
                best = Some((c, ratio));
            }
        }
        best.map(|(c, _)| c)
    }

    /// The threshold τ in force.
    pub fn tau(&self) -> f32 {
        self.tau
    }

    /// K: consecutive clean samples needed to clear.
    pub fn k_clear(&self) -> u32 {
        self.k_clear
    }

    /// N and M of the N-of-M debounce.
    pub fn n_of_m(&self) -> (u8, u8) {
        (self.n, self.m)
    }

    /// The configuration as the words it occupies in memory (the CRC's input, FSW-092): τ, the
    /// four channel thresholds, N, M, K, the decision rule's code, and the deciding channels as a
    /// bit mask.
    pub fn to_words(&self) -> [u32; LATCH_WORDS] {
        let mut w = [0; LATCH_WORDS];
        w[0] = self.tau.to_bits();
        for (slot, t) in w[1..=NUM_CHANNELS].iter_mut().zip(self.channel_tau) {
            *slot = t.to_bits();
        }
        w[5] = u32::from(self.n);
        w[6] = u32::from(self.m);
        w[7] = self.k_clear;
        w[8] = self.decide_on as u32;
        w[9] = (0..NUM_CHANNELS).fold(0, |mask, i| mask | (u32::from(self.deciding[i]) << i));
        w
    }

    /// Decodes [`Self::to_words`] without validation: what the latch would read from memory after
    /// an upset (fault injection only; flight code builds configurations with [`Self::new`]).
    /// N and M are read modulo 256 as their bytes would be, an unknown rule code reads as
    /// [`DecideOn::Either`]; [`FaultLatch::step`] is panic-free on every value (FSW-094).
    pub(crate) fn from_words(w: &[u32; LATCH_WORDS]) -> Self {
        let mut channel_tau = [0.0; NUM_CHANNELS];
        for (t, bits) in channel_tau.iter_mut().zip(&w[1..=NUM_CHANNELS]) {
            *t = f32::from_bits(*bits);
        }
        let mut deciding = [false; NUM_CHANNELS];
        for (i, d) in deciding.iter_mut().enumerate() {
            *d = w[9] & (1 << i) != 0;
        }
        LatchConfig {
            tau: f32::from_bits(w[0]),
            channel_tau,
            n: w[5] as u8,
            m: w[6] as u8,
            k_clear: w[7],
            decide_on: DecideOn::ALL
                .get(w[8] as usize)
                .copied()
                .unwrap_or(DecideOn::Either),
            deciding,
        }
    }

    /// Defaults (ours) for a detector calibrated to μ = 0, σ = 1: 3 of 5 samples to latch,
    /// 20 clean samples (1 s at 20 Hz) to clear, k = 3.2.
    pub fn default_unit() -> Self {
        // Invariant: these constants satisfy every check of `new`.
        match Self::new(
            TauCalibration {
                mu: 0.0,
                sigma: 1.0,
                k: TauCalibration::PAPER_K,
            },
            [TauCalibration::PAPER_K; NUM_CHANNELS],
            3,
            5,
            20,
        ) {
            Ok(c) => c,
            Err(_) => unreachable!(),
        }
    }
}

/// What the latch did this sample.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum LatchEvent {
    /// The latch set.
    Latched {
        /// Cycle of the first above-τ sample of this excursion.
        onset_cycle: u32,
        /// Channel the fault is attributed to, if any channel stood above its threshold.
        channel: Option<Channel>,
        /// The overall score that set it (NaN for a non-finite score).
        score: f32,
    },
    /// The latch cleared after K clean samples.
    Cleared {
        /// Cycles the latch was set.
        latched_for: u32,
    },
}

/// The latch's state. `Copy` and small, so the FDIR step stays a pure function of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultLatch {
    /// Bit i set: the sample i steps ago was above τ (bit 0 is the latest).
    window: u32,
    /// Cycle stamp of each sample in the window, indexed like the bits of `window`.
    window_cycles: [u32; MAX_WINDOW as usize],
    latched: bool,
    clean_run: u32,
    /// Cycle of the oldest above-τ sample in the window when the last latch set.
    pub onset_cycle: Option<u32>,
    /// Cycle the latch last set.
    pub latch_cycle: Option<u32>,
    /// Cycle the latch last cleared.
    pub clear_cycle: Option<u32>,
    /// Channel the current (or last) latch is attributed to.
    pub attribution: Option<Channel>,
    /// Latest scores the latch saw.
    pub last_scores: AnomalyScores,
}

impl Default for FaultLatch {
    fn default() -> Self {
        Self::new()
    }
}

impl FaultLatch {
    /// A clear latch that has seen no samples. It must see K clean samples before the mode manager
    /// allows Nominal.
    pub const fn new() -> Self {
        FaultLatch {
            window: 0,
            window_cycles: [0; MAX_WINDOW as usize],
            latched: false,
            clean_run: 0,
            onset_cycle: None,
            latch_cycle: None,
            clear_cycle: None,
            attribution: None,
            last_scores: AnomalyScores {
                overall: 0.0,
                channel: [0.0; NUM_CHANNELS],
            },
        }
    }

    /// The latch is set.
    pub fn is_latched(&self) -> bool {
        self.latched
    }

    /// Consecutive clean samples so far, saturating.
    pub fn clean_run(&self) -> u32 {
        self.clean_run
    }

    /// Clear, and the last K samples were clean (the nominal guard's share of the latch).
    pub fn clean_for_k(&self, cfg: &LatchConfig) -> bool {
        !self.latched && self.clean_run >= cfg.k_clear
    }

    /// Feeds one detector sample taken at `cycle`. A non-finite overall score counts as above τ:
    /// a detector that cannot say is not evidence of health (FSW-033).
    pub fn step(
        &self,
        cfg: &LatchConfig,
        cycle: u32,
        scores: &AnomalyScores,
    ) -> (Self, Option<LatchEvent>) {
        let mut next = *self;
        next.last_scores = *scores;
        let above = cfg.is_above(scores);
        // M ≥ 32 keeps the whole window: only an upset configuration holds M > 32 (FSW-093).
        let mask = 1u32
            .checked_shl(u32::from(cfg.m))
            .map_or(u32::MAX, |b| b - 1);
        next.window = ((self.window << 1) | above as u32) & mask;
        next.window_cycles
            .copy_within(0..MAX_WINDOW as usize - 1, 1);
        next.window_cycles[0] = cycle;
        next.clean_run = if above {
            0
        } else {
            self.clean_run.saturating_add(1)
        };

        let mut event = None;
        // N is at least 1 (LatchConfig::new); an upset N of 0 is read as 1, so a latch always
        // has an above-τ sample in its window to date its onset by (FSW-094).
        if !self.latched && next.window.count_ones() >= u32::from(cfg.n.max(1)) {
            // Onset: the oldest above-τ sample still in the window (its highest set bit).
            let oldest = 31 - next.window.leading_zeros() as usize;
            let onset = next.window_cycles[oldest];
            next.latched = true;
            next.onset_cycle = Some(onset);
            next.latch_cycle = Some(cycle);
            next.attribution = cfg.attribute(scores);
            event = Some(LatchEvent::Latched {
                onset_cycle: onset,
                channel: next.attribution,
                score: scores.overall,
            });
        } else if self.latched && next.clean_run >= cfg.k_clear {
            next.latched = false;
            next.window = 0;
            next.clear_cycle = Some(cycle);
            let since = self.latch_cycle.unwrap_or(cycle);
            event = Some(LatchEvent::Cleared {
                latched_for: cycle.wrapping_sub(since),
            });
        } else if self.latched {
            // Keep attributing while latched: the channel at fault can change (multi faults).
            if let Some(c) = cfg.attribute(scores) {
                next.attribution = Some(c);
            }
        }
        (next, event)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(overall: f32) -> AnomalyScores {
        AnomalyScores {
            overall,
            channel: [0.0; NUM_CHANNELS],
        }
    }

    /// FSW-031: N of M above τ latch; fewer do not; onset is the first above-τ sample.
    #[test]
    fn fsw_031_n_of_m_latches_with_onset() {
        let cfg = LatchConfig::default_unit(); // 3 of 5, tau 3.2
        let mut l = FaultLatch::new();
        let seq = [0.0, 5.0, 0.0, 5.0, 0.0, 0.0, 0.0, 0.0, 5.0, 0.0, 5.0, 5.0];
        let mut latched_at = None;
        for (c, &x) in seq.iter().enumerate() {
            let (n, e) = l.step(&cfg, c as u32, &s(x));
            if let Some(LatchEvent::Latched { onset_cycle, .. }) = e {
                latched_at = Some((c, onset_cycle));
            }
            l = n;
        }
        // Cycles 1 and 3 are two of five: no latch. Cycles 8, 10, 11 are three of five.
        assert_eq!(latched_at, Some((11, 8)));
        assert!(l.is_latched());
    }

    /// FSW-032: the latch clears only after K consecutive clean samples.
    #[test]
    fn fsw_032_clear_after_k_clean() {
        let cfg = LatchConfig::default_unit();
        let mut l = FaultLatch::new();
        for c in 0..3 {
            l = l.step(&cfg, c, &s(9.0)).0;
        }
        assert!(l.is_latched());
        let mut c = 3;
        for _ in 0..cfg.k_clear() - 1 {
            l = l.step(&cfg, c, &s(0.0)).0;
            c += 1;
        }
        // One dirty sample restarts the count.
        l = l.step(&cfg, c, &s(9.0)).0;
        c += 1;
        for _ in 0..cfg.k_clear() - 1 {
            l = l.step(&cfg, c, &s(0.0)).0;
            c += 1;
            assert!(l.is_latched());
        }
        let (l2, e) = l.step(&cfg, c, &s(0.0));
        assert!(!l2.is_latched());
        assert!(matches!(e, Some(LatchEvent::Cleared { .. })));
        assert_eq!(l2.clear_cycle, Some(c));
    }

    /// FSW-033: a NaN score counts as anomalous.
    #[test]
    fn fsw_033_nan_counts_as_above() {
        let cfg = LatchConfig::default_unit();
        let mut l = FaultLatch::new();
        for c in 0..3 {
            l = l.step(&cfg, c, &s(f32::NAN)).0;
        }
        assert!(l.is_latched());
    }

    /// FSW-034: attribution names the channel furthest over its own threshold.
    #[test]
    fn fsw_034_attribution() {
        let cfg = LatchConfig::default_unit();
        let mut l = FaultLatch::new();
        let mut sc = s(9.0);
        sc.channel = [4.0, 1.0, 9.0, f32::INFINITY];
        for c in 0..3 {
            l = l.step(&cfg, c, &sc).0;
        }
        assert_eq!(l.attribution, Some(Channel::Imu));
    }

    /// FSW-036: deciding on the channels, one channel over its own τ counts and the overall score
    /// does not; `Either` takes both; a NaN channel score counts as above when channels decide.
    #[test]
    fn fsw_036_channel_decision() {
        let base = LatchConfig::default_unit(); // τ 3.2, channel τ 3.2
        let mut ch = s(0.0);
        ch.channel = [0.0, 4.0, 0.0, 0.0];
        let ov = s(9.0);
        let rules = |rule| {
            let cfg = base.deciding_on(rule);
            (cfg.is_above(&ch), cfg.is_above(&ov))
        };
        assert_eq!(rules(DecideOn::Overall), (false, true));
        assert_eq!(rules(DecideOn::Channels), (true, false));
        assert_eq!(rules(DecideOn::Either), (true, true));
        let mut nan = s(0.0);
        nan.channel[2] = f32::NAN;
        assert!(base.deciding_on(DecideOn::Channels).is_above(&nan));
        assert!(!base.is_above(&nan));
        // Channel decisions latch through the same N-of-M window and attribute the channel.
        let cfg = base.deciding_on(DecideOn::Channels);
        let mut l = FaultLatch::new();
        for c in 0..3 {
            l = l.step(&cfg, c, &ch).0;
        }
        assert!(l.is_latched());
        assert_eq!(l.attribution, Some(Channel::Rgbd));
        // A channel left out of the decision neither sets the latch nor is named.
        let no_rgbd = cfg.with_deciding_channels([true, false, true, true]);
        assert!(!no_rgbd.is_above(&ch));
        assert_eq!(no_rgbd.attribute(&ch), None);
    }

    /// FSW-030: bad calibrations are refused.
    #[test]
    fn fsw_030_config_validation() {
        let good = TauCalibration {
            mu: 1.0,
            sigma: 0.5,
            k: 3.2,
        };
        let ch = [1.0; NUM_CHANNELS];
        assert!(LatchConfig::new(good, ch, 3, 5, 10).is_ok());
        let nan = TauCalibration {
            sigma: f32::NAN,
            ..good
        };
        assert_eq!(
            LatchConfig::new(nan, ch, 3, 5, 10),
            Err(LatchConfigError::BadThreshold)
        );
        assert_eq!(
            LatchConfig::new(good, ch, 6, 5, 10),
            Err(LatchConfigError::BadWindow)
        );
        let below_zero = TauCalibration { mu: -100.0, ..good };
        assert_eq!(
            LatchConfig::new(below_zero, ch, 3, 5, 10),
            Err(LatchConfigError::BadThreshold)
        );
        assert_eq!(
            LatchConfig::new(good, ch, 1, 33, 10),
            Err(LatchConfigError::BadWindow)
        );
        assert_eq!(
            LatchConfig::new(good, ch, 3, 5, 0),
            Err(LatchConfigError::BadClear)
        );
        assert_eq!(
            LatchConfig::new(good, [0.0; NUM_CHANNELS], 3, 5, 1),
            Err(LatchConfigError::BadChannelThreshold)
        );
        let tau = LatchConfig::new(good, ch, 3, 5, 10).map(|c| c.tau());
        assert_eq!(tau, Ok(1.0 + 3.2 * 0.5));
    }
}
