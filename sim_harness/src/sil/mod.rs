//! Software in the loop (issue 7): the flight core flying the plant.
//!
//! Every 50 ms of simulated time the [`executive`] hands the plant's sensor frame to the
//! navigation filter, scores it with the method's fault module ([`health`]), builds the obstacle
//! list from the LiDAR sweep ([`perception`]), computes the candidate commands (π_θ, π_safe, MPC),
//! lets `fsw::FlightCore` choose and guard one, and flies it. One [`telemetry::CycleRow`] is kept
//! per cycle. [`metrics`] turns an episode into SPEC §4's figures, [`campaign`] runs methods over
//! the same episode seeds, [`report`] and [`plots`] write the report folder. See `docs/sil.md`.

pub mod calibrate;
pub mod calibration;
pub mod campaign;
pub mod error;
pub mod executive;
pub mod health;
pub mod learned;
pub mod method;
pub mod metrics;
pub mod obs_bridge;
pub mod paper;
pub mod perception;
pub mod plots;
pub mod record;
pub mod report;
pub mod shard;
pub mod spec;
pub mod stack;
pub mod stats;
pub mod telemetry;

pub use campaign::{run_campaign, CampaignConfig, CampaignResult, MethodResult};
pub use error::SilError;
pub use executive::{run_episode, EpisodeResult, Injections, SilConfig};
pub use method::{Method, MethodError};
pub use metrics::{EpisodeMetrics, MethodSummary};
pub use stack::{Arming, FlightStack, StackInit, StackOutput};
pub use telemetry::CycleRow;
