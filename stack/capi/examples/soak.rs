//! The soak: SIL episodes flown through the stack C ABI as a flight executive flies them, with
//! the evaluation's random faults and adversarial frames, counting every status and checking
//! every command; docs/reliability.md carries its figures.
//!
//! cargo run -p aeronav-stack-capi --release --example soak -- \
//!     [--decisions 1000000] [--methods ta-ppo,ta-ppo-fused,mpc-fdir,sac-cnn] [--threads 2] \
//!     [--seed 900000] [--adversarial 0.02]
//!
//! Each cycle the plant's observation becomes an `AeronavStackFrame` (payload pointers into the
//! plant's buffers) and goes to `aeronav_stack_step`; the command it returns flies the plant
//! (thrusters off on a refused cycle). With probability `--adversarial` a cycle is attacked:
//! a non-finite or huge value in one IMU, beacon or dosimeter field, a non-finite LiDAR point or
//! camera pixel, a wrong image size, an oversized or null point list, a non-0/1 `bool` byte, a
//! dropped tick or a repeated one. The run fails (exit 1) on a panic, a non-finite or
//! unsaturated command, a status the attack does not explain, or a live heap that grows.

use std::alloc::{GlobalAlloc, Layout, System};
use std::collections::BTreeMap;
use std::ffi::CString;
use std::mem::{offset_of, size_of};
use std::process::ExitCode;
use std::ptr;
use std::sync::atomic::{AtomicIsize, AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use aeronav_stack::abi::{aeronav_stack_free, aeronav_stack_init, aeronav_stack_step};
use aeronav_stack::{
    StackConfig, StackFrame, StackOutput, StackStatus, AERONAV_STACK_CONFIG_VERSION,
    AERONAV_STACK_MAX_LIDAR_POINTS,
};
use fsw::icd::{ActuatorCommand, MAJOR_FRAME_US};
use models::rng::SplitMix64;
use sim_harness::sil::SilConfig;
use sim_harness::{Env, EnvConfig, Observation};

/// Live heap bytes, so a leak shows as growth between episodes.
struct Counting;
static LIVE: AtomicIsize = AtomicIsize::new(0);

// SAFETY: every call is forwarded to the system allocator with the same arguments; the counter
// is only arithmetic beside it.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        LIVE.fetch_add(l.size() as isize, Ordering::Relaxed);
        // SAFETY: forwarded under the caller's contract.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size() as isize, Ordering::Relaxed);
        // SAFETY: forwarded under the caller's contract.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        LIVE.fetch_add(new as isize - l.size() as isize, Ordering::Relaxed);
        // SAFETY: forwarded under the caller's contract.
        unsafe { System.realloc(p, l, new) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The attacks, by the name the report gives them.
const ATTACKS: [&str; 16] = [
    "gyro NaN",
    "accel +inf",
    "magnetometer 1e30",
    "beacon range NaN",
    "beacon azimuth -inf",
    "dose rate NaN",
    "dose rate -1e30",
    "header stamp u64::MAX",
    "LiDAR point NaN",
    "camera pixel +inf",
    "camera size wrong",
    "LiDAR count past the maximum",
    "null LiDAR points",
    "bool byte 0xFF",
    "dropped tick",
    "repeated tick",
];

/// What one attack may answer: the statuses the ABI documents for it. `fresh`: the attacked
/// payload (LiDAR or camera, by the attack) was marked fresh, so the ABI read it.
fn expected(attack: usize, status: i32, fresh: bool) -> bool {
    let ok = StackStatus::Ok as i32;
    let bad_frame = StackStatus::BadFrame as i32;
    match ATTACKS[attack] {
        // Payload values the ABI validates itself: refused when the payload was fresh, flown
        // when it was not (then it is never read).
        "LiDAR point NaN"
        | "camera pixel +inf"
        | "camera size wrong"
        | "LiDAR count past the maximum"
        | "null LiDAR points" => status == if fresh { bad_frame } else { ok },
        "repeated tick" => status == StackStatus::BadTime as i32,
        // Header fields go to the flight core's input ports, which replace bad values and
        // raise events: the cycle flies.
        _ => status == ok,
    }
}

#[derive(Default)]
struct Tally {
    decisions: u64,
    episodes: u64,
    statuses: BTreeMap<i32, u64>,
    attacks: BTreeMap<(usize, i32), u64>,
    unexpected: Vec<String>,
    unsafe_commands: u64,
    missed_frames: u64,
    fault_kinds: BTreeMap<String, u64>,
    outcomes: BTreeMap<String, u64>,
}

struct Args {
    decisions: u64,
    methods: Vec<String>,
    threads: u64,
    seed: u64,
    adversarial: f32,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        decisions: 1_000_000,
        methods: ["ta-ppo", "ta-ppo-fused", "mpc-fdir", "sac-cnn"]
            .map(String::from)
            .to_vec(),
        threads: 2,
        seed: 900_000,
        adversarial: 0.02,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let v = it.next().ok_or(format!("{flag} needs a value"))?;
        let num = |what: &str| format!("{flag}: `{v}` is not {what}");
        match flag.as_str() {
            "--decisions" => a.decisions = v.parse().map_err(|_| num("a count"))?,
            "--methods" => a.methods = v.split(',').map(String::from).collect(),
            "--threads" => a.threads = v.parse().map_err(|_| num("a count"))?,
            "--seed" => a.seed = v.parse().map_err(|_| num("a seed"))?,
            "--adversarial" => a.adversarial = v.parse().map_err(|_| num("a probability"))?,
            _ => return Err(format!("unknown flag {flag}")),
        }
    }
    if a.threads == 0 || a.methods.is_empty() || !(0.0..=1.0).contains(&a.adversarial) {
        return Err("--threads ≥ 1, at least one method, --adversarial in [0, 1]".into());
    }
    Ok(a)
}

/// The frame of `obs`, its payload pointers into `points` and `pixels` (the plant's, or an
/// attack's copies).
fn frame(obs: &Observation, points: &[[f32; 3]], pixels: &[[f32; 4]]) -> StackFrame {
    StackFrame {
        sensors: obs.frame,
        lidar_points: points.as_ptr().cast(),
        lidar_point_count: u32::try_from(points.len()).unwrap_or(u32::MAX),
        lidar_fresh: u8::from(obs.lidar_fresh),
        lidar_valid: u8::from(obs.lidar.valid),
        camera_fresh: u8::from(obs.camera_fresh),
        camera_valid: u8::from(obs.camera.valid),
        camera_pixels: pixels.as_ptr().cast(),
        camera_width: obs.camera.width as u32,
        camera_height: obs.camera.height as u32,
        lidar_stamp_us: obs.lidar.stamp_us,
        camera_stamp_us: obs.camera.stamp_us,
    }
}

/// Flies one episode through the ABI; adds what it saw to `t`.
fn episode(args: &Args, method: &str, seed: u64, t: &mut Tally) -> Result<(), String> {
    let sil = SilConfig::evaluation(EnvConfig::train());
    let mut env = Env::new(sil.env.clone()).map_err(|e| e.to_string())?;
    let (mut obs, reset) = env.reset(seed);
    for f in &reset.faults {
        *t.fault_kinds.entry(format!("{:?}", f.kind)).or_default() += 1;
    }
    let q0 = env
        .plant()
        .ok_or("the plant exists after reset")?
        .vehicle_state()
        .att_q_ib;
    let c = |s: &str| CString::new(s).map_err(|e| e.to_string());
    let (m, w, p) = (
        c(method)?,
        c(concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/weights"))?,
        c("train")?,
    );
    let cfg = StackConfig {
        version: AERONAV_STACK_CONFIG_VERSION,
        initial_att_q_ib: q0,
        method: m.as_ptr(),
        weights_dir: w.as_ptr(),
        preset: p.as_ptr(),
        flags: 0,
    };
    let mut h = ptr::null_mut();
    // SAFETY: the config and its strings outlive the call; `h` is writable.
    let status = unsafe { aeronav_stack_init(&cfg, &mut h) };
    if status != StackStatus::Ok as i32 {
        return Err(format!("{method}: init returned {status}"));
    }
    let mut rng = SplitMix64::new(seed ^ 0x50a4);
    let major = u64::from(MAJOR_FRAME_US);
    let mut time_us = 0u64;
    let outcome = loop {
        let mut attack = (rng.next_f32() < args.adversarial)
            .then(|| (rng.next_u64() % ATTACKS.len() as u64) as usize);
        // A payload attack needs a payload this cycle; without one it is no attack.
        let payload_fresh = match attack.map(|a| ATTACKS[a]) {
            Some("LiDAR point NaN") => obs.lidar_fresh && !obs.lidar.points.is_empty(),
            Some("camera pixel +inf") => obs.camera_fresh && obs.camera.valid,
            Some("camera size wrong") => obs.camera_fresh,
            Some("LiDAR count past the maximum" | "null LiDAR points") => obs.lidar_fresh,
            _ => true,
        };
        if attack
            .is_some_and(|a| ATTACKS[a] == "LiDAR point NaN" || ATTACKS[a] == "camera pixel +inf")
            && !payload_fresh
        {
            attack = None;
        }
        let mut points = if obs.lidar_fresh {
            obs.lidar.points.clone()
        } else {
            Vec::new()
        };
        let mut pixels = obs.camera.pixels.clone();
        let mut f = frame(&obs, &points, &pixels);
        let mut bool_byte = false;
        match attack.map(|a| ATTACKS[a]) {
            Some("gyro NaN") => f.sensors.imu.gyro_radps[0] = f32::NAN,
            Some("accel +inf") => f.sensors.imu.accel_mps2[1] = f32::INFINITY,
            Some("magnetometer 1e30") => f.sensors.imu.mag_ref_body[2] = 1e30,
            Some("beacon range NaN") => f.sensors.beacon.range_m = f32::NAN,
            Some("beacon azimuth -inf") => f.sensors.beacon.azimuth_rad = f32::NEG_INFINITY,
            Some("dose rate NaN") => f.sensors.radiation.dose_rate_ugy_s = f32::NAN,
            Some("dose rate -1e30") => f.sensors.radiation.dose_rate_ugy_s = -1e30,
            Some("header stamp u64::MAX") => f.sensors.stamp_us = u64::MAX,
            Some("LiDAR point NaN") if !points.is_empty() => {
                let k = (rng.next_u64() % points.len() as u64) as usize;
                points[k][1] = f32::NAN;
                f = frame(&obs, &points, &pixels);
            }
            Some("camera pixel +inf") if !pixels.is_empty() => {
                let k = (rng.next_u64() % pixels.len() as u64) as usize;
                pixels[k][3] = f32::INFINITY;
                f = frame(&obs, &points, &pixels);
            }
            Some("camera size wrong") => f.camera_width += 1,
            Some("LiDAR count past the maximum") => {
                f.lidar_point_count = AERONAV_STACK_MAX_LIDAR_POINTS + 1
            }
            Some("null LiDAR points") => {
                f.lidar_points = ptr::null();
                f.lidar_point_count = f.lidar_point_count.max(1);
            }
            Some("bool byte 0xFF") => bool_byte = true,
            _ => {}
        }
        // The frame as bytes, as a C executive's buffer is: the attack on a bool byte writes
        // what a Rust `bool` cannot hold.
        let mut bytes = vec![0u8; size_of::<StackFrame>()];
        // SAFETY: `bytes` has room for one StackFrame; an unaligned write needs no alignment.
        unsafe { ptr::write_unaligned(bytes.as_mut_ptr().cast::<StackFrame>(), f) };
        if bool_byte {
            bytes[offset_of!(StackFrame, sensors.imu.valid)] = 0xff;
        }
        let mut out = StackOutput::default();
        let dropped = attack.is_some_and(|a| ATTACKS[a] == "dropped tick");
        let command = if dropped {
            // The executive missed this frame: nothing is called, the thrusters stay off.
            *t.attacks.entry((attack.unwrap_or(0), -1)).or_default() += 1;
            ActuatorCommand::ZERO
        } else {
            // SAFETY: `h` is live; `bytes` is a whole StackFrame whose payload pointers point to
            // `points` and `pixels` (or null), both alive until after the call, holding the
            // counts the frame states except where an attack states more than the ABI reads
            // (an oversized count is refused before any point is read; a null pointer is
            // checked); `out` is writable.
            let status = unsafe { aeronav_stack_step(h, bytes.as_ptr().cast(), time_us, &mut out) };
            let mut status_seen = status;
            let repeated = attack.is_some_and(|a| ATTACKS[a] == "repeated tick") && status == 0;
            if repeated {
                // The same tick again, as a bus that delivers a frame twice.
                // SAFETY: as above.
                status_seen =
                    unsafe { aeronav_stack_step(h, bytes.as_ptr().cast(), time_us, &mut out) };
            }
            *t.statuses.entry(status).or_default() += 1;
            if repeated {
                // The repeated tick's second call is a call too.
                *t.statuses.entry(status_seen).or_default() += 1;
            }
            t.decisions += 1;
            if status == StackStatus::Panicked as i32 || status_seen == StackStatus::Panicked as i32
            {
                t.unexpected
                    .push(format!("{method} seed {seed} t {time_us}: panicked"));
                break "panicked".to_string();
            }
            match attack {
                Some(a) => {
                    *t.attacks.entry((a, status_seen)).or_default() += 1;
                    if !expected(a, status_seen, payload_fresh) {
                        t.unexpected.push(format!(
                            "{method} seed {seed} t {time_us}: {} answered {status_seen}",
                            ATTACKS[a]
                        ));
                    }
                }
                None if status != 0 => t.unexpected.push(format!(
                    "{method} seed {seed} t {time_us}: a clean frame answered {status}"
                )),
                None => {}
            }
            if status == 0 {
                t.missed_frames += u64::from(out.missed_frames);
                let c = out.command.to_array();
                if !c.iter().all(|v| v.is_finite() && v.abs() <= 1.0) {
                    t.unsafe_commands += 1;
                }
                out.command
            } else {
                ActuatorCommand::ZERO
            }
        };
        let step = env
            .step(&command, out.fault_switch)
            .map_err(|e| e.to_string())?;
        obs = step.obs;
        time_us += major;
        if step.terminated || step.truncated {
            let i = &step.info;
            break match (i.success, i.collided, i.out_of_workspace) {
                (true, _, _) => "success",
                (_, true, _) => "collision",
                (_, _, true) => "out of workspace",
                _ => "time limit",
            }
            .to_string();
        }
    };
    *t.outcomes.entry(outcome).or_default() += 1;
    t.episodes += 1;
    // SAFETY: from init above, not used again.
    unsafe { aeronav_stack_free(h) };
    Ok(())
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let start = Instant::now();
    let live_start = LIVE.load(Ordering::Relaxed);
    let done = AtomicU64::new(0);
    let next_episode = AtomicU64::new(0);
    // Live heap after each of thread 0's episodes (the other threads are mid-flight then, so
    // compare like with like: the first tenth against the last).
    let live_after = Mutex::new(Vec::<isize>::new());
    let tallies: Vec<Result<Tally, String>> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..args.threads)
            .map(|worker| {
                let (args, done, next, live_after) = (&args, &done, &next_episode, &live_after);
                s.spawn(move || {
                    let mut t = Tally::default();
                    while done.load(Ordering::Relaxed) < args.decisions {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        let method = &args.methods[(k % args.methods.len() as u64) as usize];
                        let seed = args.seed.checked_add(k).ok_or("seed overflow")?;
                        let before = t.decisions;
                        episode(args, method, seed, &mut t)?;
                        let total = done.fetch_add(t.decisions - before, Ordering::Relaxed)
                            + (t.decisions - before);
                        if worker == 0 {
                            if let Ok(mut v) = live_after.lock() {
                                v.push(LIVE.load(Ordering::Relaxed));
                            }
                            eprint!(
                                "\r{total} / {} decisions, {:.0} s",
                                args.decisions,
                                start.elapsed().as_secs_f64()
                            );
                        }
                    }
                    Ok(t)
                })
            })
            .collect();
        workers
            .into_iter()
            .map(|w| w.join().unwrap_or_else(|_| Err("a worker panicked".into())))
            .collect()
    });
    eprintln!();
    let mut all = Tally::default();
    for t in tallies {
        let t = match t {
            Ok(t) => t,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        };
        all.decisions += t.decisions;
        all.episodes += t.episodes;
        all.unsafe_commands += t.unsafe_commands;
        all.missed_frames += t.missed_frames;
        all.unexpected.extend(t.unexpected);
        for (k, v) in t.statuses {
            *all.statuses.entry(k).or_default() += v;
        }
        for (k, v) in t.attacks {
            *all.attacks.entry(k).or_default() += v;
        }
        for (k, v) in t.fault_kinds {
            *all.fault_kinds.entry(k).or_default() += v;
        }
        for (k, v) in t.outcomes {
            *all.outcomes.entry(k).or_default() += v;
        }
    }
    let live_end = LIVE.load(Ordering::Relaxed);
    let series = live_after.into_inner().unwrap_or_default();
    let tenth = (series.len() / 10).max(1);
    let max_of = |v: &[isize]| v.iter().copied().max().unwrap_or(0);
    let (first, last) = (
        max_of(&series[..tenth.min(series.len())]),
        max_of(&series[series.len().saturating_sub(tenth)..]),
    );
    let secs = start.elapsed().as_secs_f64();
    println!(
        "Run: `cargo run -p aeronav-stack-capi --release --example soak -- --decisions {} --methods {} --threads {} --seed {} --adversarial {}`",
        args.decisions,
        args.methods.join(","),
        args.threads,
        args.seed,
        args.adversarial
    );
    println!();
    println!("| figure | value |");
    println!("|---|---:|");
    println!(
        "| decisions through `aeronav_stack_step` | {} |",
        all.decisions
    );
    println!("| episodes | {} ({:?}) |", all.episodes, all.outcomes);
    println!("| scheduled faults flown | {:?} |", all.fault_kinds);
    println!(
        "| wall time | {secs:.0} s ({:.0} decisions/s) |",
        all.decisions as f64 / secs
    );
    println!(
        "| statuses (0 OK, 5 BAD_FRAME, 6 BAD_TIME) | {:?} |",
        all.statuses
    );
    println!(
        "| frames missed (dropped ticks) reported by `missed_frames` | {} |",
        all.missed_frames
    );
    println!(
        "| panics | {} |",
        all.statuses
            .get(&(StackStatus::Panicked as i32))
            .copied()
            .unwrap_or(0)
    );
    println!(
        "| non-finite or unsaturated commands | {} |",
        all.unsafe_commands
    );
    println!("| statuses no attack explains | {} |", all.unexpected.len());
    println!(
        "| live heap: before the first init, after the last free | {live_start} B, {live_end} B |"
    );
    println!(
        "| live heap after an episode: most in the first tenth, in the last tenth ({} samples) | {first} B, {last} B |",
        series.len()
    );
    println!();
    println!("| attack | cycles | answered |");
    println!("|---|---:|---|");
    for (a, name) in ATTACKS.iter().enumerate() {
        let answers: Vec<String> = all
            .attacks
            .iter()
            .filter(|((k, _), _)| *k == a)
            .map(|((_, s), n)| match s {
                -1 => format!("{n} not called"),
                s => format!("{n} × status {s}"),
            })
            .collect();
        let n: u64 = all
            .attacks
            .iter()
            .filter(|((k, _), _)| *k == a)
            .map(|(_, n)| n)
            .sum();
        println!("| {name} | {n} | {} |", answers.join(", "));
    }
    for u in all.unexpected.iter().take(20) {
        eprintln!("unexpected: {u}");
    }
    // A leak grows the heap episode after episode; 4 MiB of slack covers the other threads'
    // episodes being at other points (a learned method's weights are ~1-3 MB).
    let grew = last > first + (4 << 20);
    let failed = all.unsafe_commands > 0 || !all.unexpected.is_empty() || grew;
    if failed {
        eprintln!("FAILED: see above (live heap grew: {grew})");
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}
