//! Closed-loop scaffolding shared by the MPC tests: the test plant seen through perfect
//! navigation, and static spherical debris.

#![allow(dead_code)]

use fsw::icd::NavEstimate;
use gnc::allocation::{allocate, Saturation};
use gnc::mpc::{Mpc, MpcError, Obstacle};
use gnc::sim::RigidBodyPlant;
use gnc::vehicle::DT_S;
use nalgebra::Vector3;

/// Perfect navigation: the estimate the filter would give with no error (goal at the origin).
pub fn nav_of(p: &RigidBodyPlant) -> NavEstimate {
    let q = p.q_ib.quaternion();
    NavEstimate {
        goal_pos_body_m: (p.q_ib * -p.pos_i).map(|x| x as f32).into(),
        vel_body_mps: (p.q_ib * p.vel_i).map(|x| x as f32).into(),
        att_q_ib: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        omega_body_radps: p.omega_b.map(|x| x as f32).into(),
        pos_sigma_m: [0.0; 3],
        valid: true,
        ..NavEstimate::default()
    }
}

/// Debris in `I` as the vehicle's perception would report it: relative, in `B`.
pub fn obstacles_of(p: &RigidBodyPlant, debris: &[(Vector3<f64>, f64)]) -> Vec<Obstacle> {
    debris
        .iter()
        .map(|(c, r)| Obstacle {
            centre_body_m: (p.q_ib * (c - p.pos_i)).into(),
            radius_m: *r,
        })
        .collect()
}

/// What a closed-loop run did.
#[derive(Debug, Default)]
pub struct Run {
    pub cycles: usize,
    pub reached: bool,
    pub min_clearance_m: f64,
    pub max_speed_mps: f64,
    pub failures: Vec<(usize, MpcError)>,
    pub solve_times_s: Vec<f64>,
}

/// Flies the MPC in closed loop for up to `max_cycles`, stopping when within 0.5 m of the goal
/// at under 0.1 m/s. A failed cycle flies zero thrust (what SafeHold's π_safe would command).
pub fn fly(
    mpc: &mut Mpc,
    plant: &mut RigidBodyPlant,
    debris: &[(Vector3<f64>, f64)],
    max_cycles: usize,
) -> Run {
    let mut run = Run {
        min_clearance_m: f64::INFINITY,
        ..Run::default()
    };
    for cycle in 0..max_cycles {
        let obs = obstacles_of(plant, debris);
        let t0 = std::time::Instant::now();
        let res = mpc.step_nav(&nav_of(plant), &obs);
        run.solve_times_s.push(t0.elapsed().as_secs_f64());
        let cmd = match res {
            Ok(sol) => sol.command,
            Err(e) => {
                run.failures.push((cycle, e));
                fsw::icd::ActuatorCommand::ZERO
            }
        };
        apply(plant, &cmd);
        for (c, r) in debris {
            run.min_clearance_m = run.min_clearance_m.min((plant.pos_i - c).norm() - r);
        }
        run.max_speed_mps = run.max_speed_mps.max(plant.vel_i.norm());
        run.cycles = cycle + 1;
        if plant.pos_i.norm() < 0.5 && plant.vel_i.norm() < 0.1 {
            run.reached = true;
            break;
        }
    }
    run
}

/// Flies the MPC `cycles` more cycles in an empty field (after [`fly`] stopped on arrival; a
/// failed cycle flies zero thrust, as there): the largest distance to the goal, then the final
/// distance and speed.
pub fn hold(mpc: &mut Mpc, plant: &mut RigidBodyPlant, cycles: usize) -> (f64, f64, f64) {
    let mut max_d: f64 = 0.0;
    for _ in 0..cycles {
        let cmd = mpc
            .step_nav(&nav_of(plant), &[])
            .map_or(fsw::icd::ActuatorCommand::ZERO, |s| s.command);
        apply(plant, &cmd);
        max_d = max_d.max(plant.pos_i.norm());
    }
    (max_d, plant.pos_i.norm(), plant.vel_i.norm())
}

/// One decision period of the plant under `cmd`, allocated as the flight core does.
fn apply(plant: &mut RigidBodyPlant, cmd: &fsw::icd::ActuatorCommand) {
    let (w, _) = allocate(cmd, Saturation::PerAxis);
    plant.step(&w, Vector3::zeros(), DT_S);
}
