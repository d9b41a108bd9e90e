//! Software in the loop: the flight stack flying the plant.
//!
//! Every 50 ms of simulated time the [`executive`] hands the plant's sensor frame to the
//! navigation filter, scores it with the method's fault module ([`health`]), builds the obstacle
//! list from the LiDAR sweep ([`perception`]), computes the candidate commands (π_θ, π_safe, MPC),
//! lets `fsw::FlightCore` choose and guard one, and flies it. One [`telemetry::CycleRow`] is kept
//! per cycle. [`metrics`] turns an episode into SPEC §4's figures, [`campaign`] runs methods over
//! the same episode seeds, [`report`] and [`plots`] write the report folder. See `docs/sil.md`.

pub mod campaign;
pub mod error;
pub mod executive;
pub mod metrics;
pub mod record;
pub mod shard;
pub mod spec;
pub mod telemetry;

pub use campaign::{run_campaign, CampaignConfig, CampaignResult, MethodResult};
pub use error::SilError;
pub use executive::{run_episode, EpisodeResult, SilConfig};
pub use metrics::{EpisodeMetrics, MethodSummary};
// The flight software the SIL flies, under the names the campaigns use.
pub use stack::{Arming, FaultHooks, FlightStack, Method, MethodError, StackInit, StackOutput};
pub use telemetry::CycleRow;
