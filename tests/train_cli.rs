//! `aeronav train` end to end on the plant: a run stopped after one PPO
//! iteration and resumed equals the straight run, and its manifest still says what its
//! imitation phase did. Tiny budget: a 200-decision teacher episode, one BC epoch, one DAgger
//! episode, two PPO iterations.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aeronav-train-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

fn run(args: &[impl AsRef<OsStr>]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_aeronav"))
        .args(args)
        .output()
        .expect("aeronav runs")
}

fn aeronav(args: &[impl AsRef<OsStr>]) {
    let out = run(args);
    assert!(
        out.status.success(),
        "aeronav {:?}: {}\n{}",
        args.iter().map(|a| a.as_ref()).collect::<Vec<_>>(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The tiny imitation budget from the teacher file `teacher`.
fn imitation(teacher: &Path) -> [&str; 10] {
    [
        "--teacher",
        teacher.to_str().expect("utf-8 path"),
        "--bc-epochs",
        "1",
        "--dagger-rounds",
        "1",
        "--dagger-episodes",
        "1",
        "--dagger-epochs",
        "1",
    ]
}

/// The tiny budget from the teacher file `teacher`.
fn train(teacher: &Path, dir: &Path, extra: &[&str]) {
    train_ppo(dir, &[&imitation(teacher)[..], extra].concat());
}

/// Two PPO iterations, with the imitation given in `extra`.
fn train_ppo(dir: &Path, extra: &[&str]) {
    aeronav(&ppo_args(dir, extra));
}

/// `aeronav train`'s arguments for two PPO iterations into `dir`, then `extra`.
fn ppo_args(dir: &Path, extra: &[&str]) -> Vec<String> {
    let (out, runs) = (dir.join("out"), dir.join("runs"));
    let mut args: Vec<String> = [
        "train",
        "--method",
        "ta-ppo",
        "--timesteps",
        "512",
        "--seeds",
        "1",
    ]
    .map(String::from)
    .into();
    for (flag, path) in [("--out", &out), ("--runs", &runs)] {
        args.push(flag.into());
        args.push(path.to_str().expect("utf-8 path").into());
    }
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

fn manifest(dir: &Path) -> serde_json::Value {
    let p = dir.join("out/ta-ppo.manifest.json");
    serde_json::from_str(&std::fs::read_to_string(&p).expect("manifest")).expect("json")
}

/// TRN-036: `aeronav train --stop-after 1`, then the same command again, gives the straight
/// run's weights bit for bit (the plant's episodes in progress replayed from the checkpoint), and
/// the resumed manifest keeps the imitation phase's DAgger log and sample count (from
/// `imitation.json` in the run folder) and names the resumed seed; a resume with other PPO
/// flags is refused and leaves the checkpoint as it was.
///
/// TRN-042 (the same runs, to fly the plant once): with `--select-episodes` both candidates, the
/// seed's final weights and its PPO start, fly the selection episodes; the one the manifest
/// names is the file that ships, and the straight and resumed runs select alike.
#[test]
fn trn_036_resumed_training_equals_the_straight_run_and_keeps_its_imitation_record() {
    let d = tmp("resume");
    let teacher = d.join("teacher.json");
    aeronav(&[
        "train",
        "teacher",
        "--episodes",
        "1",
        "--max-steps",
        "200",
        "--out",
        teacher.to_str().expect("utf-8 path"),
    ]);
    let (straight, resumed) = (d.join("straight"), d.join("resumed"));
    let select = ["--select-episodes", "2"];
    train(&teacher, &straight, &select);
    train(
        &teacher,
        &resumed,
        &["--stop-after", "1", "--select-episodes", "2"],
    );
    assert!(
        !resumed.join("out/ta-ppo.safetensors").exists(),
        "stopped before shipping"
    );
    assert!(resumed.join("runs/ta-ppo-seed1/imitation.json").is_file());
    // A resume whose PPO flags differ from the checkpoint's is refused and changes nothing.
    let state = resumed.join("runs/ta-ppo-seed1/checkpoint/state.json");
    let before = std::fs::read(&state).expect("checkpoint state");
    let other = [&imitation(&teacher)[..], &["--ppo-lr", "0.001"], &select].concat();
    let refused = run(&ppo_args(&resumed, &other));
    assert!(!refused.status.success());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        err.contains("the checkpoint's PPO settings differ"),
        "{err}"
    );
    assert_eq!(std::fs::read(&state).expect("checkpoint state"), before);
    train(&teacher, &resumed, &select);

    let bytes = |p: PathBuf| std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let run_file = |dir: &Path, f: &str| dir.join("runs/ta-ppo-seed1").join(f);
    assert!(
        bytes(run_file(&straight, "final.safetensors"))
            == bytes(run_file(&resumed, "final.safetensors")),
        "the resumed run's weights differ from the straight run's"
    );
    let (a, b) = (manifest(&straight), manifest(&resumed));
    // TRN-042: both candidates flew; the named one ships.
    let sel = &a["selection"];
    assert_eq!(sel["episodes"], 2);
    let stages: Vec<_> = sel["candidates"]
        .as_array()
        .expect("candidates")
        .iter()
        .map(|c| (c["seed"].as_u64(), c["stage"].as_str().map(str::to_owned)))
        .collect();
    assert_eq!(
        stages,
        [
            (Some(1), Some("final".into())),
            (Some(1), Some("ppo-start".into()))
        ]
    );
    for c in sel["candidates"].as_array().expect("candidates") {
        assert!(c["successes"].as_u64() <= Some(2), "{c}");
    }
    assert_eq!(a["selection"], b["selection"]);
    assert_eq!(a["shipped_stage"], b["shipped_stage"]);
    let shipped_file = match a["shipped_stage"].as_str() {
        Some("final") => "final.safetensors",
        Some("ppo-start") => "imitation.safetensors",
        other => panic!("shipped_stage {other:?}"),
    };
    assert!(
        bytes(straight.join("out/ta-ppo.safetensors")) == bytes(run_file(&straight, shipped_file)),
        "the shipped weights are not the selected candidate's"
    );
    assert_eq!(a["dagger_rounds_log"].as_array().map(Vec::len), Some(1));
    assert_eq!(a["dagger_rounds_log"], b["dagger_rounds_log"]);
    assert_eq!(a["bc_samples"], b["bc_samples"]);
    assert!(
        a["bc_samples"].as_u64() > Some(0)
            && a["bc_samples"] == a["dagger_rounds_log"][0]["samples"],
        "the sample count is the last cloning's"
    );
    assert_eq!(a["final_mean_reward_20"], b["final_mean_reward_20"]);
    assert_eq!(a["resumed_seeds"], serde_json::json!([]));
    assert_eq!(b["resumed_seeds"], serde_json::json!([1]));
    // The resumed call did no imitation; its manifest still has the phase's wall time.
    for m in [&a, &b] {
        assert!(
            m["imitation_wall_s"].as_f64() > Some(0.0),
            "{}",
            m["imitation_wall_s"]
        );
    }
    // TRN-042: a run folder from before the PPO start was kept gets it rebuilt on resume, the
    // same bits a fresh `--imitation-from` run writes.
    let adopted = d.join("adopted");
    let start = run_file(&straight, "imitation.safetensors");
    let from = ["--imitation-from", start.to_str().expect("utf-8 path")];
    train_ppo(&adopted, &[&from[..], &["--stop-after", "1"]].concat());
    let kept = run_file(&adopted, "imitation.safetensors");
    let fresh = bytes(kept.clone());
    std::fs::remove_file(&kept).expect("remove the PPO start");
    train_ppo(&adopted, &from);
    assert!(bytes(kept) == fresh, "the rebuilt PPO start differs");
    // A run with a teacher names its DAgger; one from `--imitation-from` alone has none to
    // name (no teacher approach that no round used).
    assert_eq!(a["dagger"]["rounds"], 1);
    assert_eq!(manifest(&adopted)["dagger"], serde_json::Value::Null);
    std::fs::remove_dir_all(&d).ok();
}

/// TRN-081: `--asymmetric-critic` with `--select-episodes` is refused before any training,
/// naming the reason (such a file does not fly, MOD-037), and writes nothing.
#[test]
fn trn_081_asymmetric_critic_with_selection_is_refused_before_training() {
    let dir = tmp("asym-select");
    let (out, runs) = (dir.join("out"), dir.join("runs"));
    let result = run(&ppo_args(
        &dir,
        &["--asymmetric-critic", "--select-episodes", "4"],
    ));
    assert!(!result.status.success());
    let err = String::from_utf8_lossy(&result.stderr);
    assert!(
        err.contains("--asymmetric-critic with --select-episodes"),
        "{err}"
    );
    assert!(!runs.exists() && !out.exists(), "a refused run wrote files");
    let _ = std::fs::remove_dir_all(&dir);
}

/// TRN-085: `--kl-weights` of another length than the action is refused before any training,
/// and writes nothing.
#[test]
fn trn_085_kl_weights_of_another_length_are_refused_before_training() {
    let dir = tmp("kl-weights");
    let result = run(&ppo_args(
        &dir,
        &["--kl-to-start", "1", "--kl-weights", "1,1"],
    ));
    assert!(!result.status.success());
    let err = String::from_utf8_lossy(&result.stderr);
    assert!(err.contains("--kl-weights has 2 values for 6"), "{err}");
    assert!(!dir.join("runs").exists() && !dir.join("out").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
