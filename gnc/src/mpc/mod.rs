//! The MPC: a linearized 6-DOF model (translational double integrator, small-angle attitude)
//! over a 20-step horizon at the 50 ms decision period, thrust bounds, keep-out half-spaces
//! around inflated obstacles, solved by Clarabel with a fixed sparsity pattern whose data is
//! updated in place every cycle. The same controller is Table I's classical-MPC baseline and
//! the flight core's MpcFallback mode.
//!
//! Every outcome other than "solved" is a typed [`MpcError`] that maps onto
//! [`fsw::icd::MpcStatus`] for the mode manager.

mod config;
mod controller;
mod model;
mod obstacles;
mod outcome;
mod qp;

pub use config::{Approach, KeepOut, MpcConfig};
pub use controller::{Mpc, MpcSolution, MpcState};
pub use model::{discrete_model, NU, NX};
pub use obstacles::Obstacle;
pub use outcome::{to_icd, MpcError, MpcResultExt};
pub use qp::QpSnapshot;
