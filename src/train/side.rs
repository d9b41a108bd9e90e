//! The side jobs of `aeronav train`: teacher data, the perception check, the convergence plot,
//! the throughput table.

use std::path::{Path, PathBuf};
use std::time::Instant;

use ::train::ppo::bench::Throughput;
use ::train::ppo::job::train_env;
use ::train::ppo::probe::{fly_probe, probe_seeds};
use ::train::report::{plot_convergence, read_curve, Curve};
use ::train::teacher::{self, TeacherConfig};
use ::train::{Result, TrainError};

use super::bar;

pub(super) fn run_teacher(p: &models::Preset, cfg: &TeacherConfig, out: &Path) -> Result<()> {
    let env = train_env(*p);
    let b = bar(cfg.episodes as u64, "teacher episodes");
    let t0 = Instant::now();
    let data = teacher::collect(&env, cfg, &|ep| {
        b.inc(1);
        b.set_message(format!(
            "last: return {:.0}, success {}",
            ep.ret, ep.success
        ));
    })?;
    b.finish_and_clear();
    if let Some(d) = out.parent() {
        std::fs::create_dir_all(d).map_err(|e| TrainError::Io {
            path: d.display().to_string(),
            reason: e.to_string(),
        })?;
    }
    data.save(out)?;
    let steps: usize = data.episodes.iter().map(|e| e.flown.len() / 6).sum();
    let succ = data.episodes.iter().filter(|e| e.success).count();
    let mean_ret =
        data.episodes.iter().map(|e| e.ret).sum::<f64>() / data.episodes.len().max(1) as f64;
    println!(
        "{} episodes, {steps} decisions flown, {} labelled samples, teacher success {succ}/{}, mean return {mean_ret:.1}, {:.1} s -> {}",
        data.episodes.len(),
        data.samples(),
        data.episodes.len(),
        t0.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}

pub(super) fn run_perception(weights: &Path, episodes: usize, seed: u64) -> Result<()> {
    use ::train::perception::{fly_mpc, ObstacleView};
    let env = train_env(models::Preset::Small);
    let seeds = probe_seeds(seed, episodes);
    let net = ::train::plant::AgentNet::new(models::Agent::load(weights)?)?;
    let t0 = Instant::now();
    let policy = fly_probe(&net, &env, &seeds, 0)?;
    println!("policy flown ({:.0} s)", t0.elapsed().as_secs_f64());
    let returns = fly_mpc(&env, &seeds, ObstacleView::Returns)?;
    println!(
        "MPC on the returns flown ({:.0} s)",
        t0.elapsed().as_secs_f64()
    );
    let grid = fly_mpc(&env, &seeds, ObstacleView::GridCells)?;
    println!(
        "\n{episodes} plant episodes (training faults, full noise, reset seeds from {seed}), {:.0} s:\n",
        t0.elapsed().as_secs_f64()
    );
    println!("| flown by | obstacles from | successes | collisions |\n|---|---|---:|---:|");
    println!(
        "| {} (deterministic) | its LiDAR grid, camera, IMU | {} | {} |",
        weights.display(),
        policy.successes,
        policy.collisions
    );
    for (view, t) in [
        ("the LiDAR returns", returns),
        ("the LiDAR grid's occupied cells", grid),
    ] {
        println!(
            "| teacher MPC (true navigation state) | {view} | {} | {} |",
            t.successes, t.collisions
        );
    }
    Ok(())
}

pub(super) fn run_plot(logs: &Path, out: &Path) -> Result<()> {
    let mut by_method: std::collections::BTreeMap<String, Vec<Curve>> = Default::default();
    let rd = std::fs::read_dir(logs).map_err(|e| TrainError::Io {
        path: logs.display().to_string(),
        reason: e.to_string(),
    })?;
    let mut files: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
    files.sort();
    for f in files {
        let Some(stem) = f.file_stem().and_then(|s| s.to_str()) else {
            continue;
        };
        // `<method>-seed<k>` only: a probe log (`<method>-seed<k>.probe.csv`) is not a curve.
        let Some((m, k)) = stem.rsplit_once("-seed") else {
            continue;
        };
        if k.parse::<u64>().is_err() {
            continue;
        }
        by_method
            .entry(m.to_string())
            .or_default()
            .push(read_curve(&f)?);
    }
    let methods: Vec<(String, Vec<Curve>)> = by_method.into_iter().collect();
    plot_convergence(&methods, out)?;
    for (m, c) in &methods {
        println!("{m}: {} seeds", c.len());
    }
    println!("wrote {}", out.display());
    Ok(())
}

/// The throughput table, with the machine, commit, time and command, into `path`'s markers.
pub(super) fn write_bench(
    path: &Path,
    rows: &[Throughput],
    iterations: u64,
    ways: &str,
) -> Result<()> {
    let io = |e: std::io::Error| TrainError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let mut methods: Vec<&str> = rows.iter().map(|r| r.method.name()).collect();
    methods.dedup();
    let mut table = format!(
        "Run: `cargo run --release -- train bench --method {} --encoder-training {ways} --iterations {iterations} --write {}`, \
         commit {}; {}. Input normalization on and the KL anchor (β = 1) as in the shipped runs.\n\n\
         | method | encoder | env steps | s | env steps/s | rollout s | of it plant s | of it KL anchor s | update s | rollout | update |\n\
         |---|---|---:|---:|---:|---:|---:|---:|---:|---|---|\n",
        methods.join(","),
        path.display(),
        env!("AERONAV_BUILD_COMMIT"),
        crate::paper::machine(),
    );
    for r in rows {
        let c = &r.cfg;
        table.push_str(&format!(
            "| {} | {} | {} | {:.2} | **{:.1}** | {:.2} | {:.2} | {:.2} | {:.2} | {} envs × {} steps | {} epochs, minibatch {} (sequences of {}) in {} shard(s) |\n",
            r.method.name(),
            r.encoder_training.name(),
            r.steps,
            r.secs,
            r.steps_per_s(),
            r.rollout_s,
            r.plant_s,
            r.anchor_s,
            r.update_s,
            c.n_envs,
            c.n_steps,
            c.n_epochs,
            c.minibatch_size,
            c.seq_len,
            c.grad_shards,
        ));
    }
    let doc = std::fs::read_to_string(path).map_err(io)?;
    let new =
        models::doc_table::splice_marked(&doc, "throughput-table", &table).ok_or_else(|| {
            TrainError::Config(format!(
            "{} has no <!-- throughput-table:begin --> ... <!-- throughput-table:end --> markers",
            path.display()
        ))
        })?;
    std::fs::write(path, new).map_err(io)?;
    println!("wrote {}", path.display());
    Ok(())
}
