//! GNC-031: Clarabel against an independent solver (OSQP, via python/mpc_crosscheck) on
//! committed recordings. Each recording's QP is first rebuilt from its scenario, so a change in
//! the formulation shows up here as stale data (re-record and re-solve; see docs/gnc.md).
//!
//! Tolerances: objectives agree to 1e-6 relative. Solutions agree to 1e-3 in every entry
//! (normalized inputs, metres, m/s, rad): both solvers stop at ~1e-8 relative gap on an
//! objective of order 10², and with the smallest Hessian eigenvalue 2·w_input = 0.02 that gap
//! allows ‖Δz‖ up to sqrt(2·gap/λ_min) ≈ 1e-2, so 1e-3 is already tighter than guaranteed.

use gnc::mpc::{Approach, KeepOut, Mpc, MpcConfig, MpcError, MpcState, Obstacle, QpSnapshot};
use serde::Deserialize;

#[derive(Deserialize)]
struct Reference {
    status: String,
    solver: String,
    objective: Option<f64>,
    x: Option<Vec<f64>>,
}

#[derive(Deserialize)]
struct Recording {
    name: String,
    state: MpcState,
    obstacles: Vec<Obstacle>,
    qp: QpSnapshot,
    reference: Option<Reference>,
}

const CASES: [&str; 4] = [
    "empty_field",
    "one_obstacle",
    "debris_far_goal",
    "infeasible",
];

fn load(name: &str) -> Recording {
    let path = format!("{}/tests/data/mpc_{name}.json", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

#[test]
fn gnc_031_clarabel_matches_independent_solver_on_recordings() {
    let mut solved = 0;
    let mut infeasible = 0;
    for name in CASES {
        let rec = load(name);
        assert_eq!(rec.name, name);
        let reference = rec
            .reference
            .unwrap_or_else(|| panic!("{name}: no reference; run python/mpc_crosscheck"));
        assert!(
            reference.solver.starts_with("osqp"),
            "{name}: {}",
            reference.solver
        );
        let mut mpc = Mpc::new(MpcConfig {
            time_limit_s: 10.0,
            // As `examples/mpc_record.rs` recorded them (the approach only moves q's target).
            approach: Approach::Exponential,
            // ... and with hard keep-out rows, which the slack's columns would change.
            keep_out: KeepOut::Hard,
            ..MpcConfig::default()
        })
        .expect("config is valid");
        let res = mpc.solve(&rec.state, &rec.obstacles);
        // The rebuilt problem is the recorded one (pattern exactly, values to round-off).
        let qp = mpc.snapshot();
        assert_eq!(
            (qp.n, qp.m, qp.n_zero, qp.n_nonneg),
            (rec.qp.n, rec.qp.m, rec.qp.n_zero, rec.qp.n_nonneg)
        );
        assert_eq!(qp.p_colptr, rec.qp.p_colptr, "{name}: P pattern");
        assert_eq!(qp.p_rowval, rec.qp.p_rowval, "{name}: P pattern");
        assert_eq!(qp.a_colptr, rec.qp.a_colptr, "{name}: A pattern");
        assert_eq!(qp.a_rowval, rec.qp.a_rowval, "{name}: A pattern");
        assert!(
            close(&qp.p_nzval, &rec.qp.p_nzval, 1e-12),
            "{name}: P values"
        );
        assert!(
            close(&qp.a_nzval, &rec.qp.a_nzval, 1e-12),
            "{name}: A values"
        );
        assert!(close(&qp.q, &rec.qp.q, 1e-12), "{name}: q");
        assert!(close(&qp.b, &rec.qp.b, 1e-12), "{name}: b");
        match reference.status.as_str() {
            "solved" => {
                let sol = res.unwrap_or_else(|e| panic!("{name}: Clarabel {e}, OSQP solved"));
                let obj = reference
                    .objective
                    .expect("solved reference has an objective");
                let x = reference.x.expect("solved reference has a solution");
                let tol = 1e-6 * obj.abs().max(1.0);
                assert!(
                    (sol.objective - obj).abs() <= tol,
                    "{name}: {} vs {obj}",
                    sol.objective
                );
                let worst = sol
                    .z
                    .iter()
                    .zip(&x)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                assert!(
                    sol.z.len() == x.len() && worst <= 1e-3,
                    "{name}: max |Δz| {worst}"
                );
                solved += 1;
            }
            "infeasible" => {
                assert_eq!(res, Err(MpcError::Infeasible), "{name}");
                infeasible += 1;
            }
            other => panic!("{name}: unexpected reference status {other}"),
        }
    }
    assert!(solved >= 3 && infeasible >= 1);
}
