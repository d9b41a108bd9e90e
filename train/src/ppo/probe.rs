//! Probe flights during a PPO phase: the deterministic policy (the actor's mean, as the SIL
//! flies it) on a fixed set of plant episodes at full sensor noise, so the log can set what the
//! policy flies beside what its exploring rollouts fly (`success_rate_20`). The same episodes
//! every time, so two probes differ by the policy alone.

use std::path::Path;

use rayon::prelude::*;
use sim_harness::EnvConfig;

use super::trainer::episode_seed;
use super::{PolicyNet, TrainEnv};
use crate::error::{Result, TrainError};
use crate::plant::{sil_nav_config, AgentNet, PlantEnv, PlantObs};
use crate::progress::Reporter;
use crate::teacher::FULL_NOISE_TIMESTEPS;

/// Mixed into the run seed for the probe's episode seeds (training seeds, bit 62 set, apart
/// from the rollouts' own).
const PROBE_SALT: u64 = 0x9B0B_E5EE_D000_0000;
/// Decisions per probe episode at most (the training episodes' 120 s).
const PROBE_MAX_STEPS: usize = 2400;

/// How the deterministic policy flew one probe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProbeRow {
    /// PPO timesteps when the probe flew.
    pub timesteps: u64,
    /// Episodes flown.
    pub episodes: usize,
    /// Of which reached the goal.
    pub successes: usize,
    /// Of which hit a fragment.
    pub collisions: usize,
    /// Mean return.
    pub mean_return: f64,
}

/// The probe CSV's header.
pub const PROBE_HEADER: &str = "timesteps,episodes,successes,collisions,mean_return";

impl ProbeRow {
    fn csv(&self) -> String {
        format!(
            "{},{},{},{},{}",
            self.timesteps, self.episodes, self.successes, self.collisions, self.mean_return
        )
    }
}

struct Flight {
    env: PlantEnv,
    obs: PlantObs,
    ret: f64,
    done: bool,
    success: bool,
    collided: bool,
}

/// The reset seeds of run `seed`'s `episodes` probe episodes.
pub fn probe_seeds(seed: u64, episodes: usize) -> Vec<u64> {
    (0..episodes as u64)
        .map(|i| episode_seed(seed ^ PROBE_SALT, 0, i))
        .collect()
}

/// Flies one probe: an episode per reset seed in `seeds`, at full noise, with `net`'s mean
/// action, side by side on rayon's threads, the observations of the running ones encoded as one
/// batch per decision. `timesteps` only labels the row.
pub fn fly_probe(
    net: &AgentNet,
    env_cfg: &EnvConfig,
    seeds: &[u64],
    timesteps: u64,
) -> Result<ProbeRow> {
    let episodes = seeds.len();
    if episodes == 0 {
        return Err(TrainError::Config(
            "a probe flies at least one episode".into(),
        ));
    }
    let mut flights = seeds
        .par_iter()
        .map(|&s| {
            let mut env = PlantEnv::new(env_cfg.clone(), sil_nav_config())?;
            let obs = env.reset(s, FULL_NOISE_TIMESTEPS)?;
            Ok(Flight {
                env,
                obs,
                ret: 0.0,
                done: false,
                success: false,
                collided: false,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    for _ in 0..PROBE_MAX_STEPS {
        let obs: Vec<&PlantObs> = flights.iter().filter(|f| !f.done).map(|f| &f.obs).collect();
        if obs.is_empty() {
            break;
        }
        let means: Vec<Vec<f32>> = net.actor().mean(&net.encode(&obs)?)?.to_vec2()?;
        flights
            .iter_mut()
            .filter(|f| !f.done)
            .zip(means)
            .collect::<Vec<_>>()
            .into_par_iter()
            .try_for_each(|(f, a)| -> Result<()> {
                let (step, info) = f.env.step_full(&a)?;
                f.ret += f64::from(step.reward);
                f.collided |= info.collided;
                f.obs = step.obs;
                if step.terminated || step.truncated {
                    f.success = step.success;
                    f.done = true;
                }
                Ok(())
            })?;
    }
    Ok(ProbeRow {
        timesteps,
        episodes,
        successes: flights.iter().filter(|f| f.success).count(),
        collisions: flights.iter().filter(|f| f.collided).count(),
        mean_return: flights.iter().map(|f| f.ret).sum::<f64>() / episodes as f64,
    })
}

/// Where a seed's probe flights go, what they fly on, how often and how many.
pub struct Probe<'a> {
    /// The probe log.
    pub path: std::path::PathBuf,
    /// The plant they fly (the PPO phase's).
    pub env: &'a EnvConfig,
    /// The run seed (the probe episodes' seeds derive from it).
    pub seed: u64,
    /// Every this many PPO iterations (0: never).
    pub every: u64,
    /// Episodes per probe.
    pub episodes: usize,
}

impl Probe<'_> {
    /// Whether a probe is due after `iterations` PPO iterations (every `every`, and at the end).
    pub fn due(&self, iterations: u64, finished: bool) -> bool {
        self.every > 0 && (iterations % self.every == 0 || finished)
    }

    /// Flies a probe of `net` at `timesteps` and appends it to `rows` and the log, unless one
    /// at these timesteps is there.
    pub fn fly(
        &self,
        net: &AgentNet,
        timesteps: u64,
        rows: &mut Vec<ProbeRow>,
        report: &dyn Reporter,
    ) -> Result<()> {
        if self.every == 0 || rows.last().is_some_and(|r| r.timesteps >= timesteps) {
            return Ok(());
        }
        let row = fly_probe(
            net,
            self.env,
            &probe_seeds(self.seed, self.episodes),
            timesteps,
        )?;
        report.line(&format!(
            "probe at {timesteps} timesteps: deterministic policy {}/{} successes, {} collisions, mean return {:.1}",
            row.successes, row.episodes, row.collisions, row.mean_return
        ));
        rows.push(row);
        write_probe_log(&self.path, rows)
    }
}

/// Writes the probe log `rows` to `path` (the whole file each time, as the training log).
pub fn write_probe_log(path: &Path, rows: &[ProbeRow]) -> Result<()> {
    let mut text = String::from(PROBE_HEADER);
    text.push('\n');
    for r in rows {
        text.push_str(&r.csv());
        text.push('\n');
    }
    crate::report::write_text(path, &text)
}

/// Reads a probe log back (to resume a run without losing its earlier probes); an absent file
/// is an empty log.
pub fn read_probe_log(path: &Path) -> Result<Vec<ProbeRow>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => {
            return Err(TrainError::Io {
                path: path.display().to_string(),
                reason: e.to_string(),
            })
        }
    };
    let bad = |l: &str| TrainError::Config(format!("{}: bad probe row `{l}`", path.display()));
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            if f.len() != 5 {
                return Err(bad(l));
            }
            Ok(ProbeRow {
                timesteps: f[0].parse().map_err(|_| bad(l))?,
                episodes: f[1].parse().map_err(|_| bad(l))?,
                successes: f[2].parse().map_err(|_| bad(l))?,
                collisions: f[3].parse().map_err(|_| bad(l))?,
                mean_return: f[4].parse().map_err(|_| bad(l))?,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// TRN-075: the probe log reads back what it wrote; an absent log is empty and a malformed
    /// row is refused with its file named.
    #[test]
    fn trn_075_probe_log_round_trips() {
        let dir = std::env::temp_dir().join(format!("aeronav-trn075-{}", std::process::id()));
        let path = dir.join("m-seed1.probe.csv");
        assert!(read_probe_log(&path).unwrap().is_empty());
        let rows = vec![
            ProbeRow {
                timesteps: 0,
                episodes: 32,
                successes: 27,
                collisions: 4,
                mean_return: 314.7,
            },
            ProbeRow {
                timesteps: 102_400,
                episodes: 32,
                successes: 28,
                collisions: 3,
                mean_return: -1.25,
            },
        ];
        write_probe_log(&path, &rows).unwrap();
        assert_eq!(read_probe_log(&path).unwrap(), rows);
        std::fs::write(&path, format!("{PROBE_HEADER}\n1,2,3\n")).unwrap();
        let e = read_probe_log(&path).unwrap_err().to_string();
        assert!(e.contains("m-seed1.probe.csv"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
