//! Sharded campaigns and `aeronav merge`: SIL-030 onwards. Episodes are 3 s of
//! simulated time with the fault early, so every metric has something to count.

use std::fs;
use std::path::{Path, PathBuf};

use report::campaign as report;
use sim_harness::sil::metrics::percentile;
use sim_harness::sil::shard::{self, Shard};
use sim_harness::sil::spec::CampaignSpec;
use sim_harness::sil::{record, run_campaign, CampaignResult, SilError};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aeronav-shard-{}-{name}", std::process::id()));
    let _ = fs::remove_dir_all(&d);
    d
}

fn spec(episodes: usize, seed: u64) -> CampaignSpec {
    CampaignSpec {
        methods: vec!["mpc".into(), "mpc-fdir".into(), "ta-ppo".into()],
        max_steps: Some(60),
        fault_onset_s: Some((0.5, 2.0)),
        fault_duration_s: Some((0.5, 1.0)),
        ..CampaignSpec::new(episodes, seed)
    }
}

/// Replaces the latency columns (measured, so never reproducible) of the summary files.
fn mask_latency(name: &str, text: &str) -> String {
    text.lines()
        .map(|l| {
            let mut cols: Vec<&str> = if name.ends_with(".csv") {
                l.split(',').collect()
            } else {
                l.split('|').collect()
            };
            let n = cols.len();
            if name == "summary.csv" && n >= 3 {
                // latency_p50_ms, latency_p99_ms, then decisions (deterministic).
                cols[n - 3] = "*";
                cols[n - 2] = "*";
            } else if name == "summary.md" && l.starts_with("| ") && n >= 3 {
                cols[n - 2] = " * ";
            }
            cols.join(if name.ends_with(".csv") { "," } else { "|" })
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = fs::read_dir(dir)
        .expect("report folder")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// SIL-030: `k/n` parses only with 0 ≤ k < n and n ≥ 1, with an error naming the problem; the
/// shards' contiguous blocks tile 0..N exactly, without overlap, sizes within one of each other.
#[test]
fn sil_030_shard_k_of_n_validated_and_tiles_the_episodes() {
    assert_eq!(Shard::parse("3/10").ok(), Some(Shard { k: 3, n: 10 }));
    assert_eq!(Shard::parse("0/1").ok(), Some(Shard::WHOLE));
    for (bad, why) in [
        ("2/2", "not below n"),
        ("5/3", "not below n"),
        ("0/0", "at least 1"),
        ("3", "not k/n"),
        ("a/3", "not a non-negative integer"),
        ("-1/3", "not a non-negative integer"),
        ("1/", "not a non-negative integer"),
    ] {
        match Shard::parse(bad) {
            Err(SilError::InvalidParameter { field, reason }) => {
                assert_eq!(field, "shard");
                assert!(reason.contains(why), "`{bad}`: {reason}");
            }
            other => panic!("`{bad}` accepted: {other:?}"),
        }
    }
    for episodes in [1usize, 2, 7, 10, 500, 10_000] {
        for n in 1..=episodes.min(13) {
            let mut next = 0;
            let sizes: Vec<usize> = (0..n)
                .map(|k| {
                    let r = Shard { k, n }.range(episodes);
                    assert_eq!(r.start, next, "contiguous, no gap or overlap");
                    next = r.end;
                    r.len()
                })
                .collect();
            assert_eq!(next, episodes, "covers every episode");
            let (lo, hi) = (sizes.iter().min(), sizes.iter().max());
            assert!(hi.zip(lo).is_some_and(|(h, l)| h - l <= 1), "{sizes:?}");
        }
    }
    // More shards than episodes would leave shards empty: refused before anything flies.
    let err = shard::run_shard(
        &spec(2, 1),
        &tmp("w0"),
        false,
        1,
        Shard { k: 0, n: 3 },
        &tmp("s0"),
        &|_| {},
    );
    assert!(matches!(
        err,
        Err(SilError::InvalidParameter { field: "shard", .. })
    ));
}

fn run_shards(spec: &CampaignSpec, weights: &Path, n: usize, tag: &str) -> Vec<PathBuf> {
    (0..n)
        .map(|k| {
            let d = tmp(&format!("{tag}-{k}"));
            shard::run_shard(spec, weights, true, 2, Shard { k, n }, &d, &|_| {})
                .expect("shard flies");
            d
        })
        .collect()
}

/// SIL-031: three shards of a 5-episode campaign (mpc, mpc-fdir, and ta-ppo without weights)
/// merge into exactly the report the unsharded run writes: every CSV, the markdown table and
/// both figures byte-identical, except the measured decision-latency columns; those are
/// recomputed from the merged per-cycle latencies (equal to the percentiles over every stored
/// decision, and the whole merged report equals the report of the shards' in-memory results).
#[test]
fn sil_031_merged_shards_equal_the_unsharded_report() {
    let weights = tmp("weights");
    let spec = spec(5, 40);
    let cfg = spec.config(&weights, true).expect("valid spec");
    let whole = run_campaign(&cfg, &|_| {}).expect("unsharded run");
    let a = tmp("report-whole");
    report::write_report(&whole, &a, 2, report::TelemetryFormat::Parquet).expect("report");

    let dirs = run_shards(&spec, &weights, 3, "s");
    let merged = shard::merge(&dirs, None).expect("merge");
    assert_eq!(merged.threads, 2);
    let b = tmp("report-merged");
    report::write_report(
        &merged.result,
        &b,
        merged.threads,
        report::TelemetryFormat::Parquet,
    )
    .expect("merged report");

    assert_eq!(files(&a), files(&b));
    assert!(files(&a).contains(&"trajectory_mpc-fdir.png".to_string()));
    for name in files(&a) {
        let (x, y) = (
            fs::read(a.join(&name)).expect("a"),
            fs::read(b.join(&name)).expect("b"),
        );
        if name == "summary.md" || name == "summary.csv" {
            let (x, y) = (String::from_utf8_lossy(&x), String::from_utf8_lossy(&y));
            assert_eq!(mask_latency(&name, &x), mask_latency(&name, &y), "{name}");
            assert!(x.contains("`ta-ppo` skipped") || name == "summary.csv");
        } else {
            assert!(x == y, "{name} differs");
        }
    }

    // The merged percentiles are those of every stored decision of every shard.
    for (mi, name) in [(0usize, "mpc"), (1, "mpc-fdir")] {
        let mut lat: Vec<f32> = Vec::new();
        for (k, d) in dirs.iter().enumerate() {
            for i in (Shard { k, n: 3 }).range(5) {
                let ep = record::read(&d.join("episodes").join(name), 40 + i as u64)
                    .expect("readable")
                    .expect("stored");
                lat.extend(ep.episode.latency_us);
            }
        }
        lat.sort_by(f32::total_cmp);
        let run = merged.result.methods[mi].status.as_ref().expect("flew");
        assert_eq!(run.summary.decisions, lat.len());
        assert_eq!(run.summary.latency_p50_ms, percentile(&lat, 0.5) / 1000.0);
        assert_eq!(run.summary.latency_p99_ms, percentile(&lat, 0.99) / 1000.0);
    }

    // Reading the shards back loses nothing: the shards' own results, concatenated, give the
    // merged report byte for byte, latency included.
    let parts: Vec<CampaignResult> = (0..3)
        .map(|k| {
            sim_harness::sil::campaign::run_campaign_part(
                &cfg,
                Shard { k, n: 3 }.range(5),
                Some(&dirs[k].join("episodes")),
                &|_| {},
            )
            .expect("resumed from disk")
        })
        .collect();
    let mut joined = parts[0].clone();
    for (mi, m) in joined.methods.iter_mut().enumerate() {
        if let Ok(run) = &mut m.status {
            let eps: Vec<_> = parts
                .iter()
                .flat_map(|p| match &p.methods[mi].status {
                    Ok(r) => r.episodes.clone(),
                    Err(_) => Vec::new(),
                })
                .collect();
            *run = sim_harness::sil::campaign::MethodRun::of(m.method, eps, 0.05);
        }
    }
    let c = tmp("report-joined");
    report::write_report(&joined, &c, 2, report::TelemetryFormat::Parquet).expect("joined report");
    for name in files(&b) {
        assert!(
            fs::read(b.join(&name)).ok() == fs::read(c.join(&name)).ok(),
            "{name}: merged differs from the shards' own results"
        );
    }
    for d in dirs.iter().chain([&a, &b, &c]) {
        let _ = fs::remove_dir_all(d);
    }
}

/// Marks a shard folder's manifest unfinished, as a shard killed mid-run leaves it (written
/// through the shard's own writer, so its digest holds).
fn mark_unfinished(dir: &Path) {
    let mut m = shard::read_manifest(dir).expect("manifest");
    m.complete = false;
    shard::write_manifest(dir, &m).expect("rewritten");
}

fn merge_err(dirs: &[PathBuf]) -> String {
    match shard::merge(dirs, None) {
        Err(SilError::Merge(m)) => m,
        Err(e) => panic!("expected a merge refusal, got {e}"),
        Ok(_) => panic!("merge accepted {dirs:?}"),
    }
}

/// SIL-032: merge refuses shards of another campaign (configuration hash), a shard given twice,
/// a missing shard and an unfinished shard; a shard folder is not reused for another shard.
#[test]
fn sil_032_merge_refuses_foreign_overlapping_missing_and_incomplete_shards() {
    let weights = tmp("weights2");
    let mut one = spec(2, 7);
    one.methods = vec!["mpc".into()];
    let dirs = run_shards(&one, &weights, 2, "r");
    let mut other = one.clone();
    other.seed = 8;
    let foreign = run_shards(&other, &weights, 2, "f");

    let m = merge_err(&[dirs[0].clone(), foreign[1].clone()]);
    assert!(m.contains("different configurations"), "{m}");
    let m = merge_err(&[dirs[0].clone(), dirs[0].clone()]);
    assert!(m.contains("given twice") && m.contains("overlap"), "{m}");
    let m = merge_err(&[dirs[1].clone()]);
    assert!(m.contains("missing shard(s) 0/2"), "{m}");

    // A shard killed mid-run has complete = false in its manifest.
    let p = dirs[1].join("shard.json");
    let text = fs::read_to_string(&p).expect("manifest");
    mark_unfinished(&dirs[1]);
    let m = merge_err(&dirs);
    assert!(m.contains("incomplete"), "{m}");
    fs::write(&p, text).expect("restore");
    // A stored episode missing from a complete shard is named.
    fs::remove_file(dirs[1].join("episodes/mpc/8.json")).expect("remove");
    let m = merge_err(&dirs);
    assert!(m.contains("seed 8") && m.contains("missing"), "{m}");

    let again = shard::run_shard(
        &one,
        &weights,
        false,
        1,
        Shard { k: 1, n: 2 },
        &dirs[0],
        &|_| {},
    );
    assert!(matches!(
        again,
        Err(SilError::InvalidParameter { field: "shard", .. })
    ));
    for d in dirs.iter().chain(&foreign) {
        let _ = fs::remove_dir_all(d);
    }
}

/// SIL-033: a shard folder an interrupted run left behind (some episodes complete, one killed
/// between its CSV and its JSON, a stray temporary file, a damaged record) resumes into the
/// straight run's result:
/// the finished episodes are read back, not flown again (their stored latencies come back
/// unchanged), and the rest are flown.
#[test]
fn sil_033_interrupted_shard_resumes_to_the_straight_result() {
    let weights = tmp("weights3");
    let mut s = spec(4, 90);
    s.methods = vec!["mpc-fdir".into()];
    let straight_dir = tmp("straight");
    let straight = shard::run_shard(&s, &weights, false, 1, Shard::WHOLE, &straight_dir, &|_| {})
        .expect("straight");

    let dir = tmp("killed");
    shard::run_shard(&s, &weights, false, 1, Shard::WHOLE, &dir, &|_| {}).expect("first run");
    let eps = dir.join("episodes/mpc-fdir");
    let kept = record::read(&eps, 90).expect("read").expect("stored");
    // Killed: episode 91 after its CSV, 93 never started, a half-written temporary left over.
    fs::remove_file(eps.join("91.json")).expect("rm");
    fs::remove_file(eps.join("93.json")).expect("rm");
    fs::remove_file(eps.join("93.csv")).expect("rm");
    fs::write(eps.join("92.json.partial"), b"{\"format\":").expect("partial");
    // And episode 92's record was damaged afterwards: unreadable records are flown again.
    fs::write(eps.join("92.json"), b"{\"format\": 3").expect("damage");
    mark_unfinished(&dir);

    let resumed =
        shard::run_shard(&s, &weights, false, 1, Shard::WHOLE, &dir, &|_| {}).expect("resumed");
    let (a, b) = (
        straight.methods[0].status.as_ref().expect("flew"),
        resumed.methods[0].status.as_ref().expect("flew"),
    );
    assert_eq!(a.metrics, b.metrics);
    for (x, y) in a.episodes.iter().zip(&b.episodes) {
        assert!(x.same_flight(y), "seed {}", x.seed);
    }
    assert_eq!(
        b.episodes[0].latency_us, kept.episode.latency_us,
        "read back, not re-flown"
    );
    assert_eq!(
        report::episodes_csv(&straight),
        report::episodes_csv(&resumed)
    );
    assert!(shard::read_manifest(&dir).expect("manifest").complete);
    shard::merge(std::slice::from_ref(&dir), None).expect("a resumed shard merges");
    let _ = fs::remove_dir_all(&dir);
    let _ = fs::remove_dir_all(&straight_dir);
}

/// SIL-034: an episode record read back from disk is the episode flown, bit for bit (telemetry
/// rows, reset report with the fault schedule, reward, latencies, figure data).
#[test]
fn sil_034_episode_record_round_trips_exactly() {
    let weights = tmp("weights4");
    let mut s = spec(3, 5);
    s.methods = vec!["mpc-fdir".into()];
    s.fault_kinds = Some(vec!["multi".into()]);
    let cfg = s.config(&weights, false).expect("spec");
    let r = run_campaign(&cfg, &|_| {}).expect("flies");
    let run = r.methods[0].status.as_ref().expect("flew");
    let dir = tmp("records");
    for ep in &run.episodes {
        record::write(&dir, ep, "k").expect("write");
        let back = record::read(&dir, ep.seed).expect("read").expect("present");
        assert_eq!(back.key, "k");
        assert_eq!(&back.episode, ep, "seed {}", ep.seed);
        assert_eq!(
            back.episode.total_reward.to_bits(),
            ep.total_reward.to_bits()
        );
    }
    assert!(
        run.episodes[0].figures.is_some(),
        "episode 0 carries figure data"
    );
    assert!(record::read(&dir, 999).expect("absent is fine").is_none());
    // A truncated telemetry file is an error, not a shorter episode.
    let csv = dir.join("5.csv");
    let text = fs::read_to_string(&csv).expect("csv");
    let cut: Vec<&str> = text.lines().collect();
    fs::write(&csv, cut[..cut.len() - 1].join("\n")).expect("cut");
    assert!(matches!(
        record::read(&dir, 5),
        Err(SilError::Record { .. })
    ));
    let _ = fs::remove_dir_all(&dir);
}

/// One short `mpc` episode of seed `seed`, flown and written to its own record folder.
fn stored_mpc_episode(seed: u64) -> (sim_harness::sil::EpisodeResult, PathBuf) {
    let mut s = spec(1, seed);
    s.methods = vec!["mpc".into()];
    let cfg = s
        .config(&tmp(&format!("weights{seed}")), false)
        .expect("spec");
    let mut r = run_campaign(&cfg, &|_| {}).expect("flies");
    let ep = r.methods.remove(0).status.expect("flew").episodes.remove(0);
    let dir = tmp(&format!("records{seed}"));
    record::write(&dir, &ep, "k").expect("write");
    (ep, dir)
}

/// SIL-087: a stored episode is tied to its rows by a digest: changing its outcome in the JSON,
/// or one value of one telemetry row, makes the record a typed error on read (the campaign then
/// flies it again) instead of a changed figure on a report.
#[test]
fn sil_087_an_edited_stored_episode_is_refused() {
    let (ep, dir) = stored_mpc_episode(87);
    let ep = &ep;
    assert!(record::read(&dir, ep.seed).expect("intact").is_some());
    let (csv, json) = record::paths(&dir, ep.seed);
    let (csv0, json0) = (
        fs::read_to_string(&csv).expect("csv"),
        fs::read_to_string(&json).expect("json"),
    );
    let mut v: serde_json::Value = serde_json::from_str(&json0).expect("record json");
    let other = if v["outcome"] == "success" {
        "collision"
    } else {
        "success"
    };
    v["outcome"] = serde_json::json!(other);
    fs::write(&json, v.to_string()).expect("edit outcome");
    let e = record::read(&dir, ep.seed)
        .err()
        .expect("an edited outcome is refused");
    assert!(e.to_string().contains("digest"), "{e}");
    fs::write(&json, &json0).expect("restore");
    // One digit of one row's reward.
    let mut lines: Vec<String> = csv0.lines().map(String::from).collect();
    let row = &mut lines[1];
    let pos = row.rfind(|c: char| c.is_ascii_digit()).expect("a digit");
    let d = row.as_bytes()[pos];
    row.replace_range(pos..=pos, if d == b'1' { "2" } else { "1" });
    fs::write(&csv, lines.join("\n") + "\n").expect("edit row");
    assert!(matches!(
        record::read(&dir, ep.seed),
        Err(SilError::Record { .. })
    ));
    fs::write(&csv, &csv0).expect("restore");
    assert!(record::read(&dir, ep.seed).expect("restored").is_some());
    let _ = fs::remove_dir_all(&dir);
}

/// SIL-090: a shard manifest is tied to its fields by a digest: a manifest edited to mark an
/// unfinished shard complete, or to add a method to what flew, is refused when read, so a merge
/// never takes it.
#[test]
fn sil_090_an_edited_shard_manifest_is_refused() {
    let s = CampaignSpec {
        methods: vec!["mpc".into()],
        max_steps: Some(5),
        ..CampaignSpec::new(90, 2)
    };
    let dir = tmp("edited-shard");
    let _ = fs::remove_dir_all(&dir);
    shard::run_shard(
        &s,
        &tmp("weights90"),
        false,
        1,
        Shard::new(0, 2).expect("0/2"),
        &dir,
        &|_| {},
    )
    .expect("flies");
    let m = shard::read_manifest(&dir).expect("intact");
    assert!(m.complete && !m.digest.is_empty());
    let p = dir.join(shard::MANIFEST);
    let text = fs::read_to_string(&p).expect("manifest");
    for (key, value) in [
        ("complete", serde_json::json!(false)),
        ("flew", serde_json::json!(["mpc", "ta-ppo"])),
    ] {
        let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
        v[key] = value;
        fs::write(&p, v.to_string()).expect("edit");
        let e = shard::read_manifest(&dir).expect_err("an edited manifest is refused");
        assert!(e.to_string().contains("digest"), "{key}: {e}");
        assert!(shard::merge(std::slice::from_ref(&dir), None).is_err());
    }
    fs::write(&p, &text).expect("restore");
    assert!(shard::read_manifest(&dir).is_ok());
    let _ = fs::remove_dir_all(&dir);
}

/// SIL-086: counts read from files cannot size an allocation: an episode record claiming 10¹²
/// telemetry rows is a typed record error (not an abort in the allocator), and a shard
/// manifest whose shard is `k ≥ n` or has more than `MAX_SHARDS` shards is refused when read.
#[test]
fn sil_086_counts_in_files_are_checked_before_they_size_anything() {
    let (ep, dir) = stored_mpc_episode(86);
    let ep = &ep;
    let (_, json) = record::paths(&dir, ep.seed);
    let text = fs::read_to_string(&json).expect("json");
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("record json");
    v["rows"] = serde_json::json!(1_000_000_000_000u64);
    fs::write(&json, v.to_string()).expect("edit");
    assert!(matches!(
        record::read(&dir, ep.seed),
        Err(SilError::Record { .. })
    ));
    let _ = fs::remove_dir_all(&dir);
    for bad in [
        r#"{"k": 3, "n": 2}"#,
        r#"{"k": 0, "n": 4611686018427387904}"#,
    ] {
        assert!(
            serde_json::from_str::<shard::Shard>(bad).is_err(),
            "{bad} accepted"
        );
    }
    assert_eq!(
        serde_json::from_str::<shard::Shard>(r#"{"k": 1, "n": 2}"#).expect("a good shard"),
        shard::Shard::new(1, 2).expect("valid")
    );
    assert!(shard::Shard::new(0, shard::MAX_SHARDS + 1).is_err());
}

/// SIL-035: a method whose weights exist but fail when an episode loads them (here small-preset
/// weights against the paper sensors) is skipped with its typed reason, in the campaign and in
/// the shard manifest, and the other methods still fly; the merge reproduces the skip.
#[test]
fn sil_035_method_failing_at_load_is_skipped_not_fatal() {
    use models::config::{AgentConfig, Preset};
    let weights = tmp("weights-small");
    fs::create_dir_all(&weights).expect("dir");
    models::Agent::new_inference(&AgentConfig::vanilla_ppo(Preset::Small), 3)
        .expect("agent")
        .save(&sim_harness::sil::Method::PpoCnn.weights_path(&weights))
        .expect("saved");
    let s = CampaignSpec {
        methods: vec!["mpc".into(), "ppo-cnn".into()],
        preset: "paper".into(),
        max_steps: Some(10),
        ..CampaignSpec::new(1, 4)
    };
    let dir = tmp("skip-shard");
    let r = shard::run_shard(&s, &weights, false, 1, Shard::WHOLE, &dir, &|_| {}).expect("runs");
    assert!(r.methods[0].status.is_ok(), "mpc flies");
    match &r.methods[1].status {
        Err(sim_harness::sil::MethodError::LoadFailed { method, .. }) => {
            assert_eq!(*method, "ppo-cnn")
        }
        other => panic!(
            "expected LoadFailed, got {:?}",
            other.as_ref().map(|r| r.episodes.len())
        ),
    }
    assert_eq!(
        shard::read_manifest(&dir).expect("manifest").flew,
        vec!["mpc".to_string()]
    );
    let merged = shard::merge(std::slice::from_ref(&dir), None).expect("merges");
    assert!(merged.result.methods[1].status.is_err());
    assert_eq!(
        report::markdown(&merged.result, 1),
        report::markdown(&r, 1),
        "same reason"
    );
    assert!(report::markdown(&r, 1).contains("`ppo-cnn` skipped: method `ppo-cnn`: cannot load"));
    let _ = fs::remove_dir_all(&dir);
    let _ = fs::remove_dir_all(&weights);
}

/// SIL-036: an episode's key names the build's flight code: the same campaign under another
/// flight-code digest has another key for every method, and a stored episode keyed by another
/// build is flown again instead of read back (the stale record is replaced).
#[test]
fn sil_036_episodes_of_another_build_are_flown_again() {
    use sim_harness::sil::spec::{flight_key, flight_key_for_code, FLIGHT_CODE_DIGEST};
    use sim_harness::sil::Method;
    assert_eq!(FLIGHT_CODE_DIGEST.len(), 16, "{FLIGHT_CODE_DIGEST}");
    assert!(FLIGHT_CODE_DIGEST.bytes().all(|b| b.is_ascii_hexdigit()));
    let weights = tmp("weights6");
    let mut s = spec(2, 70);
    s.methods = vec!["mpc".into()];
    let cfg = s.config(&weights, false).expect("config");
    for m in [Method::Mpc, Method::MpcFdir, Method::TaPpo] {
        let here = flight_key(&cfg, m);
        assert_eq!(here, flight_key_for_code(&cfg, m, FLIGHT_CODE_DIGEST));
        assert_ne!(here, flight_key_for_code(&cfg, m, "0123456789abcdef"));
    }

    let dir = tmp("other-build");
    shard::run_shard(&s, &weights, false, 1, Shard::WHOLE, &dir, &|_| {}).expect("first run");
    let eps = dir.join("episodes/mpc");
    let kept = record::read(&eps, 70).expect("read").expect("stored");
    let other = flight_key_for_code(&cfg, Method::Mpc, "0123456789abcdef");
    let p = eps.join("70.json");
    let text = fs::read_to_string(&p).expect("record");
    assert!(text.contains(&kept.key), "the record stores its key");
    fs::write(&p, text.replace(&kept.key, &other)).expect("as if from another build");
    mark_unfinished(&dir);

    let again =
        shard::run_shard(&s, &weights, false, 1, Shard::WHOLE, &dir, &|_| {}).expect("rerun");
    let ep = &again.methods[0].status.as_ref().expect("flew").episodes[0];
    assert!(ep.same_flight(&kept.episode), "same code, same flight");
    assert_ne!(
        ep.latency_us, kept.episode.latency_us,
        "flown again, not read back"
    );
    let rewritten = record::read(&eps, 70).expect("read").expect("stored");
    assert_eq!(rewritten.key, kept.key, "the stale record is replaced");
    let _ = fs::remove_dir_all(&dir);
    let _ = fs::remove_dir_all(&weights);
}

/// SIL-037: `--safe-law` selects π_safe's law in SafeHold (`station-keeping`, the default, or
/// `velocity-nulling`); another law gives another flight key (its episodes are never mixed with
/// the default's), an unknown name is refused naming the option, and a shard manifest written
/// before the option existed reads as the default.
#[test]
fn sil_037_safe_law_selected_by_name_and_keyed() {
    use gnc::safe::SafeMode;
    use sim_harness::sil::spec::flight_key;
    use sim_harness::sil::Method;
    let w = tmp("w-safe-law");
    let base = spec(2, 1);
    let law = |name: Option<&str>| {
        let s = CampaignSpec {
            safe_law: name.map(String::from),
            ..base.clone()
        };
        s.config(&w, false)
    };
    let default = law(None).expect("default law");
    assert_eq!(default.sil.stack.safe.mode, SafeMode::StationKeeping);
    let keeping = law(Some("station-keeping")).expect("station-keeping");
    let nulling = law(Some("velocity-nulling")).expect("velocity-nulling");
    assert_eq!(nulling.sil.stack.safe.mode, SafeMode::VelocityNulling);
    for m in [Method::MpcFdir, Method::TaPpo] {
        assert_eq!(flight_key(&default, m), flight_key(&keeping, m));
        assert_ne!(flight_key(&default, m), flight_key(&nulling, m));
    }
    match law(Some("brake")) {
        Err(SilError::InvalidParameter { field, reason }) => {
            assert_eq!(field, "safe-law");
            assert!(reason.contains("velocity-nulling"), "{reason}");
        }
        other => panic!("`brake` accepted: {other:?}"),
    }
    let mut old = serde_json::to_value(&base).expect("serializes");
    old.as_object_mut().expect("an object").remove("safe_law");
    let read: CampaignSpec = serde_json::from_value(old).expect("an old manifest reads");
    assert_eq!(read.safe_law, None);
}
