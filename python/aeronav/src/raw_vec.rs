//! N plants stepped in parallel (rayon, GIL released) behind `aeronav.AeroNavVectorEnv`.
//!
//! Gymnasium's "next step" autoreset is done here: a copy whose episode ended is reset, not
//! stepped, on the following call, so one call crosses the boundary per batch step.

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use rayon::prelude::*;
use sim_harness::env::sanitize_action;
use sim_harness::icd::{ActuatorCommand, ACTION_DIM};
use sim_harness::{Observation, ResetInfo, SimError, Step, VecEnv};

use crate::config::Spec;
use crate::convert::{self, ObsBuffers, ObsKeys};
use crate::errors::{invalid, to_py, NonFiniteActionError};

enum Outcome {
    Reset(Observation, ResetInfo),
    Stepped(Result<Step, SimError>),
}

/// `aeronav._aeronav.RawVecEnv(num_envs, preset, faults, ...)`.
#[pyclass(module = "aeronav._aeronav")]
pub struct RawVecEnv {
    vec: VecEnv,
    keys: ObsKeys,
}

type Batch<'py> = (
    Bound<'py, PyDict>,
    Vec<f32>,
    Vec<bool>,
    Vec<bool>,
    Bound<'py, PyList>,
);

#[pymethods]
impl RawVecEnv {
    #[new]
    #[pyo3(signature = (num_envs, preset="train", faults=None, randomize=true, max_steps=None,
                        step_blackout_p=None, noise_scale=None, lidar=true, camera=true))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        num_envs: usize,
        preset: &str,
        faults: Option<&Bound<'_, PyAny>>,
        randomize: bool,
        max_steps: Option<u32>,
        step_blackout_p: Option<f32>,
        noise_scale: Option<f32>,
        lidar: bool,
        camera: bool,
    ) -> PyResult<Self> {
        if num_envs == 0 || num_envs > 4096 {
            return Err(invalid(format!("num_envs={num_envs}: expected 1..=4096")));
        }
        let spec = Spec::new(
            preset,
            faults,
            randomize,
            max_steps,
            step_blackout_p,
            noise_scale,
        )?;
        let mut vec = VecEnv::new(&spec.cfg, num_envs).map_err(to_py)?;
        if let Some(s) = spec.noise_scale {
            for e in vec.envs_mut() {
                e.set_noise_scale(s).map_err(to_py)?;
            }
        }
        Ok(RawVecEnv {
            vec,
            keys: ObsKeys { lidar, camera },
        })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.vec.len()
    }

    /// Every copy's curriculum noise scale from this many training timesteps, from its next
    /// reset on (what `RawEnv.set_training_timesteps` does for one plant).
    fn set_training_timesteps(&mut self, timesteps: u64) {
        for e in self.vec.envs_mut() {
            e.set_training_timesteps(timesteps);
        }
    }

    /// Resets copy `i` with `seeds[i]`: returns `(batched obs, [info])`.
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seeds: Vec<u64>,
    ) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyList>)> {
        let vec = &mut self.vec;
        let out = py.detach(|| vec.reset(&seeds)).map_err(to_py)?;
        let mut b = ObsBuffers::default();
        let infos = PyList::empty(py);
        for (obs, info) in &out {
            convert::push_obs(obs, self.keys, &mut b);
            infos.append(convert::reset_info(py, info)?)?;
        }
        Ok((b.into_dict(py, self.keys)?, infos))
    }

    /// One batch step. `actions` is `num_envs × 6` little-endian `f32` bytes; a copy with
    /// `reset_seeds[i]` set is reset with that seed instead of stepped (its action is ignored and
    /// its reward is 0). Every action of a stepped copy is checked before any copy moves, so a
    /// NaN leaves the whole batch untouched. Returns `(obs, rewards, terminated, truncated,
    /// infos)`; a reset copy's info is its reset info.
    #[pyo3(signature = (actions, reset_seeds, fault_switch=None))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &[u8],
        reset_seeds: Vec<Option<u64>>,
        fault_switch: Option<Vec<bool>>,
    ) -> PyResult<Batch<'py>> {
        let n = self.vec.len();
        if actions.len() != n * ACTION_DIM * 4 {
            return Err(invalid(format!(
                "actions: {} bytes, expected {n} x {ACTION_DIM} float32",
                actions.len()
            )));
        }
        if reset_seeds.len() != n {
            return Err(invalid(format!(
                "reset_seeds: {} for {n} envs",
                reset_seeds.len()
            )));
        }
        let switch = fault_switch.unwrap_or_else(|| vec![false; n]);
        if switch.len() != n {
            return Err(invalid(format!(
                "fault_switch: {} for {n} envs",
                switch.len()
            )));
        }
        let mut cmds = Vec::with_capacity(n);
        for (i, chunk) in actions.chunks_exact(ACTION_DIM * 4).enumerate() {
            let mut a = [0.0f32; ACTION_DIM];
            for (x, b) in a.iter_mut().zip(chunk.chunks_exact(4)) {
                // chunks_exact(4) yields 4-byte slices, so the conversion cannot fail.
                *x = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            }
            let cmd = ActuatorCommand::from_array(a);
            if reset_seeds[i].is_none() {
                if let Err(e) = sanitize_action(&cmd) {
                    return Err(NonFiniteActionError::new_err(format!("env {i}: {e}")));
                }
            }
            cmds.push(cmd);
        }
        let envs = self.vec.envs_mut();
        let out: Vec<Outcome> = py.detach(|| {
            envs.par_iter_mut()
                .zip(cmds.par_iter())
                .zip(reset_seeds.par_iter().zip(switch.par_iter()))
                .map(|((e, a), (seed, &f))| match seed {
                    Some(s) => {
                        let (o, i) = e.reset(*s);
                        Outcome::Reset(o, i)
                    }
                    None => Outcome::Stepped(e.step(a, f)),
                })
                .collect()
        });
        let mut b = ObsBuffers::default();
        let (mut rew, mut term, mut trunc) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        let infos = PyList::empty(py);
        for (i, o) in out.into_iter().enumerate() {
            match o {
                Outcome::Reset(obs, info) => {
                    convert::push_obs(&obs, self.keys, &mut b);
                    rew.push(0.0);
                    term.push(false);
                    trunc.push(false);
                    infos.append(convert::reset_info(py, &info)?)?;
                }
                Outcome::Stepped(Ok(s)) => {
                    convert::push_obs(&s.obs, self.keys, &mut b);
                    rew.push(s.reward);
                    term.push(s.terminated);
                    trunc.push(s.truncated);
                    infos.append(convert::step_info(py, &s.obs, &s.info)?)?;
                }
                Outcome::Stepped(Err(e)) => {
                    let err = to_py(e);
                    let msg = format!("env {i}: {}", err.value(py));
                    return Err(PyErr::from_type(err.get_type(py), msg));
                }
            }
        }
        Ok((b.into_dict(py, self.keys)?, rew, term, trunc, infos))
    }
}
