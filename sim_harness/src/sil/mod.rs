//! Software in the loop: the flight stack flying the plant.
//!
//! Every 50 ms of simulated time the [`executive`] hands the plant's sensor frame to the flight
//! stack (`stack::FlightStack`: navigation filter, the method's fault module, obstacles from the
//! LiDAR sweep, the candidate commands π_θ, π_safe and MPC, `fsw::FlightCore` choosing and
//! guarding one) and flies its command. One [`telemetry::CycleRow`] is kept per cycle.
//! [`metrics`] turns an episode into SPEC §4's figures, [`campaign`] runs methods over the same
//! episode seeds, [`record`] and [`shard`] store and merge what flew (the `report` crate writes
//! the pages), and [`upset`] flies the `seu` fault, radiation upsets of the flight software's
//! memory. [`budget`] paces a real-time run and logs what each rate group took against its
//! budget. See `docs/sil.md`.

pub mod budget;
pub mod campaign;
pub mod error;
pub mod executive;
pub mod metrics;
pub mod record;
pub mod shard;
pub mod spec;
pub mod telemetry;
pub mod upset;

pub use campaign::{run_campaign, CampaignConfig, CampaignResult, MethodResult};
pub use error::SilError;
pub use executive::{run_episode, CycleView, EpisodeResult, SilConfig};
pub use metrics::{EpisodeMetrics, MethodSummary};
// The flight software the SIL flies, under the names the campaigns use.
pub use stack::{
    Arming, ExecClock, FaultHooks, FlightStack, Method, MethodError, SlowPerception, StackInit,
    StackOutput,
};
pub use telemetry::CycleRow;
pub use upset::{fly_upset_episode, UpsetArm, UpsetEpisode, UpsetTarget};
