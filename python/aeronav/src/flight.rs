//! The flight software's decision step for Python: `aeronav.FlightSoftware` wraps the same
//! `stack::FlightStack` the SIL executive flies (navigation filter, fault module,
//! π_θ / π_safe / MPC, `fsw::FlightCore` with its latch, mode manager and actuator guard), fed
//! the plant's own frames from a `RawEnv`, so a Python campaign evaluates the shipped policies
//! exactly as `aeronav sil` does. `rust_fly` is the Rust executive's run of the same episode,
//! for the parity test.

use std::path::PathBuf;
use std::sync::Mutex;

use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use sim_harness::icd::MAJOR_FRAME_US;
use sim_harness::sil::executive::fly;
use sim_harness::sil::{FlightStack, Method, SilConfig, SilError, StackInit, StackOutput};

use crate::config::Spec;
use crate::errors::{invalid, to_py, AeroNavError, NotResetError};
use crate::raw_env::RawEnv;

/// The Python exception for a flight-software setup error.
pub(crate) fn sil_err(e: SilError) -> PyErr {
    match e {
        SilError::Sim(s) => to_py(s),
        SilError::Method(m @ sim_harness::sil::MethodError::Unknown(_)) => invalid(m.to_string()),
        other => AeroNavError::new_err(other.to_string()),
    }
}

/// The method and the SIL configuration of one Rust-flown episode on the plant `Spec` describes.
pub(crate) fn episode_config(
    method: &str,
    weights_dir: &str,
    preset: &str,
    faults: Option<&Bound<'_, PyAny>>,
    randomize: bool,
    max_steps: Option<u32>,
) -> PyResult<(Method, SilConfig)> {
    let method = Method::parse(method).map_err(|e| invalid(e.to_string()))?;
    let spec = Spec::new(preset, faults, randomize, max_steps, None, None)?;
    Ok((method, sil_config(&spec.cfg, weights_dir)))
}

fn sil_config(env: &sim_harness::EnvConfig, weights_dir: &str) -> SilConfig {
    // The evaluation protocol's flight software, on exactly the caller's plant configuration.
    let mut cfg = SilConfig::evaluation(env.clone());
    cfg.env = env.clone();
    cfg.stack.weights_dir = PathBuf::from(weights_dir);
    cfg
}

/// A stack in flight and the env step it last decided on.
type Flying = (FlightStack, Option<u32>);

/// One decision as a dict.
fn decision_dict<'py>(py: Python<'py>, out: &StackOutput) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("command", out.command.to_array().to_vec())?;
    d.set_item("mode", out.mode.name())?;
    d.set_item("mode_changed", out.mode_changed)?;
    d.set_item("fault_switch", out.fault_switch())?;
    d.set_item("source", out.source)?;
    d.set_item("score", out.scores.overall)?;
    d.set_item("channel_scores", out.scores.channel.to_vec())?;
    d.set_item("tau", out.tau)?;
    d.set_item("latched", out.latched)?;
    d.set_item("policy_status", out.policy_status)?;
    d.set_item("mpc_status", out.mpc_status)?;
    d.set_item("nav_valid", out.nav.valid)?;
    d.set_item("obstacles", out.obstacles)?;
    Ok(d)
}

/// `aeronav._aeronav.FlightSoftware(method, weights_dir)`: the flight stack of one method.
#[pyclass(module = "aeronav._aeronav")]
pub struct FlightSoftware {
    method: Method,
    weights_dir: String,
    /// The stack and the env step it decided on last (one decision per step). Behind a mutex
    /// because Python objects must be `Sync` and the core's clock is a `Cell`.
    state: Mutex<Option<Flying>>,
}

#[pymethods]
impl FlightSoftware {
    #[new]
    #[pyo3(signature = (method, weights_dir))]
    fn new(method: &str, weights_dir: &str) -> PyResult<Self> {
        let method = Method::parse(method).map_err(|e| invalid(e.to_string()))?;
        Ok(FlightSoftware {
            method,
            weights_dir: weights_dir.to_string(),
            state: Mutex::new(None),
        })
    }

    /// The method's name.
    #[getter]
    fn method(&self) -> &'static str {
        self.method.name()
    }

    /// Boots the stack for the episode `env` was just reset to (weights and calibration are
    /// loaded here; a missing file raises `AeroNavError` naming the command that makes it).
    fn reset(&self, env: PyRef<'_, RawEnv>) -> PyResult<()> {
        let Some((_, 0)) = env.last_obs() else {
            return Err(NotResetError::new_err(
                "FlightSoftware.reset(env): env must be freshly reset",
            ));
        };
        let truth0 = env
            .env()
            .plant()
            .map(|p| p.vehicle_state())
            .ok_or_else(|| NotResetError::new_err("env has no episode; call env.reset()"))?;
        let cfg = sil_config(env.env().config(), &self.weights_dir);
        let init = StackInit {
            initial_att_q_ib: truth0.att_q_ib,
        };
        let stack = FlightStack::new(self.method, &cfg.stack, &init).map_err(|e| {
            // A file missing from the folder: say which folder was searched and how to name
            // another, since a relative default resolves against the current directory.
            let missing = matches!(
                &e,
                stack::StackError::Method(
                    stack::MethodError::WeightsMissing { .. }
                        | stack::MethodError::CalibrationMissing { .. }
                )
            );
            let err = sil_err(e.into());
            if !missing {
                return err;
            }
            let resolved = std::path::absolute(&self.weights_dir)
                .unwrap_or_else(|_| PathBuf::from(&self.weights_dir));
            AeroNavError::new_err(format!(
                "{err}\n(weights_dir = {:?}, resolved to {}; pass FlightSoftware(method, \
                 weights_dir=...) or set AERONAV_WEIGHTS_DIR to the folder that holds the weights)",
                self.weights_dir,
                resolved.display()
            ))
        })?;
        *self.lock()? = Some((stack, None));
        Ok(())
    }

    /// One 50 ms GNC cycle on `env`'s latest observation: returns the decision dict (`command`
    /// to fly, `mode`, `fault_switch` to pass to the env's step, scores, τ, latch, statuses).
    fn step<'py>(&self, py: Python<'py>, env: PyRef<'_, RawEnv>) -> PyResult<Bound<'py, PyDict>> {
        let mut guard = self.lock()?;
        let (stack, decided_step) = guard.as_mut().ok_or_else(|| {
            NotResetError::new_err("FlightSoftware.step before FlightSoftware.reset(env)")
        })?;
        let (obs, step) = env
            .last_obs()
            .ok_or_else(|| NotResetError::new_err("env has no observation; call env.reset()"))?;
        if *decided_step == Some(*step) {
            return Err(AeroNavError::new_err(format!(
                "FlightSoftware.step: already decided on env step {step}; step the env first"
            )));
        }
        let time_us = u64::from(*step) * u64::from(MAJOR_FRAME_US);
        let out = py.detach(|| stack.step(obs, time_us));
        *decided_step = Some(*step);
        decision_dict(py, &out)
    }
}

impl FlightSoftware {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, Option<Flying>>> {
        self.state
            .lock()
            .map_err(|_| AeroNavError::new_err("FlightSoftware: an earlier step panicked"))
    }
}

/// `rust_fly(method, seed, preset=..., ...)`: the Rust SIL executive flies one episode of
/// `method` on the same plant configuration; returns the guarded commands (`n × 6` f32 bytes),
/// the mode names and the outcome.
#[pyfunction]
#[pyo3(signature = (method, seed, weights_dir, preset="train", faults=None,
                    randomize=true, max_steps=None, step_blackout_p=None, noise_scale=None))]
#[allow(clippy::too_many_arguments)]
pub fn rust_fly<'py>(
    py: Python<'py>,
    method: &str,
    seed: u64,
    weights_dir: &str,
    preset: &str,
    faults: Option<&Bound<'_, PyAny>>,
    randomize: bool,
    max_steps: Option<u32>,
    step_blackout_p: Option<f32>,
    noise_scale: Option<f32>,
) -> PyResult<Bound<'py, PyDict>> {
    let method = Method::parse(method).map_err(|e| invalid(e.to_string()))?;
    let spec = Spec::new(
        preset,
        faults,
        randomize,
        max_steps,
        step_blackout_p,
        noise_scale,
    )?;
    let mut env = spec.env()?;
    let cfg = sil_config(&spec.cfg, weights_dir);
    let ep = py
        .detach(|| {
            let (mut obs, reset) = env.reset(seed);
            fly(method, &cfg, &mut env, &mut obs, reset, seed)
        })
        .map_err(sil_err)?;
    let mut commands = Vec::with_capacity(ep.rows.len() * 24);
    for r in &ep.rows {
        for x in r.command.to_array() {
            commands.extend_from_slice(&x.to_le_bytes());
        }
    }
    let d = PyDict::new(py);
    d.set_item("commands", PyBytes::new(py, &commands))?;
    d.set_item(
        "modes",
        ep.rows.iter().map(|r| r.mode.name()).collect::<Vec<_>>(),
    )?;
    d.set_item("outcome", ep.outcome.name())?;
    d.set_item("total_reward", ep.total_reward)?;
    Ok(d)
}
