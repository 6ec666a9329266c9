//! The filter's quadratic program with slack, solved by clarabel. The solver is built once for a
//! fixed number of rows and its data (`q`, `A`, `b`) are overwritten every step with
//! clarabel's data-updating API (`update_q`, `update_A`, `update_b`), so a step
//! allocates no new problem structure and never re-factors the sparsity pattern.
//!
//! Decision vector `x = [v, w, s_1 .. s_n]`, one slack `s_i >= 0` per barrier row:
//!
//! ```text
//! minimise   (u - u_nom)' W (u - u_nom) + rho * sum_i s_i
//! subject to a_i . u + s_i >= b_i        (barrier row i, normalised to |a_i| = 1)
//!            s_i >= 0
//!            -v_max <= v <= v_max,  -w_max <= w <= w_max
//! ```
//!
//! The slack penalty is linear (an exact penalty): whenever the rows can be met inside
//! the box and `rho` exceeds every row's Lagrange multiplier, the optimum has `s = 0`
//! and equals that of the hard-constrained QP, so the closed form and clarabel agree.
//! When the rows conflict with the box the QP stays feasible and returns the command of
//! least total violation (ties broken by distance to `u_nom`); without slack there
//! would be no answer at all.
//!
//! Scaling: clarabel sees the cost divided by `max(W)` (the same minimiser) and
//! `rho = min(slack_weight / max(W), RHO_MAX)`, `RHO_MAX = 1e3`. Larger values stall the
//! interior-point method (measured: `rho = 1e6` against `W ~ 10` hit the iteration
//! limit or reported a spurious dual infeasibility). With unit rows a multiplier is at
//! most about `2 |u - u_nom|` in the scaled cost, i.e. below 1e3 for any nominal
//! command within [`NOMINAL_CLAMP`] times the limits (a row nearly
//! parallel to an active box face can exceed it; then a little slack is used and
//! reported as `infeasible`). With the default weights `[10, 1]`, the default `slack_weight = 1e4` is exactly `1e3`.
//!
//! Role: the filter answers from the closed form or the exact solver
//! ([`crate::exact`], Seidel's algorithm) wherever the slack is unused, and asks
//! clarabel only when it is (the rows conflict with the box, or a multiplier exceeds
//! `rho`) or the exact solver's multiplier check is degenerate; with the fast path off
//! ([`crate::SafetyFilter::set_fast_path`]) clarabel answers every constrained step,
//! the cross-check of the tests and benchmarks.
//!
//! Accuracy: an interior-point solution is only near the optimum (measured up to
//! 5e-6 off at tolerance 1e-10), so [`polish`] replaces it by the exact hard optimum
//! when that is no dearer, which makes clarabel agree with the closed form to ~1e-12
//! and also rescues a solve that stopped at the iteration limit.
//!
//! Clarabel form: `min 1/2 x' P x + q' x` s.t. `A x + s = b`, `s` in the non-negative
//! cone, i.e. every row reads `A_r x <= b_r`. Presolve is off and structural zeros are
//! kept (both required for data updates). Equilibration stays on: without it clarabel
//! reports a spurious dual infeasibility once `rho` reaches ~1e6 against `W ~ 10`. The
//! scaling is computed once at build time from representative placeholder rows and
//! re-applied by every update (clarabel's design), so an updated solver agrees with a
//! freshly built one to the solver tolerance rather than bit for bit (tested to 1e-8).
//! `rho` is capped at [`RHO_MAX`]: beyond it clarabel fails (seen at 1e12), and 1e8
//! already exceeds the largest multiplier the config ranges allow (`W <= 1e6`).

#![allow(non_snake_case)]

use crate::barrier::Row;
use crate::exact::ExactQp;
use asmc_cbf::config::MAX_OBSTACLES;
use asmc_cbf::{Command, InputLimits};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT,
    SolverStatus,
};

/// Largest slack weight handed to clarabel, relative to the normalised cost (see the
/// module docs).
pub const RHO_MAX: f64 = 1e3;

/// Most barrier rows a filter holds (one per obstacle).
pub const MAX_ROWS: usize = MAX_OBSTACLES;

/// A nominal command component is clamped to this many times its limit before it
/// enters the cost, so absurd inputs cannot overflow the QP data.
pub const NOMINAL_CLAMP: f64 = 10.0;

/// Exact optimum from clarabel's approximate one (in the spirit of OSQP's `polish`):
/// the hard problem's optimum from the exact solver ([`ExactQp::hard_optimum`],
/// Seidel's algorithm, expected `O(n)`), returned when it is at least as cheap as
/// clarabel's `u_c` in the cost `W` (up to 1e-6 relative: `u_c` may be slightly
/// infeasible and so slightly cheaper; a point that beat the hard optimum by more used
/// slack on purpose, see the module docs). Using the exact optimum rather than the
/// constraints active at `u_c` also rescues a solve that stalled far from the optimum
/// (CI found one where clarabel stopped at the iteration limit 0.16 rad/s away).
/// `None` when the rows conflict with the box (slack is needed) or `u_c` is cheaper.
pub fn polish(
    exact: &ExactQp,
    u_nom: Command,
    u_c: Command,
    rows: &[Row],
    weights: [f64; 2],
) -> Option<Command> {
    let cost = |u: Command| {
        let dv = u.v_mps - u_nom.v_mps;
        let dw = u.w_radps - u_nom.w_radps;
        weights[0] * dv * dv + weights[1] * dw * dw
    };
    let u = exact.hard_optimum(u_nom, rows)?;
    let (c, c_ref) = (cost(u), cost(u_c));
    (c <= c_ref + 1e-6 * (1.0 + c_ref)).then_some(u)
}

/// Result of one QP solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QpSolution {
    /// The command part of the solution, clamped into the box (the interior-point
    /// iterate is inside it up to the solver's tolerance).
    pub u: Command,
    /// Largest row violation of `u`, `max_i max(0, b_i - a_i . u)`, in the rows' units.
    pub max_violation: f64,
    /// clarabel's own `(v, w)`, before polishing and clamping.
    pub raw: Command,
    /// `u` is the polished (exact) optimum, see [`polish`].
    pub polished: bool,
}

/// Why clarabel could not be built ([`CbfQp::new`]).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("building the clarabel solver: {0}")]
pub struct BuildError(pub String);

/// Why a QP solve ([`CbfQp::solve`]) gave no usable answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum QpError {
    #[error("clarabel rejected the data update")]
    Update,
    #[error("clarabel stopped with status {0:?}")]
    Status(SolverStatus),
    #[error("clarabel returned a non-finite solution")]
    NonFinite,
    #[error("expected {expected} rows, got {got}")]
    RowCount { expected: usize, got: usize },
}

/// Why [`CbfQp::solve_fresh`] gave no answer: building or solving.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FreshError {
    #[error(transparent)]
    Build(#[from] BuildError),
    #[error(transparent)]
    Solve(#[from] QpError),
}

/// The clarabel QP for `n` barrier rows, built once, updated each step.
pub struct CbfQp {
    n: usize,
    exact: ExactQp,
    weights: [f64; 2],
    weights_int: [f64; 2],
    slack_weight: f64,
    limits: InputLimits,
    solver: DefaultSolver<f64>,
    q: Vec<f64>,
    A_nz: Vec<f64>,
    b: Vec<f64>,
}

impl CbfQp {
    /// Solver settings used for every instance (and by the tests' fresh solvers).
    pub fn settings() -> DefaultSettings<f64> {
        DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .equilibrate_enable(true)
            .tol_gap_abs(1e-10)
            .tol_gap_rel(1e-10)
            .tol_feas(1e-10)
            .max_iter(100)
            .build()
            .expect("constant clarabel settings are valid")
    }

    /// Build the solver for `n` rows with placeholder data (all rows `0 >= 0`,
    /// `u_nom = 0`). `weights` and `slack_weight` must be positive and finite, the
    /// limits positive; [`crate::SafetyFilter::new`] checks this.
    pub fn new(
        n: usize,
        weights: [f64; 2],
        slack_weight: f64,
        limits: InputLimits,
    ) -> Result<CbfQp, BuildError> {
        // Representative placeholder data (unit rows, a nominal inside the box): the
        // equilibration computed from it is kept for every later update.
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let rows = vec![Row { a: [s, s], b: 0.0 }; n];
        let (weights_int, rho) = Self::internal_cost(weights, slack_weight);
        let (P, q, A, b) =
            Self::problem(n, weights_int, rho, limits, Command::new(1.0, 0.5), &rows);
        let cones = [NonnegativeConeT(2 * n + 4)];
        let solver = DefaultSolver::new(&P, &q, &A, &b, &cones, Self::settings())
            .map_err(|e| BuildError(e.to_string()))?;
        Ok(CbfQp {
            n,
            exact: ExactQp::new(n, weights, slack_weight, limits),
            weights,
            weights_int,
            slack_weight: rho,
            limits,
            solver,
            q,
            A_nz: A.nzval,
            b,
        })
    }

    /// Number of barrier rows this solver was built for.
    pub fn rows(&self) -> usize {
        self.n
    }

    /// The full problem data for `u_nom` and `rows`, as a fresh solver needs it.
    /// Row layout: `[0, n)` barrier rows, `[n, 2n)` slack signs, then `v <= v_max`,
    /// `-v <= v_max`, `w <= w_max`, `-w <= w_max`.
    pub fn problem(
        n: usize,
        weights: [f64; 2],
        slack_weight: f64,
        limits: InputLimits,
        u_nom: Command,
        rows: &[Row],
    ) -> (CscMatrix<f64>, Vec<f64>, CscMatrix<f64>, Vec<f64>) {
        let nx = n + 2;
        let m = 2 * n + 4;
        // P = diag(2 W_v, 2 W_w, 0 ..): only the two command entries are structural.
        let P = CscMatrix::new(
            nx,
            nx,
            [0, 1]
                .into_iter()
                .chain(std::iter::repeat_n(2, n + 1))
                .collect(),
            vec![0, 1],
            vec![2.0 * weights[0], 2.0 * weights[1]],
        );
        let q = Self::q_of(n, weights, slack_weight, u_nom);
        // A by columns. Column v: barrier rows 0..n, then the two v-box rows.
        let mut colptr = Vec::with_capacity(nx + 1);
        let mut rowval = Vec::with_capacity(4 * n + 4);
        colptr.push(0);
        for r in 0..n {
            rowval.push(r);
        }
        rowval.extend([2 * n, 2 * n + 1]);
        colptr.push(rowval.len());
        for r in 0..n {
            rowval.push(r);
        }
        rowval.extend([2 * n + 2, 2 * n + 3]);
        colptr.push(rowval.len());
        for i in 0..n {
            rowval.extend([i, n + i]); // s_i in barrier row i and in its sign row
            colptr.push(rowval.len());
        }
        let mut nz = vec![0.0; rowval.len()];
        Self::fill_A(n, rows, &mut nz);
        let A = CscMatrix::new(m, nx, colptr, rowval, nz);
        let b = Self::b_of(n, limits, rows);
        (P, q, A, b)
    }

    fn q_of(n: usize, weights: [f64; 2], slack_weight: f64, u_nom: Command) -> Vec<f64> {
        let mut q = Vec::with_capacity(n + 2);
        q.push(-2.0 * weights[0] * u_nom.v_mps);
        q.push(-2.0 * weights[1] * u_nom.w_radps);
        q.extend(std::iter::repeat_n(slack_weight, n));
        q
    }

    /// Non-zeros of `A` in the column order of [`problem`](Self::problem).
    fn fill_A(n: usize, rows: &[Row], nz: &mut [f64]) {
        // column v: -a_i[0] (i < n), then +1, -1 (box)
        for (i, r) in rows.iter().enumerate() {
            nz[i] = -r.a[0];
            nz[n + 2 + i] = -r.a[1];
        }
        nz[n] = 1.0;
        nz[n + 1] = -1.0;
        // column w: -a_i[1] (i < n), then +1, -1 (box)
        nz[2 * n + 2] = 1.0;
        nz[2 * n + 3] = -1.0;
        // slack columns: -1 in barrier row i (a.u + s >= b) and -1 in its sign row
        for i in 0..n {
            nz[2 * n + 4 + 2 * i] = -1.0;
            nz[2 * n + 4 + 2 * i + 1] = -1.0;
        }
    }

    fn b_of(n: usize, limits: InputLimits, rows: &[Row]) -> Vec<f64> {
        let mut b = Vec::with_capacity(2 * n + 4);
        b.extend(rows.iter().map(|r| -r.b)); // -a.u - s <= -b
        b.extend(std::iter::repeat_n(0.0, n)); // -s <= 0
        b.extend([
            limits.v_max_mps,
            limits.v_max_mps,
            limits.w_max_radps,
            limits.w_max_radps,
        ]);
        b
    }

    /// Overwrite the data with `u_nom` and `rows` (exactly `n` of them) and solve.
    /// `rows` should be normalised ([`Row::normalized`]) and everything finite.
    pub fn solve(&mut self, u_nom: Command, rows: &[Row]) -> Result<QpSolution, QpError> {
        if rows.len() != self.n {
            return Err(QpError::RowCount {
                expected: self.n,
                got: rows.len(),
            });
        }
        let n = self.n;
        self.q[0] = -2.0 * self.weights_int[0] * u_nom.v_mps;
        self.q[1] = -2.0 * self.weights_int[1] * u_nom.w_radps;
        for (i, r) in rows.iter().enumerate() {
            self.b[i] = -r.b;
        }
        Self::fill_A(n, rows, &mut self.A_nz);
        self.solver
            .update_q(&self.q)
            .and_then(|_| self.solver.update_A(&self.A_nz))
            .and_then(|_| self.solver.update_b(&self.b))
            .map_err(|_| QpError::Update)?;
        self.solver.solve();
        Self::extract(
            &self.solver,
            &self.exact,
            u_nom,
            rows,
            self.weights,
            &self.limits,
        )
    }

    /// The cost clarabel sees: `W / max(W)` and `rho = min(slack_weight / max(W),
    /// RHO_MAX)` (same minimiser as `W`, `slack_weight / max(W)`; see the module docs).
    pub fn internal_cost(weights: [f64; 2], slack_weight: f64) -> ([f64; 2], f64) {
        let m = weights[0].max(weights[1]);
        (
            [weights[0] / m, weights[1] / m],
            (slack_weight / m).min(RHO_MAX),
        )
    }

    fn extract(
        solver: &DefaultSolver<f64>,
        exact: &ExactQp,
        u_nom: Command,
        rows: &[Row],
        weights: [f64; 2],
        limits: &InputLimits,
    ) -> Result<QpSolution, QpError> {
        let status = solver.solution.status;
        let x = &solver.solution.x;
        if !(x[0].is_finite() && x[1].is_finite()) {
            return Err(QpError::NonFinite);
        }
        let raw = Command::new(x[0], x[1]);
        let solved = matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved);
        // A stalled solve (iteration limit, slow progress) still ends near the
        // optimum; polishing can recover it exactly and proves it feasible.
        let stalled = matches!(
            status,
            SolverStatus::MaxIterations | SolverStatus::InsufficientProgress
        );
        if !solved && !stalled {
            return Err(QpError::Status(status));
        }
        let polished = polish(exact, u_nom, raw.saturate(limits), rows, weights);
        if !solved && polished.is_none() {
            return Err(QpError::Status(status));
        }
        let u = polished.unwrap_or(raw).saturate(limits);
        let max_violation = rows
            .iter()
            .map(|r| (-r.residual(u)).max(0.0))
            .fold(0.0, f64::max);
        Ok(QpSolution {
            u,
            max_violation,
            raw,
            polished: polished.is_some(),
        })
    }

    /// Solve the same problem with a solver built from scratch (for tests: the
    /// updated solver must agree with it).
    pub fn solve_fresh(
        weights: [f64; 2],
        slack_weight: f64,
        limits: InputLimits,
        u_nom: Command,
        rows: &[Row],
    ) -> Result<QpSolution, FreshError> {
        let n = rows.len();
        let (weights_int, rho) = Self::internal_cost(weights, slack_weight);
        let (P, q, A, b) = Self::problem(n, weights_int, rho, limits, u_nom, rows);
        let cones = [NonnegativeConeT(2 * n + 4)];
        let mut solver = DefaultSolver::new(&P, &q, &A, &b, &cones, Self::settings())
            .map_err(|e| BuildError(e.to_string()))?;
        solver.solve();
        let exact = ExactQp::new(n, weights, slack_weight, limits);
        Ok(Self::extract(
            &solver, &exact, u_nom, rows, weights, &limits,
        )?)
    }

    /// The slack weight `rho` this solver uses.
    pub fn slack_weight(&self) -> f64 {
        self.slack_weight
    }
}
