//! Records MPC problems for the independent-solver cross-check (GNC-031): each case is one solve
//! from a fresh controller with the default configuration, written with its QP data and
//! Clarabel's answer to `gnc/tests/data/mpc_<case>.json`. `python/mpc_crosscheck/crosscheck.py`
//! then adds OSQP's reference solution to each file.
//!
//! Run: `cargo run -p aeronav-gnc --example mpc_record`

use gnc::mpc::{Approach, KeepOut, Mpc, MpcConfig, MpcResultExt, MpcState, Obstacle};
use serde_json::json;

fn cases() -> Vec<(&'static str, MpcState, Vec<Obstacle>)> {
    let ob = |c: [f64; 3], r: f64| Obstacle {
        centre_body_m: c,
        radius_m: r,
    };
    vec![
        (
            "empty_field",
            MpcState {
                pos_m: [12.0, -4.0, 2.0],
                vel_mps: [-0.5, 0.1, 0.0],
                att_err_rad: [0.05, -0.03, 0.02],
                omega_radps: [0.01, 0.0, -0.01],
            },
            vec![],
        ),
        (
            "one_obstacle",
            MpcState {
                pos_m: [20.0, 0.5, 0.0],
                vel_mps: [-0.6, 0.0, 0.0],
                ..MpcState::default()
            },
            vec![ob([-7.0, 0.2, 0.0], 1.5)],
        ),
        (
            "debris_far_goal",
            MpcState {
                pos_m: [38.0, 10.0, -6.0],
                vel_mps: [-0.4, -0.1, 0.1],
                att_err_rad: [-0.1, 0.0, 0.05],
                omega_radps: [0.0, 0.02, 0.0],
            },
            vec![
                ob([-9.0, -1.5, 1.0], 2.0),
                ob([-5.0, 4.0, 0.0], 1.0),
                ob([3.0, -2.0, -1.0], 0.5),
                ob([-14.0, -6.0, 3.0], 2.5),
            ],
        ),
        (
            "infeasible",
            MpcState {
                pos_m: [30.0, 0.0, 0.0],
                vel_mps: [-1.5, 0.0, 0.0],
                ..MpcState::default()
            },
            vec![ob([-3.3, 0.0, 0.0], 2.0)],
        ),
    ]
}

fn main() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data");
    if let Err(e) = std::fs::create_dir_all(dir) {
        eprintln!("cannot create {dir}: {e}");
        std::process::exit(1);
    }
    for (name, state, obstacles) in cases() {
        let mut mpc = match Mpc::new(MpcConfig {
            time_limit_s: 10.0,
            // The committed recordings and their OSQP references were made with the
            // exponential approach (before `approach` existed); it only moves the target in q,
            // and the cross-check is of the solver, so they keep it.
            approach: Approach::Exponential,
            // And with hard keep-out rows (before `keep_out` existed): the infeasible
            // recording is infeasible only so.
            keep_out: KeepOut::Hard,
            ..MpcConfig::default()
        }) {
            Ok(m) => m,
            Err(e) => {
                eprintln!("setup: {e}");
                std::process::exit(1);
            }
        };
        let res = mpc.solve(&state, &obstacles);
        let clarabel = match &res {
            Ok(sol) => json!({"status": "solved", "objective": sol.objective, "x": sol.z}),
            Err(e) => json!({"status": format!("{:?}", e.status())}),
        };
        let doc = json!({
            "name": name,
            "state": state,
            "obstacles": obstacles,
            "qp": mpc.snapshot(),
            "clarabel": clarabel,
            "reference": null,
        });
        let path = format!("{dir}/mpc_{name}.json");
        let text = match serde_json::to_string(&doc) {
            Ok(t) => t,
            Err(e) => {
                eprintln!("serialize {name}: {e}");
                std::process::exit(1);
            }
        };
        if let Err(e) = std::fs::write(&path, text) {
            eprintln!("write {path}: {e}");
            std::process::exit(1);
        }
        println!("{name}: {:?} -> {path}", res.status());
    }
}
