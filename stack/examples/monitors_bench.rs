//! Cost of the fused detector's frame monitors per cycle (`stack::monitors::FrameMonitors`), both
//! sensor presets, a fresh LiDAR sweep and camera frame every cycle (the camera of the train
//! preset renders every other cycle, the LiDAR every other), the sweep a typical one (64 and 640
//! returns: the SIL's train-preset sweeps average ~40–60) and the worst case where every ray
//! hits. Prints a Markdown table and writes it into
//! docs/latency.md between its markers.
//!
//! cargo run --release -p aeronav-stack --example monitors_bench [-- --quick]

use std::sync::Arc;
use std::time::Instant;

use fsw::icd::{ImuSample, NavEstimate, RadiationSample, SensorFrame};
use models::rng::SplitMix64;
use stack::monitors::FrameMonitors;
use stack::{LidarScan, RgbdImage, SensorInput};

fn input(
    rng: &mut SplitMix64,
    columns: usize,
    hits: usize,
    (w, h): (usize, usize),
    k: usize,
) -> SensorInput {
    let mut points = Vec::with_capacity(16 * columns);
    // `hits` returns per channel, from column 0: a fragment filling that much of the sweep.
    for ch in 0..16 {
        let el = (-15.0f32 + 2.0 * ch as f32).to_radians();
        for col in 0..hits.min(columns) {
            let az = (360.0 * col as f32 / columns as f32).to_radians();
            let r = 20.0 + 0.15 * rng.next_f32();
            points.push([
                r * el.cos() * az.cos(),
                r * el.cos() * az.sin(),
                r * el.sin(),
            ]);
        }
    }
    let pixels = (0..w * h)
        .map(|_| {
            let v = rng.next_f32();
            [v, v, v, 10.0]
        })
        .collect();
    SensorInput {
        frame: SensorFrame {
            imu: ImuSample {
                mag_ref_body: [0.27, 0.53, 0.80],
                valid: true,
                ..Default::default()
            },
            radiation: RadiationSample {
                dose_rate_ugy_s: 0.1,
                valid: true,
            },
            ..Default::default()
        },
        lidar: Arc::new(LidarScan {
            stamp_us: k as u64 * 50_000,
            valid: true,
            points,
            ..Default::default()
        }),
        lidar_fresh: true,
        camera: Arc::new(RgbdImage {
            stamp_us: k as u64 * 50_000,
            valid: true,
            width: w,
            height: h,
            pixels,
        }),
        camera_fresh: true,
    }
}

fn pct(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let quick = std::env::args().any(|a| a == "--quick");
    let n = if quick { 200 } else { 2000 };
    let mut rows = Vec::new();
    for (preset, columns, hits, cam) in [
        ("small", 180, 4, (96, 80)),
        ("small", 180, 180, (96, 80)),
        ("paper", 1800, 40, (192, 160)),
        ("paper", 1800, 1800, (192, 160)),
    ] {
        let mut rng = SplitMix64::new(1);
        // A handful of frames, cycled, so building them is not what is timed.
        let frames: Vec<SensorInput> = (0..8)
            .map(|k| input(&mut rng, columns, hits, cam, k))
            .collect();
        let nav = NavEstimate::default();
        let mut mon = FrameMonitors::new(0.05);
        let mut t = Vec::with_capacity(n);
        let (mut lid, mut cam_m, mut gyr) = (
            stack::monitors::lidar::LidarMonitor::default(),
            stack::monitors::camera::CameraMonitor::default(),
            stack::monitors::gyro::GyroMonitor::new(0.05),
        );
        let mut parts = [Vec::new(), Vec::new(), Vec::new()];
        for k in 0..(n + 500) {
            let f = &frames[k % frames.len()];
            let t0 = Instant::now();
            std::hint::black_box(lid.score(&f.lidar, true));
            let t1 = Instant::now();
            std::hint::black_box(cam_m.score(&f.camera, true));
            let t2 = Instant::now();
            std::hint::black_box(gyr.score(&f.frame.imu, &nav));
            let t3 = Instant::now();
            if k >= 500 {
                parts[0].push((t1 - t0).as_secs_f64() * 1e3);
                parts[1].push((t2 - t1).as_secs_f64() * 1e3);
                parts[2].push((t3 - t2).as_secs_f64() * 1e3);
            }
        }
        let [mut pl, mut pc, mut pg] = parts;
        // Past the gyro monitor's warm-up, so every monitor does its full work.
        for k in 0..(n + 500) {
            let t0 = Instant::now();
            let s = mon.score(&frames[k % frames.len()], &nav);
            let dt = t0.elapsed().as_secs_f64() * 1e3;
            std::hint::black_box(s);
            if k >= 500 {
                t.push(dt);
            }
        }
        let row = format!(
            "| {preset} | {} of {} × 16 rays hit, {}×{} px | {n} | {:.3} / {:.3} / {:.3} | {:.3} / {:.3} / {:.3} |",
            16 * hits,
            columns,
            cam.0,
            cam.1,
            pct(&mut t, 0.5),
            pct(&mut t, 0.99),
            pct(&mut t, 1.0),
            pct(&mut pl, 0.5),
            pct(&mut pc, 0.5),
            pct(&mut pg, 0.5),
        );
        println!("{row}");
        rows.push(row);
    }
    let table = format!(
        "| preset | frames (a fresh sweep and camera frame every cycle) | cycles | frame monitors p50 / p99 / max ms | LiDAR / camera / IMU p50 ms |\n|---|---|---|---|---|\n{}\n",
        rows.join("\n")
    );
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/latency.md");
    let doc = std::fs::read_to_string(&path)?;
    match models::doc_table::splice_marked(&doc, "monitors-table", &table) {
        Some(new) => {
            std::fs::write(&path, new)?;
            println!("wrote {}", path.display());
        }
        None => println!(
            "{} has no monitors-table markers; not written",
            path.display()
        ),
    }
    Ok(())
}
