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
//! The file's flags take the place of `--config FILE` (after the subcommand) on the command line,
//! each as one `--flag=value` argument. A flag also given on the command line keeps the command
//! line's value, wherever it stands, so a file is a set of defaults that a run can override. The
//! flags are then parsed as if typed, so an unknown key is clap's own error and every check of
//! the flags applies to the file.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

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
        for (flag, value) in flags(&path)? {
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
/// for a switch.
fn flags(path: &Path) -> Result<Vec<(String, Option<String>)>, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    flags_of(&text, path)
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
    let mut out: Vec<(String, Option<String>)> = Vec::with_capacity(table.len());
    for (key, value) in &table {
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
