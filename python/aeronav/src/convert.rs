//! Observations and infos into Python objects.
//!
//! Arrays cross as `bytes` of little-endian `f32` (or `u8` for the render), which NumPy views with
//! `np.frombuffer` without another copy; this keeps the extension free of a NumPy C-API
//! dependency. Shapes and the layout of the frame vector are fixed here and exported
//! (`FRAME_FIELDS`) so the Python spaces cannot drift from them.

use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList};
use sim_harness::faults::{FaultEffect, FaultEvent};
use sim_harness::icd::Channel;
use sim_harness::sensors::camera::RgbdImage;
use sim_harness::{Observation, ResetInfo, StepInfo};

const INF: f32 = f32::INFINITY;
const PI: f32 = std::f32::consts::PI;

/// The ICD `SensorFrame` flattened (stamp and sequence number go to the info instead): name,
/// lower and upper bound of each component of the `"frame"` observation.
pub const FRAME_FIELDS: [(&str, f32, f32); FRAME_LEN] = [
    ("imu.gyro_radps.x", -INF, INF),
    ("imu.gyro_radps.y", -INF, INF),
    ("imu.gyro_radps.z", -INF, INF),
    ("imu.accel_mps2.x", -INF, INF),
    ("imu.accel_mps2.y", -INF, INF),
    ("imu.accel_mps2.z", -INF, INF),
    ("imu.mag_ref_body.x", -1.0, 1.0),
    ("imu.mag_ref_body.y", -1.0, 1.0),
    ("imu.mag_ref_body.z", -1.0, 1.0),
    ("imu.valid", 0.0, 1.0),
    ("beacon.range_m", 0.0, INF),
    ("beacon.azimuth_rad", -PI, PI),
    ("beacon.elevation_rad", -PI / 2.0, PI / 2.0),
    ("beacon.fresh", 0.0, 1.0),
    ("radiation.dose_rate_ugy_s", 0.0, INF),
    ("radiation.valid", 0.0, 1.0),
    ("lidar_returns", 0.0, INF),
    ("camera_valid", 0.0, 1.0),
    ("lidar_fresh", 0.0, 1.0),
    ("camera_fresh", 0.0, 1.0),
];

/// Components of the `"frame"` observation.
pub const FRAME_LEN: usize = 20;

fn flag(b: bool) -> f32 {
    if b {
        1.0
    } else {
        0.0
    }
}

/// The `"frame"` vector in the order of [`FRAME_FIELDS`].
pub fn frame_vec(obs: &Observation) -> [f32; FRAME_LEN] {
    let f = &obs.frame;
    let (g, a, m) = (f.imu.gyro_radps, f.imu.accel_mps2, f.imu.mag_ref_body);
    [
        g[0],
        g[1],
        g[2],
        a[0],
        a[1],
        a[2],
        m[0],
        m[1],
        m[2],
        flag(f.imu.valid),
        f.beacon.range_m,
        f.beacon.azimuth_rad,
        f.beacon.elevation_rad,
        flag(f.beacon.fresh),
        f.radiation.dose_rate_ugy_s,
        flag(f.radiation.valid),
        f.lidar_returns as f32,
        flag(f.camera_valid),
        flag(obs.lidar_fresh),
        flag(obs.camera_fresh),
    ]
}

/// Which payloads an observation carries (the camera is by far the largest).
#[derive(Debug, Clone, Copy)]
pub struct ObsKeys {
    pub lidar: bool,
    pub camera: bool,
}

/// Appends `obs` to flat buffers (used for one observation and for batches alike).
pub fn push_obs(obs: &Observation, keys: ObsKeys, out: &mut ObsBuffers) {
    out.frame.extend_from_slice(&frame_vec(obs));
    if keys.lidar {
        out.lidar
            .extend(obs.lidar.grid.as_slice().iter().map(|&c| f32::from(c)));
    }
    if keys.camera {
        push_camera(&obs.camera, &mut out.camera);
    }
}

fn push_camera(img: &RgbdImage, out: &mut Vec<f32>) {
    out.reserve(img.pixels.len() * 4);
    for p in &img.pixels {
        out.extend_from_slice(p);
    }
}

/// Flat `f32` buffers of one or more observations.
#[derive(Debug, Default)]
pub struct ObsBuffers {
    pub frame: Vec<f32>,
    pub lidar: Vec<f32>,
    pub camera: Vec<f32>,
}

/// Little-endian `f32` bytes.
pub fn f32_bytes<'py>(py: Python<'py>, v: &[f32]) -> Bound<'py, PyBytes> {
    let mut bytes = Vec::with_capacity(v.len() * 4);
    for x in v {
        bytes.extend_from_slice(&x.to_le_bytes());
    }
    PyBytes::new(py, &bytes)
}

impl ObsBuffers {
    /// `{"frame": bytes, "lidar": bytes, "camera": bytes}` (only the requested payloads).
    pub fn into_dict<'py>(self, py: Python<'py>, keys: ObsKeys) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("frame", f32_bytes(py, &self.frame))?;
        if keys.lidar {
            d.set_item("lidar", f32_bytes(py, &self.lidar))?;
        }
        if keys.camera {
            d.set_item("camera", f32_bytes(py, &self.camera))?;
        }
        Ok(d)
    }
}

/// The camera's colour channels as `u8` (H×W×3, row-major), for `render()`.
pub fn rgb_u8<'py>(py: Python<'py>, img: &RgbdImage) -> Bound<'py, PyBytes> {
    let mut bytes = Vec::with_capacity(img.pixels.len() * 3);
    for p in &img.pixels {
        for &c in &p[..3] {
            // Colours are clamped to [0, 1] by the renderer; the clamp here only guards rounding.
            bytes.push((c.clamp(0.0, 1.0) * 255.0).round() as u8);
        }
    }
    PyBytes::new(py, &bytes)
}

fn fault_list<'py>(py: Python<'py>, faults: &[FaultEvent]) -> PyResult<Bound<'py, PyList>> {
    let list = PyList::empty(py);
    for e in faults {
        let ev = PyDict::new(py);
        ev.set_item("kind", e.kind.name())?;
        ev.set_item("onset_s", e.onset_s)?;
        ev.set_item("clear_s", e.clear_s())?;
        let comps = PyList::empty(py);
        for c in &e.components {
            let d = PyDict::new(py);
            d.set_item("channel", c.channel.name())?;
            match c.effect {
                FaultEffect::Blackout => d.set_item("effect", "blackout")?,
                FaultEffect::GyroBias(b) => {
                    d.set_item("effect", "gyro_bias")?;
                    d.set_item("bias_radps", b.to_vec())?;
                }
                FaultEffect::Noise(s) => {
                    d.set_item("effect", "noise")?;
                    d.set_item("sigma", s)?;
                }
                FaultEffect::RadiationSpike(g) => {
                    d.set_item("effect", "radiation_spike")?;
                    d.set_item("gain", g)?;
                }
            }
            d.set_item("clear_s", c.clear_s)?;
            comps.append(d)?;
        }
        ev.set_item("components", comps)?;
        list.append(ev)?;
    }
    Ok(list)
}

/// The reset info: seed, start, goal, debris counts, randomized parameters, fault schedule.
pub fn reset_info<'py>(py: Python<'py>, info: &ResetInfo) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("seed", info.seed)?;
    d.set_item("start_m", info.start_m.to_vec())?;
    d.set_item("goal_m", info.goal_m.to_vec())?;
    d.set_item("debris", info.debris)?;
    d.set_item("debris_near_segment", info.debris_near_segment)?;
    let p = &info.params;
    let params = PyDict::new(py);
    params.set_item("inertia_kgm2", p.inertia_kgm2.to_vec())?;
    params.set_item("lidar_range_noise_max_m", p.lidar_range_noise_max_m)?;
    params.set_item("gyro_noise_sigma_radps", p.gyro_noise_sigma_radps)?;
    params.set_item("sun_dir_inertial", p.sun_dir_inertial.to_vec())?;
    params.set_item("sun_intensity", p.sun_intensity)?;
    params.set_item("glint_rate_hz", p.glint_rate_hz)?;
    params.set_item("radiation_background_ugy_s", p.radiation_background_ugy_s)?;
    params.set_item("radiation_spike_rate_hz", p.radiation_spike_rate_hz)?;
    params.set_item("noise_scale", p.noise_scale)?;
    d.set_item("params", params)?;
    d.set_item("faults", fault_list(py, &info.faults)?)?;
    Ok(d)
}

/// The step info: reward terms of equation (4), distances, outcome flags, faults in force and
/// the ground truth (for metrics only; a policy must not read it).
pub fn step_info<'py>(
    py: Python<'py>,
    obs: &Observation,
    info: &StepInfo,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("step", info.step)?;
    d.set_item("time_s", info.time_s)?;
    d.set_item("stamp_us", obs.frame.stamp_us)?;
    d.set_item("seq", obs.frame.seq)?;
    let t = &info.reward_terms;
    let terms = PyDict::new(py);
    terms.set_item("delta_d_goal", t.delta_d_goal)?;
    terms.set_item("c_obs", t.c_obs)?;
    terms.set_item("energy", t.energy)?;
    terms.set_item("fault_switch", t.fault_switch)?;
    terms.set_item("total", t.total)?;
    d.set_item("reward_terms", terms)?;
    d.set_item("distance_to_goal_m", info.distance_to_goal_m)?;
    d.set_item("clearance_m", info.clearance_m)?;
    d.set_item("collided", info.collided)?;
    d.set_item("success", info.success)?;
    d.set_item("out_of_workspace", info.out_of_workspace)?;
    d.set_item("action_clipped", info.action_clipped)?;
    let faulted = PyDict::new(py);
    for ch in Channel::ALL {
        faulted.set_item(ch.name(), info.faulted[ch.index()])?;
    }
    d.set_item("faulted", faulted)?;
    d.set_item("step_blackout", info.step_blackout.map(|c| c.name()))?;
    d.set_item("radiation_spike", info.radiation_spike)?;
    let truth = PyDict::new(py);
    truth.set_item("position_m", info.truth.position_m.to_vec())?;
    truth.set_item("velocity_mps", info.truth.velocity_mps.to_vec())?;
    truth.set_item("att_q_ib", info.truth.att_q_ib.to_vec())?;
    truth.set_item("omega_body_radps", info.truth.omega_body_radps.to_vec())?;
    d.set_item("truth", truth)?;
    Ok(d)
}
