//! How far a PPO phase moved the actor, per action component: the start policy flies a few
//! plant episodes (full noise, training faults) deterministically, and on every decision it saw
//! both actors' means are compared. A drift large beside a component's own spread over the
//! states is a mean that moved where the clone was precise.
//!
//! `cargo run -p aeronav-train --release --example actor_drift -- <start.safetensors>
//! <checkpoint/policy.safetensors> [episodes]` (the second file is a PPO checkpoint's network,
//! read into the start's architecture with the critic widened as the start's run had it:
//! `--asymmetric-critic` runs need `ASYMMETRIC=1`).

use std::path::PathBuf;

use models::weights;
use models::Agent;
use sim_harness::EnvConfig;
use train::plant::{sil_nav_config, AgentNet, PlantEnv};
use train::ppo::{PolicyNet, TrainEnv};
use train::privileged::PRIVILEGED_FEATURES;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (start, moved) = match (args.first(), args.get(1)) {
        (Some(a), Some(b)) => (PathBuf::from(a), PathBuf::from(b)),
        _ => {
            return Err(
                "usage: actor_drift <start.safetensors> <policy.safetensors> [episodes]".into(),
            )
        }
    };
    let episodes: u64 = args.get(2).map_or(Ok(6), |s| s.parse())?;
    let a0 = Agent::load(&start)?;
    let mut cfg = a0.config().clone();
    if std::env::var("ASYMMETRIC").is_ok_and(|v| v == "1") {
        cfg.actor_critic.critic_privileged = PRIVILEGED_FEATURES;
    }
    let a1 = Agent::new(&cfg, 0)?;
    weights::assign(&weights::parse(&weights::read(&moved)?)?, a1.store())?;
    let (n0, n1) = (AgentNet::new(a0)?, AgentNet::new(a1)?);
    let dim = n0.actor().log_std().dim(0)?;
    let mut m0: Vec<Vec<f32>> = Vec::new();
    let mut m1: Vec<Vec<f32>> = Vec::new();
    let mut env = PlantEnv::new(EnvConfig::train(), sil_nav_config())?;
    for k in 0..episodes {
        let mut obs = env.reset(4_611_686_018_427_387_904 + 777 + k, 10_000_000)?;
        for _ in 0..2400 {
            let z0 = n0.encode(&[&obs])?;
            let z1 = n1.encode(&[&obs])?;
            let a: Vec<f32> = n0.actor().mean(&z0)?.flatten_all()?.to_vec1()?;
            m1.push(n1.actor().mean(&z1)?.flatten_all()?.to_vec1()?);
            m0.push(a.clone());
            let s = env.step(&a)?;
            if s.terminated || s.truncated {
                break;
            }
            obs = s.obs;
        }
    }
    let n = m0.len() as f64;
    let s0: Vec<f32> = n0.actor().log_std().exp()?.to_vec1()?;
    let s1: Vec<f32> = n1.actor().log_std().exp()?.to_vec1()?;
    println!("{} decisions over {episodes} episodes", m0.len());
    println!("| component | start mean's spread over states | RMS drift of the mean | drift / spread | σ start → moved |");
    println!("|---|---:|---:|---:|---|");
    for j in 0..dim {
        let mean = m0.iter().map(|r| f64::from(r[j])).sum::<f64>() / n;
        let spread = (m0
            .iter()
            .map(|r| (f64::from(r[j]) - mean).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        let drift = (m0
            .iter()
            .zip(&m1)
            .map(|(a, b)| (f64::from(b[j]) - f64::from(a[j])).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        println!(
            "| {j} | {spread:.4} | {drift:.4} | {:.2} | {:.3} → {:.3} |",
            drift / spread.max(1e-9),
            s0[j],
            s1[j]
        );
    }
    Ok(())
}
