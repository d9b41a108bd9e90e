//! `aeronav replay` from the command line: the file it names, and a non-zero exit with the
//! reason when the episode cannot fly.

use std::process::Command;

#[test]
fn cli_004_replay_writes_the_named_file_or_exits_non_zero_with_the_reason() {
    let dir = std::env::temp_dir().join(format!("aeronav-replay-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = dir.join("nested").join("mpc.mcap");
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_aeronav"))
            .arg("replay")
            .args(args)
            .output()
            .expect("the binary runs")
    };
    let ok = run(&[
        "--method",
        "mpc",
        "--seed",
        "3",
        "--max-steps",
        "20",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let stdout = String::from_utf8_lossy(&ok.stdout);
    assert!(stdout.contains("mpc: 20 cycles"), "{stdout}");
    let bytes = std::fs::read(&out).expect("the named file, its folder made");
    assert!(bytes.starts_with(b"\x89MCAP0\r\n"), "MCAP's magic");

    let empty = dir.join("no-weights");
    std::fs::create_dir_all(&empty).expect("dir");
    let missing = run(&[
        "--method",
        "ta-ppo",
        "--weights",
        empty.to_str().unwrap(),
        "--out",
        dir.join("x.mcap").to_str().unwrap(),
    ]);
    assert!(!missing.status.success());
    let stderr = String::from_utf8_lossy(&missing.stderr);
    assert!(stderr.contains("aeronav train"), "{stderr}");
    assert!(!dir.join("x.mcap").exists());
    let unknown = run(&["--method", "no-such-method"]);
    assert!(!unknown.status.success());
    let _ = std::fs::remove_dir_all(&dir);
}
