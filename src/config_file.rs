//! `--config <file.toml>`: a run described by a file. Each top-level key is a long flag of the
//! subcommand it follows, with the flag's own spelling (`obs-norm`; `obs_norm` is read the same):
//!
//! ```toml
//! method = "ta-ppo"      # --method ta-ppo
//! seeds = [1, 2]         # --seeds 1,2
//! timesteps = 1000448    # --timesteps 1000448
//! obs-norm = true        # --obs-norm (false: left off)
//! ```
//!
//! A manifest is a config file too: `--config models/weights/ta-ppo.manifest.json` reads the run
//! record that [`run_record`] wrote into it (`run`: the subcommand and its flags as typed), and
//! `--config FILE.json#calibration.run` names another record by its path of keys. The record's
//! subcommand must be the command line's.
//!
//! The file's flags take the place of `--config FILE` (after the subcommand) on the command line,
//! each as one `--flag=value` argument. A flag also given on the command line keeps the command
//! line's value, wherever it stands, so a file is a set of defaults that a run can override. The
//! flags are then parsed as if typed, so an unknown key is clap's own error and every check of
//! the flags applies to the file.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The flag that names a config file.
pub const FLAG: &str = "--config";

/// Why a config file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// `--config` was the last argument.
    #[error("{FLAG} needs a file")]
    MissingPath,
    /// `--config` was given more than once (which file's value would win is not obvious).
    #[error("{FLAG} given more than once: put the run's flags in one file")]
    Repeated,
    /// `--config` before the subcommand, where its flags would not belong to any.
    #[error("{FLAG} goes after the subcommand: `aeronav <command> {FLAG} FILE`")]
    BeforeSubcommand,
    /// The file could not be read.
    #[error("cannot read the config file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not TOML, or a value has no flag form.
    #[error("config file {path}: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the key.
        reason: String,
    },
}

/// The key of a manifest's run record.
pub const RECORD: &str = "run";

/// The command line's subcommand path (`train`, `train teacher`): the words after the program
/// up to the first flag.
fn subcommand(args: &[OsString]) -> String {
    args.iter()
        .skip(1)
        .map_while(|a| a.to_str().filter(|a| !a.starts_with('-')))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The run record of a command line (as [`expand`] returns it): `{"subcommand": "train",
/// "config": {"method": "ta-ppo", "obs-norm": true, "seeds": "1,2", ...}}`, each flag as a
/// config key with its value as typed (a switch `true`, a flag given twice its values
/// comma-joined). `--config FILE.json` reads it back to the same arguments.
pub fn run_record(args: &[OsString]) -> serde_json::Value {
    let sub = subcommand(args);
    let words = sub.split(' ').filter(|w| !w.is_empty()).count();
    let mut config = serde_json::Map::new();
    let mut it = args
        .iter()
        .skip(1 + words)
        .filter_map(|a| a.to_str())
        .peekable();
    while let Some(arg) = it.next() {
        let Some(flag) = arg.strip_prefix("--") else {
            continue;
        };
        let (key, value) = match flag.split_once('=') {
            Some((k, v)) => (k, serde_json::Value::String(v.to_string())),
            // A value is the next word unless it is a flag; a negative number is a value.
            None => match it.next_if(|n| !n.starts_with("--")) {
                Some(v) => (flag, serde_json::Value::String(v.to_string())),
                None => (flag, serde_json::Value::Bool(true)),
            },
        };
        match (config.get_mut(key), value) {
            (Some(serde_json::Value::String(old)), serde_json::Value::String(v)) => {
                old.push(',');
                old.push_str(&v);
            }
            (_, v) => {
                config.insert(key.to_string(), v);
            }
        }
    }
    serde_json::json!({ "subcommand": sub, "config": config })
}

/// The command line this process runs, after `--config` was expanded (set once by `main`).
static INVOCATION: OnceLock<Vec<OsString>> = OnceLock::new();

/// Records the expanded command line for [`invocation_record`]; later calls change nothing.
pub fn set_invocation(args: &[OsString]) {
    let _ = INVOCATION.set(args.to_vec());
}

/// The run record of this process's command line (an empty one before [`set_invocation`]).
pub fn invocation_record() -> serde_json::Value {
    run_record(INVOCATION.get().map_or(&[][..], Vec::as_slice))
}

/// `args` with `--config FILE` (or `--config=FILE`) replaced by the file's flags, less those the
/// command line itself gives; at most one `--config`.
pub fn expand(args: Vec<OsString>) -> Result<Vec<OsString>, ConfigError> {
    let is_config = |a: &OsString| {
        a.to_str()
            .is_some_and(|a| a == FLAG || a.starts_with("--config="))
    };
    match args.iter().position(is_config) {
        None => return Ok(args),
        // args[0] is the program; the subcommand comes next.
        Some(i) if i < 2 => return Err(ConfigError::BeforeSubcommand),
        Some(_) => {}
    }
    if args.iter().filter(|a| is_config(a)).count() > 1 {
        return Err(ConfigError::Repeated);
    }
    let given: Vec<String> = args
        .iter()
        .filter(|a| !is_config(a))
        .filter_map(|a| a.to_str())
        .filter(|a| a.starts_with("--"))
        .map(|a| a.split('=').next().unwrap_or(a).to_string())
        .collect();
    let sub = subcommand(&args);
    let mut out = Vec::with_capacity(args.len());
    let mut it = args.into_iter();
    while let Some(arg) = it.next() {
        let path = match arg.to_str() {
            Some(FLAG) => PathBuf::from(it.next().ok_or(ConfigError::MissingPath)?),
            Some(a) if a.starts_with("--config=") => PathBuf::from(&a[FLAG.len() + 1..]),
            _ => {
                out.push(arg);
                continue;
            }
        };
        for (flag, value) in flags(&path, &sub)? {
            if !given.contains(&flag) {
                // One argument, `--flag=value`, so a value that starts with `-` stays a value.
                out.push(match value {
                    Some(v) => format!("{flag}={v}").into(),
                    None => flag.into(),
                });
            }
        }
    }
    Ok(out)
}

/// The file's (flag, value) pairs, by key (the order of flags does not matter to clap); `None`
/// for a switch. A `.json` file is a manifest, `FILE.json#a.b` its record at keys `a`, `b`.
fn flags(spec: &Path, subcommand: &str) -> Result<Vec<(String, Option<String>)>, ConfigError> {
    let text_of = |path: &Path| {
        std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })
    };
    let name = spec.to_string_lossy();
    let (file, record) = match name.rsplit_once('#') {
        Some((f, r)) if f.ends_with(".json") => (PathBuf::from(f), Some(r.to_string())),
        _ => (spec.to_path_buf(), None),
    };
    if file.extension().is_some_and(|e| e == "json") {
        let key = record.as_deref().unwrap_or(RECORD);
        return flags_of_record(&text_of(&file)?, &file, key, subcommand);
    }
    flags_of(&text_of(&file)?, &file)
}

/// The (flag, value) pairs of a manifest's run record at the dotted `key`, which must be a run
/// of `subcommand`; `path` only names the file in errors.
pub fn flags_of_record(
    text: &str,
    path: &Path,
    key: &str,
    subcommand: &str,
) -> Result<Vec<(String, Option<String>)>, ConfigError> {
    flags_of_table(&record_table(text, path, key, subcommand)?, path)
}

/// A manifest's run record at the dotted `key`, for `subcommand`, as a config table.
fn record_table(
    text: &str,
    path: &Path,
    key: &str,
    subcommand: &str,
) -> Result<toml::Table, ConfigError> {
    let invalid = |reason: String| ConfigError::Invalid {
        path: path.to_path_buf(),
        reason,
    };
    let root: serde_json::Value =
        serde_json::from_str(text).map_err(|e| invalid(format!("not JSON: {e}")))?;
    let record = key
        .split('.')
        .try_fold(&root, |v, k| v.get(k))
        .ok_or_else(|| invalid(format!("no run record `{key}`")))?;
    let recorded = record
        .get("subcommand")
        .and_then(|s| s.as_str())
        .unwrap_or("");
    if recorded != subcommand {
        return Err(invalid(format!(
            "`{key}` is a run of `aeronav {recorded}`, not of `aeronav {subcommand}`"
        )));
    }
    let config = record
        .get("config")
        .and_then(|c| c.as_object())
        .ok_or_else(|| invalid(format!("`{key}` has no `config` table")))?;
    let mut table = toml::Table::new();
    for (k, v) in config {
        let value = match v {
            serde_json::Value::Bool(b) => toml::Value::Boolean(*b),
            serde_json::Value::String(s) => toml::Value::String(s.clone()),
            serde_json::Value::Number(n) => toml::Value::String(n.to_string()),
            other => {
                return Err(invalid(format!(
                    "`{key}.config.{k}`: {other} has no flag form"
                )));
            }
        };
        table.insert(k.clone(), value);
    }
    Ok(table)
}

/// The (flag, value) pairs of a config file's text; `path` only names it in errors.
pub fn flags_of(text: &str, path: &Path) -> Result<Vec<(String, Option<String>)>, ConfigError> {
    let invalid = |reason: String| ConfigError::Invalid {
        path: path.to_path_buf(),
        reason,
    };
    let table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| invalid(e.to_string()))?;
    flags_of_table(&table, path)
}

/// The (flag, value) pairs of a config table; `path` only names it in errors.
fn flags_of_table(
    table: &toml::Table,
    path: &Path,
) -> Result<Vec<(String, Option<String>)>, ConfigError> {
    let invalid = |reason: String| ConfigError::Invalid {
        path: path.to_path_buf(),
        reason,
    };
    let mut out: Vec<(String, Option<String>)> = Vec::with_capacity(table.len());
    for (key, value) in table {
        let well_formed = key
            .chars()
            .next()
            .is_some_and(|c| c.is_ascii_alphanumeric())
            && key
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if !well_formed {
            return Err(invalid(format!("`{key}` is not a flag name")));
        }
        let flag = format!("--{}", key.replace('_', "-"));
        if flag == FLAG {
            return Err(invalid("a config file cannot name another one".into()));
        }
        if out.iter().any(|(f, _)| *f == flag) {
            return Err(invalid(format!(
                "`{key}` given twice (`-` and `_` spell the same flag)"
            )));
        }
        let scalar = |v: &toml::Value| -> Result<String, ConfigError> {
            match v {
                toml::Value::String(s) => Ok(s.clone()),
                toml::Value::Integer(i) => Ok(i.to_string()),
                toml::Value::Float(f) => Ok(f.to_string()),
                other => Err(invalid(format!(
                    "`{key}`: a {} has no flag form (strings, numbers, booleans, lists of strings or numbers)",
                    other.type_str()
                ))),
            }
        };
        match value {
            toml::Value::Boolean(true) => out.push((flag, None)),
            toml::Value::Boolean(false) => {}
            toml::Value::Array(items) if items.is_empty() => {
                return Err(invalid(format!(
                    "`{key}`: an empty list (leave the key out)"
                )));
            }
            toml::Value::Array(items) => {
                let parts = items.iter().map(scalar).collect::<Result<Vec<_>, _>>()?;
                out.push((flag, Some(parts.join(","))));
            }
            v => out.push((flag, Some(scalar(v)?))),
        }
    }
    Ok(out)
}
