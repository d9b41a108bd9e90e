//! The radiation-upset campaign (the SIL's `seu` fault, `aeronav_sim::sil::upset`): SIL
//! episodes in which one bit flips in the flight software's memory during flight; the table goes
//! to docs/reliability.md and from there to the results page.
//!
//! cargo run -p aeronav-sim --release --example seu -- \
//!     [--method ta-ppo] [--episodes 100] [--seed 950000] [--threads 2]
//!
//! Seven arms fly the same seeds, each upset at the same time: no upset; a uniform bit of the
//! pilot's weights and bit 30 (the exponent's top bit), each with the weights scrub on and off;
//! a bit of the flight core's configuration memory (its own scrub is always on); a bit of the
//! navigation estimate (no scrub covers it). It prints one row per arm: outcomes, how many upsets
//! were reported and how fast, and the share of the flight after the upset spent outside Nominal.

use std::sync::atomic::{AtomicUsize, Ordering};

use aeronav_sim::sil::executive::Outcome;
use aeronav_sim::sil::upset::UPSET_WINDOW_S;
use aeronav_sim::sil::{fly_upset_episode, Method, SilConfig, UpsetArm, UpsetEpisode, UpsetTarget};
use aeronav_sim::EnvConfig;

struct Arm {
    name: &'static str,
    arm: UpsetArm,
}

fn pct(v: &mut [f32], p: f32) -> f32 {
    v.sort_by(f32::total_cmp);
    v[((v.len() - 1) as f32 * p).round() as usize]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut method = Method::TaPpo;
    let (mut episodes, mut seed, mut threads) = (100usize, 950_000u64, 2usize);
    let args: Vec<String> = std::env::args().skip(1).collect();
    for pair in args.chunks(2) {
        let [flag, v] = pair else {
            return Err(format!("{} needs a value", pair[0]).into());
        };
        match flag.as_str() {
            "--method" => method = Method::parse(v)?,
            "--episodes" => episodes = v.parse()?,
            "--seed" => seed = v.parse()?,
            "--threads" => threads = v.parse()?,
            _ => return Err(format!("unknown flag {flag}").into()),
        }
    }
    let arm = |name, target, scrub_weights| Arm {
        name,
        arm: UpsetArm {
            target,
            scrub_weights,
            window_s: UPSET_WINDOW_S,
        },
    };
    let arms = [
        arm("no upset", None, true),
        arm(
            "weights, any bit, scrubbed",
            Some(UpsetTarget::Weights),
            true,
        ),
        arm(
            "weights, any bit, not scrubbed",
            Some(UpsetTarget::Weights),
            false,
        ),
        arm(
            "weights, bit 30, scrubbed",
            Some(UpsetTarget::WeightExponent),
            true,
        ),
        arm(
            "weights, bit 30, not scrubbed",
            Some(UpsetTarget::WeightExponent),
            false,
        ),
        arm(
            "core configuration (core scrub)",
            Some(UpsetTarget::CoreMemory),
            true,
        ),
        arm(
            "navigation state (no scrub)",
            Some(UpsetTarget::NavState),
            true,
        ),
    ];
    println!(
        "Run: `cargo run -p aeronav-sim --release --example seu -- --method {} --episodes {episodes} --seed {seed} --threads {threads}`; flight code digest {}.",
        method.name(),
        aeronav_sim::sil::spec::FLIGHT_CODE_DIGEST,
    );
    println!();
    // The scrub's cost per housekeeping tick, on this method's shipped network.
    let sil = SilConfig::evaluation(EnvConfig::train());
    let mut pilot = stack::pilot::LearnedPilot::load(
        method,
        &method.weights_path(&sil.stack.weights_dir),
        sil.stack.camera_size,
    )?;
    let mut memory = pilot.memory();
    let mut scrubber = stack::scrub::Scrubber::new(&mut memory)?;
    let mut tick_us: Vec<f32> = (0..200)
        .map(|_| {
            let t = std::time::Instant::now();
            let found = scrubber.tick(&mut memory);
            let us = t.elapsed().as_secs_f32() * 1e6;
            assert!(matches!(found, Ok(None)), "the loaded network is clean");
            us
        })
        .collect();
    println!(
        "Weights scrub: {} values in {} ticks per pass ({} s at 1 Hz); one tick {:.0} µs median, {:.0} µs max over 200 (the housekeeping budget is 4,000 µs).",
        scrubber.values(),
        scrubber.ticks_per_pass(),
        scrubber.ticks_per_pass(),
        pct(&mut tick_us, 0.5),
        tick_us.last().copied().unwrap_or(0.0),
    );
    println!();
    println!("| arm | success | collision | time limit | other | upsets that changed memory | reported, median / p95 / max s | cycles the pilot was grounded (mean) | after the upset, cycles outside Nominal | upsets to a non-finite value |");
    println!("|---|---:|---:|---:|---:|---:|---|---:|---:|---:|");
    let started = std::time::Instant::now();
    for a in &arms {
        let next = AtomicUsize::new(0);
        let results: Vec<(usize, Result<UpsetEpisode, String>)> = std::thread::scope(|s| {
            let workers: Vec<_> = (0..threads)
                .map(|_| {
                    s.spawn(|| {
                        let mut out = Vec::new();
                        loop {
                            let k = next.fetch_add(1, Ordering::Relaxed);
                            if k >= episodes {
                                return out;
                            }
                            let r = fly_upset_episode(method, &sil, a.arm, seed + k as u64);
                            out.push((k, r.map_err(|e| e.to_string())));
                        }
                    })
                })
                .collect();
            workers
                .into_iter()
                .flat_map(|w| {
                    w.join()
                        .unwrap_or_else(|_| vec![(usize::MAX, Err("a worker panicked".into()))])
                })
                .collect()
        });
        let mut results = results;
        results.sort_by_key(|(k, _)| *k);
        let results: Vec<UpsetEpisode> = results
            .into_iter()
            .map(|(_, r)| r)
            .collect::<Result<_, _>>()?;
        // An episode that ended before the upset says nothing about it: counted under "other".
        let flown: Vec<&UpsetEpisode> = results.iter().filter(|r| !r.ended_before).collect();
        let n = |o: Outcome| flown.iter().filter(|r| r.outcome == o).count();
        let other =
            results.len() - n(Outcome::Success) - n(Outcome::Collision) - n(Outcome::Truncated);
        let effective = flown.iter().filter(|r| r.effective).count();
        let mut lat: Vec<f32> = flown.iter().filter_map(|r| r.detect_s).collect();
        let latency = match (a.arm.target, lat.is_empty()) {
            (None, _) => "—".to_string(),
            (Some(_), true) => "0".to_string(),
            (Some(_), false) => {
                let (m, p95) = (pct(&mut lat, 0.5), pct(&mut lat, 0.95));
                format!(
                    "{} — {m:.2} / {p95:.2} / {:.2}",
                    lat.len(),
                    lat.last().copied().unwrap_or(0.0)
                )
            }
        };
        let grounded =
            flown.iter().map(|r| r.grounded_cycles as f32).sum::<f32>() / flown.len().max(1) as f32;
        let (off, after) = flown.iter().fold((0, 0), |(o, n), r| {
            (o + r.off_nominal_after, n + r.cycles_after)
        });
        println!(
            "| {} | {} | {} | {} | {} | {} | {latency} | {grounded:.1} | {:.1} % | {} |",
            a.name,
            n(Outcome::Success),
            n(Outcome::Collision),
            n(Outcome::Truncated),
            other,
            if a.arm.target.is_some() {
                effective.to_string()
            } else {
                "—".into()
            },
            100.0 * off as f32 / after.max(1) as f32,
            flown.iter().filter(|r| r.non_finite).count(),
        );
    }
    eprintln!("flown in {:.0} s", started.elapsed().as_secs_f32());
    Ok(())
}
