//! MOD-007: the inference runtime keeps a flat live heap over many decisions. This test binary
//! alone installs a counting global allocator.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicIsize, AtomicUsize, Ordering};

use aeronav_models::config::{AgentConfig, Preset};
use aeronav_models::features::Observation;
use aeronav_models::rng::SplitMix64;
use aeronav_models::{Agent, InferenceRuntime};
use fsw::icd::{ImuSample, NavEstimate, RadiationSample};

struct Counting;

static LIVE: AtomicIsize = AtomicIsize::new(0);
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        LIVE.fetch_add(l.size() as isize, Ordering::Relaxed);
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size() as isize, Ordering::Relaxed);
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        LIVE.fetch_add(new as isize - l.size() as isize, Ordering::Relaxed);
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        System.realloc(p, l, new)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

const DECISIONS: usize = 10_000;
const WARMUP: usize = 50;
/// Episodes of this many decisions exercise `reset_episode` inside the measured window.
const EPISODE: usize = 2_400;

fn frame(
    rng: &mut SplitMix64,
    lidar: &mut [f32],
    camera: &mut [f32],
    i: usize,
) -> (ImuSample, NavEstimate, RadiationSample) {
    // Touch a slice of each buffer so every decision sees new data without reallocating.
    for v in lidar.iter_mut().skip(i % 7).step_by(97) {
        *v = rng.next_f32();
    }
    for v in camera.iter_mut().skip(i % 5).step_by(131) {
        *v = rng.next_f32();
    }
    let imu = ImuSample {
        gyro_radps: [rng.next_f32() * 0.1, 0.0, -0.02],
        accel_mps2: [0.01, rng.next_f32() * 0.1, 0.0],
        mag_ref_body: [1.0, 0.0, 0.0],
        valid: !i.is_multiple_of(97),
    };
    let nav = NavEstimate {
        goal_pos_body_m: [100.0 - i as f32 * 0.01, 2.0, -1.0],
        vel_body_mps: [0.5, 0.0, 0.0],
        att_q_ib: [1.0, 0.0, 0.0, 0.0],
        valid: true,
        ..NavEstimate::default()
    };
    let rad = RadiationSample {
        dose_rate_ugy_s: rng.next_f32() * 10.0,
        valid: true,
    };
    (imu, nav, rad)
}

#[test]
fn mod_007_ten_thousand_decisions_keep_the_live_heap_flat() {
    // The flight loop decides on one thread (SPEC §6's small-preset target is one thread); it
    // also halves candle's allocations (no job splitting) and the test's run time. Set before
    // the first candle op, which is when rayon and candle read it; this binary has one test.
    std::env::set_var("RAYON_NUM_THREADS", "1");
    let mut rt = InferenceRuntime::new(
        Agent::new_inference(&AgentConfig::ta_ppo(Preset::Small), 41).unwrap(),
    )
    .unwrap();
    let mut rng = SplitMix64::new(42);
    let mut lidar = vec![0.0f32; rt.lidar_len()];
    let mut camera = vec![0.0f32; rt.camera_len()];
    let mut baseline = 0isize;
    let mut max_growth = isize::MIN;
    let mut allocs_measured = 0usize;
    for i in 0..DECISIONS {
        if i % EPISODE == 0 {
            rt.reset_episode().unwrap();
        }
        let (imu, nav, radiation) = frame(&mut rng, &mut lidar, &mut camera, i);
        let obs = Observation {
            lidar: &lidar,
            camera: &camera,
            imu,
            nav,
            radiation,
        };
        let a0 = ALLOCS.load(Ordering::Relaxed);
        let d = rt.decide(&obs).unwrap();
        if i >= WARMUP {
            allocs_measured += ALLOCS.load(Ordering::Relaxed) - a0;
        }
        assert!(d.action.to_array().iter().all(|v| v.abs() <= 1.0));
        assert!(d.scores.is_some_and(|s| s.overall.is_finite()));
        let live = LIVE.load(Ordering::Relaxed);
        if i == WARMUP {
            baseline = live;
        } else if i > WARMUP {
            max_growth = max_growth.max(live - baseline);
        }
    }
    let per_decision = allocs_measured as f64 / (DECISIONS - WARMUP) as f64;
    println!("live heap growth after warm-up: {max_growth} bytes; {per_decision:.0} allocations per decision");
    assert!(
        max_growth <= 0,
        "live heap grew by {max_growth} bytes over {DECISIONS} decisions"
    );
}
