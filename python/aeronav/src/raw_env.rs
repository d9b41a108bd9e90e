//! One plant behind the Gymnasium `AeroNavEnv` (`aeronav/env.py`).

use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use sim_harness::icd::{ActuatorCommand, ACTION_DIM};
use sim_harness::{Env, Observation};

use crate::config::Spec;
use crate::convert::{self, ObsBuffers, ObsKeys};
use crate::errors::{invalid, to_py};

/// An action from Python: exactly [`ACTION_DIM`] components (finiteness is the plant's check,
/// so a NaN is reported as `NonFiniteActionError` naming its index).
pub fn action_from(v: &[f32]) -> PyResult<ActuatorCommand> {
    let a: [f32; ACTION_DIM] = v.try_into().map_err(|_| {
        invalid(format!(
            "action has {} components, expected {ACTION_DIM} [f_x, f_y, f_z, tau_x, tau_y, tau_z]",
            v.len()
        ))
    })?;
    Ok(ActuatorCommand::from_array(a))
}

/// The observation as a dict of `f32` bytes.
pub fn obs_dict<'py>(
    py: Python<'py>,
    obs: &Observation,
    keys: ObsKeys,
) -> PyResult<Bound<'py, PyDict>> {
    let mut b = ObsBuffers::default();
    convert::push_obs(obs, keys, &mut b);
    b.into_dict(py, keys)
}

/// `aeronav._aeronav.RawEnv(preset, faults, ...)`: the plant with Gymnasium's call shapes.
#[pyclass(module = "aeronav._aeronav")]
pub struct RawEnv {
    env: Env,
    keys: ObsKeys,
    /// The latest observation and its step index since reset, for `FlightSoftware` (the
    /// flight stack reads the plant's frames themselves, not their Python copies).
    last_obs: Option<(Observation, u32)>,
}

impl RawEnv {
    /// The plant.
    pub fn env(&self) -> &Env {
        &self.env
    }

    /// The latest observation and the number of steps taken since reset, `None` before reset.
    pub fn last_obs(&self) -> Option<&(Observation, u32)> {
        self.last_obs.as_ref()
    }
}

#[pymethods]
impl RawEnv {
    #[new]
    #[pyo3(signature = (preset="train", faults=None, randomize=true, max_steps=None,
                        step_blackout_p=None, noise_scale=None, lidar=true, camera=true))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        preset: &str,
        faults: Option<&Bound<'_, PyAny>>,
        randomize: bool,
        max_steps: Option<u32>,
        step_blackout_p: Option<f32>,
        noise_scale: Option<f32>,
        lidar: bool,
        camera: bool,
    ) -> PyResult<Self> {
        let spec = Spec::new(
            preset,
            faults,
            randomize,
            max_steps,
            step_blackout_p,
            noise_scale,
        )?;
        Ok(RawEnv {
            env: spec.env()?,
            keys: ObsKeys { lidar, camera },
            last_obs: None,
        })
    }

    /// Camera image shape `(height, width)`.
    #[getter]
    fn camera_shape(&self) -> (usize, usize) {
        let c = &self.env.config().sensors.camera;
        (c.height, c.width)
    }

    /// Camera maximum depth, metres (upper bound of the depth channel).
    #[getter]
    fn max_depth_m(&self) -> f32 {
        self.env.config().sensors.camera.max_depth_m
    }

    /// Steps until truncation.
    #[getter]
    fn max_steps(&self) -> u32 {
        self.env.config().max_steps
    }

    /// Decision period, seconds.
    #[getter]
    fn dt_s(&self) -> f32 {
        self.env.config().dt_s
    }

    /// Sets the curriculum's noise scale for the next reset from a training timestep count.
    fn set_training_timesteps(&mut self, timesteps: u64) {
        self.env.set_training_timesteps(timesteps);
    }

    /// Starts the episode `seed`: returns `(obs, info)`.
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: u64,
    ) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
        let env = &mut self.env;
        let (obs, info) = py.detach(|| env.reset(seed));
        let out = (
            obs_dict(py, &obs, self.keys)?,
            convert::reset_info(py, &info)?,
        );
        self.last_obs = Some((obs, 0));
        Ok(out)
    }

    /// One 50 ms decision: returns `(obs, reward, terminated, truncated, info)`.
    #[pyo3(signature = (action, fault_switch=false))]
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: Vec<f32>,
        fault_switch: bool,
    ) -> PyResult<(Bound<'py, PyDict>, f32, bool, bool, Bound<'py, PyDict>)> {
        let a = action_from(&action)?;
        let env = &mut self.env;
        let s = py.detach(|| env.step(&a, fault_switch)).map_err(to_py)?;
        let out = (
            obs_dict(py, &s.obs, self.keys)?,
            s.reward,
            s.terminated,
            s.truncated,
            convert::step_info(py, &s.obs, &s.info)?,
        );
        self.last_obs = Some((s.obs, s.info.step));
        Ok(out)
    }

    /// The latest camera frame's colours as `u8` bytes (H×W×3), `None` before the first reset.
    fn render_rgb<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyBytes>> {
        self.last_obs
            .as_ref()
            .map(|(obs, _)| convert::rgb_u8(py, &obs.camera))
    }
}
