//! CLI-001's tests: a config file's flags parsed by the command line itself (`Cli`), so they live
//! beside it rather than with the library's reader (src/config_file.rs).

use std::ffi::OsString;
use std::path::PathBuf;

use aeronav::config_file::{expand, ConfigError};
use clap::Parser;

fn os(args: &[&str]) -> Vec<OsString> {
    args.iter().map(OsString::from).collect()
}

fn file(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("aeronav-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let p = dir.join(name);
    std::fs::write(&p, text).expect("config written");
    p
}

/// CLI-001: a config file's keys become the subcommand's flags in place of `--config`
/// (lists comma-joined, true switches on, false left off, `_` read as `-`), a flag given on
/// the command line keeps its value, and the parsed arguments equal those of the same flags
/// typed.
#[test]
fn cli_001_config_file_keys_are_the_flags_and_the_command_line_overrides() {
    let p = file(
        "sil.toml",
        "episodes = 100\nmethods = [\"mpc\", \"ta-ppo\"]\nsequential = true\nfault_type = \"bias\"\nseed = 500000\nmax-steps = 40\n",
    );
    let path = p.to_str().expect("utf-8 path");
    let expanded =
        expand(os(&["aeronav", "sil", "--config", path, "--seed", "7"])).expect("expands");
    assert_eq!(
        expanded,
        os(&[
            "aeronav",
            "sil",
            "--episodes=100",
            "--fault-type=bias",
            "--max-steps=40",
            "--methods=mpc,ta-ppo",
            "--sequential",
            "--seed",
            "7"
        ])
    );
    let typed = crate::Cli::try_parse_from(os(&[
        "aeronav",
        "sil",
        "--episodes",
        "100",
        "--methods",
        "mpc,ta-ppo",
        "--sequential",
        "--fault-type",
        "bias",
        "--seed",
        "7",
        "--max-steps",
        "40",
    ]))
    .expect("typed flags parse");
    let from_file = crate::Cli::try_parse_from(expanded).expect("file flags parse");
    assert_eq!(
        format!("{:?}", from_file.command),
        format!("{:?}", typed.command)
    );
    // `--config=FILE` is read the same; a false switch is left off.
    let q = file("off.toml", "sequential = false\nepisodes = 3\n");
    let eq = format!("--config={}", q.to_str().expect("utf-8 path"));
    assert_eq!(
        expand(os(&["aeronav", "sil", &eq])).expect("expands"),
        os(&["aeronav", "sil", "--episodes=3"])
    );
    // A value that starts with `-` stays the flag's value.
    let neg = file("neg.toml", "out = \"-report\"\n");
    let args = expand(os(&[
        "aeronav",
        "sil",
        "--config",
        neg.to_str().unwrap_or(""),
    ]))
    .expect("expands");
    assert_eq!(args, os(&["aeronav", "sil", "--out=-report"]));
    assert!(crate::Cli::try_parse_from(args).is_ok());
}

/// CLI-001: a missing file, a file that is not TOML, a table value, an empty list, a key that
/// is no flag name or spells one twice, a `config` key, and a dangling, repeated or
/// misplaced `--config` are errors naming the file or the key; an unknown key is clap's
/// error for that flag.
#[test]
fn cli_001_bad_config_files_are_errors_that_name_what_is_wrong() {
    let missing = std::env::temp_dir().join("aeronav-no-such-config.toml");
    let e = expand(os(&[
        "aeronav",
        "sil",
        "--config",
        missing.to_str().unwrap_or(""),
    ]));
    assert!(matches!(e, Err(ConfigError::Io { .. })), "{e:?}");
    let bad = file("bad.toml", "episodes = \n");
    let e = expand(os(&[
        "aeronav",
        "sil",
        "--config",
        bad.to_str().unwrap_or(""),
    ]));
    assert!(matches!(e, Err(ConfigError::Invalid { .. })), "{e:?}");
    let nested = file("nested.toml", "[stack]\nseed = 1\n");
    let e = expand(os(&[
        "aeronav",
        "sil",
        "--config",
        nested.to_str().unwrap_or(""),
    ]))
    .expect_err("a table has no flag form");
    assert!(e.to_string().contains("`stack`"), "{e}");
    assert!(matches!(
        expand(os(&["aeronav", "sil", "--config"])),
        Err(ConfigError::MissingPath)
    ));
    let twice = os(&["aeronav", "sil", "--config", "a.toml", "--config=b.toml"]);
    assert!(matches!(expand(twice), Err(ConfigError::Repeated)));
    let early = os(&["aeronav", "--config", "a.toml", "sil"]);
    assert!(matches!(expand(early), Err(ConfigError::BeforeSubcommand)));
    for (name, text, what) in [
        ("key.toml", "\"a=b\" = 1\n", "`a=b`"),
        ("self.toml", "config = \"x.toml\"\n", "another one"),
        ("dup.toml", "obs_norm = true\nobs-norm = true\n", "twice"),
        ("empty.toml", "methods = []\n", "empty list"),
    ] {
        let f = file(name, text);
        let e = expand(os(&[
            "aeronav",
            "sil",
            "--config",
            f.to_str().unwrap_or(""),
        ]))
        .expect_err(name);
        assert!(e.to_string().contains(what), "{name}: {e}");
    }
    let unknown = file("unknown.toml", "episods = 3\n");
    let args = expand(os(&[
        "aeronav",
        "sil",
        "--config",
        unknown.to_str().unwrap_or(""),
    ]))
    .expect("expands");
    let err = crate::Cli::try_parse_from(args).expect_err("an unknown flag is refused");
    assert!(err.to_string().contains("--episods"), "{err}");
}

/// CLI-003: one vocabulary for the two presets: `--sensors train|paper` on the flying commands
/// and `--network small|paper` on `train`, each also read from its old spelling `--preset` (and
/// the config key `preset`) so older commands and files still run.
#[test]
fn cli_003_sensors_and_network_name_the_presets() {
    let parse = |args: &[&str]| crate::Cli::try_parse_from(os(args)).expect("parses");
    for flag in ["--sensors", "--preset"] {
        match parse(&["aeronav", "sil", flag, "paper"]).command {
            crate::Command::Sil(a) => assert_eq!(a.sensors, "paper", "{flag}"),
            other => panic!("{other:?}"),
        }
        match parse(&["aeronav", "calibrate", "--method", "ta-ppo", flag, "paper"]).command {
            crate::Command::Calibrate(a) => assert_eq!(a.sensors, "paper", "{flag}"),
            other => panic!("{other:?}"),
        }
    }
    for flag in ["--network", "--preset"] {
        match parse(&["aeronav", "train", "--method", "ta-ppo", flag, "paper"]).command {
            crate::Command::Train(a) => assert_eq!(a.network, "paper", "{flag}"),
            other => panic!("{other:?}"),
        }
    }
    let p = file("sensors.toml", "preset = \"paper\"\n");
    let expanded = expand(os(&[
        "aeronav",
        "sil",
        "--config",
        p.to_str().expect("utf-8"),
    ]))
    .expect("expands");
    match crate::Cli::try_parse_from(expanded)
        .expect("parses")
        .command
    {
        crate::Command::Sil(a) => assert_eq!(a.sensors, "paper"),
        other => panic!("{other:?}"),
    }
}
