//! Actuator guard: the last check before a command leaves the core (FSW-050..FSW-052).
//!
//! Whatever mode the core is in and whatever a controller produced, the command that leaves is
//! finite and within ±1 on every axis. A non-finite component makes the whole command suspect, so
//! it is zeroed rather than patched; an out-of-range component is clamped.

use crate::icd::ActuatorCommand;

/// What the guard had to do to a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GuardReport {
    /// Some component was NaN or infinite: the command was replaced by zero thrust.
    pub non_finite: bool,
    /// Some component was outside ±1 and was clamped.
    pub clamped: bool,
}

impl GuardReport {
    /// The guard changed the command.
    pub const fn sanitized(&self) -> bool {
        self.non_finite || self.clamped
    }
}

/// Makes `cmd` safe to fly: finite, each component in [−1, 1].
pub fn guard(cmd: &ActuatorCommand) -> (ActuatorCommand, GuardReport) {
    let a = cmd.to_array();
    if a.iter().any(|x| !x.is_finite()) {
        return (
            ActuatorCommand::ZERO,
            GuardReport {
                non_finite: true,
                clamped: false,
            },
        );
    }
    let mut clamped = false;
    let out = a.map(|x| {
        let y = x.clamp(-1.0, 1.0);
        clamped |= y != x;
        y
    });
    (
        ActuatorCommand::from_array(out),
        GuardReport {
            non_finite: false,
            clamped,
        },
    )
}

/// True if every component of `cmd` is finite and within ±1: the guard's postcondition.
pub fn is_safe(cmd: &ActuatorCommand) -> bool {
    cmd.to_array()
        .iter()
        .all(|x| x.is_finite() && (-1.0..=1.0).contains(x))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// FSW-050: non-finite → zero; out of range → clamped; in range → untouched.
    #[test]
    fn fsw_050_guard_cases() {
        let nan = ActuatorCommand::from_array([0.1, f32::NAN, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(guard(&nan).0, ActuatorCommand::ZERO);
        assert!(guard(&nan).1.non_finite);
        let inf = ActuatorCommand::from_array([0.0, 0.0, 0.0, 0.0, 0.0, f32::NEG_INFINITY]);
        assert_eq!(guard(&inf).0, ActuatorCommand::ZERO);
        let big = ActuatorCommand::from_array([3.0, -2.0, 0.5, 0.0, 0.0, 1.0]);
        let (g, r) = guard(&big);
        assert_eq!(g.to_array(), [1.0, -1.0, 0.5, 0.0, 0.0, 1.0]);
        assert!(r.clamped && !r.non_finite);
        let ok = ActuatorCommand::from_array([0.2; 6]);
        assert_eq!(guard(&ok), (ok, GuardReport::default()));
        assert!(is_safe(&g) && !is_safe(&big));
    }
}
