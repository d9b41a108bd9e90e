//! `aeronav train-sac` end to end on the plant with DAgger and `--select-episodes`. Tiny budget: 200 teacher steps, 5 BC steps, one 100-decision DAgger
//! flight, 64 online steps, one selection episode per candidate.

use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aeronav-sac-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

/// The tiny budget into `dir`, `timesteps` online steps, `extra` flags after.
fn train_sac(dir: &Path, timesteps: &str, extra: &[&str]) {
    let (out, ck) = (dir.join("out"), dir.join("ck"));
    let mut args = vec![
        "train-sac",
        "--seeds",
        "1",
        "--teacher-samples",
        "200",
        "--bc-updates",
        "5",
        "--bc-loss",
        "standardized-mse",
        "--dagger-rounds",
        "1",
        "--dagger-episodes",
        "1",
        "--dagger-max-steps",
        "100",
        "--critic-warmup",
        "2",
        "--timesteps",
        timesteps,
        "--replay-capacity",
        "264",
        "--update-every",
        "32",
        "--updates-per-round",
        "1",
        "--batch",
        "16",
        "--checkpoint-every",
        "32",
        "--select-episodes",
        "1",
        "--out",
        out.to_str().expect("utf-8 path"),
        "--checkpoints",
        ck.to_str().expect("utf-8 path"),
    ];
    args.extend_from_slice(extra);
    let o = Command::new(env!("CARGO_BIN_EXE_aeronav"))
        .args(&args)
        .output()
        .expect("aeronav runs");
    assert!(
        o.status.success(),
        "aeronav {}: {}\n{}",
        args.join(" "),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

fn bytes(p: PathBuf) -> Vec<u8> {
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// TRN-064: the DAgger round and the selection land in the manifest (the sample count is the
/// teacher's steps plus the round's labels; both candidates, the final weights and the SAC
/// start, flew; the one named ships). A run to online step 0 (the DAgger clone alone) resumed
/// with more `--timesteps` gives the straight run's weights and SAC start bit for bit.
#[test]
fn trn_064_train_sac_with_dagger_selects_by_flights_and_extends_a_finished_run() {
    let d = tmp("dagger");
    let (straight, extended) = (d.join("straight"), d.join("extended"));
    train_sac(&straight, "64", &[]);
    train_sac(&extended, "0", &[]);
    assert!(extended
        .join("ck/sac-cnn-seed1.sac-start.safetensors")
        .is_file());
    train_sac(&extended, "64", &["--resume"]);

    for f in [
        "sac-cnn-seed1.safetensors",
        "sac-cnn-seed1.sac-start.safetensors",
    ] {
        assert!(
            bytes(straight.join("ck").join(f)) == bytes(extended.join("ck").join(f)),
            "{f} differs between the straight and the extended run"
        );
    }
    let m: serde_json::Value =
        serde_json::from_slice(&bytes(straight.join("out/sac-cnn.manifest.json")))
            .expect("manifest json");
    let rounds = m["per_seed"][0]["dagger_rounds"]
        .as_array()
        .expect("rounds");
    assert_eq!(rounds.len(), 1);
    // 100 decisions, every 4th labelled (unless the flight ended early).
    let labels = rounds[0]["labels"].as_u64().expect("labels");
    assert!((1..=25).contains(&labels), "{labels}");
    assert_eq!(m["bc_samples"].as_u64(), Some(200 + labels));
    assert_eq!(m["config"]["run"]["bc_loss"], "standardized-mse");
    assert_eq!(m["config"]["run"]["dagger"]["rounds"], 1);
    let stages: Vec<_> = m["selection"]["candidates"]
        .as_array()
        .expect("candidates")
        .iter()
        .map(|c| c["stage"].as_str().map(str::to_owned))
        .collect();
    assert_eq!(stages, [Some("final".into()), Some("sac-start".into())]);
    let shipped = match m["shipped_stage"].as_str() {
        Some("final") => "sac-cnn-seed1.safetensors",
        Some("sac-start") => "sac-cnn-seed1.sac-start.safetensors",
        other => panic!("shipped_stage {other:?}"),
    };
    assert!(
        bytes(straight.join("out/sac-cnn.safetensors")) == bytes(straight.join("ck").join(shipped)),
        "the shipped weights are not the selected candidate's"
    );
    std::fs::remove_dir_all(&d).ok();
}

fn tensors(p: &Path) -> std::collections::HashMap<String, Vec<u32>> {
    models::candle_core::safetensors::load(p, &models::candle_core::Device::Cpu)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .into_iter()
        .map(|(k, t)| {
            let v = t
                .flatten_all()
                .and_then(|t| t.to_vec1::<f32>())
                .expect("f32");
            (k, v.iter().map(|x| x.to_bits()).collect())
        })
        .collect()
}

fn same_under(
    a: &std::collections::HashMap<String, Vec<u32>>,
    b: &std::collections::HashMap<String, Vec<u32>>,
    prefix: &str,
) -> bool {
    let keys: Vec<_> = a.keys().filter(|k| k.starts_with(prefix)).collect();
    !keys.is_empty() && keys.iter().all(|k| a.get(*k) == b.get(*k))
}

/// TRN-089 (with TRN-087/088 on the plant): `--sac-from` starts from the shipped networks and
/// clones nothing: the teacher's steps only fill the buffer (the manifest counts them alone),
/// the SAC start keeps the file's encoder and actor bit for bit, and the online updates, read
/// from the feature cache with half of each minibatch the teacher's, move the actor and
/// leave the frozen encoder as it was.
#[test]
fn trn_089_train_sac_from_given_networks_clones_nothing_and_trains_on_cached_features() {
    let d = tmp("from");
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/weights/sac-cnn.safetensors");
    let (out, ck) = (d.join("out"), d.join("ck"));
    let args = [
        "train-sac",
        "--seeds",
        "1",
        "--teacher-samples",
        "200",
        "--sac-from",
        source.to_str().expect("utf-8 path"),
        "--frozen-encoder",
        "--cache-features",
        "--teacher-fraction",
        "0.5",
        "--actor-bc",
        "2.5",
        "--critic-warmup",
        "4",
        "--timesteps",
        "64",
        "--update-every",
        "8",
        "--updates-per-round",
        "4",
        "--batch",
        "16",
        "--checkpoint-every",
        "32",
        "--out",
        out.to_str().expect("utf-8 path"),
        "--checkpoints",
        ck.to_str().expect("utf-8 path"),
    ];
    let o = Command::new(env!("CARGO_BIN_EXE_aeronav"))
        .args(args)
        .output()
        .expect("aeronav runs");
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let m: serde_json::Value =
        serde_json::from_slice(&bytes(out.join("sac-cnn.manifest.json"))).expect("manifest json");
    assert_eq!(m["bc_samples"].as_u64(), Some(200));
    assert_eq!(m["config"]["run"]["bc_updates"], 0);
    assert_eq!(m["config"]["run"]["cache_features"], true);
    assert_eq!(m["config"]["run"]["teacher_fraction"], 0.5);
    assert_eq!(
        m["config"]["run"]["start_from"],
        source.to_str().expect("utf-8 path")
    );
    let given = tensors(&source);
    let start = tensors(&ck.join("sac-cnn-seed1.sac-start.safetensors"));
    let fin = tensors(&ck.join("sac-cnn-seed1.safetensors"));
    assert!(
        same_under(&given, &start, "cnn."),
        "the start's encoder is the file's"
    );
    assert!(
        same_under(&given, &start, "sac.actor."),
        "the start's actor is the file's"
    );
    assert!(
        same_under(&given, &fin, "cnn."),
        "the frozen encoder did not move"
    );
    assert!(
        !same_under(&start, &fin, "sac.actor."),
        "the online updates moved the actor"
    );

    // Cloning flags beside it are refused by the command line.
    let o = Command::new(env!("CARGO_BIN_EXE_aeronav"))
        .args([
            "train-sac",
            "--sac-from",
            "x.safetensors",
            "--dagger-rounds",
            "2",
        ])
        .output()
        .expect("aeronav runs");
    assert!(!o.status.success());
    std::fs::remove_dir_all(&d).ok();
}
