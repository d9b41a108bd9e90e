//! One flown episode on disk, losslessly: `<seed>.csv` holds its telemetry (the report's
//! `telemetry.csv` columns, one row a cycle) and `<seed>.json` everything else (reset report,
//! outcome, reward, per-cycle decision latency, figure data). Reading both back gives an
//! [`EpisodeResult`] equal to the one flown, bit for bit, so every metric and figure can be
//! recomputed from disk (sharded campaigns, resumable runs).
//!
//! Floats: the CSV uses Rust's shortest round-trip form and is parsed back with `str::parse`
//! (correctly rounded). The JSON stores every `f32` widened to `f64`: serde_json's float parser
//! is best-effort to within an ulp of `f64`, far inside half an ulp of `f32`, so narrowing gives
//! the original `f32` back. The one `f64` (the reward sum) is stored as its bit pattern.

use std::fs;
use std::path::{Path, PathBuf};

use fsw::icd::{ActuatorCommand, Channel, ACTION_DIM, NUM_CHANNELS};
use fsw::Mode;
use serde::{Deserialize, Serialize};

use super::error::SilError;
use super::executive::{DebrisMark, EpisodeResult, FigureData, Outcome};
use super::telemetry::{csv_header, CycleRow};
use crate::env::ResetInfo;
use crate::faults::{FaultComponent, FaultEffect, FaultEvent, FaultKind};
use crate::randomization::EpisodeParams;
use stack::method::Method;

/// Format tag of the JSON half.
pub const RECORD_FORMAT: &str = "aeronav-episode/2";

type V3 = [f64; 3];

fn w3(a: [f32; 3]) -> V3 {
    [a[0].into(), a[1].into(), a[2].into()]
}

fn n3(a: V3) -> [f32; 3] {
    [a[0] as f32, a[1] as f32, a[2] as f32]
}

#[derive(Serialize, Deserialize)]
struct ParamsRec {
    inertia_kgm2: V3,
    lidar_range_noise_max_m: f64,
    gyro_noise_sigma_radps: f64,
    sun_dir_inertial: V3,
    sun_intensity: f64,
    glint_rate_hz: f64,
    radiation_background_ugy_s: f64,
    radiation_spike_rate_hz: f64,
    noise_scale: f64,
}

#[derive(Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
enum EffectRec {
    Blackout,
    GyroBias { radps: V3 },
    Noise { sigma: f64 },
    RadiationSpike { gain: f64 },
}

#[derive(Serialize, Deserialize)]
struct ComponentRec {
    channel: String,
    effect: EffectRec,
    clear_s: Option<f64>,
}

#[derive(Serialize, Deserialize)]
struct EventRec {
    kind: String,
    onset_s: f64,
    components: Vec<ComponentRec>,
}

#[derive(Serialize, Deserialize)]
struct ResetRec {
    seed: u64,
    params: ParamsRec,
    start_m: V3,
    goal_m: V3,
    debris: usize,
    debris_near_segment: usize,
    faults: Vec<EventRec>,
}

#[derive(Serialize, Deserialize)]
struct FiguresRec {
    /// x, y, z, radius.
    debris: Vec<[f64; 4]>,
    sweep: Option<(V3, Vec<V3>)>,
}

/// The JSON half of an episode record.
#[derive(Serialize, Deserialize)]
struct EpisodeRec {
    format: String,
    /// Which flight configuration produced it ([`super::spec::flight_key`]).
    key: String,
    method: String,
    seed: u64,
    outcome: String,
    total_reward_bits: u64,
    rows: usize,
    reset: ResetRec,
    latency_us: Vec<f64>,
    figures: Option<FiguresRec>,
    /// FNV-1a 64 of the telemetry file and of this record with `digest` empty, in hex: an edit
    /// of either half (an outcome, a row) is found on read instead of reaching a report.
    digest: String,
}

/// The digest of a record: its telemetry file's bytes, then its JSON with the digest empty.
fn digest_of(rec: &EpisodeRec, csv_body: &[u8], json: &Path) -> Result<String, SilError> {
    let mut blank = serde_json::to_value(rec).map_err(|e| bad(json, e.to_string()))?;
    blank["digest"] = serde_json::Value::String(String::new());
    let mut bytes = csv_body.to_vec();
    bytes.extend_from_slice(blank.to_string().as_bytes());
    Ok(format!("{:016x}", super::spec::fnv1a64(&bytes)))
}

fn bad(path: &Path, reason: impl Into<String>) -> SilError {
    SilError::Record {
        path: path.display().to_string(),
        reason: reason.into(),
    }
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> SilError + '_ {
    move |source| SilError::Io {
        path: path.display().to_string(),
        source,
    }
}

fn channel(name: &str) -> Option<Channel> {
    Channel::ALL.into_iter().find(|c| c.name() == name)
}

fn kind(name: &str) -> Option<FaultKind> {
    FaultKind::ALL.into_iter().find(|k| k.name() == name)
}

fn outcome(name: &str) -> Option<Outcome> {
    [
        Outcome::Success,
        Outcome::Collision,
        Outcome::OutOfWorkspace,
        Outcome::Truncated,
    ]
    .into_iter()
    .find(|o| o.name() == name)
}

fn event_rec(e: &FaultEvent) -> EventRec {
    EventRec {
        kind: e.kind.name().into(),
        onset_s: e.onset_s.into(),
        components: e
            .components
            .iter()
            .map(|c| ComponentRec {
                channel: c.channel.name().into(),
                effect: match c.effect {
                    FaultEffect::Blackout => EffectRec::Blackout,
                    FaultEffect::GyroBias(b) => EffectRec::GyroBias { radps: w3(b) },
                    FaultEffect::Noise(s) => EffectRec::Noise { sigma: s.into() },
                    FaultEffect::RadiationSpike(g) => EffectRec::RadiationSpike { gain: g.into() },
                },
                clear_s: c.clear_s.map(f64::from),
            })
            .collect(),
    }
}

fn event(r: &EventRec) -> Option<FaultEvent> {
    let components = r
        .components
        .iter()
        .map(|c| {
            Some(FaultComponent {
                channel: channel(&c.channel)?,
                effect: match c.effect {
                    EffectRec::Blackout => FaultEffect::Blackout,
                    EffectRec::GyroBias { radps } => FaultEffect::GyroBias(n3(radps)),
                    EffectRec::Noise { sigma } => FaultEffect::Noise(sigma as f32),
                    EffectRec::RadiationSpike { gain } => FaultEffect::RadiationSpike(gain as f32),
                },
                clear_s: c.clear_s.map(|x| x as f32),
            })
        })
        .collect::<Option<Vec<_>>>()?;
    Some(FaultEvent {
        kind: kind(&r.kind)?,
        onset_s: r.onset_s as f32,
        components,
    })
}

fn reset_rec(r: &ResetInfo) -> ResetRec {
    let p = &r.params;
    ResetRec {
        seed: r.seed,
        params: ParamsRec {
            inertia_kgm2: w3(p.inertia_kgm2),
            lidar_range_noise_max_m: p.lidar_range_noise_max_m.into(),
            gyro_noise_sigma_radps: p.gyro_noise_sigma_radps.into(),
            sun_dir_inertial: w3(p.sun_dir_inertial),
            sun_intensity: p.sun_intensity.into(),
            glint_rate_hz: p.glint_rate_hz.into(),
            radiation_background_ugy_s: p.radiation_background_ugy_s.into(),
            radiation_spike_rate_hz: p.radiation_spike_rate_hz.into(),
            noise_scale: p.noise_scale.into(),
        },
        start_m: w3(r.start_m),
        goal_m: w3(r.goal_m),
        debris: r.debris,
        debris_near_segment: r.debris_near_segment,
        faults: r.faults.iter().map(event_rec).collect(),
    }
}

fn reset(r: &ResetRec) -> Option<ResetInfo> {
    let p = &r.params;
    Some(ResetInfo {
        seed: r.seed,
        params: EpisodeParams {
            inertia_kgm2: n3(p.inertia_kgm2),
            lidar_range_noise_max_m: p.lidar_range_noise_max_m as f32,
            gyro_noise_sigma_radps: p.gyro_noise_sigma_radps as f32,
            sun_dir_inertial: n3(p.sun_dir_inertial),
            sun_intensity: p.sun_intensity as f32,
            glint_rate_hz: p.glint_rate_hz as f32,
            radiation_background_ugy_s: p.radiation_background_ugy_s as f32,
            radiation_spike_rate_hz: p.radiation_spike_rate_hz as f32,
            noise_scale: p.noise_scale as f32,
        },
        start_m: n3(r.start_m),
        goal_m: n3(r.goal_m),
        debris: r.debris,
        debris_near_segment: r.debris_near_segment,
        faults: r.faults.iter().map(event).collect::<Option<Vec<_>>>()?,
    })
}

/// Parses one telemetry CSV line written by [`CycleRow::csv`]; returns (method, seed, row).
pub fn parse_row(line: &str) -> Result<(String, u64, CycleRow), String> {
    let f: Vec<&str> = line.split(',').collect();
    let want = 2 + 5 + NUM_CHANNELS + 2 + ACTION_DIM + 7 + NUM_CHANNELS + 7 + ACTION_DIM;
    if f.len() != want {
        return Err(format!("{} columns, expected {want}", f.len()));
    }
    let mut i = 0usize;
    let mut next = || {
        let s = f[i];
        i += 1;
        s
    };
    fn num<T: std::str::FromStr>(s: &str, what: &str) -> Result<T, String> {
        s.parse()
            .map_err(|_| format!("{what}: `{s}` is not a number"))
    }
    let flag = |s: &str, what: &str| match s {
        "0" => Ok(false),
        "1" => Ok(true),
        _ => Err(format!("{what}: `{s}` is not 0 or 1")),
    };
    let method = next().to_string();
    let seed = num(next(), "seed")?;
    let cycle = num(next(), "cycle")?;
    let t_s = num(next(), "t_s")?;
    let mode_name = next();
    let mode = Mode::ALL
        .into_iter()
        .find(|m| m.name() == mode_name)
        .ok_or_else(|| format!("mode `{mode_name}` unknown"))?;
    let source = num(next(), "source")?;
    let score = num(next(), "score")?;
    let mut channel_scores = [0f32; NUM_CHANNELS];
    for v in &mut channel_scores {
        *v = num(next(), "channel score")?;
    }
    let tau = num(next(), "tau")?;
    let latched = flag(next(), "latched")?;
    let mut a = [0f32; ACTION_DIM];
    for v in &mut a {
        *v = num(next(), "command")?;
    }
    let policy_status = num(next(), "policy_status")?;
    let mpc_status = num(next(), "mpc_status")?;
    let nav_valid = flag(next(), "nav_valid")?;
    let nav_error_m = num(next(), "nav_error_m")?;
    let distance_m = num(next(), "distance_m")?;
    let clearance_m = num(next(), "clearance_m")?;
    let fault_active = flag(next(), "fault_active")?;
    let mut faulted = [false; NUM_CHANNELS];
    for v in &mut faulted {
        *v = flag(next(), "faulted")?;
    }
    let obstacles = num(next(), "obstacles")?;
    let reward = num(next(), "reward")?;
    let mut position_m = [0f32; 3];
    for v in &mut position_m {
        *v = num(next(), "position")?;
    }
    let collided = flag(next(), "collided")?;
    let success = flag(next(), "success")?;
    let shadow: Vec<&str> = (0..ACTION_DIM).map(|_| next()).collect();
    let shadow_command = if shadow.iter().all(|s| s.is_empty()) {
        None
    } else {
        let mut a = [0f32; ACTION_DIM];
        for (v, s) in a.iter_mut().zip(&shadow) {
            *v = num(s, "shadow command")?;
        }
        Some(ActuatorCommand::from_array(a))
    };
    Ok((
        method,
        seed,
        CycleRow {
            cycle,
            t_s,
            mode,
            source,
            score,
            channel_scores,
            tau,
            latched,
            command: ActuatorCommand::from_array(a),
            policy_status,
            mpc_status,
            nav_valid,
            nav_error_m,
            distance_m,
            clearance_m,
            fault_active,
            faulted,
            obstacles,
            reward,
            position_m,
            collided,
            success,
            shadow_command,
        },
    ))
}

/// The two files of the episode of `seed` in `dir`.
pub fn paths(dir: &Path, seed: u64) -> (PathBuf, PathBuf) {
    (
        dir.join(format!("{seed}.csv")),
        dir.join(format!("{seed}.json")),
    )
}

/// Runs `write` on `<path>.partial`, then renames that to `path`: a killed run never leaves half
/// a file under the final name, and on any error the partial file is removed, so nothing is
/// left behind.
pub fn write_whole<T, E: From<SilError>>(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<T, E>,
) -> Result<T, E> {
    let mut partial = path.as_os_str().to_owned();
    partial.push(".partial");
    let partial = PathBuf::from(partial);
    let done = write(&partial).and_then(|v| {
        fs::rename(&partial, path).map_err(|e| E::from(io(path)(e)))?;
        Ok(v)
    });
    if done.is_err() {
        // Best effort: the error that stopped the write is the one to report.
        let _ = fs::remove_file(&partial);
    }
    done
}

/// Writes `body` to `path` whole or not at all ([`write_whole`]).
fn write_atomic(path: &Path, body: &[u8]) -> Result<(), SilError> {
    write_whole(path, |tmp| fs::write(tmp, body).map_err(io(tmp)))
}

/// Writes the episode into `dir` (CSV first, then the JSON, which marks it complete).
pub fn write(dir: &Path, ep: &EpisodeResult, key: &str) -> Result<(), SilError> {
    fs::create_dir_all(dir).map_err(io(dir))?;
    let (csv, json) = paths(dir, ep.seed);
    let mut body = csv_header();
    body.push('\n');
    for r in &ep.rows {
        body.push_str(&r.csv(ep.method.name(), ep.seed));
        body.push('\n');
    }
    write_atomic(&csv, body.as_bytes())?;
    let rec = EpisodeRec {
        format: RECORD_FORMAT.into(),
        key: key.into(),
        method: ep.method.name().into(),
        seed: ep.seed,
        outcome: ep.outcome.name().into(),
        total_reward_bits: ep.total_reward.to_bits(),
        rows: ep.rows.len(),
        reset: reset_rec(&ep.reset),
        latency_us: ep.latency_us.iter().map(|&x| f64::from(x)).collect(),
        figures: ep.figures.as_ref().map(|f| FiguresRec {
            debris: f
                .debris
                .iter()
                .map(|d| {
                    let p = w3(d.position_m);
                    [p[0], p[1], p[2], d.radius_m.into()]
                })
                .collect(),
            sweep: f
                .sweep
                .as_ref()
                .map(|(v, pts)| (w3(*v), pts.iter().map(|p| w3(*p)).collect())),
        }),
        digest: String::new(),
    };
    let mut rec = rec;
    rec.digest = digest_of(&rec, body.as_bytes(), &json)?;
    let text = serde_json::to_string(&rec).map_err(|e| bad(&json, e.to_string()))?;
    write_atomic(&json, text.as_bytes())
}

/// A record's text with its digest recomputed over its own fields and `body`: what [`write`]
/// would have sealed. For tools that build records by hand (the fuzz targets reach the checks
/// behind the digest with it); a campaign never reseals what it reads.
pub fn with_digest(text: &str, body: &str, json: &Path) -> Result<String, SilError> {
    let mut rec: EpisodeRec = serde_json::from_str(text).map_err(|e| bad(json, e.to_string()))?;
    rec.digest = digest_of(&rec, body.as_bytes(), json)?;
    serde_json::to_string(&rec).map_err(|e| bad(json, e.to_string()))
}

/// What [`read`] found.
pub struct Stored {
    /// The flight configuration key it was written under.
    pub key: String,
    /// The episode.
    pub episode: EpisodeResult,
}

/// Reads the episode of `seed` from `dir`; `Ok(None)` if it was never completed there.
pub fn read(dir: &Path, seed: u64) -> Result<Option<Stored>, SilError> {
    let (csv, json) = paths(dir, seed);
    if !json.is_file() {
        return Ok(None);
    }
    let text = fs::read_to_string(&json).map_err(io(&json))?;
    let body = fs::read_to_string(&csv).map_err(io(&csv))?;
    parse(&text, &body, seed, (&csv, &json)).map(Some)
}

/// Validates a stored episode: its record's text, its telemetry's text, the seed it must hold
/// and the digest that ties them; `files` (telemetry, record) only name them in errors.
pub fn parse(
    text: &str,
    body: &str,
    seed: u64,
    (csv, json): (&Path, &Path),
) -> Result<Stored, SilError> {
    let rec: EpisodeRec = serde_json::from_str(text).map_err(|e| bad(json, e.to_string()))?;
    if rec.format != RECORD_FORMAT {
        return Err(bad(json, format!("format `{}` unknown", rec.format)));
    }
    if rec.seed != seed {
        return Err(bad(json, format!("holds seed {}", rec.seed)));
    }
    let method = Method::parse(&rec.method).map_err(|e| bad(json, e.to_string()))?;
    let reset = reset(&rec.reset).ok_or_else(|| bad(json, "unknown fault kind or channel"))?;
    let outcome =
        outcome(&rec.outcome).ok_or_else(|| bad(json, format!("outcome `{}`", rec.outcome)))?;
    if digest_of(&rec, body.as_bytes(), json)? != rec.digest {
        return Err(bad(
            json,
            "digest differs: the record or its telemetry was changed after it was written",
        ));
    }
    let mut lines = body.lines();
    if lines.next() != Some(csv_header().as_str()) {
        return Err(bad(csv, "telemetry header differs"));
    }
    // Sized by the file's own lines, never by the count the record claims (a record edited to
    // 10¹² rows must fail the count check below, not abort in the allocator).
    let mut rows = Vec::with_capacity(rec.rows.min(body.lines().count()));
    for (n, line) in lines.enumerate() {
        let (m, s, row) = parse_row(line).map_err(|e| bad(csv, format!("line {}: {e}", n + 2)))?;
        if m != rec.method || s != seed {
            return Err(bad(csv, format!("line {}: row of {m} seed {s}", n + 2)));
        }
        rows.push(row);
    }
    if rows.len() != rec.rows || rec.latency_us.len() != rec.rows {
        return Err(bad(
            csv,
            format!(
                "{} rows and {} latencies, the record says {}",
                rows.len(),
                rec.latency_us.len(),
                rec.rows
            ),
        ));
    }
    let figures = rec.figures.map(|f| FigureData {
        debris: f
            .debris
            .iter()
            .map(|d| DebrisMark {
                position_m: [d[0] as f32, d[1] as f32, d[2] as f32],
                radius_m: d[3] as f32,
            })
            .collect(),
        sweep: f
            .sweep
            .map(|(v, pts)| (n3(v), pts.into_iter().map(n3).collect())),
    });
    Ok(Stored {
        key: rec.key,
        episode: EpisodeResult {
            method,
            seed,
            reset,
            rows,
            outcome,
            total_reward: f64::from_bits(rec.total_reward_bits),
            latency_us: rec.latency_us.iter().map(|&x| x as f32).collect(),
            budget: None,
            figures,
        },
    })
}
