//! TensorBoard event files beside the training CSVs, written from the documented format with no
//! TensorFlow: a TFRecord stream (length, masked CRC-32C of the length, the record, masked CRC-32C
//! of the record) of `tensorflow.Event` protobufs, the first carrying the file version and each
//! later one a `Summary` of scalars (`simple_value`) at one step.
//!
//! The file is a pure function of the log's rows, rewritten whole with the CSV: `wall_time` is
//! the run's own clock (the rows' rollout + update seconds summed), so TensorBoard's "relative"
//! axis is the run's time, and a resumed run writes the same file as an uninterrupted one would
//! from the same rows. NaN values (no finished episode yet) are left out.

use fsw::integrity::crc32c;
use std::path::{Path, PathBuf};

use super::error::{io_err, Result};
use super::ppo::trainer::{LogRow, LOG_HEADER};
use super::sac::LogRow as SacRow;

/// The file version TensorBoard expects in the first event.
const FILE_VERSION: &str = "brain.Event:2";

/// One event's scalars: the step (environment steps), the run's clock in seconds, and
/// (tag, value) pairs.
#[derive(Debug, Clone, PartialEq)]
pub struct Scalars {
    /// Environment steps.
    pub step: u64,
    /// Seconds since the run's start.
    pub wall_s: f64,
    /// Tags and values.
    pub values: Vec<(String, f32)>,
}

/// The event file of `events`, in order, after the file-version event.
pub fn event_file(events: &[Scalars]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut version = Vec::new();
    put_double(&mut version, 1, 0.0);
    put_bytes(&mut version, 3, FILE_VERSION.as_bytes());
    put_record(&mut out, &version);
    for e in events {
        let mut summary = Vec::new();
        for (tag, v) in e.values.iter().filter(|(_, v)| !v.is_nan()) {
            let mut value = Vec::new();
            put_bytes(&mut value, 1, tag.as_bytes());
            put_key(&mut value, 2, 5);
            value.extend_from_slice(&v.to_le_bytes());
            put_bytes(&mut summary, 1, &value);
        }
        let mut event = Vec::new();
        put_double(&mut event, 1, e.wall_s);
        put_key(&mut event, 2, 0);
        put_varint(&mut event, e.step);
        put_bytes(&mut event, 5, &summary);
        put_record(&mut out, &event);
    }
    out
}

/// The PPO log's rows as events: every column of [`LOG_HEADER`] after `timesteps`, tagged
/// `ppo/<column>`, at step `timesteps`.
pub fn ppo_events(rows: &[LogRow]) -> Vec<Scalars> {
    let names: Vec<&str> = LOG_HEADER.split(',').skip(1).collect();
    let mut clock = 0.0f64;
    rows.iter()
        .map(|r| {
            // Rows of a log from before the timing columns have none (NaN): the clock stands.
            let dt = f64::from(r.rollout_s) + f64::from(r.update_s);
            if dt.is_finite() {
                clock += dt;
            }
            let values = std::iter::once(r.episodes as f32).chain(r.floats());
            scalars("ppo", r.timesteps, clock, names.iter().copied().zip(values))
        })
        .collect()
}

/// The SAC log's rows as events, tagged `sac/<column>`; the clock advances by each row's steps
/// at its `steps_per_s`.
pub fn sac_events(rows: &[SacRow]) -> Vec<Scalars> {
    let mut clock = 0.0f64;
    let mut last = 0u64;
    rows.iter()
        .map(|r| {
            let steps = r.timesteps.saturating_sub(last) as f64;
            last = r.timesteps;
            if r.steps_per_s > 0.0 {
                clock += steps / f64::from(r.steps_per_s);
            }
            let nan = |v: Option<f32>| v.unwrap_or(f32::NAN);
            let values = [
                ("episodes", r.episodes as f32),
                ("mean_reward_20", nan(r.mean_reward_20)),
                ("success_rate_20", nan(r.success_rate_20)),
                ("policy_loss", nan(r.policy_loss)),
                ("value_loss", nan(r.value_loss)),
                ("entropy", nan(r.entropy)),
                ("steps_per_s", r.steps_per_s),
            ];
            scalars("sac", r.timesteps, clock, values)
        })
        .collect()
}

/// One event of (column, value) pairs, each tagged `<trainer>/<column>`.
fn scalars<'a>(
    trainer: &str,
    step: u64,
    wall_s: f64,
    columns: impl IntoIterator<Item = (&'a str, f32)>,
) -> Scalars {
    Scalars {
        step,
        wall_s,
        values: columns
            .into_iter()
            .map(|(name, v)| (format!("{trainer}/{name}"), v))
            .collect(),
    }
}

/// Where the events of the log at `csv` go: `<csv's folder>/tensorboard/<csv's stem>/`, so
/// `tensorboard --logdir <folder>/tensorboard` shows one run per log.
pub fn events_path(csv: &Path) -> PathBuf {
    let dir = csv.parent().unwrap_or(Path::new("."));
    let stem = csv
        .file_stem()
        .map_or_else(|| "run".into(), |s| s.to_string_lossy().into_owned());
    dir.join("tensorboard")
        .join(stem)
        .join("events.out.tfevents.aeronav")
}

/// Writes `bytes` as the event file of the log at `csv` ([`events_path`]).
pub fn write_beside(csv: &Path, bytes: &[u8]) -> Result<PathBuf> {
    let path = events_path(csv);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    }
    std::fs::write(&path, bytes).map_err(|e| io_err(&path, e))?;
    Ok(path)
}

/// TFRecord's masked CRC: rotated right by 15 and offset, so a CRC of data holding CRCs stays
/// informative.
pub fn masked_crc(data: &[u8]) -> u32 {
    let c = crc32c(data);
    c.rotate_right(15).wrapping_add(0xA282_EAD8)
}

fn put_record(out: &mut Vec<u8>, data: &[u8]) {
    let len = (data.len() as u64).to_le_bytes();
    out.extend_from_slice(&len);
    out.extend_from_slice(&masked_crc(&len).to_le_bytes());
    out.extend_from_slice(data);
    out.extend_from_slice(&masked_crc(data).to_le_bytes());
}

fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8 & 0x7F) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// A field key: number and wire type (0 varint, 1 64-bit, 2 length-delimited, 5 32-bit).
fn put_key(out: &mut Vec<u8>, field: u32, wire: u32) {
    put_varint(out, u64::from(field << 3 | wire));
}

fn put_double(out: &mut Vec<u8>, field: u32, v: f64) {
    put_key(out, field, 1);
    out.extend_from_slice(&v.to_le_bytes());
}

fn put_bytes(out: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    put_key(out, field, 2);
    put_varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

#[cfg(test)]
mod tests {
    use super::*;

    const MASKED_CHECK: u32 = 0xC78A_B0E5;

    /// TRN-078: CRC-32C of the standard check string and of the empty string, and TFRecord's
    /// mask (the reference values of the CRC catalogue and of TensorFlow's `crc32c.h`).
    #[test]
    fn trn_078_crc32c_and_its_mask_match_their_references() {
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(b""), 0);
        assert_eq!(masked_crc(b""), 0xA282_EAD8);
        // TensorFlow's mask, ((c >> 15) | (c << 17)) + 0xa282ead8, of the check value.
        assert_eq!(masked_crc(b"123456789"), MASKED_CHECK);
    }
}
