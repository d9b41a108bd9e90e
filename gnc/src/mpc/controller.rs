//! The MPC controller: builds the QP once, then each cycle writes the new initial state, target
//! and keep-out half-spaces into Clarabel's data in place and solves.

use super::config::{Approach, KeepOut, MpcConfig};
use super::model::{discrete_model, NU, NX};
use super::obstacles::{self, Obstacle};
use super::outcome::MpcError;
use super::qp::{Qp, QpSnapshot};
use crate::attitude::{attitude_error, quat_from_icd};
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT,
    SolverStatus, SupportedConeT, ZeroConeT,
};
use fsw::icd::{ActuatorCommand, NavEstimate};
use nalgebra::{SVector, UnitQuaternion, Vector3};

/// The MPC's initial state, in the body frame at the start of the horizon.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct MpcState {
    /// Vehicle position relative to the goal, m (the negative of the ICD's goal position).
    pub pos_m: [f64; 3],
    /// Vehicle velocity relative to the goal, m/s.
    pub vel_mps: [f64; 3],
    /// Attitude error φ from the reference (φ̇ = ω), rad.
    pub att_err_rad: [f64; 3],
    /// Body rate, rad/s.
    pub omega_radps: [f64; 3],
}

impl MpcState {
    /// The state as the model's vector `[p, v, φ, ω]`.
    pub fn to_vector(&self) -> SVector<f64, NX> {
        let mut x = SVector::<f64, NX>::zeros();
        for i in 0..3 {
            x[i] = self.pos_m[i];
            x[3 + i] = self.vel_mps[i];
            x[6 + i] = self.att_err_rad[i];
            x[9 + i] = self.omega_radps[i];
        }
        x
    }

    /// The state from a navigation estimate and an attitude reference.
    pub fn from_nav(nav: &NavEstimate, q_ref: &UnitQuaternion<f64>) -> Result<Self, MpcError> {
        if !nav.valid {
            return Err(MpcError::NavInvalid);
        }
        let q = quat_from_icd(&nav.att_q_ib).ok_or(MpcError::InvalidInput("attitude"))?;
        let phi = attitude_error(&q, q_ref);
        let state = MpcState {
            pos_m: nav.goal_pos_body_m.map(|x| -f64::from(x)),
            vel_mps: nav.vel_body_mps.map(f64::from),
            att_err_rad: [phi.x, phi.y, phi.z],
            omega_radps: nav.omega_body_radps.map(f64::from),
        };
        Ok(state)
    }
}

/// A solved cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcSolution {
    /// The first control of the horizon, clamped to ±1 (interior-point solutions may sit a
    /// tolerance outside the bounds).
    pub command: ActuatorCommand,
    /// The same control in f64, unclamped.
    pub u0: [f64; NU],
    /// Objective ½zᵀPz + qᵀz.
    pub objective: f64,
    /// Clarabel's iterations.
    pub iterations: u32,
    /// Clarabel's own time for this solve, s (setup excluded, see [`Mpc::new`]).
    pub solve_time_s: f64,
    /// Clarabel reported `AlmostSolved` (reduced tolerances).
    pub reduced_accuracy: bool,
    /// Predicted positions p₁ … p_N, relative to the goal.
    pub predicted_pos: Vec<[f64; 3]>,
    /// The largest keep-out slack σ of the solution, m: how far the least-violating plan
    /// still enters a row ([`KeepOut::Soft`]); 0 when every row holds, and always 0 when hard.
    pub keep_out_slack_m: f64,
    /// The full primal solution z.
    pub z: Vec<f64>,
}

/// The MPC controller. Deterministic: the same sequence of inputs gives the same commands.
pub struct Mpc {
    cfg: MpcConfig,
    qp: Qp,
    solver: DefaultSolver<f64>,
    obstacle_idx: Vec<usize>,
    prev_disp: Option<Vec<Vector3<f64>>>,
    att_ref: Option<UnitQuaternion<f64>>,
}

fn validate(cfg: &MpcConfig) -> Result<(), MpcError> {
    let weights = [
        cfg.lambda_pos,
        cfg.lambda_att,
        cfg.w_surface_pos,
        cfg.w_pos,
        cfg.w_surface_att,
        cfg.w_att,
        cfg.terminal_scale,
        cfg.carrot_m,
        cfg.approach_linear_m,
        cfg.obstacle_range_m,
        cfg.inflation_m,
        cfg.brake_horizon_s,
    ];
    let slack_ok = match cfg.keep_out {
        KeepOut::Hard => true,
        // A zero linear price would make the slack free: the rows would not bind at all.
        KeepOut::Soft { linear, quadratic } => {
            linear.is_finite() && linear > 0.0 && quadratic.is_finite() && quadratic >= 0.0
        }
    };
    let ok = slack_ok
        && cfg.horizon >= 2
        && cfg.horizon <= 200
        && cfg.max_obstacles <= 64
        && cfg.dt_s.is_finite()
        && cfg.dt_s > 0.0
        && cfg.w_input.is_finite()
        && cfg.w_input > 0.0
        && cfg.time_limit_s > 0.0
        && cfg.max_iter > 0
        // The constant-deceleration profile divides by it, and is shaped inside the carrot.
        && cfg.approach_linear_m > 0.0
        && cfg.approach_linear_m <= cfg.carrot_m
        && weights.iter().all(|w| w.is_finite() && *w >= 0.0);
    if ok {
        Ok(())
    } else {
        Err(MpcError::Setup("invalid MpcConfig".into()))
    }
}

impl Mpc {
    /// Builds the fixed-pattern QP and the solver.
    pub fn new(cfg: MpcConfig) -> Result<Self, MpcError> {
        validate(&cfg)?;
        let (a, b) = discrete_model(cfg.dt_s);
        let qp = Qp::new(&cfg, &a, &b);
        let settings: DefaultSettings<f64> = DefaultSettingsBuilder::default()
            .verbose(false)
            // In-place updates need the original structure: no presolve (SPEC §7).
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .time_limit(cfg.time_limit_s)
            .max_iter(cfg.max_iter)
            .iterative_refinement_enable(cfg.kkt_refinement)
            .max_threads(1)
            .build()
            .map_err(|e| MpcError::Setup(e.to_string()))?;
        let cones: [SupportedConeT<f64>; 2] =
            [ZeroConeT(qp.n_zero()), NonnegativeConeT(qp.n_nonneg())];
        let mut solver = DefaultSolver::new(&qp.p, &qp.q, &qp.a, &qp.b, &cones, settings)
            .map_err(|e| MpcError::Setup(e.to_string()))?;
        // Clarabel 0.11 compares `time_limit` with setup + solve time (and reports that sum as
        // `solve_time`): the one-off setup would eat into every cycle's limit. Zero it.
        if let Some(t) = solver.timers.as_mut() {
            t.reset_timer("setup");
        }
        if !solver.is_data_update_allowed() {
            return Err(MpcError::Setup("clarabel refuses in-place updates".into()));
        }
        let obstacle_idx = qp.obstacle_nz_indices();
        Ok(Mpc {
            cfg,
            qp,
            solver,
            obstacle_idx,
            prev_disp: None,
            att_ref: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MpcConfig {
        &self.cfg
    }

    /// A controller that from here on solves exactly as this one would: a fresh solver set up
    /// from the same initial data (Clarabel's setup, equilibration included, sees only that; it
    /// keeps no iterate between solves, having no warm start), this one's problem data, attitude
    /// reference and previous prediction.
    pub fn fork(&self) -> Result<Self, MpcError> {
        let mut twin = Mpc::new(self.cfg)?;
        twin.qp = self.qp.clone();
        twin.prev_disp = self.prev_disp.clone();
        twin.att_ref = self.att_ref;
        Ok(twin)
    }

    /// Forgets the attitude reference and the previous prediction (call on entering the mode).
    pub fn reset(&mut self) {
        self.prev_disp = None;
        self.att_ref = None;
    }

    /// Sets the attitude to hold; without one, the first valid estimate's attitude is held.
    pub fn set_attitude_reference(&mut self, q_ref: UnitQuaternion<f64>) {
        self.att_ref = Some(q_ref);
    }

    /// One cycle from the navigation estimate (MpcFallback and the classical baseline).
    pub fn step_nav(
        &mut self,
        nav: &NavEstimate,
        obstacles: &[Obstacle],
    ) -> Result<MpcSolution, MpcError> {
        if !nav.valid {
            return Err(MpcError::NavInvalid);
        }
        let q = quat_from_icd(&nav.att_q_ib).ok_or(MpcError::InvalidInput("attitude"))?;
        let q_ref = *self.att_ref.get_or_insert(q);
        let x0 = MpcState::from_nav(nav, &q_ref)?;
        self.solve(&x0, obstacles)
    }

    /// One cycle from an explicit state. Non-finite inputs are rejected before the solver sees
    /// them; every solver outcome other than solved is a typed error.
    pub fn solve(
        &mut self,
        x0: &MpcState,
        obstacles: &[Obstacle],
    ) -> Result<MpcSolution, MpcError> {
        let x = x0.to_vector();
        if !x.iter().all(|v| v.is_finite() && v.abs() < 1e6) {
            self.prev_disp = None;
            return Err(MpcError::InvalidInput("state"));
        }
        if !obstacles.iter().all(Obstacle::is_valid) {
            self.prev_disp = None;
            return Err(MpcError::InvalidInput("obstacle"));
        }
        let p0 = Vector3::new(x[0], x[1], x[2]);
        let v0 = Vector3::new(x[3], x[4], x[5]);
        self.qp.set_initial_state(&x);
        self.qp.set_target(&self.carrot(&p0));
        self.write_keep_out(&p0, &v0, obstacles);

        let idx_vals = self.qp.obstacle_nz_values(&self.obstacle_idx);
        let up = (self.obstacle_idx.clone(), idx_vals);
        let updated = self
            .solver
            .update_q(&self.qp.q)
            .and_then(|_| self.solver.update_b(&self.qp.b))
            .and_then(|_| self.solver.update_A(&up));
        if let Err(e) = updated {
            self.prev_disp = None;
            return Err(MpcError::Setup(e.to_string()));
        }
        self.solver.solve();
        let result = self.read_solution();
        self.prev_disp = match &result {
            Ok(sol) => Some(displacements(&sol.predicted_pos)),
            Err(_) => None,
        };
        result
    }

    /// The tracked point: the point `carrot_m` along the line to the goal when the goal is
    /// farther; inside, the goal itself ([`Approach::Exponential`]) or a point past it whose
    /// distance shapes a constant-deceleration approach ([`Approach::ConstantDeceleration`]).
    fn carrot(&self, p0: &Vector3<f64>) -> Vector3<f64> {
        let (d, c, l) = (p0.norm(), self.cfg.carrot_m, self.cfg.approach_linear_m);
        let ahead = match self.cfg.approach {
            _ if d > c => c,
            Approach::Exponential => return Vector3::zeros(),
            Approach::ConstantDeceleration if d > l => (c * d).sqrt(),
            Approach::ConstantDeceleration => d * (c / l).sqrt(),
        };
        if d > 0.0 {
            p0 * (1.0 - ahead / d)
        } else {
            Vector3::zeros()
        }
    }

    fn write_keep_out(&mut self, p0: &Vector3<f64>, v0: &Vector3<f64>, obstacles: &[Obstacle]) {
        let n_h = self.cfg.horizon;
        let chosen = obstacles::select(
            obstacles,
            v0,
            self.cfg.inflation_m,
            self.cfg.brake_horizon_s,
            self.cfg.obstacle_range_m,
            self.cfg.max_obstacles,
        );
        let p_bar: Vec<Vector3<f64>> = (1..=n_h)
            .map(|k| match &self.prev_disp {
                Some(d) => p0 + d[k - 1],
                None => p0 + v0 * (k as f64 * self.cfg.dt_s),
            })
            .collect();
        for j in 0..self.cfg.max_obstacles {
            for k in 1..=n_h {
                match chosen.get(j) {
                    Some(&i) => {
                        let o = &obstacles[i];
                        let c = p0 + Vector3::from(o.centre_body_m);
                        let n = obstacles::normal(&p_bar[k - 1], p0, &c);
                        let rhs = n.dot(&c) + o.radius_m + self.cfg.inflation_m;
                        self.qp.set_keep_out(k, j, &n, rhs);
                    }
                    None => self.qp.clear_keep_out(k, j),
                }
            }
        }
    }

    fn read_solution(&self) -> Result<MpcSolution, MpcError> {
        let sol = &self.solver.solution;
        let reduced_accuracy = match sol.status {
            SolverStatus::Solved => false,
            SolverStatus::AlmostSolved => true,
            SolverStatus::PrimalInfeasible
            | SolverStatus::DualInfeasible
            | SolverStatus::AlmostPrimalInfeasible
            | SolverStatus::AlmostDualInfeasible => return Err(MpcError::Infeasible),
            SolverStatus::MaxTime => {
                return Err(MpcError::OutOfTime {
                    iterations: sol.iterations,
                })
            }
            other => return Err(MpcError::Numerical(format!("{other:?}"))),
        };
        if !sol.x.iter().all(|v| v.is_finite()) || !sol.obj_val.is_finite() {
            return Err(MpcError::Numerical("non-finite solution".into()));
        }
        let mut u0 = [0.0; NU];
        for (j, u) in u0.iter_mut().enumerate() {
            *u = sol.x[self.qp.ui(0, j)];
        }
        let command = ActuatorCommand::from_array(u0.map(|u| u.clamp(-1.0, 1.0) as f32));
        let predicted_pos = (1..=self.cfg.horizon)
            .map(|k| [0, 1, 2].map(|d| sol.x[self.qp.x_col(k, d)]))
            .collect();
        // Interior-point slacks sit a tolerance above zero even when the rows hold.
        let keep_out_slack_m = sol.x[self.qp.slack_cols()]
            .iter()
            .fold(0.0f64, |m, &v| m.max(v));
        Ok(MpcSolution {
            command,
            u0,
            objective: sol.obj_val,
            iterations: sol.iterations,
            solve_time_s: sol.solve_time,
            reduced_accuracy,
            predicted_pos,
            keep_out_slack_m,
            z: sol.x.clone(),
        })
    }

    /// The QP data of the latest solve, for recording.
    pub fn snapshot(&self) -> QpSnapshot {
        self.qp.snapshot()
    }
}

/// Displacements of the predicted positions from the first, shifted one step: what the next
/// cycle expects to fly relative to where it will then be (extrapolated at the end).
fn displacements(pred: &[[f64; 3]]) -> Vec<Vector3<f64>> {
    let p: Vec<Vector3<f64>> = pred.iter().map(|x| Vector3::from(*x)).collect();
    let n = p.len();
    let mut d: Vec<Vector3<f64>> = (1..n).map(|k| p[k] - p[0]).collect();
    let last = if n >= 3 {
        d[n - 2] + (p[n - 1] - p[n - 2])
    } else {
        d.last().copied().unwrap_or_else(Vector3::zeros)
    };
    d.push(last);
    d
}
