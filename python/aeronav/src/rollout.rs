//! Rust-only loops over the plant, for comparison with the Python binding: a rollout whose
//! trajectory the tests match bit for bit against the Gymnasium env, and the benchmark's
//! reference steps-per-second figure.

use std::time::Instant;

use pyo3::prelude::*;
use pyo3::types::PyDict;
use sim_harness::icd::{ActuatorCommand, ACTION_DIM};

use crate::config::Spec;
use crate::convert::{self, ObsBuffers, ObsKeys};
use crate::errors::{invalid, to_py};

/// `rust_rollout(seed, actions, preset=..., ...)`: resets with `seed` and applies `actions`
/// (`k × 6` little-endian `f32` bytes) until they run out or the episode ends, entirely in Rust.
/// Returns the reset observation followed by every step's, as flat `f32` bytes, plus rewards,
/// flags and true positions.
#[pyfunction]
#[pyo3(signature = (seed, actions, preset="train", faults=None, randomize=true, max_steps=None,
                    step_blackout_p=None, noise_scale=None, lidar=true, camera=true))]
#[allow(clippy::too_many_arguments)]
pub fn rust_rollout<'py>(
    py: Python<'py>,
    seed: u64,
    actions: &[u8],
    preset: &str,
    faults: Option<&Bound<'_, PyAny>>,
    randomize: bool,
    max_steps: Option<u32>,
    step_blackout_p: Option<f32>,
    noise_scale: Option<f32>,
    lidar: bool,
    camera: bool,
) -> PyResult<Bound<'py, PyDict>> {
    if actions.len() % (ACTION_DIM * 4) != 0 {
        return Err(invalid("actions: length is not a multiple of 6 float32"));
    }
    let spec = Spec::new(
        preset,
        faults,
        randomize,
        max_steps,
        step_blackout_p,
        noise_scale,
    )?;
    let mut env = spec.env()?;
    let keys = ObsKeys { lidar, camera };
    let cmds: Vec<ActuatorCommand> = actions
        .chunks_exact(ACTION_DIM * 4)
        .map(|c| {
            let mut a = [0.0f32; ACTION_DIM];
            for (x, b) in a.iter_mut().zip(c.chunks_exact(4)) {
                *x = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            }
            ActuatorCommand::from_array(a)
        })
        .collect();
    type Rows = (ObsBuffers, Vec<f32>, Vec<bool>, Vec<bool>, Vec<[f32; 3]>);
    let run = || -> Result<Rows, sim_harness::SimError> {
        let mut b = ObsBuffers::default();
        let (mut rew, mut term, mut trunc, mut pos) = (vec![], vec![], vec![], vec![]);
        let (obs, _) = env.reset(seed);
        convert::push_obs(&obs, keys, &mut b);
        for a in &cmds {
            let s = env.step(a, false)?;
            convert::push_obs(&s.obs, keys, &mut b);
            rew.push(s.reward);
            term.push(s.terminated);
            trunc.push(s.truncated);
            pos.push(s.info.truth.position_m);
            if s.terminated || s.truncated {
                break;
            }
        }
        Ok((b, rew, term, trunc, pos))
    };
    let (b, rew, term, trunc, pos) = py.detach(run).map_err(to_py)?;
    let d = b.into_dict(py, keys)?;
    d.set_item("steps", rew.len())?;
    d.set_item("reward", convert::f32_bytes(py, &rew))?;
    d.set_item("terminated", term)?;
    d.set_item("truncated", trunc)?;
    let flat: Vec<f32> = pos.iter().flatten().copied().collect();
    d.set_item("position", convert::f32_bytes(py, &flat))?;
    Ok(d)
}

/// The benchmark's action at step `k`: a smooth sweep through the whole box, so thrust and
/// rotation vary (the same formula is in `aeronav/bench.py`).
pub fn bench_action(k: u64) -> ActuatorCommand {
    let mut a = [0.0f32; ACTION_DIM];
    for (i, x) in a.iter_mut().enumerate() {
        *x = (0.05 * k as f64 + i as f64).sin() as f32 * 0.5;
    }
    ActuatorCommand::from_array(a)
}

/// `rust_bench(steps, seed, preset=..., ...)`: steps the plant `steps` times in Rust (resetting
/// with the next seed when an episode ends) and returns `{"steps", "episodes", "seconds"}`.
#[pyfunction]
#[pyo3(signature = (steps, seed=0, preset="train", faults=None, randomize=true, max_steps=None))]
pub fn rust_bench<'py>(
    py: Python<'py>,
    steps: u64,
    seed: u64,
    preset: &str,
    faults: Option<&Bound<'_, PyAny>>,
    randomize: bool,
    max_steps: Option<u32>,
) -> PyResult<Bound<'py, PyDict>> {
    let spec = Spec::new(preset, faults, randomize, max_steps, None, None)?;
    let mut env = spec.env()?;
    let run = || -> Result<(u64, f64), sim_harness::SimError> {
        let t0 = Instant::now();
        let mut episodes = 1;
        env.reset(seed);
        for k in 0..steps {
            let s = env.step(&bench_action(k), false)?;
            if s.terminated || s.truncated {
                env.reset(seed + episodes);
                episodes += 1;
            }
        }
        Ok((episodes, t0.elapsed().as_secs_f64()))
    };
    let (episodes, seconds) = py.detach(run).map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("steps", steps)?;
    d.set_item("episodes", episodes)?;
    d.set_item("seconds", seconds)?;
    Ok(d)
}
