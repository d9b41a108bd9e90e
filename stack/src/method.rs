//! The methods a campaign compares, by name (Table I and Table II), and what each needs to fly.

use std::path::{Path, PathBuf};

use thiserror::Error;

/// A method of Table I / Table II, plus one of ours.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Method {
    /// Table I's classical MPC baseline: the Clarabel MPC is π_θ, no fault module.
    Mpc,
    /// Ours: the same MPC with the flight core's FDIR fed by the frame-health monitor
    /// ([`crate::health`]), so SafeHold and MpcFallback engage without trained weights.
    MpcFdir,
    /// Vanilla PPO with a CNN encoder.
    PpoCnn,
    /// SAC with a CNN encoder.
    SacCnn,
    /// TA-PPO: ViT perception, LSTM critic, VAE fault module.
    TaPpo,
    /// Table II: without the ViT (CNN encoder).
    TaPpoNoVit,
    /// Table II: without the LSTM critic.
    TaPpoNoLstm,
    /// Table II: without the fault module.
    TaPpoNoFdrm,
    /// Table II: without the ViT and the LSTM.
    TaPpoNoVitNoLstm,
    /// Ours: TA-PPO's weights with the fused detector: the classical frame monitors
    /// ([`crate::monitors`]) decide per channel, each against its own τ, beside the VAE.
    TaPpoFused,
}

/// Why a method cannot fly.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum MethodError {
    /// No method has this name.
    #[error("unknown method `{0}` (known: {known})", known = Method::names().join(", "))]
    Unknown(String),
    /// The method's weights file is not there.
    #[error("method `{method}`: weights not found at {path}; make them with `{command}` (the manifests in models/weights/ name the exact budget)")]
    WeightsMissing {
        /// The method's name.
        method: &'static str,
        /// The file expected.
        path: String,
        /// The command that would write it.
        command: String,
    },
    /// The weights file could not be loaded or does not fit the plant's sensors.
    #[error("method `{method}`: cannot load {path}: {reason}")]
    LoadFailed {
        /// The method's name.
        method: &'static str,
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
    /// The agent has a VAE detector but no calibration of τ beside its weights.
    #[error(
        "method `{method}`: detector calibration not found at {path}; make it with `{command}`"
    )]
    CalibrationMissing {
        /// The method's name.
        method: &'static str,
        /// The file expected.
        path: String,
        /// The command that writes it.
        command: String,
    },
    /// The calibration beside the weights cannot be read or gives no valid latch.
    #[error("method `{method}`: detector calibration {path} is unusable ({reason}); rewrite it with `{command}`")]
    CalibrationInvalid {
        /// The method's name.
        method: &'static str,
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
        /// The command that rewrites it.
        command: String,
    },
    /// A file's digest differs from the one its manifest recorded when it was written.
    #[error("method `{method}`: {path} is not the file its manifest records (FNV-1a {found}, the manifest says {expected}); it was changed after it was written: restore it or rewrite it with the command its manifest names")]
    DigestMismatch {
        /// The method's name.
        method: &'static str,
        /// The file.
        path: String,
        /// The manifest's digest.
        expected: String,
        /// The file's.
        found: String,
    },
    /// The manifest beside the weights cannot be read (so its digests cannot be checked).
    #[error("method `{method}`: manifest {path} is unreadable ({reason})")]
    ManifestUnreadable {
        /// The method's name.
        method: &'static str,
        /// The manifest.
        path: String,
        /// Why.
        reason: String,
    },
}

impl Method {
    /// Every method, in table order.
    pub const ALL: [Method; 10] = [
        Method::Mpc,
        Method::MpcFdir,
        Method::PpoCnn,
        Method::SacCnn,
        Method::TaPpo,
        Method::TaPpoNoVit,
        Method::TaPpoNoLstm,
        Method::TaPpoNoFdrm,
        Method::TaPpoNoVitNoLstm,
        Method::TaPpoFused,
    ];

    /// The name on the command line and in tables.
    pub const fn name(self) -> &'static str {
        match self {
            Method::Mpc => "mpc",
            Method::MpcFdir => "mpc-fdir",
            Method::PpoCnn => "ppo-cnn",
            Method::SacCnn => "sac-cnn",
            Method::TaPpo => "ta-ppo",
            Method::TaPpoNoVit => "ta-ppo-no-vit",
            Method::TaPpoNoLstm => "ta-ppo-no-lstm",
            Method::TaPpoNoFdrm => "ta-ppo-no-fdrm",
            Method::TaPpoNoVitNoLstm => "ta-ppo-no-vit-no-lstm",
            Method::TaPpoFused => "ta-ppo-fused",
        }
    }

    /// Every name, in table order.
    pub fn names() -> Vec<&'static str> {
        Self::ALL.iter().map(|m| m.name()).collect()
    }

    /// Parses a name (exact, lower case).
    pub fn parse(name: &str) -> Result<Method, MethodError> {
        Self::ALL
            .iter()
            .copied()
            .find(|m| m.name() == name)
            .ok_or_else(|| MethodError::Unknown(name.to_string()))
    }

    /// Whether the method has a fault module feeding the latch (detection latency applies).
    pub const fn has_fault_module(self) -> bool {
        matches!(
            self,
            Method::MpcFdir
                | Method::TaPpo
                | Method::TaPpoNoVit
                | Method::TaPpoNoLstm
                | Method::TaPpoNoVitNoLstm
                | Method::TaPpoFused
        )
    }

    /// Whether the fault latch decides on the classical frame monitors (the fused detector).
    pub const fn has_frame_monitors(self) -> bool {
        matches!(self, Method::TaPpoFused)
    }

    /// The method whose trained weights this one flies (itself, except the fused detector,
    /// which flies TA-PPO's).
    pub const fn weights_method(self) -> Method {
        match self {
            Method::TaPpoFused => Method::TaPpo,
            m => m,
        }
    }

    /// Whether the method needs trained weights.
    pub const fn needs_weights(self) -> bool {
        !matches!(self, Method::Mpc | Method::MpcFdir)
    }

    /// The weights file the method loads, under `weights_dir`.
    pub fn weights_path(self, weights_dir: &Path) -> PathBuf {
        weights_dir.join(format!("{}.safetensors", self.weights_method().name()))
    }

    /// The detector calibration file the method reads, under `weights_dir`.
    pub fn calibration_path(self, weights_dir: &Path) -> PathBuf {
        weights_dir.join(format!("{}.calibration.json", self.name()))
    }

    /// The command that writes the detector calibration for the weights in `weights_dir`.
    pub fn calibrate_command(self, weights_dir: &Path) -> String {
        format!(
            "aeronav calibrate --method {} --weights {}",
            self.name(),
            weights_dir.display()
        )
    }

    /// Checks that the method can fly with the weights in `weights_dir`.
    pub fn check_available(self, weights_dir: &Path) -> Result<(), MethodError> {
        if !self.needs_weights() {
            return Ok(());
        }
        let path = self.weights_path(weights_dir);
        if !path.is_file() {
            return Err(MethodError::WeightsMissing {
                method: self.name(),
                path: path.display().to_string(),
                command: if self == Method::SacCnn {
                    format!("aeronav train-sac --out {}", weights_dir.display())
                } else {
                    format!(
                        "aeronav train --method {} --out {}",
                        self.weights_method().name(),
                        weights_dir.display()
                    )
                },
            });
        }
        Ok(())
    }
}
