//! Event logging through defmt (FSW-063).
//!
//! With the `defmt` feature every event raised is also logged as a compact defmt frame; the flight
//! target (or, on a host, the shim in `fsw/defmt-host`) supplies the global logger. Without the
//! feature this compiles to nothing, so the core has no logging dependency at all.

use crate::events::Event;

/// Logs one event.
#[cfg(feature = "defmt")]
pub fn emit(ev: &Event) {
    use crate::events::EventKind;
    let c = ev.cycle;
    match ev.kind {
        EventKind::ModeChanged(t) => {
            defmt::info!("[{=u32}] mode {} -> {} on {}", c, t.from, t.to, t.trigger)
        }
        EventKind::FaultLatched {
            onset_cycle,
            channel,
            score,
        } => defmt::warn!(
            "[{=u32}] fault latched: onset {=u32}, channel {}, score {=f32}",
            c,
            onset_cycle,
            channel,
            score
        ),
        EventKind::FaultCleared { latched_for } => {
            defmt::info!("[{=u32}] fault cleared after {=u32} cycles", c, latched_for)
        }
        EventKind::CycleSlip {
            group,
            exec_us,
            budget_us,
        } => defmt::warn!(
            "[{=u32}] cycle slip in {}: {=u32} us > {=u32} us",
            c,
            group,
            exec_us,
            budget_us
        ),
        EventKind::InputRejected { port, reason } => {
            defmt::warn!("[{=u32}] input rejected on {}: {}", c, port, reason)
        }
        EventKind::CommandSanitized {
            non_finite,
            clamped,
        } => defmt::warn!(
            "[{=u32}] command sanitized: non_finite={=bool} clamped={=bool}",
            c,
            non_finite,
            clamped
        ),
        EventKind::ThrottlesCleared => defmt::info!("[{=u32}] event throttles cleared", c),
        EventKind::MemoryUpset { region, repaired } => defmt::error!(
            "[{=u32}] memory upset in {}: repaired={=bool}",
            c,
            region,
            repaired
        ),
    }
}

/// Logs one event (no-op: the `defmt` feature is off).
#[cfg(not(feature = "defmt"))]
#[inline(always)]
pub fn emit(_ev: &Event) {}
