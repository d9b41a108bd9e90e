//! What the int8 encoder costs in accuracy on the frames a flight records: the f32 fixed-memory
//! stack flies each episode, and on every frame two pilots beside it, the same weights in f32
//! and with the encoder in int8, decide from that frame and the stack's navigation estimate.
//! Prints the action difference (each component, of ±1) and the VAE score's relative difference
//! as a markdown table for docs/latency.md.
//!
//! cargo run -p aeronav-sim --release --example int8 -- [--method ta-ppo] [--episodes 20] [--seed 960000]

use aeronav_sim::icd::MAJOR_FRAME_US;
use aeronav_sim::sil::{FlightStack, Method, SilConfig, StackInit};
use aeronav_sim::{Env, EnvConfig};
use stack::pilot::LearnedPilot;
use stack::{PilotRuntime, Precision};

fn pct(v: &mut [f32], p: f32) -> f32 {
    v.sort_by(f32::total_cmp);
    v[((v.len() - 1) as f32 * p).round() as usize]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (mut method, mut episodes, mut seed) = (Method::TaPpo, 20usize, 960_000u64);
    let args: Vec<String> = std::env::args().skip(1).collect();
    for pair in args.chunks(2) {
        let [flag, v] = pair else {
            return Err(format!("{} needs a value", pair[0]).into());
        };
        match flag.as_str() {
            "--method" => method = Method::parse(v)?,
            "--episodes" => episodes = v.parse()?,
            "--seed" => seed = v.parse()?,
            other => return Err(format!("unknown flag {other}").into()),
        }
    }
    let mut cfg = SilConfig::evaluation(EnvConfig::train());
    cfg.stack.pilot_runtime = PilotRuntime::FixedMemory(Precision::F32);
    let path = method.weights_path(&cfg.stack.weights_dir);
    let pilot = |precision| -> Result<LearnedPilot, Box<dyn std::error::Error>> {
        Ok(LearnedPilot::load(method, &path, cfg.stack.camera_size)?
            .into_fixed_memory(method, precision)?)
    };
    let (mut action_gap, mut score_gap) = (Vec::new(), Vec::new());
    for e in 0..episodes as u64 {
        let mut env = Env::new(cfg.env.clone())?;
        let (mut obs, _) = env.reset(seed + e);
        let init = StackInit {
            initial_att_q_ib: env.plant().ok_or("not reset")?.vehicle_state().att_q_ib,
        };
        let mut stack = FlightStack::new(method, &cfg.stack, &init)?;
        let (mut f32_pilot, mut int8_pilot) = (pilot(Precision::F32)?, pilot(Precision::Int8)?);
        for cycle in 0u64.. {
            let out = stack.step(&obs, cycle * u64::from(MAJOR_FRAME_US));
            let a = (f32_pilot.perceive(&obs, &out.nav), f32_pilot.act());
            let b = (int8_pilot.perceive(&obs, &out.nav), int8_pilot.act());
            if let ((Ok(sa), Ok(aa)), (Ok(sb), Ok(ab))) = (a, b) {
                for (x, y) in aa.to_array().iter().zip(ab.to_array()) {
                    action_gap.push((x - y).abs());
                }
                if let (Some(sa), Some(sb)) = (sa, sb) {
                    score_gap.push((sa.overall - sb.overall).abs() / sa.overall.abs().max(1e-6));
                }
            }
            let step = env.step(&out.command, out.fault_switch())?;
            obs = step.obs;
            if step.terminated || step.truncated {
                break;
            }
        }
        eprintln!(
            "episode {} of {episodes}: {} frames so far",
            e + 1,
            action_gap.len() / 6
        );
    }
    let frames = action_gap.len() / 6;
    let mean = action_gap.iter().sum::<f32>() / action_gap.len().max(1) as f32;
    println!(
        "Run: `cargo run -p aeronav-sim --release --example int8 -- --method {} --episodes {episodes} --seed {seed}`\n",
        method.name()
    );
    println!("| frames | action gap, each component: mean / p99 / max | VAE score, relative gap: p50 / p99 / max |\n|---:|---|---|");
    println!(
        "| {frames} | {mean:.5} / {:.4} / {:.4} | {:.4} / {:.4} / {:.4} |",
        pct(&mut action_gap, 0.99),
        pct(&mut action_gap, 1.0),
        pct(&mut score_gap, 0.5),
        pct(&mut score_gap, 0.99),
        pct(&mut score_gap, 1.0),
    );
    Ok(())
}
