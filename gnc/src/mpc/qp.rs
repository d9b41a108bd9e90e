//! The QP in Clarabel's standard form, `min ½ zᵀPz + qᵀz  s.t.  Az + s = b, s ∈ K`, with a
//! sparsity pattern fixed at construction so that every cycle only overwrites values.
//!
//! Variables `z = [x₁ … x_N, u₀ … u_{N−1}, σ]`, where σ (soft keep-out only,
//! [`KeepOut::Soft`]) holds one slack per keep-out row. Rows of `A`, in order:
//! 1. dynamics `xₖ₊₁ − A xₖ − B uₖ = 0` (zero cone; for k = 0 the right side is `A x₀`),
//! 2. input bounds `±u ≤ 1` (non-negative cone),
//! 3. one keep-out half-space per (step, obstacle slot) (non-negative cone) on the position
//!    projected `τ_b` seconds ahead, `nᵀ(pₖ + τ_b vₖ − c) + σₖⱼ ≥ r_inf` (no σ when hard); an
//!    unused slot is the always-true row `0 ≤ 1`, its coefficients structural zeros,
//! 4. soft only: `σ ≥ 0` (non-negative cone).

use super::config::{KeepOut, MpcConfig};
use super::model::{NU, NX};
use clarabel::algebra::CscMatrix;
use nalgebra::{SMatrix, SVector, Vector3};
use serde::{Deserialize, Serialize};

/// The problem data of one solve, in Clarabel's form, for recording and cross-checking.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QpSnapshot {
    /// Number of variables.
    pub n: usize,
    /// Number of constraint rows.
    pub m: usize,
    /// Upper triangle of P, CSC column pointers.
    pub p_colptr: Vec<usize>,
    /// Upper triangle of P, CSC row indices.
    pub p_rowval: Vec<usize>,
    /// Upper triangle of P, CSC values.
    pub p_nzval: Vec<f64>,
    /// Linear cost.
    pub q: Vec<f64>,
    /// A, CSC column pointers.
    pub a_colptr: Vec<usize>,
    /// A, CSC row indices.
    pub a_rowval: Vec<usize>,
    /// A, CSC values.
    pub a_nzval: Vec<f64>,
    /// Right-hand side.
    pub b: Vec<f64>,
    /// Leading rows in the zero cone (equalities).
    pub n_zero: usize,
    /// Following rows in the non-negative cone (`Az ≤ b`).
    pub n_nonneg: usize,
}

/// The QP data and where the per-cycle values live in it.
#[derive(Debug, Clone)]
pub struct Qp {
    pub(super) horizon: usize,
    pub(super) slots: usize,
    /// Slack variables: one per keep-out row when soft, none when hard.
    slacks: usize,
    pub(super) p: CscMatrix<f64>,
    pub(super) q: Vec<f64>,
    pub(super) a: CscMatrix<f64>,
    pub(super) b: Vec<f64>,
    /// For each (step k = 1..N, slot j) row: the `nzval` indices of its coefficients on pₖ
    /// and on vₖ.
    obstacle_nz: Vec<[usize; 6]>,
    brake_s: f64,
    /// Stage weight (the terminal one is `terminal_scale` times it).
    w: SMatrix<f64, NX, NX>,
    terminal_scale: f64,
    a_dyn: SMatrix<f64, NX, NX>,
}

impl Qp {
    /// Column of state entry `j` at step `k` (1..=N).
    fn xi(&self, k: usize, j: usize) -> usize {
        (k - 1) * NX + j
    }
    /// Number of variables.
    pub fn n(&self) -> usize {
        self.horizon * (NX + NU) + self.slacks
    }
    /// Rows of the zero cone.
    pub fn n_zero(&self) -> usize {
        self.horizon * NX
    }
    /// Rows of the non-negative cone.
    pub fn n_nonneg(&self) -> usize {
        self.horizon * 2 * NU + self.horizon * self.slots + self.slacks
    }
    fn obstacle_row(&self, k: usize, j: usize) -> usize {
        self.n_zero() + self.horizon * 2 * NU + (k - 1) * self.slots + j
    }

    /// Builds the fixed pattern for `cfg` and the model `(A, B)`, with a zero initial state,
    /// target at the origin and every obstacle slot unused.
    pub fn new(
        cfg: &MpcConfig,
        a_dyn: &SMatrix<f64, NX, NX>,
        b_dyn: &SMatrix<f64, NX, NU>,
    ) -> Self {
        let n_h = cfg.horizon;
        let slots = cfg.max_obstacles;
        let (slacks, slack_price) = match cfg.keep_out {
            KeepOut::Hard => (0, (0.0, 0.0)),
            KeepOut::Soft { linear, quadratic } => (n_h * slots, (linear, quadratic)),
        };
        let nx_all = n_h * NX;
        // Column of the slack of keep-out row (k = 1..=N, slot j).
        let si = |k: usize, j: usize| n_h * (NX + NU) + (k - 1) * slots + j;
        let ui = |k: usize, j: usize| nx_all + k * NU + j;
        let xi = |k: usize, j: usize| (k - 1) * NX + j;

        // Stage weight: per axis, w_s (v + λp)² + w_p p², the same for (φ, ω).
        let mut w = SMatrix::<f64, NX, NX>::zeros();
        for i in 0..3 {
            let (l, ws, wp) = (cfg.lambda_pos, cfg.w_surface_pos, cfg.w_pos);
            w[(i, i)] = ws * l * l + wp;
            w[(i, 3 + i)] = ws * l;
            w[(3 + i, i)] = ws * l;
            w[(3 + i, 3 + i)] = ws;
            let (l, ws, wp) = (cfg.lambda_att, cfg.w_surface_att, cfg.w_att);
            w[(6 + i, 6 + i)] = ws * l * l + wp;
            w[(6 + i, 9 + i)] = ws * l;
            w[(9 + i, 6 + i)] = ws * l;
            w[(9 + i, 9 + i)] = ws;
        }

        let (mut pi, mut pj, mut pv) = (Vec::new(), Vec::new(), Vec::new());
        for k in 1..=n_h {
            let s = if k == n_h { cfg.terminal_scale } else { 1.0 };
            for r in 0..NX {
                for c in r..NX {
                    if w[(r, c)] != 0.0 {
                        pi.push(xi(k, r));
                        pj.push(xi(k, c));
                        pv.push(2.0 * s * w[(r, c)]);
                    }
                }
            }
        }
        for k in 0..n_h {
            for j in 0..NU {
                pi.push(ui(k, j));
                pj.push(ui(k, j));
                pv.push(2.0 * cfg.w_input);
            }
        }
        for col in n_h * (NX + NU)..n_h * (NX + NU) + slacks {
            pi.push(col);
            pj.push(col);
            pv.push(2.0 * slack_price.1);
        }
        let n = n_h * (NX + NU) + slacks;
        let p = CscMatrix::new_from_triplets(n, n, pi, pj, pv);

        let (mut ai, mut aj, mut av) = (Vec::new(), Vec::new(), Vec::new());
        let mut push = |r: usize, c: usize, v: f64| {
            ai.push(r);
            aj.push(c);
            av.push(v);
        };
        for k in 0..n_h {
            for r in 0..NX {
                let row = k * NX + r;
                push(row, xi(k + 1, r), 1.0);
                if k > 0 {
                    for c in 0..NX {
                        if a_dyn[(r, c)] != 0.0 {
                            push(row, xi(k, c), -a_dyn[(r, c)]);
                        }
                    }
                }
                for c in 0..NU {
                    if b_dyn[(r, c)] != 0.0 {
                        push(row, ui(k, c), -b_dyn[(r, c)]);
                    }
                }
            }
        }
        let n_zero = n_h * NX;
        for k in 0..n_h {
            for j in 0..NU {
                let row = n_zero + 2 * (k * NU + j);
                push(row, ui(k, j), 1.0);
                push(row + 1, ui(k, j), -1.0);
            }
        }
        let obs0 = n_zero + n_h * 2 * NU;
        for k in 1..=n_h {
            for j in 0..slots {
                let row = obs0 + (k - 1) * slots + j;
                for d in 0..6 {
                    // Structural zeros: the pattern must not change when a slot is filled.
                    push(row, xi(k, d), 0.0);
                }
                if slacks > 0 {
                    push(row, si(k, j), -1.0);
                }
            }
        }
        let slack0 = obs0 + n_h * slots;
        if slacks > 0 {
            for k in 1..=n_h {
                for j in 0..slots {
                    push(slack0 + (k - 1) * slots + j, si(k, j), -1.0);
                }
            }
        }
        let m = slack0 + slacks;
        let a = CscMatrix::new_from_triplets(m, n, ai, aj, av);

        let mut b = vec![0.0; m];
        for v in &mut b[n_zero..slack0] {
            *v = 1.0;
        }
        let mut q = vec![0.0; n];
        for v in &mut q[n_h * (NX + NU)..] {
            *v = slack_price.0;
        }
        let mut qp = Qp {
            horizon: n_h,
            slots,
            slacks,
            p,
            q,
            a,
            b,
            obstacle_nz: Vec::new(),
            w,
            terminal_scale: cfg.terminal_scale,
            a_dyn: *a_dyn,
            brake_s: cfg.brake_horizon_s,
        };
        let mut idx = Vec::with_capacity(n_h * slots);
        for k in 1..=n_h {
            for j in 0..slots {
                let row = qp.obstacle_row(k, j);
                idx.push([0, 1, 2, 3, 4, 5].map(|d| qp.nz_index(row, qp.xi(k, d))));
            }
        }
        qp.obstacle_nz = idx;
        qp
    }

    /// Index into `a.nzval` of entry (row, col). Only called for entries pushed above.
    fn nz_index(&self, row: usize, col: usize) -> usize {
        let lo = self.a.colptr[col];
        let hi = self.a.colptr[col + 1];
        match self.a.rowval[lo..hi].binary_search(&row) {
            Ok(off) => lo + off,
            // Invariant: `new` pushes every (row, col) it later asks for.
            Err(_) => unreachable!("entry ({row}, {col}) is part of the fixed pattern"),
        }
    }

    /// Sets the initial state: the right side of the first dynamics block is `A x₀`.
    pub fn set_initial_state(&mut self, x0: &SVector<f64, NX>) {
        let ax0 = self.a_dyn * x0;
        self.b[..NX].copy_from_slice(ax0.as_slice());
    }

    /// Sets the reference `x_ref = [t, 0, 0, 0]` of every step: `q = −2 W x_ref`.
    pub fn set_target(&mut self, t: &Vector3<f64>) {
        let mut x_ref = SVector::<f64, NX>::zeros();
        x_ref.fixed_rows_mut::<3>(0).copy_from(t);
        let g = self.w * x_ref * -2.0;
        for k in 1..=self.horizon {
            let s = if k == self.horizon {
                self.terminal_scale
            } else {
                1.0
            };
            let base = self.xi(k, 0);
            for j in 0..NX {
                self.q[base + j] = s * g[j];
            }
        }
    }

    /// Sets slot `j` at step `k` (1..=N) to `nᵀ(pₖ + τ_b vₖ) ≥ rhs`, i.e. the row
    /// `−nᵀ pₖ − τ_b nᵀ vₖ ≤ −rhs`.
    pub fn set_keep_out(&mut self, k: usize, j: usize, n: &Vector3<f64>, rhs: f64) {
        let row = self.obstacle_row(k, j);
        let idx = self.obstacle_nz[(k - 1) * self.slots + j];
        for d in 0..3 {
            self.a.nzval[idx[d]] = -n[d];
            self.a.nzval[idx[3 + d]] = -self.brake_s * n[d];
        }
        self.b[row] = -rhs;
    }

    /// Frees slot `j` at step `k`: the row becomes `0 ≤ 1`.
    pub fn clear_keep_out(&mut self, k: usize, j: usize) {
        let row = self.obstacle_row(k, j);
        let idx = self.obstacle_nz[(k - 1) * self.slots + j];
        for i in idx {
            self.a.nzval[i] = 0.0;
        }
        self.b[row] = 1.0;
    }

    /// `nzval` indices of every obstacle coefficient, in slot order (for partial updates).
    pub fn obstacle_nz_indices(&self) -> Vec<usize> {
        self.obstacle_nz.iter().flatten().copied().collect()
    }

    /// The current values at [`Qp::obstacle_nz_indices`].
    pub fn obstacle_nz_values(&self, idx: &[usize]) -> Vec<f64> {
        idx.iter().map(|&i| self.a.nzval[i]).collect()
    }

    /// Column of input entry `j` at step `k` (0..N).
    pub fn ui(&self, k: usize, j: usize) -> usize {
        self.horizon * NX + k * NU + j
    }

    /// Column of state entry `j` at step `k` (1..=N).
    pub fn x_col(&self, k: usize, j: usize) -> usize {
        self.xi(k, j)
    }

    /// Columns of the keep-out slacks (empty when the rows are hard).
    pub fn slack_cols(&self) -> std::ops::Range<usize> {
        self.horizon * (NX + NU)..self.n()
    }

    /// A copy of the data as it stands.
    pub fn snapshot(&self) -> QpSnapshot {
        QpSnapshot {
            n: self.n(),
            m: self.b.len(),
            p_colptr: self.p.colptr.clone(),
            p_rowval: self.p.rowval.clone(),
            p_nzval: self.p.nzval.clone(),
            q: self.q.clone(),
            a_colptr: self.a.colptr.clone(),
            a_rowval: self.a.rowval.clone(),
            a_nzval: self.a.nzval.clone(),
            b: self.b.clone(),
            n_zero: self.n_zero(),
            n_nonneg: self.n_nonneg(),
        }
    }
}
