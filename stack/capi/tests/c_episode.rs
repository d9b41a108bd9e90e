//! SIL-080: the assembled flight software from C. A Rust SIL episode is flown by the executive
//! while every sensor frame the plant produced is recorded; a C program (tests/c/replay_episode.c,
//! compiled with the system `cc` against include/aeronav_stack.h and this crate's staticlib)
//! replays the frames through `aeronav_stack_step`; its guarded commands and modes must equal the
//! Rust executive's bit for bit. Once with `mpc-fdir` (a LiDAR/RGB-D/IMU blackout drives SafeHold
//! and back) and once with `ppo-cnn` (the candle policy path, from a weights file).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use fsw::icd::{SensorFrame, MAJOR_FRAME_US};
use models::config::{AgentConfig, Preset};
use models::Agent;
use sim_harness::config::FaultConfig;
use sim_harness::faults::FaultKind;
use sim_harness::sil::executive::fly;
use sim_harness::sil::{FlightStack, Method, SilConfig, StackInit};
use sim_harness::{Env, EnvConfig, Observation};

fn show(out: &Output) -> String {
    format!(
        "status {}\n--- stdout\n{}\n--- stderr\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// The staticlib cargo built for this test (crate-type includes staticlib): a dependency build
/// is not copied up to target/<profile>/, so take the newest `libaeronav_stack-*.a` in deps/.
fn staticlib() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let deps = exe
        .parent()
        .expect("test executable lives in target/<profile>/deps");
    let newest = std::fs::read_dir(deps)
        .expect("deps dir")
        .filter_map(Result::ok)
        .filter(|e| {
            let n = e.file_name();
            let n = n.to_string_lossy();
            n.starts_with("libaeronav_stack-") && n.ends_with(".a")
        })
        .filter_map(|e| Some((e.metadata().ok()?.modified().ok()?, e.path())))
        .max();
    match newest {
        Some((_, lib)) => lib,
        None => panic!("no libaeronav_stack-*.a in {}", deps.display()),
    }
}

fn cc() -> String {
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    if let Err(e) = Command::new(&cc).arg("--version").output() {
        panic!("SIL-080 needs a system C compiler: `{cc} --version` failed ({e})");
    }
    cc
}

fn compile(work: &Path) -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let exe = work.join("replay_episode");
    let out = Command::new(cc())
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-pedantic", "-I"])
        .arg(root.join("include"))
        .arg("-I")
        .arg(root.join("../../fsw/include"))
        .arg(root.join("tests").join("c").join("replay_episode.c"))
        .arg(staticlib())
        // What std needs, and nothing else: the flight stack links no plant and no plotting.
        .args([
            "-lgcc_s",
            "-lutil",
            "-lrt",
            "-lpthread",
            "-lm",
            "-ldl",
            "-lc",
            "-o",
        ])
        .arg(&exe)
        .output()
        .expect("cc runs");
    assert!(out.status.success(), "cc failed: {}", show(&out));
    exe
}

/// A short evaluation episode with an early blackout, so the fault handling runs through C.
fn sil_config(weights: &Path) -> SilConfig {
    let mut env = EnvConfig::train();
    env.max_steps = 240;
    let mut sil = SilConfig::evaluation(env);
    sil.env.faults = FaultConfig {
        onset_s: (3.0, 4.0),
        duration_s: (2.0, 3.0),
        kinds: vec![FaultKind::Blackout],
        ..FaultConfig::evaluation()
    };
    sil.stack.weights_dir = weights.to_path_buf();
    sil
}

fn put_f32s(buf: &mut Vec<u8>, v: &[f32]) {
    for x in v {
        buf.extend_from_slice(&x.to_le_bytes());
    }
}

/// The frame record tests/c/replay_episode.c reads (little-endian, field by field).
fn encode(buf: &mut Vec<u8>, time_us: u64, obs: &Observation) {
    let f: &SensorFrame = &obs.frame;
    buf.extend_from_slice(&time_us.to_le_bytes());
    buf.extend_from_slice(&f.stamp_us.to_le_bytes());
    buf.extend_from_slice(&f.seq.to_le_bytes());
    put_f32s(buf, &f.imu.gyro_radps);
    put_f32s(buf, &f.imu.accel_mps2);
    put_f32s(buf, &f.imu.mag_ref_body);
    buf.push(u8::from(f.imu.valid));
    put_f32s(
        buf,
        &[
            f.beacon.range_m,
            f.beacon.azimuth_rad,
            f.beacon.elevation_rad,
        ],
    );
    buf.push(u8::from(f.beacon.fresh));
    put_f32s(buf, &[f.radiation.dose_rate_ugy_s]);
    buf.push(u8::from(f.radiation.valid));
    buf.extend_from_slice(&f.lidar_returns.to_le_bytes());
    buf.push(u8::from(f.camera_valid));

    buf.push(u8::from(obs.lidar_fresh));
    buf.push(u8::from(obs.lidar.valid));
    buf.extend_from_slice(&obs.lidar.stamp_us.to_le_bytes());
    let n = if obs.lidar_fresh {
        obs.lidar.points.len()
    } else {
        0
    };
    buf.extend_from_slice(&(n as u32).to_le_bytes());
    if obs.lidar_fresh {
        for p in &obs.lidar.points {
            put_f32s(buf, p);
        }
    }
    buf.push(u8::from(obs.camera_fresh));
    buf.push(u8::from(obs.camera.valid));
    buf.extend_from_slice(&obs.camera.stamp_us.to_le_bytes());
    if obs.camera_fresh && obs.camera.valid {
        for px in &obs.camera.pixels {
            put_f32s(buf, px);
        }
    }
}

/// Flies `method` through the executive (the reference), and again through a bare FlightStack
/// loop that records every frame. Returns (frames file, executive commands, executive modes).
fn record(method: Method, sil: &SilConfig, seed: u64, path: &Path) -> (Vec<[f32; 6]>, Vec<u8>) {
    let mut env = Env::new(sil.env.clone()).expect("env");
    let (mut obs, reset) = env.reset(seed);
    let ep = fly(method, sil, &mut env, &mut obs, reset, seed).expect("executive flies");
    let want: Vec<[f32; 6]> = ep.rows.iter().map(|r| r.command.to_array()).collect();
    let modes: Vec<u8> = ep.rows.iter().map(|r| r.mode as u8).collect();

    let mut env = Env::new(sil.env.clone()).expect("env");
    let (mut obs, reset) = env.reset(seed);
    assert!(
        !reset.faults.is_empty(),
        "the episode has a scheduled fault"
    );
    let q0 = env.plant().expect("reset").vehicle_state().att_q_ib;
    let mut stack = FlightStack::new(
        method,
        &sil.stack,
        &StackInit {
            initial_att_q_ib: q0,
        },
    )
    .expect("stack");
    let cam = &sil.env.sensors.camera;
    let mut buf = Vec::new();
    buf.extend_from_slice(b"ANSF");
    buf.extend_from_slice(&1u32.to_le_bytes());
    buf.extend_from_slice(&(want.len() as u32).to_le_bytes());
    buf.extend_from_slice(&(cam.width as u32).to_le_bytes());
    buf.extend_from_slice(&(cam.height as u32).to_le_bytes());
    buf.extend_from_slice(&q0.map(f32::to_bits).map(u32::to_le_bytes).concat());
    for (i, w) in want.iter().enumerate() {
        let t = i as u64 * u64::from(MAJOR_FRAME_US);
        encode(&mut buf, t, &obs);
        let out = stack.step(&obs, t);
        assert_eq!(
            &out.command.to_array(),
            w,
            "stack loop = executive at cycle {i}"
        );
        obs = env
            .step(&out.command, out.fault_switch())
            .expect("step")
            .obs;
    }
    std::fs::File::create(path)
        .and_then(|mut f| f.write_all(&buf))
        .expect("write frames");
    (want, modes)
}

fn replay(exe: &Path, frames: &Path, method: Method, weights: &Path, out: &Path) -> String {
    let o = Command::new(exe)
        .arg(frames)
        .arg(method.name())
        .arg(weights)
        .arg(out)
        .output()
        .expect("replay runs");
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "C replay failed: {}", show(&o));
    assert!(text.lines().any(|l| l == "PASS"), "no PASS: {}", show(&o));
    text
}

fn read_c_output(path: &Path) -> (Vec<[f32; 6]>, Vec<u8>) {
    let bytes = std::fs::read(path).expect("C output");
    assert_eq!(bytes.len() % 25, 0, "records of 6 f32 + mode byte");
    let mut cmds = Vec::new();
    let mut modes = Vec::new();
    for rec in bytes.chunks_exact(25) {
        let mut c = [0.0f32; 6];
        for (k, x) in c.iter_mut().enumerate() {
            let b = &rec[4 * k..4 * k + 4];
            *x = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
        cmds.push(c);
        modes.push(rec[24]);
    }
    (cmds, modes)
}

fn check(method: Method, weights: &Path, seed: u64, work: &Path, exe: &Path) -> String {
    let sil = sil_config(weights);
    let frames = work.join(format!("{}.frames", method.name()));
    let (want, want_modes) = record(method, &sil, seed, &frames);
    let out = work.join(format!("{}.out", method.name()));
    let text = replay(exe, &frames, method, weights, &out);
    let (got, modes) = read_c_output(&out);
    assert_eq!(got.len(), want.len(), "one command per recorded frame");
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        let (gb, wb) = (g.map(f32::to_bits), w.map(f32::to_bits));
        assert_eq!(gb, wb, "{} cycle {i}: C {g:?} vs Rust {w:?}", method.name());
    }
    assert_eq!(modes, want_modes, "{} mode timeline", method.name());
    text
}

#[test]
fn sil_080_c_executive_flies_the_recorded_episode_like_the_rust_executive() {
    let work = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("stack-capi");
    std::fs::create_dir_all(&work).expect("work dir");
    let exe = compile(&work);

    let text = check(Method::MpcFdir, &work, 7, &work, &exe);
    // The blackout was detected and handled through the ABI.
    assert!(text.contains("SafeHold"), "no SafeHold in: {text}");

    let weights = work.join("weights");
    std::fs::create_dir_all(&weights).expect("weights dir");
    Agent::new(&AgentConfig::vanilla_ppo(Preset::Small), 5)
        .expect("agent")
        .save(&Method::PpoCnn.weights_path(&weights))
        .expect("save");
    check(Method::PpoCnn, &weights, 8, &work, &exe);
}
