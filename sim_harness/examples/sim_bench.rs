//! Environment throughput benchmark (SPEC §6): env steps/s per core with the train and paper
//! sensors, real-time factor, LiDAR rays/s (culled direct casts vs rapier's BVH query pipeline),
//! and a 2-thread vector env. Prints a Markdown report and writes it to docs/sim_bench.md.
//!
//! cargo run --release -p aeronav-sim --example sim_bench [-- --steps N --out PATH]

use std::fmt::Write as _;
use std::time::Instant;

use aeronav_sim::config::{EnvConfig, SensorConfig};
use aeronav_sim::icd::ActuatorCommand;
use aeronav_sim::rng::{SimRng, Stream};
use aeronav_sim::sensors::lidar::Lidar;
use aeronav_sim::{Env, VecEnv};

fn action(rng: &mut SimRng) -> ActuatorCommand {
    let mut a = [0.0f32; 6];
    for x in a.iter_mut() {
        *x = rng.uniform(-1.0, 1.0) as f32;
    }
    ActuatorCommand::from_array(a)
}

/// Steps one env `steps` times with random actions, resetting finished episodes; returns
/// (steps/s, resets).
fn run_env(cfg: &EnvConfig, steps: u64, seed: u64) -> (f64, u64) {
    let Ok(mut env) = Env::new(cfg.clone()) else {
        return (0.0, 0);
    };
    let mut rng = SimRng::new(seed, Stream::Episode);
    let mut ep = seed;
    env.reset(ep);
    let mut resets = 1;
    let t0 = Instant::now();
    for _ in 0..steps {
        match env.step(&action(&mut rng), false) {
            Ok(s) if !(s.terminated || s.truncated) => {}
            _ => {
                ep += 1;
                env.reset(ep);
                resets += 1;
            }
        }
    }
    (steps as f64 / t0.elapsed().as_secs_f64(), resets)
}

fn run_vec(cfg: &EnvConfig, n: usize, steps: u64) -> f64 {
    let Ok(mut v) = VecEnv::new(cfg, n) else {
        return 0.0;
    };
    let seeds: Vec<u64> = (0..n as u64).map(|i| 1000 + i).collect();
    let _ = v.reset(&seeds);
    let mut rng = SimRng::new(5, Stream::Episode);
    let mut next_seed = 2000u64;
    let t0 = Instant::now();
    let rounds = steps / n as u64;
    for _ in 0..rounds {
        let acts: Vec<ActuatorCommand> = (0..n).map(|_| action(&mut rng)).collect();
        let Ok(res) = v.step(&acts, &vec![false; n]) else {
            break;
        };
        for (i, r) in res.iter().enumerate() {
            let over = !matches!(r, Ok(s) if !(s.terminated || s.truncated));
            if over {
                next_seed += 1;
                v.envs_mut()[i].reset(next_seed);
            }
        }
    }
    (rounds * n as u64) as f64 / t0.elapsed().as_secs_f64()
}

/// Rays/s of the culled LiDAR and of rapier's BVH on the same world; also checks they agree.
fn lidar_rays(sensors: &SensorConfig, scans: usize) -> (f64, f64, usize, usize, usize, f64) {
    let mut cfg = EnvConfig::paper();
    cfg.sensors = sensors.clone();
    cfg.world.debris_count = (80, 80);
    let Ok(mut env) = Env::new(cfg.clone()) else {
        return (0.0, 0.0, 0, 0, 0, 0.0);
    };
    env.reset(7);
    // One step so the broad phase (used by the BVH query) is built.
    let _ = env.step(&ActuatorCommand::ZERO, false);
    let Some(plant) = env.plant() else {
        return (0.0, 0.0, 0, 0, 0, 0.0);
    };
    let pose = plant.vehicle_pose();
    let mut views = Vec::new();
    plant.debris_views(&mut views);
    let mut lidar = Lidar::new(&cfg.sensors.lidar, SimRng::new(1, Stream::Lidar));
    let rays = cfg.sensors.lidar.rays_per_scan();
    let t0 = Instant::now();
    let mut culled = Vec::new();
    for _ in 0..scans {
        culled = lidar.true_ranges(&pose, &views, plant.debris());
    }
    let culled_rps = (rays * scans) as f64 / t0.elapsed().as_secs_f64();
    let cast_fraction = lidar.rays_cast() as f64 / (rays * scans) as f64;
    let o = [pose.translation.x, pose.translation.y, pose.translation.z];
    let bvh_scans = scans.div_ceil(10).max(1);
    let t1 = Instant::now();
    let mut bvh = vec![f32::INFINITY; rays];
    for _ in 0..bvh_scans {
        for ch in 0..16 {
            for col in 0..lidar.columns() {
                let db = lidar.ray_dir_body(ch, col);
                let d = pose.rotation * aeronav_sim_vec(db);
                let dir = [d.x, d.y, d.z];
                bvh[ch * lidar.columns() + col] = plant
                    .cast_ray_bvh(o, dir, cfg.sensors.lidar.max_range_m)
                    .unwrap_or(f32::INFINITY);
            }
        }
    }
    let bvh_rps = (rays * bvh_scans) as f64 / t1.elapsed().as_secs_f64();
    let hits_c = culled.iter().filter(|r| r.is_finite()).count();
    let hits_b = bvh.iter().filter(|r| r.is_finite()).count();
    let mismatches = culled
        .iter()
        .zip(&bvh)
        .filter(|(a, b)| {
            !(a == b || (a.is_finite() && b.is_finite() && (*a - *b).abs() < 1e-4 * b.max(1.0)))
        })
        .count();
    (
        culled_rps,
        bvh_rps,
        hits_c,
        hits_b,
        mismatches,
        cast_fraction,
    )
}

fn aeronav_sim_vec(v: [f32; 3]) -> rapier3d::math::Vector {
    rapier3d::math::Vector::new(v[0], v[1], v[2])
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into())
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mut steps: u64 = 20_000;
    let mut out = String::from("docs/sim_bench.md");
    let mut i = 1;
    while i < args.len() {
        match args[i].as_str() {
            "--steps" if i + 1 < args.len() => {
                steps = args[i + 1].parse().unwrap_or(steps);
                i += 1;
            }
            "--out" if i + 1 < args.len() => {
                out = args[i + 1].clone();
                i += 1;
            }
            _ => {}
        }
        i += 1;
    }
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let load = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "unknown".into());
    let train = EnvConfig::train();
    let paper = EnvConfig::paper();
    let dt = train.dt_s as f64;

    let (train_sps, train_resets) = run_env(&train, steps, 1);
    let paper_steps = (steps / 5).max(200);
    let (paper_sps, paper_resets) = run_env(&paper, paper_steps, 1);
    let mut physics_only = train.clone();
    physics_only.sensors.lidar.period_steps = u32::MAX;
    physics_only.sensors.camera.period_steps = u32::MAX;
    let (phys_sps, _) = run_env(&physics_only, steps, 1);
    let pool = rayon::current_num_threads();
    let vec_sps = run_vec(&train, 2 * pool, steps);
    let (c_rps, b_rps, hc, hb, mism, frac) = lidar_rays(&SensorConfig::paper(), 20);

    let mut md = String::new();
    let _ = writeln!(md, "# AeroNav-Sim benchmark\n");
    let _ = writeln!(
        md,
        "Command: `cargo run --release -p aeronav-sim --example sim_bench -- --steps {steps}`  "
    );
    let _ = writeln!(
        md,
        "Machine: {} ({} hardware threads available, shared with other work; load average at start {}). Single-env figures run on one thread.\n",
        cpu_model(),
        threads,
        load
    );
    let _ = writeln!(md, "Random actions in [-1, 1]^6, default presets (15-80 debris, training faults for `train`, evaluation faults for `paper`), finished episodes reset and the reset time counted.\n");
    let _ = writeln!(md, "| figure | value | target |\n|---|---|---|");
    let _ = writeln!(
        md,
        "| env steps/s per core, train sensors ({steps} steps, {train_resets} episodes) | {train_sps:.0} | >= 5,000 |"
    );
    let _ = writeln!(
        md,
        "| env steps/s per core, paper sensors ({paper_steps} steps, {paper_resets} episodes) | {paper_sps:.0} | |"
    );
    let _ = writeln!(
        md,
        "| real-time factor, paper sensors (steps/s x 50 ms) | {:.1}x | >= 10x |",
        paper_sps * dt
    );
    let _ = writeln!(
        md,
        "| real-time factor, train sensors | {:.1}x | |",
        train_sps * dt
    );
    let _ = writeln!(
        md,
        "| physics + IMU/beacon/dosimeter only (no LiDAR, no camera), steps/s | {phys_sps:.0} | |"
    );
    let _ = writeln!(
        md,
        "| vector env, {} copies on {pool} rayon threads, train sensors, steps/s total | {vec_sps:.0} | |",
        2 * pool
    );
    let _ = writeln!(
        md,
        "| LiDAR rays/s of scan, cone-culled direct casts (paper scan, 28,800 rays, 80 debris; {:.1}% of rays reach an exact cast) | {:.3e} | |",
        100.0 * frac,
        c_rps
    );
    let _ = writeln!(
        md,
        "| LiDAR rays/s, rapier BVH `cast_ray_and_get_normal` per ray | {:.3e} | |",
        b_rps
    );
    let _ = writeln!(
        md,
        "\nCull check on that scan: {hc} hits culled, {hb} hits BVH, {mism} rays disagree beyond 1e-4 relative."
    );
    let _ = writeln!(
        md,
        "\nThe per-core figures are single-thread wall clock on a 2-core machine that other builds share; \
         expect them to swing by 2x with load. The vector-env line is the total over all copies; it\
         scales worst under load, since every batch waits for its slowest worker thread."
    );
    print!("{md}");
    if let Err(e) = std::fs::write(&out, &md) {
        eprintln!("could not write {out}: {e}");
    }
}
