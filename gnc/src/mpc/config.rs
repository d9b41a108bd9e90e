//! Tuning of the MPC.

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
            brake_horizon_s: 7.5,
            max_obstacles: 8,
            obstacle_range_m: 20.0,
            inflation_m: 1.0,
            time_limit_s: 0.02,
            max_iter: 50,
            kkt_refinement: false,
        }
    }
}
