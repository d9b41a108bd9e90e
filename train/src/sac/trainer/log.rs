//! The SAC run's CSV rows (the PPO log's columns) and its phases.

/// One CSV row (the `approx_kl` and `clip_fraction` columns of the PPO logs stay empty).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogRow {
    /// Online environment steps.
    pub timesteps: u64,
    /// Online episodes finished.
    pub episodes: u64,
    /// Mean return of the last 20 online episodes (fewer while fewer exist).
    pub mean_reward_20: Option<f32>,
    /// Success fraction of the same episodes.
    pub success_rate_20: Option<f32>,
    /// Mean actor loss since the previous row.
    pub policy_loss: Option<f32>,
    /// Mean critic loss since the previous row.
    pub value_loss: Option<f32>,
    /// Mean policy entropy since the previous row.
    pub entropy: Option<f32>,
    /// Online steps per wall-clock second since the previous row (not deterministic).
    pub steps_per_s: f32,
}

/// The CSV header every trainer's log shares.
pub const CSV_HEADER: &str = "timesteps,episodes,mean_reward_20,success_rate_20,policy_loss,value_loss,entropy,approx_kl,clip_fraction,steps_per_s";

pub(super) fn opt(v: Option<f32>) -> String {
    v.map(|x| x.to_string()).unwrap_or_default()
}

impl LogRow {
    /// The row as CSV.
    pub fn csv(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},,,{:.1}",
            self.timesteps,
            self.episodes,
            opt(self.mean_reward_20),
            opt(self.success_rate_20),
            opt(self.policy_loss),
            opt(self.value_loss),
            opt(self.entropy),
            self.steps_per_s
        )
    }

    /// Everything but the wall-clock rate (the determinism checks compare this).
    pub fn same_as(&self, o: &LogRow) -> bool {
        let b = |x: Option<f32>| x.map(f32::to_bits);
        self.timesteps == o.timesteps
            && self.episodes == o.episodes
            && b(self.mean_reward_20) == b(o.mean_reward_20)
            && b(self.success_rate_20) == b(o.success_rate_20)
            && b(self.policy_loss) == b(o.policy_loss)
            && b(self.value_loss) == b(o.value_loss)
            && b(self.entropy) == b(o.entropy)
    }
}

/// Where a run stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Phase {
    /// The teacher flies.
    Teacher = 0,
    /// Behaviour cloning.
    Clone = 1,
    /// Critic-only updates.
    Warmup = 2,
    /// Online SAC.
    Online = 3,
    /// Budget spent.
    Done = 4,
    /// DAgger rounds (after cloning, before the critic warm-up; numbered last so the older
    /// checkpoints' phase numbers keep their meaning).
    Dagger = 5,
}

impl Phase {
    pub(super) fn from_u8(v: u8) -> Option<Phase> {
        [
            Phase::Teacher,
            Phase::Clone,
            Phase::Warmup,
            Phase::Online,
            Phase::Done,
            Phase::Dagger,
        ]
        .into_iter()
        .find(|p| *p as u8 == v)
    }

    /// Name for progress bars.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Teacher => "teacher",
            Phase::Clone => "behaviour cloning",
            Phase::Dagger => "DAgger",
            Phase::Warmup => "critic warm-up",
            Phase::Online => "SAC",
            Phase::Done => "done",
        }
    }
}
