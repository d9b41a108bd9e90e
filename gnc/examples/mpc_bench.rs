//! MPC solve-time benchmark: 1,000 closed-loop cycles through a debris field on the test plant,
//! with perfect navigation. Prints p50/p99/max solve time and writes `docs/mpc_bench.md`.
//!
//! Run: `cargo run --release -p aeronav-gnc --example mpc_bench` (add `-- --no-write` to only
//! print; prefix `taskset -c 1` to pin it to one core).

use fsw::icd::{ActuatorCommand, MpcStatus};
use gnc::allocation::{allocate, Saturation};
use gnc::mpc::{Mpc, MpcConfig, MpcResultExt, Obstacle};
use gnc::sim::{RigidBodyPlant, Rng};
use gnc::vehicle::DT_S;
use nalgebra::{UnitQuaternion, Vector3};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::time::Instant;

const CYCLES: usize = 1000;
const SEED: u64 = 20261213;
const N_DEBRIS: usize = 40;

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

fn main() {
    let write = !std::env::args().any(|a| a == "--no-write");
    let mut rng = Rng::new(SEED);
    let start = Vector3::new(60.0, 8.0, -5.0);
    let debris = debris_field(&mut rng, &start);
    let cfg = MpcConfig::default();
    let mut mpc = match Mpc::new(cfg) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("MPC setup failed: {e}");
            std::process::exit(1);
        }
    };
    let mut plant = RigidBodyPlant::new(start, UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7));
    let mut wall = Vec::with_capacity(CYCLES);
    let mut iters = Vec::with_capacity(CYCLES);
    let mut outcomes: BTreeMap<String, usize> = BTreeMap::new();
    let mut min_clear = f64::INFINITY;
    let mut reached_at = None;
    let mut active_max = 0;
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
        active_max = active_max.max(in_range);
        let t0 = Instant::now();
        let res = mpc.step_nav(&nav, &obs);
        wall.push(t0.elapsed().as_secs_f64());
        *outcomes.entry(format!("{:?}", res.status())).or_default() += 1;
        let cmd = match &res {
            Ok(sol) => {
                iters.push(sol.iterations as f64);
                sol.command
            }
            Err(_) => ActuatorCommand::ZERO,
        };
        let (w, _) = allocate(&cmd, Saturation::PerAxis);
        plant.step(&w, Vector3::zeros(), DT_S);
        for (c, r) in &debris {
            min_clear = min_clear.min((plant.pos_i - c).norm() - r);
        }
        if reached_at.is_none() && plant.pos_i.norm() < 0.5 && plant.vel_i.norm() < 0.1 {
            reached_at = Some(cycle + 1);
        }
    }
    let mut w = wall.clone();
    w.sort_by(f64::total_cmp);
    let mut it = iters.clone();
    it.sort_by(f64::total_cmp);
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
    let solved = outcomes
        .get(&format!("{:?}", MpcStatus::Solved))
        .copied()
        .unwrap_or(0);

    let mut md = String::new();
    let _ = writeln!(md, "# MPC solve-time benchmark (GNC-030)\n");
    let _ = writeln!(
        md,
        "Generated by `cargo run --release -p aeronav-gnc --example mpc_bench`."
    );
    let _ = writeln!(md, "Machine: {cpu}, {threads} hardware threads visible, shared with other jobs; Clarabel runs single-threaded (QDLDL).\n");
    let _ = writeln!(md, "Scenario: {CYCLES} closed-loop cycles (50 ms each) on the double-integrator test plant with perfect navigation, start 61 m from the goal, {N_DEBRIS} static debris spheres (radius 0.25–2.5 m, half within 8 m of the start–goal segment), seed {SEED}. Horizon N = {}, {} obstacle slots, time limit {} ms. A failed cycle flies zero thrust.\n", cfg.horizon, cfg.max_obstacles, cfg.time_limit_s * 1e3);
    let _ = writeln!(md, "| figure | p50 | p99 | max | target |");
    let _ = writeln!(md, "|---|---|---|---|---|");
    let _ = writeln!(
        md,
        "| MPC cycle (update + solve), wall clock, ms | {:.3} | {:.3} | {:.3} | p50 ≤ 2, p99 ≤ 5 |",
        ms(percentile(&w, 0.5)),
        ms(percentile(&w, 0.99)),
        ms(w[w.len() - 1])
    );
    if !it.is_empty() {
        let _ = writeln!(
            md,
            "| interior-point iterations (solved cycles) | {:.0} | {:.0} | {:.0} | |",
            percentile(&it, 0.5),
            percentile(&it, 0.99),
            it[it.len() - 1]
        );
    }
    let _ = writeln!(md);
    let _ = writeln!(
        md,
        "Outcomes: {}.",
        outcomes
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(md, "Closest approach to any debris surface: {min_clear:.2} m (vehicle radius 0.5 m). Most debris within the {} m selection range at once: {active_max}.", cfg.obstacle_range_m);
    let _ = writeln!(
        md,
        "Goal (within 0.5 m, under 0.1 m/s) reached at cycle: {}.",
        reached_at.map_or("not reached".to_string(), |c| c.to_string())
    );
    let _ = writeln!(
        md,
        "Final distance to the goal: {:.2} m, speed {:.2} m/s.",
        plant.pos_i.norm(),
        plant.vel_i.norm()
    );
    let _ = writeln!(md, "Solved {solved} of {CYCLES} cycles.\n");
    let _ = writeln!(md, "The wall clock is measured around `Mpc::step_nav` (state conversion, obstacle selection and linearization, the in-place data update and the solve). Clarabel's own `solve_time` is not used: it includes the one-off setup time.");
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
