//! The `preset` / `faults` / options of `aeronav.make` turned into a validated [`EnvConfig`].

use pyo3::prelude::*;
use sim_harness::config::FaultConfig;
use sim_harness::faults::FaultKind;
use sim_harness::randomization::DomainRandomization;
use sim_harness::{Env, EnvConfig};

use crate::errors::{invalid, to_py};

/// What every constructor of the module accepts (all validated in [`Spec::config`]).
#[derive(Debug, Clone)]
pub struct Spec {
    pub cfg: EnvConfig,
    pub noise_scale: Option<f32>,
}

fn fault_config(faults: Option<&Bound<'_, PyAny>>, preset: &EnvConfig) -> PyResult<FaultConfig> {
    let Some(f) = faults else {
        return Ok(preset.faults.clone());
    };
    if f.is_none() {
        return Ok(preset.faults.clone());
    }
    if let Ok(name) = f.extract::<String>() {
        return match name.as_str() {
            "training" => Ok(FaultConfig::training()),
            "evaluation" => Ok(FaultConfig::evaluation()),
            "none" => Ok(FaultConfig::none()),
            other => Err(invalid(format!(
                "faults={other:?}: expected 'training', 'evaluation', 'none' or a list of kinds"
            ))),
        };
    }
    // A list of kinds: the evaluation protocol (one scheduled event) drawn from those kinds.
    let names: Vec<String> = f
        .extract()
        .map_err(|_| invalid("faults must be a str or a list of fault kind names"))?;
    if names.is_empty() {
        return Err(invalid("faults: the list of kinds is empty"));
    }
    let mut kinds = Vec::with_capacity(names.len());
    for n in &names {
        let k = FaultKind::ALL
            .into_iter()
            .find(|k| k.name() == n.as_str())
            .ok_or_else(|| {
                invalid(format!(
                    "faults: unknown kind {n:?} (blackout, bias, noise, multi)"
                ))
            })?;
        kinds.push(k);
    }
    Ok(FaultConfig {
        kinds,
        ..FaultConfig::evaluation()
    })
}

impl Spec {
    /// Builds and validates the configuration; the error names the offending option.
    pub fn new(
        preset: &str,
        faults: Option<&Bound<'_, PyAny>>,
        randomize: bool,
        max_steps: Option<u32>,
        step_blackout_p: Option<f32>,
        noise_scale: Option<f32>,
    ) -> PyResult<Spec> {
        let mut cfg = stack::SensorPreset::parse(preset)
            .map(EnvConfig::for_preset)
            .map_err(|e| invalid(format!("preset={preset:?}: {e}")))?;
        cfg.faults = fault_config(faults, &cfg)?;
        if let Some(p) = step_blackout_p {
            cfg.faults.step_blackout_p = p;
        }
        if !randomize {
            cfg.randomization = DomainRandomization::nominal();
        }
        if let Some(n) = max_steps {
            cfg.max_steps = n;
        }
        cfg.validate().map_err(to_py)?;
        if let Some(s) = noise_scale {
            if !(0.0..=1.0).contains(&s) {
                return Err(invalid(format!(
                    "noise_scale={s}: expected a value in [0, 1]"
                )));
            }
        }
        Ok(Spec { cfg, noise_scale })
    }

    /// A fresh environment with this configuration.
    pub fn env(&self) -> PyResult<Env> {
        let mut env = Env::new(self.cfg.clone()).map_err(to_py)?;
        if let Some(s) = self.noise_scale {
            env.set_noise_scale(s).map_err(to_py)?;
        }
        Ok(env)
    }
}
