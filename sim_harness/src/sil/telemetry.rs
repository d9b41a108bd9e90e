//! One telemetry row per GNC cycle, and its CSV form (header + rows; pandas and polars read it
//! with their default CSV readers).

use std::fmt::Write as _;

use fsw::icd::{ActuatorCommand, Channel, ACTION_DIM, NUM_CHANNELS};
use fsw::Mode;

/// What the SIL records every cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleRow {
    /// GNC cycle (0 = first decision after reset).
    pub cycle: u32,
    /// Simulated time of the decision, s.
    pub t_s: f32,
    /// Mode after the decision.
    pub mode: Mode,
    /// [`fsw::icd::CommandSource`] code of the command flown.
    pub source: u8,
    /// Overall anomaly score fed to the latch.
    pub score: f32,
    /// Per-channel scores, by [`Channel::index`].
    pub channel_scores: [f32; NUM_CHANNELS],
    /// τ in force.
    pub tau: f32,
    /// The fault latch is set.
    pub latched: bool,
    /// The command flown (guarded).
    pub command: ActuatorCommand,
    /// Policy inference status code.
    pub policy_status: u8,
    /// MPC status code.
    pub mpc_status: u8,
    /// The navigation estimate is valid.
    pub nav_valid: bool,
    /// Navigation position error ‖p̂ − p‖ relative to the goal, m.
    pub nav_error_m: f32,
    /// Distance to the goal after the step, m (truth).
    pub distance_m: f32,
    /// Clearance to the nearest fragment after the step, m (truth).
    pub clearance_m: f32,
    /// The scheduled fault event is in force.
    pub fault_active: bool,
    /// Channels faulted this step (scheduled or per-step blackout).
    pub faulted: [bool; NUM_CHANNELS],
    /// Obstacles the perception handed the MPC.
    pub obstacles: u16,
    /// Reward of the step.
    pub reward: f32,
    /// Vehicle position after the step, `I`, m (truth, for plots).
    pub position_m: [f32; 3],
    /// The vehicle collided this step.
    pub collided: bool,
    /// The vehicle reached the goal this step.
    pub success: bool,
    /// The shadow stack's command this cycle: from the scheduled fault's onset, the flight
    /// software forked at the onset and fed the frames the plant would have produced without
    /// the fault (`None` before the onset, without a fault, or without a shadow).
    pub shadow_command: Option<ActuatorCommand>,
}

/// CSV header of [`CycleRow::csv`], with the leading `method,seed` columns.
pub fn csv_header() -> String {
    let mut h = String::from("method,seed,cycle,t_s,mode,source,score");
    for c in Channel::ALL {
        let _ = write!(h, ",score_{}", c.name());
    }
    h.push_str(",tau,latched");
    for a in ["fx", "fy", "fz", "tx", "ty", "tz"] {
        let _ = write!(h, ",cmd_{a}");
    }
    h.push_str(
        ",policy_status,mpc_status,nav_valid,nav_error_m,distance_m,clearance_m,fault_active",
    );
    for c in Channel::ALL {
        let _ = write!(h, ",faulted_{}", c.name());
    }
    h.push_str(",obstacles,reward,x_m,y_m,z_m,collided,success");
    for a in ["fx", "fy", "fz", "tx", "ty", "tz"] {
        let _ = write!(h, ",shadow_cmd_{a}");
    }
    h
}

impl CycleRow {
    /// The row as CSV (floats in Rust's shortest round-trip form, so the file is exact).
    pub fn csv(&self, method: &str, seed: u64) -> String {
        let b = |v: bool| u8::from(v);
        let mut s = String::with_capacity(320);
        let _ = write!(
            s,
            "{method},{seed},{},{},{},{},{}",
            self.cycle,
            self.t_s,
            self.mode.name(),
            self.source,
            self.score
        );
        for v in self.channel_scores {
            let _ = write!(s, ",{v}");
        }
        let _ = write!(s, ",{},{}", self.tau, b(self.latched));
        let a: [f32; ACTION_DIM] = self.command.to_array();
        for v in a {
            let _ = write!(s, ",{v}");
        }
        let _ = write!(
            s,
            ",{},{},{},{},{},{},{}",
            self.policy_status,
            self.mpc_status,
            b(self.nav_valid),
            self.nav_error_m,
            self.distance_m,
            self.clearance_m,
            b(self.fault_active)
        );
        for v in self.faulted {
            let _ = write!(s, ",{}", b(v));
        }
        let p = self.position_m;
        let _ = write!(
            s,
            ",{},{},{},{},{},{},{}",
            self.obstacles,
            self.reward,
            p[0],
            p[1],
            p[2],
            b(self.collided),
            b(self.success)
        );
        // Empty cells without a shadow command: pandas and polars read them as missing.
        match self.shadow_command {
            Some(c) => {
                for v in c.to_array() {
                    let _ = write!(s, ",{v}");
                }
            }
            None => s.push_str(",,,,,,"),
        }
        s
    }
}
