//! What a reader sees of a SIL campaign: the report folder of `aeronav sil` ([`campaign`]: the
//! Table-I-style summary, CSVs of episodes and per-cycle telemetry; [`plots`]: Fig. 1 and
//! Fig. 4; [`budget`]: a real-time run's latency budget report) and the results page `docs/results.md` of `aeronav paper` ([`paper`], with
//! [`stats`]' intervals and [`paper::paired`]'s seed-by-seed comparisons).
//!
//! Everything here reads flown episodes and recomputes nothing a stored episode holds, so it is
//! outside the flight-code digest that keys the episode store: changing a page never forces a
//! campaign to be flown again.

pub mod budget;
pub mod campaign;
pub mod detection;
pub mod paper;
pub mod plots;
pub mod stats;
pub mod telemetry_parquet;
