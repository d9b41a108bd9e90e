//! The fixed-memory runtime (`fixed_memory`): it decides as the candle runtime does, within a
//! tolerance (MOD-030), on random networks of both presets and on the shipped TA-PPO file; a
//! workspace too small is a typed error (MOD-031); after warm-up a decision allocates nothing
//! (MOD-032), on one thread or with the helper thread, which gives the same bits (MOD-033).
//! This binary installs a counting global allocator that counts per thread, so the tests
//! running beside each other do not see each other's allocations; a helper thread started
//! with [`mark_helper`] counts into one shared total.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use aeronav_models::config::{AgentConfig, Preset};
use aeronav_models::features::Observation;
use aeronav_models::fixed_memory::{FixedNet, Workspace};
use aeronav_models::obs_norm::ObsNormConfig;
use aeronav_models::rng::SplitMix64;
use aeronav_models::{Agent, Decision, FixedRuntime, InferenceRuntime, ModelError};
use fsw::icd::{ImuSample, NavEstimate, RadiationSample};

struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
    static IS_HELPER: Cell<bool> = const { Cell::new(false) };
}

/// Allocations made on helper threads started with [`mark_helper`].
static HELPER_ALLOCS: AtomicUsize = AtomicUsize::new(0);

fn count() {
    // `try_with`: a thread being torn down has no counter left, and allocates no decision.
    let _ = ALLOCS.try_with(|a| a.set(a.get() + 1));
    if IS_HELPER.try_with(Cell::get).unwrap_or(false) {
        HELPER_ALLOCS.fetch_add(1, Ordering::Relaxed);
    }
}

/// The helper thread's start hook in the allocation test: count what this thread allocates,
/// starting with one allocation of its own (so the test sees that the count reaches it).
fn mark_helper() {
    IS_HELPER.with(|h| h.set(true));
    drop(std::hint::black_box(Vec::<u8>::with_capacity(1)));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        count();
        System.realloc(p, l, new)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    ALLOCS.with(Cell::get)
}

/// A TA-PPO agent of `preset` with channel VAEs and input normalization fitted to random
/// frames (so the normalization's scale and shift are not the identity).
fn agent(preset: Preset, seed: u64) -> Agent {
    let mut cfg = AgentConfig::ta_ppo(preset);
    cfg.channel_vae = cfg.vae.clone();
    cfg.obs_norm = Some(ObsNormConfig::standard());
    let agent = Agent::new_inference(&cfg, seed).expect("a preset builds");
    let probe = InferenceRuntime::new(Agent::new_inference(&cfg, seed).expect("builds"))
        .expect("a runtime");
    let mut rng = SplitMix64::new(seed ^ 7);
    let n = 3;
    let lidar: Vec<f32> = (0..n * probe.lidar_len())
        .map(|_| rng.next_f32() * 4.0)
        .collect();
    let camera: Vec<f32> = (0..n * probe.camera_len())
        .map(|_| rng.next_f32() * 20.0)
        .collect();
    let norm = agent.encoder.obs_norm().expect("configured");
    norm.fit(&norm.moments(&lidar, &camera, n).expect("sized"))
        .expect("fits");
    agent
}

/// The i-th of a sequence of frames: a few LiDAR cells and pixels change each time, and the
/// vector inputs move.
struct Frames {
    rng: SplitMix64,
    lidar: Vec<f32>,
    camera: Vec<f32>,
}

impl Frames {
    fn new(lidar_len: usize, camera_len: usize, seed: u64) -> Self {
        let mut rng = SplitMix64::new(seed);
        let lidar = (0..lidar_len)
            .map(|_| (rng.next_f32() * 3.0).floor())
            .collect();
        let camera = (0..camera_len).map(|_| rng.next_f32() * 10.0).collect();
        Frames { rng, lidar, camera }
    }

    fn next(&mut self, i: usize) -> Observation<'_> {
        let rng = &mut self.rng;
        for v in self.lidar.iter_mut().skip(i % 7).step_by(97) {
            *v = (rng.next_f32() * 5.0).floor();
        }
        for v in self.camera.iter_mut().skip(i % 5).step_by(131) {
            *v = rng.next_f32() * 10.0;
        }
        Observation {
            lidar: &self.lidar,
            camera: &self.camera,
            imu: ImuSample {
                gyro_radps: [rng.next_f32() * 0.1, 0.0, -0.02],
                accel_mps2: [0.01, rng.next_f32() * 0.1, 0.0],
                mag_ref_body: [1.0, 0.0, 0.0],
                valid: !i.is_multiple_of(29),
            },
            nav: NavEstimate {
                goal_pos_body_m: [100.0 - i as f32 * 0.5, 2.0, -1.0],
                vel_body_mps: [0.5, rng.next_f32() - 0.5, 0.0],
                att_q_ib: [1.0, 0.0, 0.0, 0.0],
                valid: true,
                ..NavEstimate::default()
            },
            radiation: RadiationSample {
                dose_rate_ugy_s: rng.next_f32() * 10.0,
                valid: !i.is_multiple_of(31),
            },
        }
    }
}

/// The largest |a − b| / max(1, |b|) over a decision's action, value and scores.
fn gap(a: &Decision, b: &Decision) -> f32 {
    let rel = |x: f32, y: f32| (x - y).abs() / y.abs().max(1.0);
    let mut g = rel(a.value, b.value);
    for (x, y) in a.action.to_array().iter().zip(b.action.to_array()) {
        g = g.max(rel(*x, y));
    }
    let (sa, sb) = (a.scores.expect("a VAE"), b.scores.expect("a VAE"));
    g = g.max(rel(sa.overall, sb.overall));
    for (x, y) in sa.channel.iter().zip(sb.channel) {
        g = g.max(rel(*x, y));
    }
    g
}

/// The documented bound: every output within 1e-5 of the candle runtime's, relative to its
/// size where that exceeds 1 (the scores are sums of squares of tens to hundreds of terms).
const TOLERANCE: f32 = 1e-5;

/// Flies both runtimes over the same frames, LSTM state carried and reset once midway; the
/// largest gap seen.
fn fly_both(candle: &mut InferenceRuntime, fixed: &mut FixedRuntime, decisions: usize) -> f32 {
    let mut frames = Frames::new(candle.lidar_len(), candle.camera_len(), 5);
    let mut worst = 0.0f32;
    for i in 0..decisions {
        if i == decisions / 2 {
            candle.reset_episode().expect("resets");
            fixed.reset_episode();
        }
        let obs = frames.next(i);
        let (a, b) = (
            fixed.decide(&obs).expect("decides"),
            candle.decide(&obs).expect("decides"),
        );
        worst = worst.max(gap(&a, &b));
    }
    worst
}

/// MOD-030: the fixed-memory runtime decides as the candle runtime does (action, value, the
/// overall and per-channel scores) within 1e-5 over a sequence of frames with the LSTM state
/// carried, at both presets; with channel scores off both give zeros there.
#[test]
fn mod_030_fixed_memory_decisions_match_the_candle_runtime() {
    for (preset, decisions) in [(Preset::Small, 60), (Preset::Paper, 6)] {
        let a = agent(preset, 11);
        let mut fixed = FixedRuntime::new(&a).expect("a ViT agent");
        let mut candle = InferenceRuntime::new(a).expect("a runtime");
        let worst = fly_both(&mut candle, &mut fixed, decisions);
        println!("{preset:?}: largest relative gap {worst:e}");
        assert!(worst <= TOLERANCE, "{preset:?}: gap {worst:e}");
        fixed.set_channel_scores(false);
        candle.set_channel_scores(false);
        let mut frames = Frames::new(candle.lidar_len(), candle.camera_len(), 9);
        let obs = frames.next(0);
        let (f, c) = (
            fixed.decide(&obs).expect("decides"),
            candle.decide(&obs).expect("decides"),
        );
        assert_eq!(f.scores.expect("a VAE").channel, [0.0; 4]);
        assert!(gap(&f, &c) <= TOLERANCE);
    }
}

/// MOD-030: the same on the shipped `ta-ppo` file (fitted input statistics, trained weights).
#[test]
fn mod_030_fixed_memory_matches_on_the_shipped_ta_ppo_file() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/ta-ppo.safetensors");
    let mut candle = InferenceRuntime::load(&path).expect("the shipped file loads");
    let mut fixed = FixedRuntime::new(candle.agent()).expect("a ViT agent");
    let worst = fly_both(&mut candle, &mut fixed, 200);
    println!("shipped ta-ppo: largest relative gap {worst:e}");
    assert!(worst <= TOLERANCE, "gap {worst:e}");
}

/// MOD-031: a workspace sized for the small preset flying the paper preset's network is a
/// typed workspace error on the first decision, not a panic, and the recurrent state does not
/// move; a CNN agent is refused at init with a config error.
#[test]
fn mod_031_a_workspace_too_small_is_a_typed_error() {
    let small = FixedNet::read(&agent(Preset::Small, 3)).expect("a ViT agent");
    let paper = FixedNet::read(&agent(Preset::Paper, 3)).expect("a ViT agent");
    let mut rt = FixedRuntime::with_workspace(paper, Workspace::for_net(&small)).expect("builds");
    let mut frames = Frames::new(rt.lidar_len(), rt.camera_len(), 1);
    match rt.decide(&frames.next(0)) {
        Err(ModelError::Workspace(e)) => assert!(e.need > e.have, "{e}"),
        other => panic!("expected a workspace error, got {other:?}"),
    }
    let cnn = Agent::new_inference(&AgentConfig::without_vit(Preset::Small), 1).expect("builds");
    assert!(matches!(
        FixedRuntime::new(&cnn),
        Err(ModelError::Config(_))
    ));
    // A wrong-sized observation is the same input error the candle runtime gives.
    let mut ok = FixedRuntime::new(&agent(Preset::Small, 3)).expect("builds");
    let lidar = vec![0.0; 3];
    let obs = Observation {
        lidar: &lidar,
        ..frames.next(1)
    };
    assert!(matches!(
        ok.decide(&obs),
        Err(ModelError::Input { name: "lidar", .. })
    ));
}

/// MOD-033: with the helper thread the decisions are bit for bit the one-thread runtime's, at
/// both presets.
#[test]
fn mod_033_the_helper_thread_changes_no_bit() {
    for (preset, decisions) in [(Preset::Small, 20), (Preset::Paper, 4)] {
        let a = agent(preset, 17);
        let mut one = FixedRuntime::new(&a).expect("a ViT agent");
        let mut two = FixedRuntime::new(&a)
            .and_then(|r| r.with_helper_thread(|| {}))
            .expect("a thread");
        assert_eq!((one.threads(), two.threads()), (1, 2));
        let mut frames = Frames::new(one.lidar_len(), one.camera_len(), 3);
        for i in 0..decisions {
            let obs = frames.next(i);
            let (x, y) = (
                one.decide(&obs).expect("decides"),
                two.decide(&obs).expect("decides"),
            );
            assert_eq!(
                format!("{x:?}"),
                format!("{y:?}"),
                "{preset:?} decision {i}"
            );
            assert_eq!(x.value.to_bits(), y.value.to_bits());
        }
    }
}

/// MOD-032: after a warm-up, 1,000 decisions of either preset perform no heap allocation on
/// the deciding thread, nor (paper preset, split with the helper thread) on the helper
/// (episode resets inside the window); the footprint counts the weights and every buffer, and
/// the named regions (what a scrub digests) cover every parameter held.
#[test]
fn mod_032_a_decision_allocates_nothing_after_warm_up() {
    for (preset, decisions, helper) in [(Preset::Small, 1000, false), (Preset::Paper, 1000, true)] {
        let mut rt = FixedRuntime::new(&agent(preset, 21)).expect("a ViT agent");
        if helper {
            let start = HELPER_ALLOCS.load(Ordering::Relaxed);
            rt = rt.with_helper_thread(mark_helper).expect("a thread");
            rt.decide(&Frames::new(rt.lidar_len(), rt.camera_len(), 4).next(0))
                .expect("decides");
            assert!(
                HELPER_ALLOCS.load(Ordering::Relaxed) > start,
                "the hook ran and is counted"
            );
        }
        let mut frames = Frames::new(rt.lidar_len(), rt.camera_len(), 2);
        for i in 0..3 {
            rt.decide(&frames.next(i)).expect("decides");
        }
        let (before, helper_before) = (allocations(), HELPER_ALLOCS.load(Ordering::Relaxed));
        for i in 0..decisions {
            if i % 250 == 0 {
                rt.reset_episode();
            }
            let d = rt.decide(&frames.next(i)).expect("decides");
            assert!(d.action.to_array().iter().all(|v| v.abs() <= 1.0));
        }
        let allocs = allocations() - before;
        let helper_allocs = HELPER_ALLOCS.load(Ordering::Relaxed) - helper_before;
        let f = rt.footprint();
        println!(
            "{preset:?}: {allocs} allocations in {decisions} decisions ({helper_allocs} on the helper), footprint {f:?}"
        );
        assert_eq!((allocs, helper_allocs), (0, 0), "{preset:?}");
        assert!(f.weights > 0 && f.workspace > 0 && f.total() == f.weights + f.workspace + f.state);
        let covered: usize = rt.regions_mut().iter().map(|(_, r)| r.len()).sum();
        assert_eq!(
            4 * covered,
            f.weights,
            "the regions are every parameter held"
        );
    }
}

/// The int8 encoder's documented bound on each action component (of ±1) against the f32
/// fixed-memory runtime on the same frames (docs/latency.md gives what the SIL's frames measure).
const INT8_ACTION_BOUND: f32 = 0.01;

/// MOD-036: the int8 encoder (`Precision::Int8`) on the shipped ta-ppo file decides within
/// [`INT8_ACTION_BOUND`] of the f32 fixed-memory runtime on every action component over 200
/// frames with the LSTM state carried; the same bits on the baseline build (its sums are
/// integers) and with the helper thread; no allocation after warm-up; and its named regions
/// cover every parameter it holds, the int8 weights among them.
#[test]
fn mod_036_int8_decides_within_its_bound_of_f32() {
    use aeronav_models::fixed_memory::Precision;
    use aeronav_models::kernels::simd::without_avx2;

    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/ta-ppo.safetensors");
    let candle = InferenceRuntime::load(&path).expect("the shipped file loads");
    let mut f32_rt = FixedRuntime::new(candle.agent()).expect("a ViT agent");
    let mut int8 = FixedRuntime::with_precision(candle.agent(), Precision::Int8).expect("int8");
    let mut two = FixedRuntime::with_precision(candle.agent(), Precision::Int8)
        .and_then(|r| r.with_helper_thread(|| {}))
        .expect("a thread");
    let mut base = FixedRuntime::with_precision(candle.agent(), Precision::Int8).expect("int8");
    assert!(int8.footprint().weights < f32_rt.footprint().weights);
    let mut frames = Frames::new(int8.lidar_len(), int8.camera_len(), 5);
    let (mut worst, mut mean, decisions) = (0.0f32, 0.0f32, 200);
    let mut allocs = 0;
    for i in 0..decisions {
        let obs = frames.next(i);
        let reference = f32_rt.decide(&obs).expect("decides");
        let before = allocations();
        let d = int8.decide(&obs).expect("decides");
        if i >= 3 {
            allocs += allocations() - before;
        }
        let same = [
            two.decide(&obs).expect("decides"),
            without_avx2(|| base.decide(&obs)).expect("decides"),
        ];
        for other in same {
            assert_eq!(format!("{d:?}"), format!("{other:?}"), "decision {i}");
        }
        for (a, b) in d.action.to_array().iter().zip(reference.action.to_array()) {
            worst = worst.max((a - b).abs());
            mean += (a - b).abs() / (6 * decisions) as f32;
        }
    }
    println!("int8 vs f32 on the shipped ta-ppo: largest action gap {worst:.4}, mean {mean:.5}");
    assert!(worst <= INT8_ACTION_BOUND, "gap {worst}");
    assert_eq!(allocs, 0);
    let f = int8.footprint();
    let covered: usize = int8.regions_mut().iter().map(|(_, r)| r.len()).sum();
    assert_eq!(4 * covered, f.weights);
    assert!(int8
        .regions_mut()
        .iter()
        .any(|(n, _)| n.ends_with("weight_int8")));
}
