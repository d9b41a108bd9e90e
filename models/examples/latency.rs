//! Decision latency per module (perception, policy head, detector, total) for both presets on
//! one and two threads, for the candle runtime and the fixed-memory one (f32, and its encoder in
//! int8), with
//! allocations per decision and the fixed-memory runtime's footprint; writes docs/latency.md.
//!
//! cargo run -p aeronav-models --release --example latency [-- --quick]
//!
//! Thread count is fixed per process (candle reads RAYON_NUM_THREADS once), so the parent
//! re-runs itself as a child per (preset, threads) and collects one result line from each.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use aeronav_models::config::{AgentConfig, Preset};
use aeronav_models::features::Observation as Obs;
use aeronav_models::fixed_memory::Precision;
use aeronav_models::rng::SplitMix64;
use aeronav_models::runtime::ModuleTimes;
use aeronav_models::{Agent, Decision, FixedRuntime, InferenceRuntime};
use fsw::icd::{ImuSample, NavEstimate, RadiationSample};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn pct(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let i = ((v.len() as f64 - 1.0) * p).round() as usize;
    v[i.min(v.len() - 1)]
}

/// CPU time of the whole process (all threads), ms: unlike the wall clock, time other jobs hold
/// the cores does not count, so on one thread it is the cost on a dedicated core.
fn cpu_ms() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_PROCESS_CPUTIME_ID is supported on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 * 1e-6
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// Either runtime, over the same agent.
enum Runtime {
    Candle(InferenceRuntime),
    Fixed(Box<FixedRuntime>),
}

impl Runtime {
    fn decide_timed(&mut self, obs: &Obs<'_>) -> aeronav_models::Result<(Decision, ModuleTimes)> {
        match self {
            Runtime::Candle(r) => r.decide_timed(obs),
            Runtime::Fixed(r) => r.decide_timed(obs),
        }
    }

    /// Values the LiDAR grid and the camera frame must hold.
    fn input_lens(&self) -> (usize, usize) {
        match self {
            Runtime::Candle(r) => (r.lidar_len(), r.camera_len()),
            Runtime::Fixed(r) => (r.lidar_len(), r.camera_len()),
        }
    }

    /// Weights + workspace + state, KB (the fixed-memory runtime's; the candle runtime's
    /// intermediates are allocated per decision).
    fn footprint(&self) -> String {
        match self {
            Runtime::Candle(_) => "–".into(),
            Runtime::Fixed(r) => {
                let f = r.footprint();
                let kb = |b: usize| b as f64 / 1024.0;
                format!(
                    "{:.0} + {:.0} + {:.1} = {:.0}",
                    kb(f.weights),
                    kb(f.workspace),
                    kb(f.state),
                    kb(f.total())
                )
            }
        }
    }
}

fn child(
    preset: &str,
    n: usize,
    channels: bool,
    runtime: &str,
) -> Result<String, Box<dyn std::error::Error>> {
    let p = if preset == "paper" {
        Preset::Paper
    } else {
        Preset::Small
    };
    let mut cfg = AgentConfig::ta_ppo(p);
    cfg.channel_vae = cfg.vae.clone();
    let agent = Agent::new_inference(&cfg, 1)?;
    let mut rt = if runtime != "candle" {
        let precision = match runtime {
            "int8" => Precision::Int8,
            _ => Precision::F32,
        };
        let mut r = FixedRuntime::with_precision(&agent, precision)?;
        if std::env::var("RAYON_NUM_THREADS").as_deref() == Ok("2") {
            r = r.with_helper_thread(|| {})?;
        }
        r.set_channel_scores(channels);
        Runtime::Fixed(Box::new(r))
    } else {
        let mut r = InferenceRuntime::new(agent)?;
        r.set_channel_scores(channels);
        Runtime::Candle(r)
    };
    let (lidar_len, camera_len) = rt.input_lens();
    let mut rng = SplitMix64::new(2);
    let lidar: Vec<f32> = (0..lidar_len).map(|_| rng.next_f32()).collect();
    let camera: Vec<f32> = (0..camera_len).map(|_| rng.next_f32()).collect();
    let obs = Obs {
        lidar: &lidar,
        camera: &camera,
        imu: ImuSample {
            mag_ref_body: [1.0, 0.0, 0.0],
            valid: true,
            ..Default::default()
        },
        nav: NavEstimate {
            goal_pos_body_m: [100.0, 0.0, 0.0],
            att_q_ib: [1.0, 0.0, 0.0, 0.0],
            valid: true,
            ..Default::default()
        },
        radiation: RadiationSample {
            dose_rate_ugy_s: 1.0,
            valid: true,
        },
    };
    for _ in 0..(n / 10).max(3) {
        rt.decide_timed(&obs)?;
    }
    // Sized before the count starts: the bench's own pushes are not the runtime's allocations.
    let (mut per, mut pol, mut det, mut tot, mut cpu) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    let a0 = ALLOCS.load(Ordering::Relaxed);
    for _ in 0..n {
        let (t, c) = (std::time::Instant::now(), cpu_ms());
        let (_, m) = rt.decide_timed(&obs)?;
        tot.push(ms(t.elapsed()));
        cpu.push(cpu_ms() - c);
        per.push(ms(m.perception));
        pol.push(ms(m.policy));
        det.push(ms(m.detector));
    }
    let allocs = (ALLOCS.load(Ordering::Relaxed) - a0) as f64 / n as f64;
    let mut cols = Vec::new();
    for v in [&mut per, &mut pol, &mut det, &mut tot] {
        cols.push(format!(
            "{:.3} / {:.3} / {:.3}",
            pct(v, 0.5),
            pct(v, 0.99),
            pct(v, 1.0)
        ));
    }
    let cpu_col = format!("{:.3} / {:.3}", pct(&mut cpu, 0.5), pct(&mut cpu, 0.99));
    Ok(format!(
        "{} | {cpu_col} | {:.0} | {}",
        cols.join(" | "),
        allocs,
        rt.footprint()
    ))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // Before any thread exists: candle otherwise re-reads /proc/cpuinfo per matmul.
    aeronav_models::threads::pin_thread_count();
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("--child") {
        let n: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(100);
        let channels = args.get(4).map(String::as_str) != Some("z-only");
        let runtime = args.get(5).map_or("candle", String::as_str);
        println!("{}", child(&args[2], n, channels, runtime)?);
        return Ok(());
    }
    let quick = args.iter().any(|a| a == "--quick");
    let exe = std::env::current_exe()?;
    let mut rows = Vec::new();
    for (preset, n) in [
        ("small", if quick { 200 } else { 2000 }),
        ("paper", if quick { 20 } else { 200 }),
    ] {
        for (threads, scores, runtime) in [
            (1, "channels", "candle"),
            (2, "channels", "candle"),
            (1, "z-only", "candle"),
            (2, "z-only", "candle"),
            (1, "channels", "fixed"),
            (2, "channels", "fixed"),
            (1, "z-only", "fixed"),
            (2, "z-only", "fixed"),
            (1, "channels", "int8"),
            (2, "channels", "int8"),
        ] {
            let out = std::process::Command::new(&exe)
                .args(["--child", preset, &n.to_string(), scores, runtime])
                .env("RAYON_NUM_THREADS", threads.to_string())
                .output()?;
            if !out.status.success() {
                return Err(
                    format!("child failed: {}", String::from_utf8_lossy(&out.stderr)).into(),
                );
            }
            let line = String::from_utf8(out.stdout)?.trim().to_string();
            let scoring = if scores == "channels" {
                "z_perct + 4 channel VAEs (ta-ppo)"
            } else {
                "z_perct only (ta-ppo-fused)"
            };
            let runtime = match runtime {
                "fixed" => "fixed-memory",
                "int8" => "fixed-memory, int8 encoder",
                _ => "candle",
            };
            let row = format!("| {preset} | {runtime} | {threads} | {scoring} | {n} | {line} |");
            println!("{row}");
            rows.push(row);
        }
    }
    let table = format!(
        "| preset | runtime | threads | VAE scores | decisions | perception p50 / p99 / max ms | policy head | detector | total | total CPU time p50 / p99 ms (all threads) | allocations / decision | footprint KB: weights + workspace + state |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n{}\n",
        rows.join("\n")
    );
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/latency.md");
    let doc = std::fs::read_to_string(&path)?;
    match aeronav_models::doc_table::splice_marked(&doc, "latency-table", &table) {
        Some(new) => {
            std::fs::write(&path, new)?;
            println!("wrote {}", path.display());
        }
        None => println!(
            "{} has no latency-table markers; not written",
            path.display()
        ),
    }
    Ok(())
}
