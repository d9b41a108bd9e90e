//! Tuning of the MPC.

/// How the tracked point moves inside the carrot distance: the shape of the final approach.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Approach {
    /// The goal itself is tracked, so the sliding surface makes the approach exponential with
    /// time constant 1/λ: from `carrot_m` to 0.5 m in ln(30)/λ, ~34 s at the defaults, most
    /// of it creeping (the MPC's truncated episodes end 0.5–1.6 m out and still closing).
    Exponential,
    /// The tracked point sits `sqrt(carrot_m · d)` along the line to the goal (d: the goal
    /// distance; past the goal), so the surface commands `λ·sqrt(carrot_m · d)`: the
    /// constant-deceleration profile `v² = 2 a_b d` with `a_b = λ² carrot_m / 2` (0.075 m/s²
    /// at the defaults, well inside the 0.2 m/s² available), continuous with the cruise speed
    /// `λ·carrot_m` at the carrot distance. From `carrot_m` to 0.5 m in ~16 s, arriving at
    /// 0.27 m/s; inside `approach_linear_m` it turns exponential again (ours).
    ConstantDeceleration,
}

impl Approach {
    /// Every profile, in the order of the command line's help.
    pub const ALL: [Approach; 2] = [Approach::Exponential, Approach::ConstantDeceleration];

    /// The profile's name on the command line, in files and reports.
    pub fn name(self) -> &'static str {
        match self {
            Approach::Exponential => "exponential",
            Approach::ConstantDeceleration => "constant-deceleration",
        }
    }
}

/// How the keep-out half-spaces bind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum KeepOut {
    /// Hard rows: a state from which no input sequence holds every row (an obstacle closing
    /// faster than braking can answer, or the vehicle already inside a row) is `Infeasible`,
    /// and the cycle has no command at all.
    Hard,
    /// Each row `(step, slot)` gets its own slack `σ ≥ 0`, priced `linear·σ + quadratic·σ²` in
    /// the cost (ours). With `linear` above the rows' Lagrange multipliers the penalty is exact:
    /// whenever the hard problem is feasible its solution is this one's with every σ = 0
    /// (GNC-018 checks it on a debris crossing); when it is not, the solver returns the
    /// command that violates the rows least over the horizon, i.e. brakes and steers away,
    /// instead of no command. That is the case the MPC fallback meets most: it takes over from
    /// a policy that flies closer to debris than the MPC would.
    Soft {
        /// Price of one metre of violation of one row, per step.
        linear: f64,
        /// Price of a square metre of violation (keeps the slack's Hessian block positive).
        quadratic: f64,
    },
}

impl KeepOut {
    /// The default slack prices. On GNC-018's debris crossing every slack stays under 1e-9 m
    /// (exact) and the IPM takes 11.6 iterations a solve against the hard rows' 10.0 (at most 4
    /// more, 15 at most); 1e3 / 1e2 is as exact but takes 14.0 (8 more).
    pub const SOFT: KeepOut = KeepOut::Soft {
        linear: 1.0e2,
        quadratic: 1.0,
    };
}

/// Horizon, weights, limits and solver settings. Values are ours unless SPEC says otherwise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MpcConfig {
    /// Steps in the horizon (SPEC §3: 20).
    pub horizon: usize,
    /// Step length, s (the 50 ms decision period).
    pub dt_s: f64,
    /// Time constant inverse λ of the translational sliding surface `v + λ (p − t) = 0`, 1/s:
    /// small enough that following it never needs more than the 0.2 m/s² available.
    pub lambda_pos: f64,
    /// λ of the rotational sliding surface `ω + λ φ = 0`, 1/s.
    pub lambda_att: f64,
    /// Weight of the translational sliding variable.
    pub w_surface_pos: f64,
    /// Weight of the position error itself (keeps the final approach converging).
    pub w_pos: f64,
    /// Weight of the rotational sliding variable.
    pub w_surface_att: f64,
    /// Weight of the attitude error itself.
    pub w_att: f64,
    /// Weight of each normalized input (the E_t term).
    pub w_input: f64,
    /// Multiplier of the stage weights at the last step.
    pub terminal_scale: f64,
    /// Distance of the "carrot": a goal farther than this is tracked through a point this far
    /// along the line to it, which bounds the commanded approach speed to `λ · carrot`, m.
    pub carrot_m: f64,
    /// The final approach's profile inside `carrot_m`.
    pub approach: Approach,
    /// Inside this distance [`Approach::ConstantDeceleration`] tracks the point
    /// `d·sqrt(carrot_m / approach_linear_m)` along the line instead (continuous at the
    /// boundary): an exponential of rate `λ·sqrt(carrot_m / approach_linear_m)`, 0.55 /s at the
    /// defaults. It bounds the profile's gain, which `sqrt` makes unbounded as d → 0; on the
    /// test plant the MPC's input weight settles the vehicle with or without it (GNC-017's
    /// hold: 0.10 m at most with 0.5 m, 0.02 m with 1e-3 m). m.
    pub approach_linear_m: f64,
    /// Braking look-ahead τ_b of the keep-out constraint, s: the half-space holds for the
    /// position projected τ_b ahead along the velocity, so that approaching at speed s needs a
    /// clearance of τ_b·s. At τ_b = s_max / a_max (1.5 m/s over 0.2 m/s²) the constraint's
    /// boundary can always be held by braking, so the 1 s horizon cannot run into a wall it
    /// saw too late.
    pub brake_horizon_s: f64,
    /// Obstacle slots in the fixed sparsity pattern: the nearest this many obstacles are used.
    pub max_obstacles: usize,
    /// Obstacles whose inflated surface is farther than this are ignored, m.
    pub obstacle_range_m: f64,
    /// Vehicle radius plus safety margin added to every obstacle radius, m.
    pub inflation_m: f64,
    /// Hard or slack-softened keep-out rows.
    pub keep_out: KeepOut,
    /// Solver wall-clock limit per solve, s; Clarabel checks it once per iteration, so the
    /// limit sits well inside the 50 ms cycle.
    pub time_limit_s: f64,
    /// Solver iteration limit.
    pub max_iter: u32,
    /// Iterative refinement of every KKT solve (Clarabel's default: on). Off here: on this
    /// QP the refinement steps (a KKT product and another triangular solve per step, up to 10
    /// per solve, chasing a 1e-13 residual) cost ~40 % of the MPC's time, while the solutions
    /// agree with OSQP's as closely without them and the IPM takes the same iterations
    /// (docs/gnc.md "KKT refinement"; GNC-032 checks both settings against each other).
    pub kkt_refinement: bool,
}

impl Default for MpcConfig {
    fn default() -> Self {
        MpcConfig {
            horizon: 20,
            dt_s: crate::vehicle::DT_S,
            lambda_pos: 0.1,
            lambda_att: 0.3,
            w_surface_pos: 1.0,
            w_pos: 0.01,
            w_surface_att: 1.0,
            w_att: 0.1,
            w_input: 0.01,
            terminal_scale: 5.0,
            carrot_m: 15.0,
            approach: Approach::ConstantDeceleration,
            approach_linear_m: 0.5,
            brake_horizon_s: 7.5,
            max_obstacles: 8,
            obstacle_range_m: 20.0,
            inflation_m: 1.0,
            keep_out: KeepOut::SOFT,
            time_limit_s: 0.02,
            max_iter: 50,
            kkt_refinement: false,
        }
    }
}
