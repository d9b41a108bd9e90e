//! The radiation-upset campaign: SIL episodes in which bits of the learned pilot's weights flip
//! during flight, with the housekeeping scrub on and off; docs/reliability.md carries its table.
//!
//! cargo run -p aeronav-sim --release --example seu -- \
//!     [--method ta-ppo] [--episodes 100] [--seed 950000] [--flips 1] [--threads 2]
//!
//! Each episode flies the evaluation plant without sensor faults; at a uniform time in
//! [10 s, 40 s] `--flips` bits flip in the pilot's memory (any value the network reads, any of
//! its 32 bits, or only bit 30, the exponent's top bit, which turns a weight of ~0.1 into
//! ~10³⁷). Five arms fly the same seeds: no upset, uniform bits and bit 30, each scrubbed and
//! not. It prints one row per arm: outcomes, the scrub's detection latency, and the share of
//! the flight after the upset spent outside Nominal.

use std::sync::atomic::{AtomicUsize, Ordering};

use aeronav_sim::config::FaultConfig;
use aeronav_sim::sil::{FlightStack, Method, SilConfig, StackInit};
use aeronav_sim::{Env, EnvConfig};
use fsw::Mode;
use models::rng::SplitMix64;
use stack::ScrubEvent;

#[derive(Clone, Copy, PartialEq)]
enum Bits {
    None,
    Uniform,
    ExponentTop,
}

struct Arm {
    name: &'static str,
    bits: Bits,
    scrub: bool,
}

#[derive(Default, Clone)]
struct EpisodeResult {
    outcome: &'static str,
    detect_s: Option<f32>,
    upset_cycles: usize,
    off_nominal_after: usize,
    after: usize,
    non_finite_flips: usize,
}

fn episode(method: Method, arm: &Arm, seed: u64, flips: u32) -> Result<EpisodeResult, String> {
    let mut sil = SilConfig::evaluation(EnvConfig::train());
    sil.env.faults = FaultConfig::none();
    sil.stack.scrub_weights = arm.scrub;
    let mut env = Env::new(sil.env.clone()).map_err(|e| e.to_string())?;
    let (mut obs, _) = env.reset(seed);
    let q0 = env.plant().ok_or("no plant")?.vehicle_state().att_q_ib;
    let mut stack = FlightStack::new(
        method,
        &sil.stack,
        &StackInit {
            initial_att_q_ib: q0,
        },
    )
    .map_err(|e| e.to_string())?;
    let dt = sil.env.dt_s;
    let mut rng = SplitMix64::new(seed ^ 0x5e0_5e0);
    let onset = ((10.0 + 30.0 * rng.next_f32()) / dt) as usize;
    let mut r = EpisodeResult::default();
    let mut cycle = 0usize;
    loop {
        if cycle == onset && arm.bits != Bits::None {
            for _ in 0..flips {
                let pick = match arm.bits {
                    Bits::ExponentTop => (rng.next_u64() & !31) | 30,
                    _ => rng.next_u64(),
                };
                let f = stack
                    .flip_weight_bit(pick)
                    .ok_or("the method has no learned pilot")??;
                r.non_finite_flips += usize::from(!f.after.is_finite());
            }
        }
        let t = cycle as u64 * u64::from(fsw::icd::MAJOR_FRAME_US);
        let out = stack.step(&obs, t);
        if cycle >= onset {
            r.after += 1;
            r.off_nominal_after += usize::from(out.mode != Mode::Nominal);
            r.upset_cycles += usize::from(out.weights_upset);
            if out.scrub == ScrubEvent::Detected && r.detect_s.is_none() {
                r.detect_s = Some((cycle - onset) as f32 * dt);
            }
        }
        let step = env
            .step(&out.command, out.fault_switch())
            .map_err(|e| e.to_string())?;
        obs = step.obs;
        cycle += 1;
        if step.terminated || step.truncated {
            let i = &step.info;
            r.outcome = match (i.success, i.collided, i.out_of_workspace) {
                (true, _, _) => "success",
                (_, true, _) => "collision",
                (_, _, true) => "out of workspace",
                _ => "time limit",
            };
            // An episode that ended before the upset says nothing about it.
            if cycle <= onset {
                r.outcome = "ended before the upset";
            }
            return Ok(r);
        }
    }
}

fn pct(v: &mut [f32], p: f32) -> f32 {
    v.sort_by(f32::total_cmp);
    v[((v.len() - 1) as f32 * p).round() as usize]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut method = Method::TaPpo;
    let (mut episodes, mut seed, mut flips, mut threads) = (100usize, 950_000u64, 1u32, 2usize);
    let args: Vec<String> = std::env::args().skip(1).collect();
    for pair in args.chunks(2) {
        let [flag, v] = pair else {
            return Err(format!("{} needs a value", pair[0]).into());
        };
        match flag.as_str() {
            "--method" => method = Method::parse(v)?,
            "--episodes" => episodes = v.parse()?,
            "--seed" => seed = v.parse()?,
            "--flips" => flips = v.parse()?,
            "--threads" => threads = v.parse()?,
            _ => return Err(format!("unknown flag {flag}").into()),
        }
    }
    let arms = [
        Arm {
            name: "no upset",
            bits: Bits::None,
            scrub: true,
        },
        Arm {
            name: "uniform bit, scrubbed",
            bits: Bits::Uniform,
            scrub: true,
        },
        Arm {
            name: "uniform bit, not scrubbed",
            bits: Bits::Uniform,
            scrub: false,
        },
        Arm {
            name: "bit 30, scrubbed",
            bits: Bits::ExponentTop,
            scrub: true,
        },
        Arm {
            name: "bit 30, not scrubbed",
            bits: Bits::ExponentTop,
            scrub: false,
        },
    ];
    println!(
        "Run: `cargo run -p aeronav-sim --release --example seu -- --method {} --episodes {episodes} --seed {seed} --flips {flips} --threads {threads}`",
        method.name()
    );
    println!();
    // The scrub's cost per housekeeping tick, on this method's shipped network.
    let sil = SilConfig::evaluation(EnvConfig::train());
    let agent = models::Agent::load_inference(&method.weights_path(&sil.stack.weights_dir))?;
    let mut scrubber = stack::scrub::Scrubber::new(agent.store())?;
    let mut tick_us: Vec<f32> = (0..200)
        .map(|_| {
            let t = std::time::Instant::now();
            let found = scrubber.tick();
            let us = t.elapsed().as_secs_f32() * 1e6;
            assert!(matches!(found, Ok(None)), "the loaded network is clean");
            us
        })
        .collect();
    println!(
        "Scrub: {} values in {} ticks per pass ({} s at 1 Hz); one tick {:.0} µs median, {:.0} µs max over 200 (the housekeeping budget is 4,000 µs).",
        scrubber.values(),
        scrubber.ticks_per_pass(),
        scrubber.ticks_per_pass(),
        pct(&mut tick_us, 0.5),
        tick_us.last().copied().unwrap_or(0.0),
    );
    println!();
    println!("| arm | success | collision | time limit | other | scrub detection, median / p95 / max s | cycles flown with upset weights pending (mean) | after the upset, cycles outside Nominal | flips to a non-finite value |");
    println!("|---|---:|---:|---:|---:|---|---:|---:|---:|");
    for arm in &arms {
        let next = AtomicUsize::new(0);
        let results: Vec<Result<EpisodeResult, String>> = std::thread::scope(|s| {
            let workers: Vec<_> = (0..threads)
                .map(|_| {
                    s.spawn(|| {
                        let mut out = Vec::new();
                        loop {
                            let k = next.fetch_add(1, Ordering::Relaxed);
                            if k >= episodes {
                                return out;
                            }
                            out.push((k, episode(method, arm, seed + k as u64, flips)));
                        }
                    })
                })
                .collect();
            let mut all: Vec<(usize, Result<EpisodeResult, String>)> = workers
                .into_iter()
                .flat_map(|w| {
                    w.join()
                        .unwrap_or_else(|_| vec![(usize::MAX, Err("a worker panicked".into()))])
                })
                .collect();
            all.sort_by_key(|(k, _)| *k);
            all.into_iter().map(|(_, r)| r).collect()
        });
        let results: Vec<EpisodeResult> = results.into_iter().collect::<Result<_, _>>()?;
        let n = |o: &str| results.iter().filter(|r| r.outcome == o).count();
        let other = results.len() - n("success") - n("collision") - n("time limit");
        let mut lat: Vec<f32> = results.iter().filter_map(|r| r.detect_s).collect();
        let latency = if lat.is_empty() {
            "—".to_string()
        } else {
            let (a, b) = (pct(&mut lat, 0.5), pct(&mut lat, 0.95));
            format!(
                "{a:.2} / {b:.2} / {:.2} ({} detected)",
                lat.last().copied().unwrap_or(0.0),
                lat.len()
            )
        };
        let upset: f32 =
            results.iter().map(|r| r.upset_cycles as f32).sum::<f32>() / results.len() as f32;
        let (off, after) = results
            .iter()
            .fold((0, 0), |(o, a), r| (o + r.off_nominal_after, a + r.after));
        println!(
            "| {} | {} | {} | {} | {} | {latency} | {upset:.1} | {:.1} % | {} |",
            arm.name,
            n("success"),
            n("collision"),
            n("time limit"),
            other,
            100.0 * off as f32 / after.max(1) as f32,
            results.iter().map(|r| r.non_finite_flips).sum::<usize>(),
        );
    }
    Ok(())
}
