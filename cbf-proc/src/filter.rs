//! The safety filter: `u* = argmin (u - u_nom)' W (u - u_nom)` subject to one barrier
//! row per obstacle and the input box (eq. 73 / 77 with a weighted cost), tried in
//! order of cost:
//!
//! 1. **Unconstrained**: `clip(u_nom)` already satisfies every row. With a diagonal `W`
//!    the box-only problem separates per component, so this is the optimum.
//! 2. **ClosedForm**: some row `i` is violated; the W-metric projection of `u_nom` onto
//!    its half-plane ([`crate::barrier::project`]) lies in the box and satisfies every
//!    other row. It is the optimum of a relaxation (row `i` only) and feasible for the
//!    full problem, hence the full problem's unique optimum. Every violated row is
//!    tried (at most [`MAX_OBSTACLES`]).
//! 3. **Qp**: the QP with one slack per row (see `qp.rs`), so it is always feasible.
//!    The exact solver ([`crate::exact`], Seidel's algorithm, expected `O(n)`) answers
//!    it wherever the slack is unused (the rows can be met in the box and every row's
//!    multiplier is at most `rho`); clarabel answers the rest (slack used, or a
//!    degenerate multiplier check). `infeasible` is set when the returned command
//!    still violates a row by more than [`VIOLATION_TOL`] (the barrier cannot be met
//!    inside the box).
//! 4. **Fallback**: the pose, the rows or clarabel gave nothing usable: brake,
//!    `u = 0`, `infeasible = true` (clarabel's error kind in
//!    [`FilterOutput::solver_error`]). Braking is always safe for the look-ahead barrier:
//!    its row at `u = 0` reads `0 >= -alpha h_l`, met whenever `h_l >= 0` (and a robot
//!    that stands still does not approach anything).
//!
//! Non-finite input never propagates: a NaN component of `u_nom` counts as 0, an
//! infinite one (or one beyond [`NOMINAL_CLAMP`] times its limit) as that bound; a
//! non-finite pose gives the Fallback with `h = 0`.
//!
//! The paper's formulation ([`CbfFormulation::Paper`]) is nonconvex (`barrier.rs`).
//! It is solved locally from `u_nom`: linearise every `g_i` at the current command,
//! solve the convex problem above (closed form, exact solver or clarabel), repeat up to
//! [`PAPER_ITERATIONS`] times or until the command moves less than 1e-9, then verify
//! `g_i(u) >= 0` for every obstacle at the result. If the check fails and braking
//! meets every condition (`g_i(0) = alpha^2 h_i > 0`), the filter brakes (Fallback,
//! `infeasible = true`); otherwise it keeps the last iterate with `infeasible = true`.

use crate::barrier::{self, PaperBarrier, Row};
use crate::exact::{Exact, ExactQp};
use crate::qp::{BuildError, CbfQp, QpError};
pub use crate::qp::{MAX_ROWS, NOMINAL_CLAMP};
use asmc_cbf::config::{CbfConfig, CbfFormulation, MAX_OBSTACLES};
use asmc_cbf::{Command, InputLimits, Obstacle, Pose, Scenario};

/// Largest row violation (in units of the normalised row, i.e. of command, m/s or
/// rad/s) still counted as meeting it.
pub const VIOLATION_TOL: f64 = 1e-6;

/// Linearise-and-solve rounds for [`CbfFormulation::Paper`].
pub const PAPER_ITERATIONS: usize = 8;

/// Which step of the filter produced the command: the log's own enum, so the
/// filter, the lab and the live logger share one definition.
pub use asmc_cbf::log::FilterPath;

/// One filter step's result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterOutput {
    /// Safe command, finite, within limits.
    pub u: Command,
    /// Barrier value per obstacle, m^2: `h_l` for the look-ahead formulation, the
    /// paper's `h` (eq. 78) for the paper's; 0 beyond `n_obstacles` and for a
    /// non-finite pose.
    pub h: [f64; MAX_OBSTACLES],
    pub n_obstacles: usize,
    /// `u` differs from `u_nom` by more than 1e-9 in a component (clipping counts).
    pub active: bool,
    /// The barrier could not be met within the box: slack was used (a row is violated
    /// by more than [`VIOLATION_TOL`]) or the Fallback was taken.
    pub infeasible: bool,
    pub path: FilterPath,
    /// Why clarabel gave nothing usable, when it did not (then `path` is `Fallback`).
    pub solver_error: Option<QpError>,
}

/// Why a filter could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    #[error("cbf filter: {count} obstacles given, at most {max} are supported")]
    TooManyObstacles { count: usize, max: usize },
    #[error("cbf filter: {field} must be in {range}, got {value}")]
    Parameter {
        field: &'static str,
        range: &'static str,
        value: f64,
    },
    #[error("cbf filter: obstacles[{index}] {what}: centre ({x}, {y}), radius {r}")]
    Obstacle {
        index: usize,
        what: &'static str,
        x: f64,
        y: f64,
        r: f64,
    },
    #[error("cbf filter: {0}")]
    Solver(#[from] BuildError),
}

/// The safety filter of eq. 73/77. Plain struct, no I/O; see the module docs.
pub struct SafetyFilter {
    cfg: CbfConfig,
    obstacles: Vec<Obstacle>,
    limits: InputLimits,
    qp: Option<CbfQp>,
    exact: ExactQp,
    fast_path: bool,
    solver_error: Option<QpError>,
    rows: Vec<Row>,
    paper: Vec<PaperBarrier>,
}

fn check(
    field: &'static str,
    value: f64,
    ok: bool,
    range: &'static str,
) -> Result<(), FilterError> {
    if ok {
        Ok(())
    } else {
        Err(FilterError::Parameter {
            field,
            range,
            value,
        })
    }
}

impl SafetyFilter {
    /// The filter for a validated scenario (`s.cbf`, `s.obstacles`, `s.limits`).
    pub fn from_scenario(s: &Scenario) -> Result<Self, FilterError> {
        Self::new(&s.cbf, &s.obstacles, s.limits)
    }

    /// Check the parameters (ranges as in `asmc_cbf::config`) and build the clarabel
    /// solver once for `obstacles.len()` rows.
    pub fn new(
        cfg: &CbfConfig,
        obstacles: &[Obstacle],
        limits: InputLimits,
    ) -> Result<Self, FilterError> {
        if obstacles.len() > MAX_OBSTACLES {
            return Err(FilterError::TooManyObstacles {
                count: obstacles.len(),
                max: MAX_OBSTACLES,
            });
        }
        let a = cfg.alpha;
        check("cbf.alpha", a, a > 0.0 && a <= 1000.0, "(0, 1000]")?;
        let l = cfg.lookahead_m;
        check("cbf.lookahead_m", l, l > 0.0 && l <= 5.0, "(0, 5]")?;
        let m = cfg.margin_m;
        check("cbf.margin_m", m, (0.0..=5.0).contains(&m), "[0, 5]")?;
        let [wv, ww] = cfg.weights;
        check("cbf.weights[0]", wv, wv > 0.0 && wv <= 1e6, "(0, 1e6]")?;
        check("cbf.weights[1]", ww, ww > 0.0 && ww <= 1e6, "(0, 1e6]")?;
        let rho = cfg.slack_weight;
        check(
            "cbf.slack_weight",
            rho,
            (1.0..=1e12).contains(&rho),
            "[1, 1e12]",
        )?;
        if let Some((field, value)) = limits.out_of_range() {
            check(field, value, false, InputLimits::RANGE)?;
        }
        for (index, o) in obstacles.iter().enumerate() {
            let what = if !(o.center_x_m.is_finite() && o.center_y_m.is_finite()) {
                Some("centre must be finite")
            } else if !(o.radius_m > 0.0 && o.radius_m <= 1000.0) {
                Some("radius must be in (0, 1000]")
            } else {
                None
            };
            if let Some(what) = what {
                return Err(FilterError::Obstacle {
                    index,
                    what,
                    x: o.center_x_m,
                    y: o.center_y_m,
                    r: o.radius_m,
                });
            }
        }
        let n = obstacles.len();
        let qp = if n > 0 {
            Some(CbfQp::new(n, cfg.weights, rho, limits)?)
        } else {
            None
        };
        Ok(SafetyFilter {
            cfg: cfg.clone(),
            obstacles: obstacles.to_vec(),
            limits,
            qp,
            exact: ExactQp::new(n, cfg.weights, rho, limits),
            fast_path: true,
            solver_error: None,
            rows: vec![Row::default(); n],
            paper: Vec::with_capacity(n),
        })
    }

    /// `false`: skip the closed form and the exact solver and send every constrained
    /// step to clarabel (the cross-check of tests and benchmarks). Default `true`.
    pub fn set_fast_path(&mut self, enabled: bool) {
        self.fast_path = enabled;
    }

    pub fn config(&self) -> &CbfConfig {
        &self.cfg
    }

    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    pub fn limits(&self) -> InputLimits {
        self.limits
    }

    /// One filter step. Never panics; the command is always finite and within limits.
    pub fn filter(&mut self, pose: &Pose, u_nom: Command) -> FilterOutput {
        let n = self.obstacles.len();
        let mut out = FilterOutput {
            u: Command::ZERO,
            h: [0.0; MAX_OBSTACLES],
            n_obstacles: n,
            active: false,
            infeasible: true,
            path: FilterPath::Fallback,
            solver_error: None,
        };
        self.solver_error = None;
        let target = self.nominal_target(u_nom);
        if !pose.is_finite() {
            out.active = differs(out.u, u_nom);
            return out;
        }
        // Barrier values (and, for the look-ahead formulation, the rows).
        let mut finite = true;
        self.paper.clear();
        for (i, o) in self.obstacles.iter().enumerate() {
            match self.cfg.formulation {
                CbfFormulation::Lookahead => {
                    let (h, row) = barrier::lookahead(
                        pose,
                        o,
                        self.cfg.alpha,
                        self.cfg.lookahead_m,
                        self.cfg.margin_m,
                    );
                    finite &= h.is_finite() && row.is_finite();
                    out.h[i] = h;
                    self.rows[i] = row.normalized();
                }
                CbfFormulation::Paper => {
                    let b = barrier::paper(pose, o, self.cfg.alpha);
                    finite &= b.h.is_finite() && b.dpar_m.is_finite();
                    out.h[i] = b.h;
                    self.paper.push(b);
                }
            }
        }
        if !finite {
            out.h = [0.0; MAX_OBSTACLES];
            out.active = differs(out.u, u_nom);
            return out;
        }
        if !self.cfg.enabled {
            out.u = target.saturate(&self.limits);
            out.infeasible = false;
            out.path = FilterPath::Disabled;
            out.active = differs(out.u, u_nom);
            return out;
        }
        let (u, path, infeasible) = match self.cfg.formulation {
            CbfFormulation::Lookahead => self.solve_rows(target),
            CbfFormulation::Paper => self.solve_paper(target),
        };
        // Belt and braces: whatever happened above, never emit a non-finite command.
        let (u, path, infeasible) = if u.is_finite() && u.within(&self.limits) {
            (u, path, infeasible)
        } else {
            (Command::ZERO, FilterPath::Fallback, true)
        };
        out.u = u;
        out.path = path;
        out.infeasible = infeasible;
        out.solver_error = self.solver_error;
        out.active = differs(u, u_nom);
        out
    }

    /// `u_nom` as it enters the cost: NaN -> 0, clamped to `NOMINAL_CLAMP` x limits.
    fn nominal_target(&self, u: Command) -> Command {
        let c = |x: f64, m: f64| {
            if x.is_nan() {
                0.0
            } else {
                x.clamp(-NOMINAL_CLAMP * m, NOMINAL_CLAMP * m)
            }
        };
        Command::new(
            c(u.v_mps, self.limits.v_max_mps),
            c(u.w_radps, self.limits.w_max_radps),
        )
    }

    /// Steps 1-4 of the module docs for the rows in `self.rows`.
    fn solve_rows(&mut self, target: Command) -> (Command, FilterPath, bool) {
        let lim = self.limits;
        let u0 = target.saturate(&lim);
        if self.rows.iter().all(|r| r.residual(u0) >= 0.0) {
            return (u0, FilterPath::Unconstrained, false);
        }
        if self.fast_path {
            if let Some(u) = closed_form(target, &self.rows, self.cfg.weights, &lim) {
                return (u, FilterPath::ClosedForm, false);
            }
            // Exact where the slack problem equals the hard one; else clarabel.
            if let Exact::Optimal(u) = self.exact.solve(target, &self.rows) {
                return (u, FilterPath::Qp, false);
            }
        }
        let Some(qp) = self.qp.as_mut() else {
            // Unreachable with rows present (the solver exists iff n > 0); brake anyway.
            return (Command::ZERO, FilterPath::Fallback, true);
        };
        match qp.solve(target, &self.rows) {
            Ok(sol) => (sol.u, FilterPath::Qp, sol.max_violation > VIOLATION_TOL),
            Err(e) => {
                self.solver_error = Some(e);
                (Command::ZERO, FilterPath::Fallback, true)
            }
        }
    }

    /// The paper's eq. 77 condition, solved locally (module docs).
    fn solve_paper(&mut self, target: Command) -> (Command, FilterPath, bool) {
        let lim = self.limits;
        let mut u = target.saturate(&lim);
        let met = |p: &[PaperBarrier], u: Command| {
            p.iter().all(|b| {
                let g = b.g(u);
                let scale = b.grad(u)[0].hypot(b.grad(u)[1]).max(1.0);
                g >= -VIOLATION_TOL * scale
            })
        };
        if met(&self.paper, u) {
            return (u, FilterPath::Unconstrained, false);
        }
        let mut path = FilterPath::ClosedForm;
        for _ in 0..PAPER_ITERATIONS {
            for (row, b) in self.rows.iter_mut().zip(&self.paper) {
                *row = b.linearized(u).normalized();
            }
            let (next, p, _) = self.solve_rows(target);
            match p {
                FilterPath::Fallback => break,
                FilterPath::Qp => path = FilterPath::Qp,
                _ => {}
            }
            let step = (next.v_mps - u.v_mps)
                .abs()
                .max((next.w_radps - u.w_radps).abs());
            u = next;
            if step < 1e-9 {
                break;
            }
        }
        if met(&self.paper, u) {
            return (u, path, false);
        }
        if self.paper.iter().all(|b| b.h > 0.0) {
            (Command::ZERO, FilterPath::Fallback, true)
        } else {
            (u, path, true)
        }
    }
}

/// Step 2 of the module docs: the W-metric projection of `target` onto one violated
/// row that lands in the box and meets every other row, if there is one. `rows` should
/// be normalised. `None` when no single row does it (then the QP decides).
pub fn closed_form(
    target: Command,
    rows: &[Row],
    weights: [f64; 2],
    limits: &InputLimits,
) -> Option<Command> {
    let u0 = target.saturate(limits);
    for (i, r) in rows.iter().enumerate() {
        if r.residual(target) >= 0.0 && r.residual(u0) >= 0.0 {
            continue; // not violated: projecting onto it cannot help
        }
        let x = barrier::project(target, r, weights);
        if !(x.is_finite() && x.within(limits)) {
            continue;
        }
        let others_met = rows
            .iter()
            .enumerate()
            .all(|(j, rj)| j == i || rj.residual(x) >= -1e-12);
        if others_met {
            return Some(x);
        }
    }
    None
}

fn differs(u: Command, u_nom: Command) -> bool {
    !((u.v_mps - u_nom.v_mps).abs() <= 1e-9 && (u.w_radps - u_nom.w_radps).abs() <= 1e-9)
}
