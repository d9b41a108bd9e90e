//! FUZ-001: every committed corpus input of every fuzz target runs to its end: no panic, no
//! abort, no hang (each target's whole corpus within its time bound). The corpus is the seeds
//! plus what libFuzzer's runs kept (docs/reliability.md); a crash a fuzzer finds is added here
//! once fixed, so it stays fixed. A unit-test module, so the crate builds one test binary.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use crate::TARGETS;

fn corpus(target: &str) -> Vec<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("corpus")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("corpus entry").path())
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    files
}

#[test]
fn fuz_001_every_corpus_input_replays_without_a_crash() {
    for (name, target) in TARGETS {
        let files = corpus(name);
        assert!(!files.is_empty(), "target {name} has no corpus");
        let start = Instant::now();
        for f in &files {
            let data = std::fs::read(f).expect("corpus file reads");
            target(&data);
        }
        // A hang would show as one target's corpus far past its bound (a debug build, both
        // cores shared with the rest of the suite).
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "{name}: {} inputs took {:?}",
            files.len(),
            start.elapsed()
        );
    }
}

/// Agent files the size of a unit test (a ViT and a CNN encoder, every head, the channel VAEs,
/// input normalization): small enough for a fuzzer to mutate quickly, complete enough that a
/// mutation reaches every part of the loader.
fn tiny_agents() -> Vec<(&'static str, Vec<u8>)> {
    use models::config::{EncoderConfig, PerceptionConfig, VaeConfig};
    use models::{obs_norm::ObsNormConfig, Agent, AgentConfig, Preset};
    let mut vit = AgentConfig::ta_ppo(Preset::Small);
    vit.preset = Preset::Custom;
    vit.encoder = EncoderConfig::Vit(PerceptionConfig {
        lidar_grid: [8, 8, 8],
        lidar_patch: [4, 4, 4],
        camera_res: [16, 16],
        camera_patch: 8,
        d_model: 8,
        n_layers: 1,
        n_heads: 2,
        d_ff: 8,
        ..PerceptionConfig::small()
    });
    vit.actor_critic.z_dim = 8;
    vit.actor_critic.actor_hidden = 4;
    vit.actor_critic.critic_hidden = 4;
    vit.actor_critic.lstm_hidden = 4;
    let vae = VaeConfig {
        z_dim: 8,
        hidden: 4,
        latent: 2,
        beta_kl: 0.5,
    };
    vit.vae = Some(vae.clone());
    vit.channel_vae = Some(vae);
    vit.obs_norm = Some(ObsNormConfig::standard());
    let mut cnn = AgentConfig::vanilla_ppo(Preset::Small);
    cnn.preset = Preset::Custom;
    if let EncoderConfig::Cnn(c) = &mut cnn.encoder {
        c.camera_conv = [2, 2, 2];
        c.lidar_conv = [2, 2, 2];
        c.z_dim = 8;
    }
    cnn.actor_critic.z_dim = 8;
    cnn.actor_critic.actor_hidden = 4;
    cnn.actor_critic.critic_hidden = 4;
    [("seed-vit.safetensors", vit), ("seed-cnn.safetensors", cnn)]
        .into_iter()
        .map(|(name, cfg)| {
            let a = Agent::new(&cfg, 1).expect("a valid tiny config");
            (name, a.to_bytes().expect("serializes"))
        })
        .collect()
}

/// `n` on-time cycles for `fuzzing::abi::stack_step` (its input layout): valid IMU, beacon and
/// dosimeter flags, a fresh valid sweep of one point 10 m ahead and a fresh valid image of one
/// grey pixel; `preset` 0 is the train sensors, 1 the paper's.
fn stack_cycles(preset: u8, n: u64) -> Vec<u8> {
    use fsw::icd::SensorFrame;
    use std::mem::{offset_of, size_of};
    let mut out = vec![preset];
    for k in 0..n {
        out.push(0x0f); // next tick; LiDAR and camera fresh and valid; the right camera size
        let mut header = vec![0u8; size_of::<SensorFrame>()];
        let mut put =
            |off: usize, bytes: &[u8]| header[off..off + bytes.len()].copy_from_slice(bytes);
        put(
            offset_of!(SensorFrame, stamp_us),
            &(k * 50_000).to_le_bytes(),
        );
        put(offset_of!(SensorFrame, seq), &(k as u32).to_le_bytes());
        put(offset_of!(SensorFrame, imu.valid), &[1]);
        put(offset_of!(SensorFrame, beacon.fresh), &[1]);
        put(offset_of!(SensorFrame, radiation.valid), &[1]);
        put(offset_of!(SensorFrame, camera_valid), &[1]);
        out.extend_from_slice(&header);
        out.push(1);
        for v in [10.0f32, 0.0, 0.0, 0.5, 0.5, 0.5, 20.0] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// FUZ-001: the generated seeds (the tiny agent files, the fsw ABI's default configuration and
/// quiet cycles, the stack ABI's on-time cycles) are the bytes this build writes, so a format change
/// cannot leave the fuzzers mutating files no reader accepts any more. `AERONAV_BLESS=1`
/// rewrites them.
#[test]
fn fuz_001_generated_seeds_are_current() {
    let mut seeds: Vec<(&str, &str, Vec<u8>)> = tiny_agents()
        .into_iter()
        .map(|(n, b)| ("weights", n, b))
        .collect();
    let mut cfg = aeronav_fsw::FswConfig::default();
    // SAFETY: `cfg` is a writable FswConfig.
    let status = unsafe { aeronav_fsw::abi::aeronav_fsw_default_config(&mut cfg) };
    assert_eq!(status, aeronav_fsw::Status::Ok);
    // SAFETY: FswConfig is plain integers and floats (no padding read as a value): viewing it
    // as its bytes is what C's memcpy does.
    let cfg_bytes = unsafe {
        std::slice::from_raw_parts(
            (&cfg as *const aeronav_fsw::FswConfig).cast::<u8>(),
            std::mem::size_of::<aeronav_fsw::FswConfig>(),
        )
    }
    .to_vec();
    let mut quiet = cfg_bytes.clone();
    quiet.resize(
        cfg_bytes.len() + 4 * std::mem::size_of::<fsw::icd::CycleInputs>(),
        0,
    );
    seeds.push(("fsw_abi", "seed-default-config", cfg_bytes));
    seeds.push(("fsw_abi", "seed-four-zero-cycles", quiet));
    seeds.push(("stack_abi", "seed-train-eight-cycles", stack_cycles(0, 8)));
    seeds.push(("stack_abi", "seed-paper-three-cycles", stack_cycles(1, 3)));
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("corpus");
    let bless = std::env::var_os("AERONAV_BLESS").is_some();
    for (target, name, bytes) in seeds {
        let p = root.join(target).join(name);
        if bless {
            std::fs::create_dir_all(p.parent().expect("in a folder")).expect("corpus folder");
            std::fs::write(&p, &bytes).expect("seed written");
        }
        let on_disk = std::fs::read(&p).unwrap_or_default();
        assert!(
            on_disk == bytes,
            "{} differs from what this build writes: AERONAV_BLESS=1 cargo test -p aeronav-fuzzing",
            p.display()
        );
    }
}

/// FUZ-001: every reader accepts its own seeds, so each fuzzer starts from inputs that reach
/// past the first check (a stale seed after a format change fails here, not silently).
#[test]
fn fuz_001_the_readers_accept_their_seeds() {
    use std::path::Path;
    let seeds = |t: &str| {
        corpus(t)
            .into_iter()
            .filter(|p| {
                p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("seed-"))
            })
            .map(|p| (std::fs::read(&p).expect("seed reads"), p))
            .collect::<Vec<_>>()
    };
    let text = |b: &[u8]| String::from_utf8(b.to_vec()).expect("a text seed");
    for (b, p) in seeds("weights") {
        let r = models::Agent::from_bytes(&b);
        assert!(r.is_ok(), "{}: {:?}", p.display(), r.err());
    }
    for (b, p) in seeds("calibration") {
        let r = stack::calibration::DetectorCalibration::parse(&text(&b), &p);
        assert!(r.is_ok(), "{}: {:?}", p.display(), r.err());
    }
    for (b, p) in seeds("config_file") {
        let r = aeronav::config_file::flags_of(&text(&b), &p);
        assert!(r.is_ok(), "{}: {:?}", p.display(), r.err());
    }
    for (b, p) in seeds("config_record") {
        let r = aeronav::config_file::flags_of_record(&text(&b), &p, "run", "train");
        assert!(r.is_ok(), "{}: {:?}", p.display(), r.err());
    }
    for (b, p) in seeds("shard_manifest") {
        let r = sim_harness::sil::shard::parse_manifest(&text(&b), &p);
        assert!(r.is_ok(), "{}: {:?}", p.display(), r.err());
    }
    for (b, p) in seeds("episode_record") {
        let i = b
            .iter()
            .position(|&x| x == 0)
            .expect("record NUL telemetry");
        let (json, csv) = (text(&b[..i]), text(&b[i + 1..]));
        let seed = serde_json::from_str::<serde_json::Value>(&json).expect("JSON")["seed"]
            .as_u64()
            .expect("a seed");
        let r = sim_harness::sil::record::parse(&json, &csv, seed, (Path::new("t.csv"), &p));
        assert!(
            r.is_ok(),
            "{}: {:?}",
            p.display(),
            r.err().map(|e| e.to_string())
        );
    }
}
