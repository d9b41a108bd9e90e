//! The fault space F = {blackout, bias, noise, multi} (SPEC §3–4): one scheduled event per
//! episode at t ~ U(10, 90) s, drawn from the episode seed and reported in the reset info, plus
//! the per-step training blackout.

use fsw::icd::Channel;

use crate::config::FaultConfig;
use crate::rng::SimRng;
use crate::sensors::radiation::Dosimeter;

/// The four members of F.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FaultKind {
    /// Zero-valued frames of one of LiDAR, RGB-D, IMU.
    Blackout,
    /// A persistent gyro bias jump of U(0.1, 0.5) °/s.
    Bias,
    /// Gaussian LiDAR range noise with σ ∈ [0.2, 0.8] m.
    Noise,
    /// Two or three channels at once.
    Multi,
}

impl FaultKind {
    /// Every kind, in the order they are drawn from.
    pub const ALL: [FaultKind; 4] = [
        FaultKind::Blackout,
        FaultKind::Bias,
        FaultKind::Noise,
        FaultKind::Multi,
    ];

    /// Short name for tables and logs.
    pub const fn name(self) -> &'static str {
        match self {
            FaultKind::Blackout => "blackout",
            FaultKind::Bias => "bias",
            FaultKind::Noise => "noise",
            FaultKind::Multi => "multi",
        }
    }
}

/// What a fault does to its channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultEffect {
    /// Zero-valued frames.
    Blackout,
    /// Gyro bias jump, rad/s, per body axis.
    GyroBias([f32; 3]),
    /// Gaussian noise σ: metres of range for the LiDAR, RGB units and metres for the camera.
    Noise(f32),
    /// A forced radiation spike of this gain (multiples of the background).
    RadiationSpike(f32),
}

/// One channel's part of a fault event.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultComponent {
    /// The channel hit.
    pub channel: Channel,
    /// The effect.
    pub effect: FaultEffect,
    /// Time the effect ends, seconds; `None` if it persists (a bias jump).
    pub clear_s: Option<f32>,
}

/// One scheduled fault event.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultEvent {
    /// Member of F.
    pub kind: FaultKind,
    /// Injection time, seconds since reset.
    pub onset_s: f32,
    /// The channels hit and how.
    pub components: Vec<FaultComponent>,
}

impl FaultEvent {
    /// The channels this event hits, in component order.
    pub fn channels(&self) -> Vec<Channel> {
        self.components.iter().map(|c| c.channel).collect()
    }

    /// The time the last transient effect ends; `None` if any effect persists.
    pub fn clear_s(&self) -> Option<f32> {
        let mut latest = self.onset_s;
        for c in &self.components {
            latest = latest.max(c.clear_s?);
        }
        Some(latest)
    }
}

impl FaultComponent {
    /// The effect is in force at time `t_s` of an event injected at `onset_s`.
    pub fn active_at(&self, onset_s: f32, t_s: f32) -> bool {
        t_s >= onset_s && self.clear_s.is_none_or(|c| t_s < c)
    }
}

/// Channels a blackout may hit (SPEC §4).
pub const BLACKOUT_CHANNELS: [Channel; 3] = [Channel::Lidar, Channel::Rgbd, Channel::Imu];

fn uniform(rng: &mut SimRng, r: (f32, f32)) -> f32 {
    rng.uniform(r.0 as f64, r.1 as f64) as f32
}

fn bias_jump(cfg: &FaultConfig, rng: &mut SimRng) -> [f32; 3] {
    let mag = uniform(rng, cfg.bias_dps).to_radians();
    let d = rng.unit_vector();
    [d[0] as f32 * mag, d[1] as f32 * mag, d[2] as f32 * mag]
}

fn component_for(
    channel: Channel,
    cfg: &FaultConfig,
    clear_s: f32,
    rng: &mut SimRng,
) -> FaultComponent {
    // Each channel's fault in a multi event is one of the ways that channel can fail.
    let transient = |effect| FaultComponent {
        channel,
        effect,
        clear_s: Some(clear_s),
    };
    match channel {
        Channel::Lidar | Channel::Rgbd => {
            if rng.chance(0.5) {
                transient(FaultEffect::Blackout)
            } else {
                transient(FaultEffect::Noise(uniform(rng, cfg.noise_sigma)))
            }
        }
        Channel::Imu => {
            if rng.chance(0.5) {
                transient(FaultEffect::Blackout)
            } else {
                FaultComponent {
                    channel,
                    effect: FaultEffect::GyroBias(bias_jump(cfg, rng)),
                    clear_s: None,
                }
            }
        }
        Channel::Radiation => transient(FaultEffect::RadiationSpike(Dosimeter::fault_gain(rng))),
    }
}

/// Draws one event: kind uniform over `cfg.kinds` (F by default), onset U(onset_s), transient
/// duration U(duration_s).
pub fn sample_event(cfg: &FaultConfig, rng: &mut SimRng) -> FaultEvent {
    let n = cfg.kinds.len().max(1) as u64;
    let i = rng.int_inclusive(0, n - 1) as usize;
    let kind = cfg.kinds.get(i).copied().unwrap_or(FaultKind::Blackout);
    sample_event_of(kind, cfg, rng)
}

/// Draws one event of a given kind.
pub fn sample_event_of(kind: FaultKind, cfg: &FaultConfig, rng: &mut SimRng) -> FaultEvent {
    let onset_s = uniform(rng, cfg.onset_s);
    let clear_s = onset_s + uniform(rng, cfg.duration_s);
    let components = match kind {
        FaultKind::Blackout => {
            let ch = BLACKOUT_CHANNELS[rng.int_inclusive(0, 2) as usize];
            vec![FaultComponent {
                channel: ch,
                effect: FaultEffect::Blackout,
                clear_s: Some(clear_s),
            }]
        }
        FaultKind::Bias => vec![FaultComponent {
            channel: Channel::Imu,
            effect: FaultEffect::GyroBias(bias_jump(cfg, rng)),
            clear_s: None,
        }],
        FaultKind::Noise => vec![FaultComponent {
            channel: Channel::Lidar,
            effect: FaultEffect::Noise(uniform(rng, cfg.noise_sigma)),
            clear_s: Some(clear_s),
        }],
        FaultKind::Multi => {
            let k = rng.int_inclusive(2, 3) as usize;
            let mut chans = Channel::ALL;
            // Partial Fisher–Yates: the first k entries are a uniform k-subset.
            for i in 0..k {
                let j = rng.int_inclusive(i as u64, chans.len() as u64 - 1) as usize;
                chans.swap(i, j);
            }
            let mut picked: Vec<Channel> = chans[..k].to_vec();
            picked.sort();
            picked
                .into_iter()
                .map(|c| component_for(c, cfg, clear_s, rng))
                .collect()
        }
    };
    FaultEvent {
        kind,
        onset_s,
        components,
    }
}

/// The episode's scheduled events (empty when scheduling is off).
pub fn schedule(cfg: &FaultConfig, rng: &mut SimRng) -> Vec<FaultEvent> {
    if cfg.scheduled {
        vec![sample_event(cfg, rng)]
    } else {
        Vec::new()
    }
}

/// The per-step training blackout: with probability `p` one of LiDAR, RGB-D, IMU goes dark for
/// this step.
pub fn step_blackout(p: f32, rng: &mut SimRng) -> Option<Channel> {
    if p > 0.0 && rng.chance(p as f64) {
        Some(BLACKOUT_CHANNELS[rng.int_inclusive(0, 2) as usize])
    } else {
        None
    }
}

/// What is in force on each channel at one instant, merged over every active component.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ActiveFaults {
    /// Channel is blacked out (index by [`Channel::index`]).
    pub blackout: [bool; fsw::icd::NUM_CHANNELS],
    /// LiDAR noise σ, metres (0 when none).
    pub lidar_sigma_m: f32,
    /// Camera noise σ (0 when none).
    pub camera_sigma: f32,
    /// Forced radiation spike gain, if any.
    pub radiation_gain: Option<f32>,
    /// Some scheduled component is in force.
    pub any_scheduled: bool,
}

impl ActiveFaults {
    /// Collects the components of `events` active at `t_s`.
    pub fn at(events: &[FaultEvent], t_s: f32) -> Self {
        let mut a = ActiveFaults::default();
        for e in events {
            for c in &e.components {
                if !c.active_at(e.onset_s, t_s) {
                    continue;
                }
                a.any_scheduled = true;
                match (c.channel, c.effect) {
                    (ch, FaultEffect::Blackout) => a.blackout[ch.index()] = true,
                    (Channel::Lidar, FaultEffect::Noise(s)) => {
                        a.lidar_sigma_m = a.lidar_sigma_m.max(s)
                    }
                    (_, FaultEffect::Noise(s)) => a.camera_sigma = a.camera_sigma.max(s),
                    (_, FaultEffect::RadiationSpike(g)) => {
                        a.radiation_gain = Some(a.radiation_gain.unwrap_or(0.0).max(g))
                    }
                    // The bias is applied once, at onset, to the IMU's bias state.
                    (_, FaultEffect::GyroBias(_)) => {}
                }
            }
        }
        a
    }
}
