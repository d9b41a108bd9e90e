//! The MPC in closed loop on the double-integrator test plant, and its typed outcomes.

mod common;

use common::{fly, hold, nav_of};
use fsw::icd::{ActuatorCommand, MpcStatus, NavEstimate};
use gnc::mpc::{
    to_icd, Approach, KeepOut, Mpc, MpcConfig, MpcError, MpcResultExt, MpcSolution, MpcState,
    Obstacle,
};
use gnc::sim::RigidBodyPlant;
use nalgebra::{UnitQuaternion, Vector3};

/// The default configuration with a time limit no loaded test machine can hit: the tests judge
/// the formulation; the real-time limit has its own test (GNC-014) and the benchmark.
fn test_cfg() -> MpcConfig {
    MpcConfig {
        time_limit_s: 10.0,
        ..MpcConfig::default()
    }
}

fn plant_at(p: [f64; 3]) -> RigidBodyPlant {
    RigidBodyPlant::new(
        Vector3::from(p),
        UnitQuaternion::from_euler_angles(0.1, 0.2, -0.3),
    )
}

#[test]
fn gnc_010_mpc_reaches_goal_in_empty_field() {
    let mut mpc = Mpc::new(test_cfg()).expect("test config is valid");
    let mut plant = plant_at([18.0, -8.0, 4.0]);
    let run = fly(&mut mpc, &mut plant, &[], 2000);
    println!("cycles {} max speed {:.2}", run.cycles, run.max_speed_mps);
    assert!(
        run.failures.is_empty(),
        "{:?}",
        &run.failures[..run.failures.len().min(3)]
    );
    assert!(
        run.reached,
        "at {:?} after {} cycles",
        plant.pos_i, run.cycles
    );
    assert!(
        run.max_speed_mps < 2.0,
        "SPEC §3 speeds < 2 m/s: {}",
        run.max_speed_mps
    );
}

#[test]
fn gnc_011_mpc_keeps_out_of_placed_obstacle() {
    let mut mpc = Mpc::new(test_cfg()).expect("test config is valid");
    let start = Vector3::new(25.0, 0.0, 0.0);
    let mut plant = plant_at(start.into());
    // A 2 m sphere almost on the start-goal line, 12 m ahead.
    let debris = [(Vector3::new(13.0, 0.4, -0.2), 2.0)];
    let run = fly(&mut mpc, &mut plant, &debris, 3000);
    println!(
        "cycles {} min clearance {:.3} reached {} failures {}",
        run.cycles,
        run.min_clearance_m,
        run.reached,
        run.failures.len()
    );
    // Vehicle radius 0.5 m (the rest of the 1 m inflation is margin): never touches.
    assert!(
        run.min_clearance_m > 0.5,
        "clearance {}",
        run.min_clearance_m
    );
    assert!(
        run.reached,
        "at {:?} after {} cycles",
        plant.pos_i, run.cycles
    );
}

/// A smaller version of the benchmark's field: 16 spheres of 0.25–2.5 m, half within 6 m of
/// the 35 m start-goal segment, none within 3 m of either end; and the start.
fn small_debris_field() -> (Vector3<f64>, Vec<(Vector3<f64>, f64)>) {
    let mut rng = gnc::sim::Rng::new(99);
    let start = Vector3::new(30.0, -15.0, 8.0);
    let mut debris = Vec::new();
    while debris.len() < 16 {
        let r = rng.range(0.25, 2.5);
        let spread = if debris.len() % 2 == 0 { 6.0 } else { 15.0 };
        let c = start * rng.range(0.15, 0.85) + Vector3::from(rng.normal3(spread / 2.0));
        if (c - start).norm() - r > 3.0 && c.norm() - r > 3.0 {
            debris.push((c, r));
        }
    }
    (start, debris)
}

#[test]
fn gnc_011_mpc_crosses_debris_field_without_contact() {
    let (start, debris) = small_debris_field();
    let mut mpc = Mpc::new(test_cfg()).expect("test config is valid");
    let mut plant = plant_at(start.into());
    let run = fly(&mut mpc, &mut plant, &debris, 1600);
    println!(
        "cycles {} min clearance {:.2} reached {} failures {}",
        run.cycles,
        run.min_clearance_m,
        run.reached,
        run.failures.len()
    );
    assert!(
        run.failures.is_empty(),
        "{:?}",
        &run.failures[..run.failures.len().min(3)]
    );
    assert!(
        run.min_clearance_m > 0.5,
        "clearance {}",
        run.min_clearance_m
    );
    assert!(
        run.reached,
        "at {:?} after {} cycles",
        plant.pos_i, run.cycles
    );
}

/// 1.5 m/s straight at an obstacle whose inflated surface is 0.3 m ahead: 0.2 m/s² cannot stop
/// in time, so the keep-out half-spaces cannot all hold.
fn closing_on_obstacle() -> (MpcState, [Obstacle; 1]) {
    let x0 = MpcState {
        vel_mps: [-1.5, 0.0, 0.0],
        pos_m: [30.0, 0.0, 0.0],
        ..MpcState::default()
    };
    let obs = [Obstacle {
        centre_body_m: [-3.3, 0.0, 0.0],
        radius_m: 2.0,
    }];
    (x0, obs)
}

#[test]
fn gnc_012_infeasible_problem_returns_typed_outcome() {
    let mut mpc = Mpc::new(MpcConfig {
        keep_out: KeepOut::Hard,
        ..test_cfg()
    })
    .expect("test config is valid");
    let (x0, obs) = closing_on_obstacle();
    let res = mpc.solve(&x0, &obs);
    assert_eq!(res, Err(MpcError::Infeasible));
    assert_eq!(res.status(), MpcStatus::Infeasible);
    assert_eq!(
        to_icd(&res),
        (ActuatorCommand::ZERO, MpcStatus::Infeasible as u8)
    );
    // The controller is not poisoned: a feasible problem right after solves.
    let ok = mpc.solve(
        &MpcState {
            pos_m: [5.0, 0.0, 0.0],
            ..MpcState::default()
        },
        &[],
    );
    assert_eq!(ok.status(), MpcStatus::Solved);
    let (cmd, code) = to_icd(&ok);
    assert_eq!(code, MpcStatus::Solved as u8);
    assert!(cmd.force[0] < 0.0, "pushes toward the goal: {cmd:?}");
}

#[test]
fn gnc_013_nan_state_input_rejected() {
    let mut mpc = Mpc::new(test_cfg()).expect("test config is valid");
    let mut x0 = MpcState {
        pos_m: [5.0, 1.0, 0.0],
        ..MpcState::default()
    };
    x0.vel_mps[1] = f64::NAN;
    let r = mpc.solve(&x0, &[]);
    assert_eq!(r, Err(MpcError::InvalidInput("state")));
    assert_eq!(r.status(), MpcStatus::NotRun);
    x0.vel_mps[1] = 0.0;
    x0.omega_radps[2] = f64::INFINITY;
    assert_eq!(mpc.solve(&x0, &[]), Err(MpcError::InvalidInput("state")));
    x0.omega_radps[2] = 0.0;
    let bad_obs = [Obstacle {
        centre_body_m: [1.0, f64::NAN, 0.0],
        radius_m: 1.0,
    }];
    assert_eq!(
        mpc.solve(&x0, &bad_obs),
        Err(MpcError::InvalidInput("obstacle"))
    );
    let neg = [Obstacle {
        centre_body_m: [10.0, 0.0, 0.0],
        radius_m: -1.0,
    }];
    assert_eq!(
        mpc.solve(&x0, &neg),
        Err(MpcError::InvalidInput("obstacle"))
    );
    // From a navigation estimate: invalid flag, NaN field, broken quaternion.
    let plant = plant_at([5.0, 0.0, 0.0]);
    let good = nav_of(&plant);
    let invalid = NavEstimate {
        valid: false,
        ..good
    };
    assert_eq!(mpc.step_nav(&invalid, &[]).status(), MpcStatus::NotRun);
    let mut nan = good;
    nan.goal_pos_body_m[0] = f32::NAN;
    assert_eq!(
        mpc.step_nav(&nan, &[]),
        Err(MpcError::InvalidInput("state"))
    );
    let mut quat = good;
    quat.att_q_ib = [2.0, 0.0, 0.0, 0.0];
    assert_eq!(
        mpc.step_nav(&quat, &[]),
        Err(MpcError::InvalidInput("attitude"))
    );
    assert_eq!(mpc.step_nav(&good, &[]).status(), MpcStatus::Solved);
}

#[test]
fn gnc_014_time_limit_gives_out_of_time() {
    let cfg = MpcConfig {
        time_limit_s: 1e-9,
        ..MpcConfig::default()
    };
    let mut mpc = Mpc::new(cfg).expect("config is valid");
    let x0 = MpcState {
        pos_m: [10.0, -3.0, 2.0],
        ..MpcState::default()
    };
    let r = mpc.solve(&x0, &[]);
    assert!(matches!(r, Err(MpcError::OutOfTime { .. })), "{r:?}");
    assert_eq!(r.status(), MpcStatus::OutOfTime);
    // The limit and the reported time cover this solve only, not the one-off setup.
    let mut mpc = Mpc::new(test_cfg()).expect("test config is valid");
    let t0 = std::time::Instant::now();
    let sol = mpc.solve(&x0, &[]).expect("feasible");
    let wall = t0.elapsed().as_secs_f64();
    assert!(
        sol.solve_time_s > 0.0 && sol.solve_time_s <= wall,
        "{} vs {wall}",
        sol.solve_time_s
    );
    let it = MpcConfig {
        max_iter: 1,
        ..MpcConfig::default()
    };
    let r = Mpc::new(it).expect("config is valid").solve(&x0, &[]);
    assert_eq!(r.status(), MpcStatus::NumericalError, "{r:?}");
    assert!(Mpc::new(MpcConfig {
        horizon: 0,
        ..MpcConfig::default()
    })
    .is_err());
}

#[test]
fn gnc_015_solution_within_bounds_and_keep_out() {
    let mut mpc = Mpc::new(test_cfg()).expect("test config is valid");
    let x0 = MpcState {
        pos_m: [12.0, 0.5, 0.0],
        vel_mps: [-0.3, 0.0, 0.1],
        att_err_rad: [0.05, -0.02, 0.1],
        omega_radps: [0.0, 0.01, 0.0],
    };
    let obs = [
        Obstacle {
            centre_body_m: [-7.0, 0.3, 0.0],
            radius_m: 1.5,
        },
        Obstacle {
            centre_body_m: [-2.0, 4.0, 1.0],
            radius_m: 0.8,
        },
    ];
    let sol = mpc.solve(&x0, &obs).expect("feasible");
    let n = mpc.config().horizon;
    for k in 0..n {
        for j in 0..6 {
            let u = sol.z[n * 12 + k * 6 + j];
            assert!(u.abs() <= 1.0 + 1e-6, "u[{k}][{j}] = {u}");
        }
    }
    let p0 = Vector3::from(x0.pos_m);
    for p in &sol.predicted_pos {
        for o in &obs {
            let c = p0 + Vector3::from(o.centre_body_m);
            // The half-spaces are tangent planes of the inflated sphere (applied τ_b ahead
            // along the velocity), so they keep the predicted positions outside it.
            let d = (Vector3::from(*p) - c).norm();
            assert!(d >= o.radius_m + mpc.config().inflation_m - 1e-6, "{d}");
        }
    }
    assert!(sol.command.to_array().iter().all(|u| u.abs() <= 1.0));
}

#[test]
fn gnc_016_mpc_is_deterministic() {
    let run = || {
        let mut mpc = Mpc::new(test_cfg()).expect("test config is valid");
        let mut plant = plant_at([10.0, 3.0, -2.0]);
        let debris = [(Vector3::new(5.0, 1.5, -1.0), 1.0)];
        let r = fly(&mut mpc, &mut plant, &debris, 100);
        (plant.pos_i, plant.vel_i, plant.q_ib, r.failures.len())
    };
    let a = run();
    let b = run();
    assert_eq!(a.0.as_slice(), b.0.as_slice());
    assert_eq!(a.1.as_slice(), b.1.as_slice());
    assert_eq!(a.2, b.2);
    assert_eq!(a.3, b.3);
}

/// GNC-017: the constant-deceleration final approach (the default) arrives (within 0.5 m under
/// 0.1 m/s) in at most 70 % of the exponential approach's time from the same start inside the
/// carrot distance, never above the cruise speed, then settles: 20 s more on the goal stay
/// within 0.5 m and end within 5 cm; an invalid `approach_linear_m` is refused.
#[test]
fn gnc_017_constant_deceleration_approach_arrives_sooner_and_settles() {
    let fly_with = |approach| {
        let mut mpc = Mpc::new(MpcConfig {
            approach,
            ..test_cfg()
        })
        .expect("test config is valid");
        let mut plant = plant_at([11.0, -6.0, 4.0]);
        let run = fly(&mut mpc, &mut plant, &[], 2000);
        (run, mpc, plant)
    };
    let (expo, _, _) = fly_with(Approach::Exponential);
    let (cd, mut mpc, mut plant) = fly_with(Approach::ConstantDeceleration);
    let (max_d, end_d, end_v) = hold(&mut mpc, &mut plant, 400);
    println!(
        "cycles: exponential {} constant-deceleration {}; max speed {:.3} / {:.3} m/s; \
         holding: max {max_d:.3} m, end {end_d:.4} m at {end_v:.4} m/s",
        expo.cycles, cd.cycles, expo.max_speed_mps, cd.max_speed_mps
    );
    assert!(expo.reached && cd.reached, "{expo:?} {cd:?}");
    assert!(expo.failures.is_empty() && cd.failures.is_empty());
    assert!(
        (cd.cycles as f64) <= 0.7 * expo.cycles as f64,
        "constant deceleration {} cycles against exponential {}",
        cd.cycles,
        expo.cycles
    );
    assert!(max_d < 0.5 && end_d < 0.05, "{max_d} {end_d} {end_v}");
    let cfg = test_cfg();
    assert_eq!(cfg.approach, Approach::ConstantDeceleration);
    // Never above the cruise speed λ·carrot (the profile's own peak from 13.2 m is 1.41 m/s).
    assert!(cd.max_speed_mps <= cfg.lambda_pos * cfg.carrot_m);
    for bad in [0.0, -1.0, f64::NAN, cfg.carrot_m + 1.0] {
        assert!(Mpc::new(MpcConfig {
            approach_linear_m: bad,
            ..test_cfg()
        })
        .is_err());
    }
}

mod arbitrary_inputs {
    use super::*;
    use proptest::prelude::*;

    fn coord() -> impl Strategy<Value = f64> {
        prop_oneof![
            8 => -60.0f64..60.0,
            1 => proptest::num::f64::ANY,
        ]
    }

    fn state() -> impl Strategy<Value = MpcState> {
        (
            proptest::array::uniform3(coord()),
            proptest::array::uniform3(-3.0f64..3.0),
            proptest::array::uniform3(-0.5f64..0.5),
            proptest::array::uniform3(prop_oneof![4 => -0.2f64..0.2, 1 => proptest::num::f64::ANY]),
        )
            .prop_map(|(p, v, a, w)| MpcState {
                pos_m: p,
                vel_mps: v,
                att_err_rad: a,
                omega_radps: w,
            })
    }

    fn obstacle() -> impl Strategy<Value = Obstacle> {
        (
            proptest::array::uniform3(coord()),
            prop_oneof![8 => 0.0f64..5.0, 1 => proptest::num::f64::ANY],
        )
            .prop_map(|(c, r)| Obstacle {
                centre_body_m: c,
                radius_m: r,
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        /// GNC-013: any state and obstacle list gives a typed outcome, never a panic, and a
        /// solved command is finite and within ±1.
        #[test]
        fn gnc_013_any_input_gives_typed_outcome(
            x0 in state(), obs in proptest::collection::vec(obstacle(), 0..12)) {
            let mut mpc = Mpc::new(test_cfg()).expect("test config is valid");
            match mpc.solve(&x0, &obs) {
                Ok(sol) => {
                    prop_assert!(sol.command.to_array().iter().all(|u| u.is_finite() && u.abs() <= 1.0));
                    prop_assert!(sol.objective.is_finite());
                }
                Err(e) => prop_assert_ne!(e.status(), MpcStatus::Solved),
            }
        }
    }
}

/// GNC-011's debris crossing, 600 cycles, flown by `flown` with `beside` solving every cycle's
/// problem too; `each(cycle, flown's result, beside's result)` checks the pair and returns the
/// command to fly.
fn fly_crossing_beside(
    flown: &mut Mpc,
    beside: &mut Mpc,
    mut each: impl FnMut(
        usize,
        &Result<MpcSolution, MpcError>,
        &Result<MpcSolution, MpcError>,
    ) -> ActuatorCommand,
) {
    let (start, debris) = small_debris_field();
    let mut plant = plant_at(start.into());
    for cycle in 0..600 {
        let nav = nav_of(&plant);
        let obs = common::obstacles_of(&plant, &debris);
        let a = flown.step_nav(&nav, &obs);
        let b = beside.step_nav(&nav, &obs);
        let cmd = each(cycle, &a, &b);
        let (w, _) = gnc::allocation::allocate(&cmd, gnc::allocation::Saturation::PerAxis);
        plant.step(&w, Vector3::zeros(), gnc::vehicle::DT_S);
    }
}

/// GNC-032: the KKT refinement the default configuration leaves off changes no decision. The
/// debris crossing of GNC-011 is flown with refinement on; every cycle's problem is solved
/// again without it: the same outcome, first controls within 1e-3 (GNC-031's tolerance), at
/// most two more IPM iterations, and not the same bits (the setting reaches the solver). With
/// hard keep-out rows the objectives also agree within 1e-6 relative (GNC-031's tolerance).
/// With the soft rows of the default the objective also prices the slacks at their interior-
/// point values (~1e-10 m each, 160 of them), which moves it by ~1e-6 relative between the two
/// settings without moving the plan, so there the check is the decision itself.
#[test]
fn gnc_032_kkt_refinement_off_gives_the_same_solutions() {
    assert!(!test_cfg().kkt_refinement, "the default is off");
    for keep_out in [KeepOut::Hard, KeepOut::SOFT] {
        let cfg = MpcConfig {
            keep_out,
            ..test_cfg()
        };
        let (solved, worst_obj) = refinement_on_against_off(cfg);
        assert!(solved >= 500, "{keep_out:?}: solved {solved}");
        if keep_out == KeepOut::Hard {
            assert!(worst_obj <= 1e-6, "objective {worst_obj:e}");
        }
    }
}

/// GNC-032's crossing for one configuration: the cycles both settings solved and the worst
/// relative objective difference; panics on a differing outcome or decision.
fn refinement_on_against_off(cfg: MpcConfig) -> (usize, f64) {
    let mut refined = Mpc::new(MpcConfig {
        kkt_refinement: true,
        ..cfg
    })
    .expect("test config is valid");
    let mut plain = Mpc::new(cfg).expect("test config is valid");
    let (mut solved, mut worst_u, mut worst_obj, mut extra_iter) = (0, 0.0f64, 0.0f64, 0i64);
    let mut differs = false;
    fly_crossing_beside(&mut refined, &mut plain, |cycle, a, b| match (a, b) {
        (Ok(a), Ok(b)) => {
            solved += 1;
            worst_obj =
                worst_obj.max((a.objective - b.objective).abs() / a.objective.abs().max(1.0));
            for (x, y) in a.u0.iter().zip(&b.u0) {
                worst_u = worst_u.max((x - y).abs());
            }
            differs |= a.objective.to_bits() != b.objective.to_bits();
            extra_iter = extra_iter.max(i64::from(b.iterations) - i64::from(a.iterations));
            a.command
        }
        (Err(ea), Err(eb)) => {
            assert_eq!(ea, eb, "cycle {cycle}");
            ActuatorCommand::ZERO
        }
        _ => panic!("cycle {cycle}: refined {a:?} vs plain {b:?}"),
    });
    let k = cfg.keep_out;
    println!(
        "{k:?}: solved {solved} worst objective {worst_obj:e} worst u0 {worst_u:e} extra \
         iterations {extra_iter}"
    );
    // The setting reaches the solver: refinement moves the last bits somewhere.
    assert!(
        differs,
        "{k:?}: refinement on and off gave the same bits on every cycle"
    );
    assert!(worst_u <= 1e-3, "{k:?}: u0 {worst_u:e}");
    assert!(extra_iter <= 2, "{k:?}: extra iterations {extra_iter}");
    (solved, worst_obj)
}

/// GNC-018: the soft keep-out rows (the default) are an exact penalty. Where the hard rows are
/// infeasible (GNC-012's closing obstacle) the soft MPC still solves, reports the violation, and
/// brakes away from the obstacle at full thrust; on the debris crossing of GNC-011, flown with
/// hard rows, every cycle's problem solved with soft rows gives the hard first control (1e-3,
/// GNC-031's tolerance) with every slack at zero (1e-4 m), at most six more IPM iterations and
/// 20 in all. A slack price that would make the rows free is refused.
#[test]
fn gnc_018_soft_keep_out_brakes_where_hard_is_infeasible_and_agrees_where_feasible() {
    assert_eq!(
        MpcConfig::default().keep_out,
        KeepOut::SOFT,
        "soft is the default"
    );
    let mut soft = Mpc::new(test_cfg()).expect("test config is valid");
    let (x0, obs) = closing_on_obstacle();
    let sol = soft
        .solve(&x0, &obs)
        .expect("the soft problem is always feasible");
    assert!(
        sol.keep_out_slack_m > 1.0,
        "violation reported: {}",
        sol.keep_out_slack_m
    );
    assert!(sol.command.force[0] > 0.99, "full brake: {:?}", sol.command);
    assert_eq!(&sol.command.force[1..], &[0.0, 0.0]);

    let hard_cfg = MpcConfig {
        keep_out: KeepOut::Hard,
        ..test_cfg()
    };
    let mut hard = Mpc::new(hard_cfg).expect("test config is valid");
    let (mut solved, mut worst_u, mut worst_slack, mut extra_iter) = (0, 0.0f64, 0.0f64, 0i64);
    let mut hard_infeasible = 0;
    let mut iters = (0u64, 0u64, 0u32);
    fly_crossing_beside(&mut hard, &mut soft, |cycle, h, s| {
        match (h, s) {
            (Ok(h), Ok(s)) => {
                solved += 1;
                for (x, y) in h.u0.iter().zip(&s.u0) {
                    worst_u = worst_u.max((x - y).abs());
                }
                worst_slack = worst_slack.max(s.keep_out_slack_m);
                assert_eq!(h.keep_out_slack_m, 0.0, "hard rows have no slack");
                extra_iter = extra_iter.max(i64::from(s.iterations) - i64::from(h.iterations));
                iters.0 += u64::from(h.iterations);
                iters.1 += u64::from(s.iterations);
                iters.2 = iters.2.max(s.iterations);
                h.command
            }
            // Where the hard rows cannot hold, the soft problem still has its answer; the
            // crossing flies the hard controller's (zero) command as GNC-032 does.
            (Err(MpcError::Infeasible), Ok(_)) => {
                hard_infeasible += 1;
                ActuatorCommand::ZERO
            }
            _ => panic!("cycle {cycle}: hard {h:?} vs soft {s:?}"),
        }
    });
    println!(
        "solved {solved} (hard infeasible {hard_infeasible}) worst u0 {worst_u:e} worst slack \
         {worst_slack:e} extra iterations {extra_iter}; iterations hard {} soft {} (max {})",
        iters.0, iters.1, iters.2
    );
    assert!(solved >= 500, "solved {solved}");
    assert!(worst_u <= 1e-3, "u0 {worst_u:e}");
    assert!(worst_slack <= 1e-4, "slack {worst_slack:e}");
    // Measured: 4 more at most, 15 in all; the SIL's limit is 50.
    assert!(extra_iter <= 6, "extra iterations {extra_iter}");
    assert!(iters.2 <= 20, "soft iterations {}", iters.2);

    for (linear, quadratic) in [(0.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (f64::NAN, 1.0)] {
        let cfg = MpcConfig {
            keep_out: KeepOut::Soft { linear, quadratic },
            ..test_cfg()
        };
        assert!(
            matches!(Mpc::new(cfg), Err(MpcError::Setup(_))),
            "{linear} {quadratic}"
        );
    }
}
