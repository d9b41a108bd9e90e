//! Detector calibration (`aeronav calibrate`): SIL-052 onwards. An untrained
//! small TA-PPO agent in a temporary weights folder, 2 s episodes, so the suite stays fast; the
//! wiring and the statistics are under test, not the detector's skill.

use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use models::channel_vae::ChannelVaes;
use models::config::{AgentConfig, Preset};
use models::{weights, Agent};
use sim_harness::sil::{run_episode, Method, MethodError, SilConfig, SilError};
use sim_harness::EnvConfig;
use stack::calibration::{calibration_path, DetectorCalibration};
use train::calibrate::{calibrate, CalibrateConfig, CalibrateError, CalibrateReport};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aeronav-cal-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

/// A weights folder holding an untrained small agent of `cfg` for `method`.
fn weights_dir(name: &str, method: Method, cfg: &AgentConfig) -> PathBuf {
    let dir = tmp(name);
    let agent = Agent::new(cfg, 31).expect("agent builds");
    agent
        .save(&method.weights_path(&dir))
        .expect("weights saved");
    dir
}

fn sil(dir: &Path, seconds: u32) -> SilConfig {
    let mut sil = SilConfig::evaluation(EnvConfig::train());
    sil.env.max_steps = seconds * 20;
    sil.stack.weights_dir = dir.to_path_buf();
    sil
}

fn tiny(dir: &Path) -> CalibrateConfig {
    let mut cfg = CalibrateConfig::new(Method::TaPpo, sil(dir, 2));
    cfg.episodes = 3;
    cfg.sample_every = 1;
    cfg.epochs = 12;
    cfg.batch_size = 16;
    cfg.false_alarm_episodes = 1;
    cfg.fault_episodes = 1;
    cfg.fault_onset_s = (0.5, 0.5);
    cfg.seed = 5;
    cfg.provenance = "test".into();
    cfg
}

fn mean_std(v: &[f32]) -> (f64, f64) {
    let n = v.len() as f64;
    let mu = v.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
    let var = v.iter().map(|&x| (f64::from(x) - mu).powi(2)).sum::<f64>() / (n - 1.0);
    (mu, var.sqrt())
}

fn run(dir: &Path) -> CalibrateReport {
    calibrate(&tiny(dir), &|_| {}).expect("calibration runs")
}

/// SIL-052: a calibration on a tiny budget trains the VAE and each channel's VAE (their losses
/// fall), sets τ = μ + 3.2σ of the held-out overall scores and each channel's τ the same way from
/// its own VAE's scores (recomputed here from the VAE written back into the weights file), adds
/// the channel VAEs to a file without them and leaves every other tensor of that file unchanged,
/// and the SIL then loads the calibration and flies the method with its VAE scores on the latch.
#[test]
fn sil_052_calibration_trains_vae_sets_tau_and_sil_flies_with_it() {
    let dir = weights_dir("main", Method::TaPpo, &AgentConfig::ta_ppo(Preset::Small));
    let path = Method::TaPpo.weights_path(&dir);
    let before = weights::parse(&std::fs::read(&path).expect("read")).expect("parse");
    let r = run(&dir);

    for fit in [&r.overall_fit, &r.channel_fit] {
        assert!(
            fit.loss_after < fit.loss_before,
            "VAE loss {} → {}",
            fit.loss_before,
            fit.loss_after
        );
        let e = &fit.epoch_loss;
        assert_eq!(e.len(), 12);
        assert!(e[11] < e[0], "epoch loss {} → {}", e[0], e[11]);
    }

    // The trained VAE is the one in the file: its scores of the held-out z are the report's.
    let after = weights::parse(&std::fs::read(&path).expect("read")).expect("parse");
    let mut vae_changed = false;
    for (name, t) in &before.tensors {
        if name.starts_with("vae.") {
            vae_changed |= after.tensors[name] != *t;
        } else {
            assert_eq!(after.tensors[name], *t, "{name} unchanged");
        }
    }
    assert!(vae_changed, "the VAE's weights were written back");
    let added: Vec<_> = after
        .tensors
        .keys()
        .filter(|k| !before.tensors.contains_key(*k))
        .collect();
    assert_eq!(
        added.len(),
        10,
        "five grouped layers, a weight and a bias each"
    );
    assert!(
        added.iter().all(|k| k.starts_with("channel_vae.")),
        "{added:?}"
    );
    let agent = Agent::load(&path).expect("reloads");
    let vae = agent.vae.as_ref().expect("has a VAE");
    let n = r.held_out_z.len();
    let z: Vec<f32> = r.held_out_z.iter().flatten().copied().collect();
    let z = Tensor::from_vec(z, (n, r.held_out_z[0].len()), &Device::Cpu).expect("tensor");
    let scores = vae
        .score(&z)
        .expect("scores")
        .to_vec1::<f32>()
        .expect("vec");
    assert_eq!(scores, r.held_out_scores);

    let cal = DetectorCalibration::load(&calibration_path(&path)).expect("calibration written");
    assert_eq!(cal, r.calibration);
    assert_eq!(cal.held_out_samples, n);
    assert_eq!(cal.overall.k, 3.2);
    let (mu, sigma) = mean_std(&scores);
    let tau = mu + 3.2 * sigma;
    assert!(
        (f64::from(cal.tau_fault()) - tau).abs() <= 1e-5 * tau.abs().max(1.0),
        "τ {} vs μ + 3.2σ = {tau}",
        cal.tau_fault()
    );
    // The channel VAEs in the file score the held-out channel latents as the report says.
    let channel_vaes = agent.channel_vaes.as_ref().expect("channel VAEs written");
    let per: [Tensor; 4] = std::array::from_fn(|c| {
        let v: Vec<f32> = r
            .held_out_channel_z
            .iter()
            .flat_map(|s| s[c].clone())
            .collect();
        Tensor::from_vec(v, (n, r.held_out_z[0].len()), &Device::Cpu).expect("tensor")
    });
    let saved = channel_vaes
        .score(&ChannelVaes::stack(&per).expect("stack"))
        .expect("scores")
        .to_vec2::<f32>()
        .expect("vec");
    for (c, scores) in saved.iter().enumerate() {
        let reported: Vec<f32> = r.held_out_channel_scores.iter().map(|s| s[c]).collect();
        assert_eq!(*scores, reported, "channel {c}");
    }
    for c in 0..4 {
        let ch: Vec<f32> = r.held_out_channel_scores.iter().map(|s| s[c]).collect();
        let (m, s) = mean_std(&ch);
        let t = m + 3.2 * s;
        assert!(
            (f64::from(cal.channel_tau[c]) - t).abs() <= 1e-5 * t.abs().max(1.0),
            "channel {c}: τ {} vs {t}",
            cal.channel_tau[c]
        );
    }

    // The evaluation flew every fault type, and the SIL flies with the calibration armed.
    assert_eq!(r.detection.len(), 4);
    assert_eq!(r.false_alarm_cycles, 40);
    let ep = run_episode(Method::TaPpo, &sil(&dir, 1), 9).expect("ta-ppo flies");
    assert_eq!(ep.rows.len(), 20);
    for row in &ep.rows {
        assert_eq!(
            row.tau.to_bits(),
            cal.tau_fault().to_bits(),
            "τ from the file"
        );
        assert_eq!(row.policy_status, 0, "inference Ok");
        assert!(
            row.score.is_finite() && row.score > 0.0,
            "VAE score {}",
            row.score
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// SIL-053: two calibrations from the same agent and seed write byte-identical weights and
/// calibration files.
#[test]
fn sil_053_calibration_is_deterministic() {
    let cfg = AgentConfig::ta_ppo(Preset::Small);
    let (a, b) = (
        weights_dir("det-a", Method::TaPpo, &cfg),
        weights_dir("det-b", Method::TaPpo, &cfg),
    );
    let (ra, rb) = (run(&a), run(&b));
    assert_eq!(ra.overall_fit, rb.overall_fit);
    assert_eq!(ra.channel_fit, rb.channel_fit);
    let files = |d: &Path| {
        let w = Method::TaPpo.weights_path(d);
        (
            std::fs::read(&w).expect("weights"),
            std::fs::read(calibration_path(&w)).expect("calibration"),
        )
    };
    let (fa, fb) = (files(&a), files(&b));
    assert!(fa.0 == fb.0, "weights files identical");
    assert_eq!(
        String::from_utf8_lossy(&fa.1),
        String::from_utf8_lossy(&fb.1)
    );
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

/// SIL-057: `fallback_episodes` adds nominal rollouts flown by the MPC that MpcFallback flies to
/// both splits. π_θ's samples are unchanged and come first on each side; the MPC's flights
/// follow and are other flights; a single fallback rollout (nothing to hold out) is refused.
#[test]
fn sil_057_fallback_rollouts_join_both_splits() {
    let dir = weights_dir(
        "fallback",
        Method::TaPpo,
        &AgentConfig::ta_ppo(Preset::Small),
    );
    let base = run(&dir);
    let mut cfg = tiny(&dir);
    cfg.fallback_episodes = 3;
    // z_perct comes from the frozen encoder, so the VAE the first run wrote back changes none.
    let with = calibrate(&cfg, &|_| {}).expect("calibration with fallback rollouts runs");
    let n0 = base.held_out_z.len();
    assert!(
        with.held_out_z.len() > n0,
        "held-out samples {} → {}",
        n0,
        with.held_out_z.len()
    );
    assert!(
        with.train_samples > base.train_samples,
        "training samples {} → {}",
        base.train_samples,
        with.train_samples
    );
    assert_eq!(
        with.held_out_z[..n0],
        base.held_out_z[..],
        "π_θ's held-out rows first, unchanged"
    );
    for row in &with.held_out_z[n0..] {
        assert!(
            !base.held_out_z.contains(row),
            "a fallback sample repeats one of π_θ's flights"
        );
    }
    assert_eq!(with.calibration.held_out_samples, with.held_out_z.len());

    cfg.fallback_episodes = 1;
    match calibrate(&cfg, &|_| {}) {
        Err(CalibrateError::InvalidParameter { field, .. }) => {
            assert_eq!(field, "fallback_episodes")
        }
        other => panic!("one fallback rollout: expected InvalidParameter, got {other:?}"),
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// SIL-054: an agent with a VAE and no calibration, or a corrupt one, is a typed error naming
/// the file and the calibrate command; an agent without a VAE cannot be calibrated.
#[test]
fn sil_054_missing_or_corrupt_calibration_is_typed_error() {
    let dir = weights_dir("typed", Method::TaPpo, &AgentConfig::ta_ppo(Preset::Small));
    let cal = calibration_path(&Method::TaPpo.weights_path(&dir));
    let cfg = sil(&dir, 1);
    match run_episode(Method::TaPpo, &cfg, 1) {
        Err(SilError::Method(MethodError::CalibrationMissing {
            method,
            path,
            command,
        })) => {
            assert_eq!(method, "ta-ppo");
            assert_eq!(Path::new(&path), cal);
            assert_eq!(
                command,
                format!(
                    "aeronav calibrate --method ta-ppo --weights {}",
                    dir.display()
                )
            );
        }
        other => panic!("expected CalibrationMissing, got {:?}", other.err()),
    }
    for corrupt in ["{not json", "{\"version\": 1}"] {
        std::fs::write(&cal, corrupt).expect("write");
        match run_episode(Method::TaPpo, &cfg, 1) {
            Err(SilError::Method(MethodError::CalibrationInvalid { path, command, .. })) => {
                assert_eq!(Path::new(&path), cal);
                assert!(command.starts_with("aeronav calibrate --method ta-ppo"));
            }
            other => panic!("expected CalibrationInvalid, got {:?}", other.err()),
        }
    }
    let ppo = weights_dir(
        "ppo",
        Method::PpoCnn,
        &AgentConfig::vanilla_ppo(Preset::Small),
    );
    let mut c = tiny(&ppo);
    c.method = Method::PpoCnn;
    assert!(matches!(
        calibrate(&c, &|_| {}),
        Err(CalibrateError::NoDetector { .. })
    ));
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&ppo);
}

/// SIL-059: the fused detector's calibration (`ta-ppo-fused`) needs TA-PPO's VAE calibration
/// (missing: a typed error naming the command), takes its τ_fault, sets each channel's τ by the
/// chosen rule (the paper's μ + kσ, or at least the largest held-out nominal score), decides on
/// LiDAR, RGB-D and IMU, is reproducible bit for bit from its seed, and the SIL flies the method
/// with the monitors' scores on the latch.
#[test]
fn sil_059_fused_calibration_sets_channel_tau_and_is_reproducible() {
    use fsw::latch::DecideOn;
    use train::monitor_cal::{calibrate_monitors, TauRule};
    let dir = weights_dir("fused", Method::TaPpo, &AgentConfig::ta_ppo(Preset::Small));
    let fused = |dir: &Path| {
        let mut cfg = tiny(dir);
        cfg.method = Method::TaPpoFused;
        // Past the gyro monitor's 20 s warm-up, so every channel has nominal scores.
        cfg.sil = sil(dir, 22);
        cfg.fallback_episodes = 2;
        cfg.fault_episodes = 1;
        cfg.fault_onset_s = (1.0, 1.0);
        cfg
    };
    let short = {
        let mut c = fused(&dir);
        c.sil = sil(&dir, 3);
        c
    };
    let missing = calibrate_monitors(&short, TauRule::Paper, &|_| {});
    assert!(
        matches!(&missing, Err(CalibrateError::Sil(SilError::Method(MethodError::CalibrationInvalid { command, .. })))
            if command.contains("aeronav calibrate --method ta-ppo")),
        "{missing:?}"
    );
    let vae = run(&dir);
    assert!(matches!(
        calibrate_monitors(&short, TauRule::Paper, &|_| {}),
        Err(CalibrateError::InvalidParameter {
            field: "seconds",
            ..
        })
    ));
    let paper = calibrate_monitors(&fused(&dir), TauRule::Paper, &|_| {}).expect("fused runs");
    let bytes = std::fs::read(Method::TaPpoFused.calibration_path(&dir)).expect("written");
    let again = calibrate_monitors(&fused(&dir), TauRule::Paper, &|_| {}).expect("fused runs");
    assert_eq!(paper, again);
    assert_eq!(
        std::fs::read(Method::TaPpoFused.calibration_path(&dir)).expect("written"),
        bytes,
        "the same seed writes the same file"
    );
    let c = &paper.calibration;
    assert_eq!(c.overall, vae.calibration.overall);
    assert_eq!(c.decide_on, DecideOn::Channels);
    assert_eq!(c.deciding_channels, [true, true, true, false]);
    for r in &paper.roc {
        assert_eq!(r.chosen.tau, r.paper.tau);
        assert_eq!(c.channel_tau[r.channel.index()], r.paper.tau);
        assert!(r.points.windows(2).all(|w| w[0].tau < w[1].tau
            && w[0].false_alarm >= w[1].false_alarm
            && w[0].detection >= w[1].detection));
    }
    let held = calibrate_monitors(&fused(&dir), TauRule::HeldOutMax, &|_| {}).expect("runs");
    for r in &held.roc {
        assert!(r.chosen.tau >= r.paper.tau && r.chosen.tau >= r.zero_false_alarm.tau);
        assert_eq!(r.chosen.false_alarm, 0.0, "{:?}", r.channel);
    }
    let ep = run_episode(Method::TaPpoFused, &sil(&dir, 3), 9).expect("the SIL flies it");
    let tau = held.calibration.tau_fault();
    assert!(ep.rows.iter().all(|r| (r.tau - tau).abs() < 1e-6));
    assert!(
        ep.rows.iter().any(|r| r.channel_scores[3] > 0.0),
        "monitors score"
    );
    // A blackout reaches the latch through its channel's monitor, and only after its onset.
    let mut dark = sil(&dir, 3);
    dark.env.faults = sim_harness::config::FaultConfig {
        onset_s: (1.0, 1.0),
        duration_s: (1.5, 1.5),
        kinds: vec![sim_harness::faults::FaultKind::Blackout],
        ..sim_harness::config::FaultConfig::evaluation()
    };
    let ep = run_episode(Method::TaPpoFused, &dark, 9).expect("flies");
    let hit = ep.reset.faults[0].channels()[0];
    assert!(ep.rows.iter().filter(|r| r.t_s < 1.0).all(|r| !r.latched));
    let latched = ep
        .rows
        .iter()
        .find(|r| r.latched)
        .expect("the blackout latches");
    assert!(latched.t_s < 1.5, "latched at {} s", latched.t_s);
    assert_eq!(
        latched.channel_scores[hit.index()],
        stack::monitors::MISSING_SCORE,
        "{hit:?}"
    );
    // The fused detector has no overall score on a failed decision: a file that decides on it
    // is refused.
    let mut overall = held.calibration.clone();
    overall.decide_on = DecideOn::Overall;
    overall
        .save(&Method::TaPpoFused.calibration_path(&dir))
        .expect("saved");
    assert!(matches!(
        run_episode(Method::TaPpoFused, &dark, 9),
        Err(SilError::Method(MethodError::CalibrationInvalid { .. }))
    ));
}

/// SIL-089: with `keep_overall_vae` a calibration fits only the channel VAEs: every tensor of
/// the paper's VAE on z_perct stays bit for bit, and τ_fault is that VAE's μ + 3.2σ on the same
/// held-out split, so a calibrated file gains channel scores without its overall detector moving.
#[test]
fn sil_089_keeping_the_overall_vae_fits_only_the_channel_vaes() {
    let dir = weights_dir("keep", Method::TaPpo, &AgentConfig::ta_ppo(Preset::Small));
    let path = Method::TaPpo.weights_path(&dir);
    let full = run(&dir);
    let before = weights::parse(&std::fs::read(&path).expect("read")).expect("parse");
    let mut cfg = tiny(&dir);
    cfg.keep_overall_vae = true;
    let kept = calibrate(&cfg, &|_| {}).expect("calibration runs");
    let after = weights::parse(&std::fs::read(&path).expect("read")).expect("parse");
    let mut channel_changed = false;
    for (name, t) in &before.tensors {
        if name.starts_with("channel_vae.") {
            channel_changed |= after.tensors[name] != *t;
        } else {
            assert_eq!(after.tensors[name], *t, "{name} unchanged");
        }
    }
    assert!(channel_changed, "the channel VAEs were fitted again");
    assert!(
        kept.overall_fit.epoch_loss.is_empty(),
        "no epochs on z_perct"
    );
    assert_eq!(kept.overall_fit.loss_before, kept.overall_fit.loss_after);
    // The same rollouts and split as the first calibration, scored by the VAE it wrote.
    assert_eq!(kept.held_out_scores, full.held_out_scores);
    assert_eq!(
        kept.calibration.tau_fault().to_bits(),
        full.calibration.tau_fault().to_bits()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
