//! Thruster allocation: the normalized 6-D command `a ∈ [−1, 1]⁶` to a body-frame wrench at the
//! actuator limits of SPEC §4, with saturation, and the energy term E_t = ‖a‖² of reward (4).
//!
//! The vehicle is modelled as having independent force and torque authority on each body axis
//! (SPEC §4), so allocation is a per-axis scaling; what matters is the saturation, which either
//! clamps each axis or, for the force, scales the whole vector so its direction is kept.

use crate::vehicle::{F_MAX_N, TAU_MAX_NM};
use fsw::icd::{ActuatorCommand, ACTION_DIM};

/// How an over-range command is brought back within ±1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Saturation {
    /// Clamp each component on its own (what the flight core's guard does).
    #[default]
    PerAxis,
    /// Scale the force vector and the torque vector each by its largest component, so that the
    /// direction of push and of twist survives saturation.
    PreserveDirection,
}

/// Force and torque in the body frame, SI.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Wrench {
    /// Force along body x, y, z, newtons.
    pub force_n: [f64; 3],
    /// Torque about body x, y, z, newton-metres.
    pub torque_nm: [f64; 3],
}

/// What allocation had to do to the command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AllocationReport {
    /// A component was NaN or infinite: the whole command was replaced by zero thrust.
    pub non_finite: bool,
    /// A component was outside ±1 and was saturated.
    pub saturated: bool,
}

/// Saturates `cmd` to ±1 on every axis; a command with any non-finite component becomes zero.
pub fn saturate(cmd: &ActuatorCommand, mode: Saturation) -> (ActuatorCommand, AllocationReport) {
    let a = cmd.to_array();
    if a.iter().any(|x| !x.is_finite()) {
        let report = AllocationReport {
            non_finite: true,
            saturated: false,
        };
        return (ActuatorCommand::ZERO, report);
    }
    let saturated = a.iter().any(|x| x.abs() > 1.0);
    let out = match mode {
        Saturation::PerAxis => a.map(|x| x.clamp(-1.0, 1.0)),
        Saturation::PreserveDirection => {
            let mut out = a;
            for half in out.chunks_mut(3) {
                let peak = half.iter().fold(0.0f32, |m, x| m.max(x.abs()));
                if peak > 1.0 {
                    half.iter_mut()
                        .for_each(|x| *x = (*x / peak).clamp(-1.0, 1.0));
                }
            }
            out
        }
    };
    let report = AllocationReport {
        non_finite: false,
        saturated,
    };
    (ActuatorCommand::from_array(out), report)
}

/// Allocates a normalized command to the body-frame wrench it produces, after saturation.
pub fn allocate(cmd: &ActuatorCommand, mode: Saturation) -> (Wrench, AllocationReport) {
    let (sat, report) = saturate(cmd, mode);
    let wrench = Wrench {
        force_n: sat.force.map(|f| f64::from(f) * F_MAX_N),
        torque_nm: sat.torque.map(|t| f64::from(t) * TAU_MAX_NM),
    };
    (wrench, report)
}

/// E_t = ‖a‖² of the normalized action (SPEC §4); pass the command that was flown.
/// A non-finite command yields a non-finite energy, so a caller cannot mistake it for a cheap one.
pub fn energy(cmd: &ActuatorCommand) -> f32 {
    let a: [f32; ACTION_DIM] = cmd.to_array();
    a.iter().map(|x| x * x).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn gnc_040_allocation_scales_to_limits() {
        let cmd = ActuatorCommand::from_array([1.0, -0.5, 0.0, 0.25, -1.0, 0.0]);
        let (w, r) = allocate(&cmd, Saturation::PerAxis);
        assert_eq!(w.force_n, [10.0, -5.0, 0.0]);
        assert_eq!(w.torque_nm, [0.25, -1.0, 0.0]);
        assert_eq!(r, AllocationReport::default());
        assert_eq!(energy(&cmd), 1.0 + 0.25 + 0.0625 + 1.0);
    }

    #[test]
    fn gnc_041_saturation_modes() {
        let cmd = ActuatorCommand::from_array([2.0, 1.0, 0.0, 0.0, 0.0, -4.0]);
        let (a, r) = saturate(&cmd, Saturation::PerAxis);
        assert!(r.saturated);
        assert_eq!(a.to_array(), [1.0, 1.0, 0.0, 0.0, 0.0, -1.0]);
        let (b, _) = saturate(&cmd, Saturation::PreserveDirection);
        assert_eq!(b.to_array(), [1.0, 0.5, 0.0, 0.0, 0.0, -1.0]);
        let nan = ActuatorCommand::from_array([0.0, f32::NAN, 0.0, 0.0, 0.0, 0.0]);
        let (z, r) = allocate(&nan, Saturation::PreserveDirection);
        assert!(r.non_finite);
        assert_eq!(z, Wrench::default());
    }

    proptest! {
        /// GNC-041: whatever comes in, the wrench is finite and within the limits of SPEC §4.
        #[test]
        fn gnc_041_wrench_within_limits(a in proptest::array::uniform6(proptest::num::f32::ANY),
                                        keep_dir in any::<bool>()) {
            let mode = if keep_dir { Saturation::PreserveDirection } else { Saturation::PerAxis };
            let (w, _) = allocate(&ActuatorCommand::from_array(a), mode);
            for f in w.force_n { prop_assert!(f.is_finite() && f.abs() <= F_MAX_N); }
            for t in w.torque_nm { prop_assert!(t.is_finite() && t.abs() <= TAU_MAX_NM); }
        }
    }
}
