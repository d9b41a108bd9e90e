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

/// The arguments `--config <manifest>[#record]` expands to for `sub`, parsed.
fn from_manifest(sub: &[&str], spec: &str) -> crate::Cli {
    let mut args = vec!["aeronav"];
    args.extend_from_slice(sub);
    args.extend(["--config", spec]);
    let expanded = expand(os(&args)).unwrap_or_else(|e| panic!("{spec}: {e}"));
    crate::Cli::try_parse_from(expanded).unwrap_or_else(|e| panic!("{spec}: {e}"))
}

/// CLI-005: a run record (`run_record`, what training, calibration and `paper` write into a
/// manifest) read back by `--config FILE.json[#key.path]` gives the arguments typed, switches,
/// lists and negative numbers included; a record of another subcommand, a missing record and a
/// record without a config are errors naming the record.
#[test]
fn cli_005_a_manifest_run_record_reads_back_as_the_command_line() {
    use aeronav::config_file::run_record;
    let train = [
        "aeronav",
        "train",
        "--method",
        "ta-ppo",
        "--obs-norm",
        "--kl-to-start",
        "1",
        "--seeds",
        "1,2",
        "--timesteps=10240",
        "--out",
        "/tmp/x",
        "--bc-near-goal-weight=-3",
        "--bc-near-goal-m",
        "1.5",
    ];
    let calibrate = [
        "aeronav",
        "calibrate",
        "--method",
        "ta-ppo-no-lstm",
        "--episodes",
        "9",
    ];
    let manifest = serde_json::json!({
        "run": run_record(&os(&train)),
        "calibration": { "run": run_record(&os(&calibrate)) },
        "evaluation": { "note": "no run here" },
    });
    assert_eq!(manifest["run"]["subcommand"], "train");
    assert_eq!(manifest["run"]["config"]["obs-norm"], true);
    assert_eq!(manifest["run"]["config"]["bc-near-goal-weight"], "-3");
    let p = file("m.manifest.json", &manifest.to_string());
    let path = p.to_str().expect("utf-8");
    let typed = |args: &[&str]| crate::Cli::try_parse_from(os(args)).expect("typed flags parse");
    assert_eq!(
        format!("{:?}", from_manifest(&["train"], path).command),
        format!("{:?}", typed(&train).command)
    );
    let cal = format!("{path}#calibration.run");
    assert_eq!(
        format!("{:?}", from_manifest(&["calibrate"], &cal).command),
        format!("{:?}", typed(&calibrate).command)
    );
    // The command line still overrides the record.
    let over =
        expand(os(&["aeronav", "train", "--config", path, "--seeds", "7"])).expect("expands");
    match crate::Cli::try_parse_from(over).expect("parses").command {
        crate::Command::Train(a) => assert_eq!(a.seeds, vec![7]),
        other => panic!("{other:?}"),
    }
    let err = |args: &[&str]| expand(os(args)).expect_err("refused").to_string();
    let wrong = err(&["aeronav", "calibrate", "--config", path]);
    assert!(
        wrong.contains("`aeronav train`, not of `aeronav calibrate`"),
        "{wrong}"
    );
    let missing = err(&[
        "aeronav",
        "train",
        "--config",
        &format!("{path}#nothing.run"),
    ]);
    assert!(missing.contains("no run record `nothing.run`"), "{missing}");
    let empty = err(&[
        "aeronav",
        "paper",
        "--config",
        &format!("{path}#evaluation"),
    ]);
    assert!(empty.contains("evaluation"), "{empty}");
}

/// CLI-005: every shipped manifest's records parse as the command that made its file: the
/// training run names the manifest's method, timesteps and shipped seed (and, for PPO, its KL
/// anchor and input normalization); the calibration run names the method; the evaluation run
/// the page's episodes and first seed.
#[test]
fn cli_005_shipped_manifests_parse_from_their_run_records() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/weights");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).expect("the shipped weights") {
        let p = entry.expect("entry").path();
        let Some(name) = p.to_str().filter(|n| n.ends_with(".manifest.json")) else {
            continue;
        };
        seen += 1;
        let m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&p).expect("read")).expect("JSON");
        assert!(m.get("command").is_none(), "{name}: the run is a record");
        let method = m["method"].as_str().expect("method");
        let shipped_seed = m["shipped_seed"].as_u64().expect("shipped seed");
        let timesteps = m["timesteps"].as_u64().expect("timesteps");
        let sub = m["run"]["subcommand"].as_str().expect("a run record");
        match from_manifest(&[sub], name).command {
            crate::Command::Train(a) => {
                // ta-ppo-no-fdrm is written by the ta-ppo run itself.
                let trained = if m.get("derived_from").is_some() {
                    "ta-ppo"
                } else {
                    method
                };
                assert_eq!(a.method.as_deref(), Some(trained), "{name}");
                assert_eq!(a.timesteps, timesteps, "{name}");
                assert!(a.seeds.contains(&shipped_seed), "{name}");
                assert_eq!(a.kl_to_start, m["ppo"]["kl_to_start"].as_f64(), "{name}");
                assert_eq!(a.obs_norm, !m["config"]["obs_norm"].is_null(), "{name}");
            }
            crate::Command::TrainSac(a) => {
                assert_eq!(method, "sac-cnn");
                assert_eq!(a.timesteps, timesteps, "{name}");
                assert!(a.seeds.contains(&shipped_seed), "{name}");
            }
            other => panic!("{name}: {other:?}"),
        }
        if m["calibration"].is_object() {
            match from_manifest(&["calibrate"], &format!("{name}#calibration.run")).command {
                crate::Command::Calibrate(a) => assert_eq!(a.method, method, "{name}"),
                other => panic!("{name}: {other:?}"),
            }
        }
        match from_manifest(&["paper"], &format!("{name}#evaluation.run")).command {
            crate::Command::Paper(a) => {
                assert_eq!(
                    Some(a.episodes as u64),
                    m["evaluation"]["episodes"].as_u64()
                );
                assert_eq!(Some(a.seed), m["evaluation"]["first_seed"].as_u64());
            }
            other => panic!("{name}: {other:?}"),
        }
    }
    assert_eq!(seen, 7, "every shipped manifest");
}
