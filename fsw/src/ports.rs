//! Input ports: every value from outside the core is checked here, once, on entry (FSW-040..FSW-044).
//!
//! A rejected input is replaced by its safe value and reported; nothing downstream ever sees a raw
//! wire code or an unchecked float. The safe value of each port is the one that moves the vehicle
//! toward safety: a bad score reads as anomalous, a bad policy action as unavailable inference, a
//! bad MPC solution as a failed solve, a bad failsafe command as zero thrust.

use heapless::Vec;

use crate::events::{Port, Rejection};
use crate::icd::{
    opcode, ActuatorCommand, AnomalyScores, CycleInputs, InferenceStatus, MpcStatus, NavEstimate,
    UnknownCode,
};
use crate::modes::{GroundCommand, Mode};

/// At most one rejection per port per cycle.
pub const MAX_REJECTIONS: usize = Port::COUNT;

/// A cycle's inputs after validation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidInputs {
    /// Fresh detector scores, if any arrived; a non-finite overall score reads as +∞.
    pub scores: Option<AnomalyScores>,
    /// The policy's status; `Unavailable` if its code or its action was bad.
    pub inference: InferenceStatus,
    /// The policy's action (finite; may still be out of range for the guard to clamp).
    pub policy: ActuatorCommand,
    /// π_safe's command (finite).
    pub safe: ActuatorCommand,
    /// The MPC's status; `NumericalError` if its code or a solved command was bad.
    pub mpc: MpcStatus,
    /// The MPC's command (finite).
    pub mpc_command: ActuatorCommand,
    /// The decoded ground command.
    pub ground: Option<GroundCommand>,
    /// The navigation estimate is valid and finite.
    pub nav_valid: bool,
}

/// Rejections found while validating one cycle.
pub type Rejections = Vec<(Port, Rejection), MAX_REJECTIONS>;

fn finite(cmd: &ActuatorCommand) -> bool {
    cmd.to_array().iter().all(|x| x.is_finite())
}

fn nav_finite(nav: &NavEstimate) -> bool {
    nav.goal_pos_body_m
        .iter()
        .chain(nav.vel_body_mps.iter())
        .chain(nav.att_q_ib.iter())
        .chain(nav.omega_body_radps.iter())
        .chain(nav.pos_sigma_m.iter())
        .all(|x| x.is_finite())
}

/// Decodes a ground command from the uplink.
pub fn decode_ground(opcode_byte: u8, arg: u8) -> Result<Option<GroundCommand>, UnknownCode> {
    match opcode_byte {
        opcode::NONE => Ok(None),
        opcode::INHIBIT => Ok(Some(GroundCommand::Inhibit)),
        opcode::RESUME => Ok(Some(GroundCommand::Resume)),
        opcode::CLEAR_THROTTLES => Ok(Some(GroundCommand::ClearThrottles)),
        opcode::FORCE_MODE => match Mode::try_from(arg)? {
            Mode::Passive => Ok(Some(GroundCommand::Inhibit)),
            m => Ok(Some(GroundCommand::ForceMode(m))),
        },
        other => Err(UnknownCode(other)),
    }
}

/// Validates one cycle's raw inputs, replacing each bad value by its safe value.
pub fn validate(raw: &CycleInputs) -> (ValidInputs, Rejections) {
    let mut rej = Rejections::new();
    // Invariant: each port below pushes at most once and there are MAX_REJECTIONS ports.
    let mut reject = |port, reason| {
        let _ = rej.push((port, reason));
    };

    let scores = if raw.scores_fresh {
        let mut s = raw.scores;
        if !s.overall.is_finite() || s.channel.iter().any(|c| !c.is_finite()) {
            reject(Port::Scores, Rejection::NonFinite);
        }
        if !s.overall.is_finite() {
            s.overall = f32::INFINITY;
        }
        Some(s)
    } else {
        None
    };

    let c = &raw.controllers;
    let (inference, policy) = match InferenceStatus::try_from(c.policy_status) {
        Err(e) => {
            reject(Port::Policy, Rejection::UnknownCode(e));
            (InferenceStatus::Unavailable, ActuatorCommand::ZERO)
        }
        Ok(InferenceStatus::Ok) if !finite(&c.policy) => {
            reject(Port::Policy, Rejection::NonFinite);
            (InferenceStatus::Unavailable, ActuatorCommand::ZERO)
        }
        Ok(st) if finite(&c.policy) => (st, c.policy),
        Ok(st) => (st, ActuatorCommand::ZERO),
    };

    let safe = if finite(&c.safe) {
        c.safe
    } else {
        reject(Port::Safe, Rejection::NonFinite);
        ActuatorCommand::ZERO
    };

    let (mpc, mpc_command) = match MpcStatus::try_from(c.mpc_status) {
        Err(e) => {
            reject(Port::Mpc, Rejection::UnknownCode(e));
            (MpcStatus::NumericalError, ActuatorCommand::ZERO)
        }
        Ok(MpcStatus::Solved) if !finite(&c.mpc) => {
            reject(Port::Mpc, Rejection::NonFinite);
            (MpcStatus::NumericalError, ActuatorCommand::ZERO)
        }
        Ok(st) if finite(&c.mpc) => (st, c.mpc),
        Ok(st) => (st, ActuatorCommand::ZERO),
    };

    let ground = match decode_ground(raw.ground.opcode, raw.ground.arg) {
        Ok(g) => g,
        Err(e) => {
            reject(Port::Ground, Rejection::UnknownCode(e));
            None
        }
    };

    let nav_ok = nav_finite(&raw.nav);
    if raw.nav.valid && !nav_ok {
        reject(Port::Nav, Rejection::NonFinite);
    }

    (
        ValidInputs {
            scores,
            inference,
            policy,
            safe,
            mpc,
            mpc_command,
            ground,
            nav_valid: raw.nav.valid && nav_ok,
        },
        rej,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::icd::GroundCommandWire;

    /// FSW-040, FSW-041: non-finite values and unknown codes become safe values, each reported.
    #[test]
    fn fsw_041_bad_inputs_become_safe_values() {
        let mut raw = CycleInputs {
            scores_fresh: true,
            ..CycleInputs::default()
        };
        raw.scores.overall = f32::NAN;
        raw.controllers.policy_status = 0;
        raw.controllers.policy.force[0] = f32::INFINITY;
        raw.controllers.safe.torque[2] = f32::NAN;
        raw.controllers.mpc_status = 77;
        raw.ground = GroundCommandWire {
            opcode: 200,
            arg: 0,
        };
        raw.nav.valid = true;
        raw.nav.att_q_ib[0] = f32::NAN;
        let (v, rej) = validate(&raw);
        assert_eq!(v.scores.map(|s| s.overall), Some(f32::INFINITY));
        assert_eq!(v.inference, InferenceStatus::Unavailable);
        assert_eq!(v.safe, ActuatorCommand::ZERO);
        assert_eq!(v.mpc, MpcStatus::NumericalError);
        assert_eq!(v.ground, None);
        assert!(!v.nav_valid);
        let ports: Vec<Port, 8> = rej.iter().map(|(p, _)| *p).collect();
        assert_eq!(
            &ports[..],
            &[
                Port::Scores,
                Port::Policy,
                Port::Safe,
                Port::Mpc,
                Port::Ground,
                Port::Nav
            ]
        );
    }

    /// FSW-042: ground opcodes decode; ForceMode(Passive) means Inhibit; a bad mode is unknown.
    #[test]
    fn fsw_042_ground_decoding() {
        assert_eq!(decode_ground(opcode::NONE, 9), Ok(None));
        assert_eq!(
            decode_ground(opcode::FORCE_MODE, Mode::Passive as u8),
            Ok(Some(GroundCommand::Inhibit))
        );
        assert_eq!(
            decode_ground(opcode::FORCE_MODE, Mode::SafeHold as u8),
            Ok(Some(GroundCommand::ForceMode(Mode::SafeHold)))
        );
        assert_eq!(decode_ground(opcode::FORCE_MODE, 9), Err(UnknownCode(9)));
        assert_eq!(decode_ground(99, 0), Err(UnknownCode(99)));
    }
}
