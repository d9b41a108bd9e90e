//! The replay export: the file reads back with the MCAP crate's own reader, holds every topic
//! with its schema and one message a cycle where it should, and flies the campaign's episode.

use std::collections::BTreeMap;
use std::path::PathBuf;

use replay::{record, ReplayError, METADATA, TOPICS};
use sim_harness::sil::campaign::DEFAULT_WEIGHTS_DIR;
use sim_harness::sil::spec::CampaignSpec;
use sim_harness::sil::{run_episode, Method, SilConfig};

const SEED: u64 = 500_003;

fn sil(max_steps: u32) -> SilConfig {
    let mut spec = CampaignSpec::new(1, SEED);
    spec.max_steps = Some(max_steps);
    spec.config(std::path::Path::new(DEFAULT_WEIGHTS_DIR), false)
        .expect("the evaluation campaign builds")
        .effective_sil()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("aeronav-replay-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

#[test]
fn rep_001_replay_reads_back_with_every_topic_and_a_message_per_cycle() {
    let cfg = sil(80);
    let dir = scratch("roundtrip");
    let path = dir.join("mpc-fdir.mcap");
    let r = record(Method::MpcFdir, &cfg, SEED, &path).expect("the replay is written");
    let cycles = r.episode.rows.len();
    assert_eq!(cycles, 80, "max_steps bounds the episode");

    // The replay observes the flight without changing it: the campaign's episode, bit for bit.
    let flown = run_episode(Method::MpcFdir, &cfg, SEED).expect("the episode flies");
    assert!(r.episode.same_flight(&flown));

    let bytes = std::fs::read(&path).expect("the file exists");
    assert_eq!(bytes.len() as u64, r.bytes);
    let mut per_topic: BTreeMap<String, (String, usize)> = BTreeMap::new();
    let mut first: BTreeMap<String, serde_json::Value> = BTreeMap::new();
    let mut last_time: BTreeMap<String, u64> = BTreeMap::new();
    let mut first_time: BTreeMap<String, u64> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let m = m.expect("every record reads");
        let schema = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(m.channel.message_encoding, "json");
        let value: serde_json::Value = serde_json::from_slice(&m.data).expect("JSON messages");
        let topic = m.channel.topic.clone();
        // Each topic's messages are in time order.
        let t = last_time.entry(topic.clone()).or_insert(0);
        assert!(m.log_time >= *t, "{topic} out of order");
        *t = m.log_time;
        first.entry(topic.clone()).or_insert(value);
        first_time.entry(topic.clone()).or_insert(m.log_time);
        per_topic
            .entry(topic)
            .or_insert_with(|| (schema.name.clone(), 0))
            .1 += 1;
    }
    assert_eq!(
        r.messages,
        per_topic.values().map(|v| v.1 as u64).sum::<u64>()
    );
    for (topic, schema) in TOPICS {
        let (name, _) = per_topic
            .get(topic)
            .unwrap_or_else(|| panic!("{topic} has no message"));
        assert_eq!(name, schema.name(), "{topic}");
    }
    for topic in ["/vehicle", "/gnc", "/mode", "/fdir"] {
        assert_eq!(per_topic[topic].1, cycles, "one {topic} message a cycle");
    }
    // The poses at the reset, then after every step.
    assert_eq!(per_topic["/tf"].1, cycles + 1);
    assert_eq!(first_time["/tf"], 0);
    assert_eq!(first_time["/scene"], 0);
    let lidar = r.episode.rows.len() / 2;
    assert!(per_topic["/lidar"].1 >= lidar - 1 && per_topic["/lidar"].1 <= lidar + 1);
    assert_eq!(per_topic["/camera/rgb"].1, per_topic["/camera/depth"].1);
    assert!(per_topic["/camera/rgb"].1 > 0);

    // The first scene holds every fragment, the goal and the beacon.
    let scene = &first["/scene"]["entities"];
    assert_eq!(
        scene.as_array().map(Vec::len),
        Some(r.episode.reset.debris + 2)
    );
    // The vehicle and every fragment are posed each cycle.
    let tf = first["/tf"]["transforms"].as_array().expect("a list");
    assert_eq!(tf.len(), 1 + r.episode.reset.debris);
    // Each channel's score is shown against its own τ.
    let fdir = &first["/fdir"]["channels"];
    for c in fsw::icd::Channel::ALL {
        let tau = fdir[c.name()]["tau"].as_f64().expect("a τ per channel");
        assert!(tau.is_finite() && tau > 0.0, "{}", c.name());
    }
    assert_eq!(first["/events"]["message"], "mode - -> Boot");

    let summary = mcap::Summary::read(&bytes)
        .expect("the summary reads")
        .expect("the file has a summary");
    assert_eq!(summary.channels.len(), TOPICS.len());
    let index = &summary.metadata_indexes;
    assert_eq!(index.len(), 1);
    assert_eq!(index[0].name, METADATA);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn rep_002_a_replay_that_fails_leaves_no_file() {
    let dir = scratch("fails");
    // No weights for a learned method: the flight's own error, and nothing written.
    let mut cfg = sil(20);
    cfg.stack.weights_dir = dir.join("no-weights");
    let path = dir.join("ta-ppo.mcap");
    match record(Method::TaPpo, &cfg, SEED, &path) {
        Err(ReplayError::Sil(_)) => {}
        other => panic!("expected the SIL's error, got {other:?}"),
    }
    // Neither the file nor its partial copy is left behind.
    let left: Vec<_> = std::fs::read_dir(&dir)
        .expect("dir")
        .filter_map(Result::ok)
        .map(|e| e.path())
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
    // An unwritable destination is an error naming the file.
    let nowhere = dir.join("missing-folder").join("x.mcap");
    match record(Method::MpcFdir, &sil(20), SEED, &nowhere) {
        Err(e @ ReplayError::Io { .. }) => assert!(e.to_string().contains("x.mcap")),
        other => panic!("expected an I/O error, got {other:?}"),
    }
    let _ = std::fs::remove_dir_all(&dir);
}
