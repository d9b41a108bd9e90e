//! MPC solve-time benchmark: 1,000 closed-loop cycles through a debris field on the test plant,
//! with perfect navigation. Prints p50/p99/max solve time and writes `docs/mpc_bench.md`.
//!
//! Run: `cargo run --release -p aeronav-gnc --example mpc_bench` (add `-- --no-write` to only
//! print; prefix `taskset -c 1` to pin it to one core). `-- --kkt-refinement` flies Clarabel's
//! default KKT refinement instead of ours (off) for an A/B; it only prints.

use fsw::icd::ActuatorCommand;
use gnc::allocation::{allocate, Saturation};
use gnc::mpc::{KeepOut, Mpc, MpcConfig, MpcResultExt, Obstacle};
use gnc::sim::{RigidBodyPlant, Rng};
use gnc::vehicle::DT_S;
use nalgebra::{UnitQuaternion, Vector3};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::time::Instant;

const CYCLES: usize = 1000;
const SEED: u64 = 20261213;
const N_DEBRIS: usize = 40;
const REPEATS: usize = 3;

/// CPU time of the calling thread, s: unlike the wall clock it does not count the time other
/// jobs on this shared machine hold the core, so it is the solve's own cost on one core.
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_THREAD_CPUTIME_ID is supported on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Debris as SPEC §4 places it: half within 8 m of the start-goal segment (so avoidance
/// matters), the rest around it; none within 3 m of the start or the goal.
fn debris_field(rng: &mut Rng, start: &Vector3<f64>) -> Vec<(Vector3<f64>, f64)> {
    let mut out = Vec::new();
    while out.len() < N_DEBRIS {
        let r = rng.range(0.25, 2.5);
        let along = rng.range(0.1, 0.9);
        let spread = if out.len() % 2 == 0 { 8.0 } else { 25.0 };
        let c = start * along + Vector3::from(rng.normal3(spread / 2.0));
        let clear_start = (c - start).norm() - r;
        let clear_goal = c.norm() - r;
        if clear_start > 3.0 && clear_goal > 3.0 {
            out.push((c, r));
        }
    }
    out
}

/// One closed-loop run's figures.
struct RunStats {
    wall: Vec<f64>,
    cpu: Vec<f64>,
    iters: Vec<f64>,
    outcomes: BTreeMap<String, usize>,
    min_clear: f64,
    reached_at: Option<usize>,
    active_max: usize,
    final_dist: f64,
    final_speed: f64,
}

fn run(
    cfg: MpcConfig,
    debris: &[(Vector3<f64>, f64)],
    start: Vector3<f64>,
) -> Result<RunStats, String> {
    let mut mpc = Mpc::new(cfg).map_err(|e| format!("MPC setup failed: {e}"))?;
    let mut plant = RigidBodyPlant::new(start, UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7));
    let mut st = RunStats {
        wall: Vec::with_capacity(CYCLES),
        cpu: Vec::with_capacity(CYCLES),
        iters: Vec::with_capacity(CYCLES),
        outcomes: BTreeMap::new(),
        min_clear: f64::INFINITY,
        reached_at: None,
        active_max: 0,
        final_dist: 0.0,
        final_speed: 0.0,
    };
    for cycle in 0..CYCLES {
        let q = plant.q_ib.quaternion();
        let nav = fsw::icd::NavEstimate {
            goal_pos_body_m: (plant.q_ib * -plant.pos_i).map(|x| x as f32).into(),
            vel_body_mps: (plant.q_ib * plant.vel_i).map(|x| x as f32).into(),
            att_q_ib: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
            omega_body_radps: plant.omega_b.map(|x| x as f32).into(),
            valid: true,
            ..Default::default()
        };
        let obs: Vec<Obstacle> = debris
            .iter()
            .map(|(c, r)| Obstacle {
                centre_body_m: (plant.q_ib * (c - plant.pos_i)).into(),
                radius_m: *r,
            })
            .collect();
        let in_range = obs
            .iter()
            .filter(|o| {
                Vector3::from(o.centre_body_m).norm() - o.radius_m - cfg.inflation_m
                    <= cfg.obstacle_range_m
            })
            .count();
        st.active_max = st.active_max.max(in_range);
        let c0 = thread_cpu_s();
        let t0 = Instant::now();
        let res = mpc.step_nav(&nav, &obs);
        st.wall.push(t0.elapsed().as_secs_f64());
        st.cpu.push(thread_cpu_s() - c0);
        *st.outcomes
            .entry(format!("{:?}", res.status()))
            .or_default() += 1;
        let cmd = match &res {
            Ok(sol) => {
                st.iters.push(sol.iterations as f64);
                sol.command
            }
            Err(_) => ActuatorCommand::ZERO,
        };
        let (w, _) = allocate(&cmd, Saturation::PerAxis);
        plant.step(&w, Vector3::zeros(), DT_S);
        for (c, r) in debris {
            st.min_clear = st.min_clear.min((plant.pos_i - c).norm() - r);
        }
        if st.reached_at.is_none() && plant.pos_i.norm() < 0.5 && plant.vel_i.norm() < 0.1 {
            st.reached_at = Some(cycle + 1);
        }
    }
    st.final_dist = plant.pos_i.norm();
    st.final_speed = plant.vel_i.norm();
    st.wall.sort_by(f64::total_cmp);
    st.cpu.sort_by(f64::total_cmp);
    st.iters.sort_by(f64::total_cmp);
    Ok(st)
}

fn main() {
    let refine = std::env::args().any(|a| a == "--kkt-refinement");
    let write = !refine && !std::env::args().any(|a| a == "--no-write");
    let mut rng = Rng::new(SEED);
    let start = Vector3::new(60.0, 8.0, -5.0);
    let debris = debris_field(&mut rng, &start);
    let cfg = MpcConfig {
        kkt_refinement: refine,
        ..MpcConfig::default()
    };
    let mut runs = Vec::new();
    for _ in 0..REPEATS {
        match run(cfg, &debris, start) {
            Ok(r) => runs.push(r),
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(1);
            }
        }
    }
    let ms = |x: f64| x * 1e3;
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let threads = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(0);
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let load = load.split_whitespace().next().unwrap_or("?").to_string();

    let mut md = String::new();
    let _ = writeln!(md, "# MPC solve-time benchmark (GNC-030)\n");
    let _ = writeln!(md, "Generated by `cargo run --release -p aeronav-gnc --example mpc_bench` (it writes this file).");
    let _ = writeln!(md, "Machine: {cpu}, {threads} hardware threads visible, shared with other jobs (1-min load average {load} at the end); Clarabel runs single-threaded (QDLDL), so each solve uses one core.\n");
    let _ = writeln!(md, "Scenario: {CYCLES} closed-loop cycles (50 ms each) on the double-integrator test plant with perfect navigation, start 61 m from the goal, {N_DEBRIS} static debris spheres (radius 0.25–2.5 m, half within 8 m of the start–goal segment), seed {SEED}. Horizon N = {}, {} obstacle slots, time limit {} ms, KKT refinement {}, keep-out rows {}. A failed cycle flies zero thrust. The run is repeated {REPEATS} times (same problems unless a time-out changes the trajectory).\n", cfg.horizon, cfg.max_obstacles, cfg.time_limit_s * 1e3, if cfg.kkt_refinement { "on" } else { "off" }, keep_out_text(cfg.keep_out));
    let _ = writeln!(md, "| run | wall clock p50 ms | p99 ms | max ms | thread CPU p50 ms | p99 ms | max ms | IPM iterations p50 / p99 / max | outcomes |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|");
    for (i, r) in runs.iter().enumerate() {
        let (w, it) = (&r.wall, &r.iters);
        let its = if it.is_empty() {
            "-".to_string()
        } else {
            format!(
                "{:.0} / {:.0} / {:.0}",
                percentile(it, 0.5),
                percentile(it, 0.99),
                it[it.len() - 1]
            )
        };
        let c = &r.cpu;
        let _ = writeln!(
            md,
            "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {its} | {} |",
            i + 1,
            ms(percentile(w, 0.5)),
            ms(percentile(w, 0.99)),
            ms(w[w.len() - 1]),
            ms(percentile(c, 0.5)),
            ms(percentile(c, 0.99)),
            ms(c[c.len() - 1]),
            r.outcomes
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let mut pooled: Vec<f64> = runs.iter().flat_map(|r| r.wall.iter().copied()).collect();
    pooled.sort_by(f64::total_cmp);
    let mut pooled_cpu: Vec<f64> = runs.iter().flat_map(|r| r.cpu.iter().copied()).collect();
    pooled_cpu.sort_by(f64::total_cmp);
    let _ = writeln!(
        md,
        "| all | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | | targets: p50 ≤ 2, p99 ≤ 5 (SPEC §6) |\n",
        ms(percentile(&pooled, 0.5)),
        ms(percentile(&pooled, 0.99)),
        ms(pooled[pooled.len() - 1]),
        ms(percentile(&pooled_cpu, 0.5)),
        ms(percentile(&pooled_cpu, 0.99)),
        ms(pooled_cpu[pooled_cpu.len() - 1])
    );
    let r = &runs[0];
    let _ = writeln!(md, "Run 1: closest approach to any debris surface {:.2} m (vehicle radius 0.5 m); at most {} debris within the {} m selection range at once; goal (within 0.5 m, under 0.1 m/s) {}; final distance {:.2} m at {:.2} m/s.\n", r.min_clear, r.active_max, cfg.obstacle_range_m, r.reached_at.map_or("not reached in 50 s".to_string(), |c| format!("reached at cycle {c}")), r.final_dist, r.final_speed);
    let _ = writeln!(md, "The wall clock is measured around `Mpc::step_nav` (state conversion, obstacle selection and linearization, the in-place data update and the solve). That is what the cycle pays on this machine; the thread CPU time (`CLOCK_THREAD_CPUTIME_ID`) over the same call leaves out the time other jobs held the core, so it is the cost on one dedicated core. Clarabel's own `solve_time` covers the solve alone.");
    print!("{md}");
    if write {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/mpc_bench.md");
        if let Err(e) = std::fs::write(path, &md) {
            eprintln!("could not write {path}: {e}");
            std::process::exit(1);
        }
        eprintln!("wrote {path}");
    }
}

/// How the bench page names the keep-out formulation.
fn keep_out_text(k: KeepOut) -> String {
    match k {
        KeepOut::Hard => "hard".into(),
        KeepOut::Soft { linear, quadratic } => {
            format!("soft (one slack per row, priced {linear}·σ + {quadratic}·σ²)")
        }
    }
}
