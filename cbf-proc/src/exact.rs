//! The filter's QP solved exactly, in expected `O(n)`, by Seidel's randomized
//! incremental algorithm (R. Seidel, "Small-dimensional linear programming and convex
//! hulls made easy", 1991; here for the quadratic cost, as in Welzl's smallest
//! enclosing circle).
//!
//! The hard problem, `n` barrier rows and the input box:
//!
//! ```text
//! minimise   (u - u_nom)' W_int (u - u_nom)        W_int = W / max(W)
//! subject to a_i . u >= b_i                         (rows, |a_i| = 1)
//!            |v| <= v_max,  |w| <= w_max
//! ```
//!
//! With `z = S (u - u_nom)`, `S = sqrt(W_int)`, the cost is `|z|^2` and every
//! constraint reads `c . z >= d` with `c = S^-1 a`, `d = b - a . u_nom`; `c . z - d` is
//! exactly the constraint's residual `a . u - b` in its own units. The optimum of the
//! box alone is `clip(u_nom)` (the cost separates per component). The rows are then
//! added one by one in a fixed pseudo-random order: if the current optimum meets row
//! `k`, it stays; otherwise the new optimum lies on the line `c_k . z = d_k`, and is
//! the point of that line nearest the origin clamped to the interval that the box and
//! the rows added before `k` leave on it (a one-dimensional problem, `O(k)`). If that
//! interval is empty, the rows and the box have no common point. A row changes the
//! optimum with probability at most `2 / k` over random orders, so the expected work is
//! `O(n)`; the order is a Fisher-Yates shuffle with a fixed seed, built once per row
//! count, so every run (lab or live) computes the same floating-point operations and
//! the same result bit for bit.
//!
//! **Slack.** The filter's problem is the slack problem of `qp.rs` (an exact `L1`
//! penalty `rho * sum_i s_i` on the rows, `rho = min(slack_weight / max(W), RHO_MAX)`),
//! not the hard one. The two have the same optimum exactly when the hard problem is
//! feasible and its optimum has Lagrange multipliers `mu_i <= rho` for every row
//! (`mu` from `2 z = sum_j mu_j c_j` over the active constraints; box faces are hard in
//! both problems, so theirs are unbounded). [`ExactQp::solve`] checks this and answers
//! [`Exact::Optimal`] only then. Otherwise ([`Exact::Infeasible`], [`Exact::UsesSlack`],
//! or [`Exact::Degenerate`] when three or more distinct constraint directions meet at
//! the optimum and the multipliers are not unique) the slack problem's optimum is not
//! the hard one and the filter hands it to clarabel, which solves that problem (with
//! `n + 2` unknowns, one slack per row) as before.

use crate::barrier::Row;
use crate::qp::CbfQp;
use asmc_cbf::{Command, InputLimits};

/// Residual tolerance of a constraint, relative to `1 + |d|` (in the rows' units):
/// the optimum meets every constraint to this.
const FEAS_TOL: f64 = 1e-12;
/// A constraint counts as active at the optimum (for the multiplier check) when its
/// residual is below this, relative to `1 + |d|`.
const ACTIVE_TOL: f64 = 1e-9;
/// Seed of the row order (any fixed value; fixed so that results repeat bit for bit).
const SEED: u64 = 0x5EED_CBF0_0001;

/// What [`ExactQp::solve`] found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Exact {
    /// The optimum of the hard problem, and (multipliers `<= rho`) of the slack problem:
    /// the filter's answer, exact. Within the box, every row met to `1e-12 (1 + |d|)`
    /// (`d = b - a . u_nom`).
    Optimal(Command),
    /// The rows and the box have no common point: slack is needed (clarabel).
    Infeasible,
    /// The hard optimum exists, but a row's multiplier exceeds `rho`, so the slack
    /// problem's optimum trades a little violation for cost (clarabel).
    UsesSlack(Command),
    /// The hard optimum exists, but three or more distinct constraint directions are
    /// active there and the multiplier check was not made (clarabel).
    Degenerate(Command),
}

/// The exact solver for `n` rows: the fixed row order and the cost the multiplier
/// check uses. Built once per filter, nothing allocated per step.
#[derive(Clone, Debug)]
pub struct ExactQp {
    order: Vec<usize>,
    weights: [f64; 2],
    rho: f64,
    limits: InputLimits,
}

/// The same pseudo-random permutation of `0..n` every time (Fisher-Yates driven by
/// splitmix64 with a fixed seed).
pub fn permutation(n: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    let mut state = SEED;
    for i in (1..n).rev() {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut x = state;
        x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        x ^= x >> 31;
        let j = (x % (i as u64 + 1)) as usize;
        order.swap(i, j);
    }
    order
}

/// A constraint `c . z >= d` in the scaled coordinates.
#[derive(Clone, Copy, Debug)]
struct Half {
    c: [f64; 2],
    d: f64,
    /// A box face (hard in the slack problem too), not a barrier row.
    face: bool,
}

impl Half {
    fn residual(&self, z: [f64; 2]) -> f64 {
        self.c[0] * z[0] + self.c[1] * z[1] - self.d
    }
    fn tol(&self, rel: f64) -> f64 {
        rel * (1.0 + self.d.abs())
    }
}

/// The problem in scaled coordinates: `u_nom`, `S^-1` and the constraints.
struct Scaled<'a> {
    u_nom: Command,
    s_inv: [f64; 2],
    rows: &'a [Row],
    faces: [Half; 4],
    limits: InputLimits,
}

impl Scaled<'_> {
    fn new<'a>(
        u_nom: Command,
        rows: &'a [Row],
        weights_int: [f64; 2],
        limits: &InputLimits,
    ) -> Scaled<'a> {
        let s_inv = [1.0 / weights_int[0].sqrt(), 1.0 / weights_int[1].sqrt()];
        let (v, w) = (limits.v_max_mps, limits.w_max_radps);
        let face = |a: [f64; 2], b: f64| Half {
            c: [a[0] * s_inv[0], a[1] * s_inv[1]],
            d: b - (a[0] * u_nom.v_mps + a[1] * u_nom.w_radps),
            face: true,
        };
        Scaled {
            u_nom,
            s_inv,
            rows,
            faces: [
                face([-1.0, 0.0], -v), // v <= v_max
                face([1.0, 0.0], -v),  // v >= -v_max
                face([0.0, -1.0], -w), // w <= w_max
                face([0.0, 1.0], -w),  // w >= -w_max
            ],
            limits: *limits,
        }
    }

    fn row(&self, i: usize) -> Half {
        let r = &self.rows[i];
        Half {
            c: [r.a[0] * self.s_inv[0], r.a[1] * self.s_inv[1]],
            d: r.b - (r.a[0] * self.u_nom.v_mps + r.a[1] * self.u_nom.w_radps),
            face: false,
        }
    }

    fn z_of(&self, u: Command) -> [f64; 2] {
        [
            (u.v_mps - self.u_nom.v_mps) / self.s_inv[0],
            (u.w_radps - self.u_nom.w_radps) / self.s_inv[1],
        ]
    }

    fn u_of(&self, z: [f64; 2]) -> Command {
        Command::new(
            self.u_nom.v_mps + self.s_inv[0] * z[0],
            self.u_nom.w_radps + self.s_inv[1] * z[1],
        )
    }
}

/// The point of the line `h.c . z = h.d` nearest the origin, within the constraints
/// `earlier`; `None` when none of the line meets them all.
fn on_line(h: &Half, earlier: impl Iterator<Item = Half>) -> Option<[f64; 2]> {
    let cc = h.c[0] * h.c[0] + h.c[1] * h.c[1];
    let n = cc.sqrt();
    if n.is_nan() || n <= 1e-12 {
        return None; // `0 >= d` with `d > 0`: the row alone is unsatisfiable
    }
    let p0 = [h.c[0] * h.d / cc, h.c[1] * h.d / cc];
    let dir = [-h.c[1] / n, h.c[0] / n];
    // t in [lo, hi]; k_lo, k_hi: the slopes that set them (to measure a conflict)
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    let (mut k_lo, mut k_hi) = (0.0f64, 0.0f64);
    for g in earlier {
        let k = g.c[0] * dir[0] + g.c[1] * dir[1];
        let r = g.d - (g.c[0] * p0[0] + g.c[1] * p0[1]);
        let gn = g.c[0].hypot(g.c[1]);
        if k.abs() <= 1e-12 * gn {
            // parallel to the line: met everywhere on it or nowhere
            if r > g.tol(FEAS_TOL) {
                return None;
            }
        } else if k > 0.0 {
            if r / k > lo {
                lo = r / k;
                k_lo = k;
            }
        } else if r / k < hi {
            hi = r / k;
            k_hi = k;
        }
    }
    let t = if lo <= hi {
        0.0f64.clamp(lo, hi)
    } else {
        // An empty interval by rounding only (the two bounds violated by at most the
        // tolerance at its midpoint) still counts as a point.
        let mid = 0.5 * (lo + hi);
        let miss = 0.5 * (lo - hi) * k_lo.abs().max(k_hi.abs());
        if miss > FEAS_TOL * (1.0 + h.d.abs()) {
            return None;
        }
        mid
    };
    Some([p0[0] + t * dir[0], p0[1] + t * dir[1]])
}

/// Seidel's algorithm on `p` with the rows taken in `order`: the hard optimum in
/// scaled coordinates, `None` when the rows and the box have no common point.
fn seidel(p: &Scaled, order: &[usize]) -> Option<[f64; 2]> {
    // the box-only optimum: clip(u_nom), the cost separates per component
    let mut z = p.z_of(p.u_nom.saturate(&p.limits));
    for (k, &i) in order.iter().enumerate() {
        let h = p.row(i);
        if h.residual(z) >= -h.tol(FEAS_TOL) {
            continue;
        }
        let earlier = p
            .faces
            .iter()
            .copied()
            .chain(order[..k].iter().map(|&j| p.row(j)));
        z = on_line(&h, earlier)?;
    }
    Some(z)
}

/// Multipliers of the hard optimum `z` against `rho`: `Some(true)` when every row's is
/// at most `rho` (the slack problem has the same optimum), `Some(false)` when one
/// exceeds it, `None` when the active directions do not determine them.
fn multipliers_within(p: &Scaled, z: [f64; 2], rho: f64) -> Option<bool> {
    if z[0] == 0.0 && z[1] == 0.0 {
        return Some(true); // u_nom itself: nothing active
    }
    // Active constraints grouped by direction: (unit direction, bound on the summed
    // multiplier `Lambda = sum_j mu_j |c_j|` along it).
    let mut groups: [([f64; 2], f64); 2] = [([0.0; 2], 0.0); 2];
    let mut ng = 0;
    let active = p
        .faces
        .iter()
        .copied()
        .chain((0..p.rows.len()).map(|i| p.row(i)))
        .filter(|h| h.residual(z).abs() <= h.tol(ACTIVE_TOL));
    for h in active {
        let n = h.c[0].hypot(h.c[1]);
        if n.is_nan() || n <= 1e-12 {
            return None;
        }
        let g = [h.c[0] / n, h.c[1] / n];
        // mu_j <= rho for rows, unbounded for box faces
        let bound = if h.face { f64::INFINITY } else { rho * n };
        let same = groups[..ng].iter().position(|(e, _)| {
            (e[0] * g[1] - e[1] * g[0]).abs() <= 1e-12 && e[0] * g[0] + e[1] * g[1] > 0.0
        });
        match same {
            Some(j) => groups[j].1 += bound,
            None if ng < 2 => {
                groups[ng] = (g, bound);
                ng += 1;
            }
            None => return None,
        }
    }
    let rhs = [2.0 * z[0], 2.0 * z[1]];
    let within = |lambda: f64, bound: f64| lambda <= bound * (1.0 + 1e-9);
    match ng {
        1 => {
            let (g, bound) = groups[0];
            Some(within(g[0] * rhs[0] + g[1] * rhs[1], bound))
        }
        2 => {
            let [(g1, b1), (g2, b2)] = groups;
            let det = g1[0] * g2[1] - g1[1] * g2[0];
            if det.abs() <= 1e-9 {
                return None;
            }
            let l1 = (rhs[0] * g2[1] - rhs[1] * g2[0]) / det;
            let l2 = (g1[0] * rhs[1] - g1[1] * rhs[0]) / det;
            Some(within(l1, b1) && within(l2, b2))
        }
        _ => None,
    }
}

impl ExactQp {
    /// The solver for `n` rows with the filter's cost: weights and slack weight as
    /// [`CbfQp::new`] takes them (scaled the same way, [`CbfQp::internal_cost`]).
    pub fn new(n: usize, weights: [f64; 2], slack_weight: f64, limits: InputLimits) -> ExactQp {
        let (w, rho) = CbfQp::internal_cost(weights, slack_weight);
        ExactQp {
            order: permutation(n),
            weights: w,
            rho,
            limits,
        }
    }

    /// Number of rows this solver was built for.
    pub fn rows(&self) -> usize {
        self.order.len()
    }

    /// The optimum of the hard problem (rows and box), exact; `None` when the rows and
    /// the box have no common point. `rows` should be finite and normalised, and
    /// [`rows`](Self::rows) of them (another count is solved too, with a row order
    /// built for it on the spot).
    pub fn hard_optimum(&self, u_nom: Command, rows: &[Row]) -> Option<Command> {
        let p = Scaled::new(u_nom, rows, self.weights, &self.limits);
        self.seidel(&p).map(|z| p.u_of(z).saturate(&self.limits))
    }

    fn seidel(&self, p: &Scaled) -> Option<[f64; 2]> {
        if p.rows.len() == self.order.len() {
            seidel(p, &self.order)
        } else {
            seidel(p, &permutation(p.rows.len()))
        }
    }

    /// The filter's (slack) problem where it equals the hard one, see [`Exact`].
    /// `rows` as for [`hard_optimum`](Self::hard_optimum).
    pub fn solve(&self, u_nom: Command, rows: &[Row]) -> Exact {
        let p = Scaled::new(u_nom, rows, self.weights, &self.limits);
        let Some(z) = self.seidel(&p) else {
            return Exact::Infeasible;
        };
        let u = p.u_of(z).saturate(&self.limits);
        match multipliers_within(&p, z, self.rho) {
            Some(true) => Exact::Optimal(u),
            Some(false) => Exact::UsesSlack(u),
            None => Exact::Degenerate(u),
        }
    }
}
