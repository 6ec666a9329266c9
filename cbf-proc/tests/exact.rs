//! The exact solver (Seidel's algorithm, `exact.rs`) against two independent answers:
//! the brute-force enumeration of every candidate optimum (test-local, `O(n^2)`: the
//! unconstrained point, each line's projection, each pair's intersection) for the hard
//! problem, and clarabel for the filter's slack problem.

mod common;

use asmc_cbf::config::{CbfConfig, MAX_OBSTACLES};
use asmc_cbf::{Command, InputLimits, Obstacle, Pose};
use cbf_proc::barrier::{self, Row};
use cbf_proc::exact::permutation;
use cbf_proc::{CbfQp, Exact, ExactQp, FilterPath, SafetyFilter};
use common::LIM;
use proptest::prelude::*;

/// The row `a . u >= b`.
fn row(a: [f64; 2], b: f64) -> Row {
    Row { a, b }
}

fn close(a: Command, b: Command, tol: f64) -> bool {
    (a.v_mps - b.v_mps).abs() <= tol && (a.w_radps - b.w_radps).abs() <= tol
}

fn cost(u: Command, u_nom: Command, w: [f64; 2]) -> f64 {
    let (dv, dw) = (u.v_mps - u_nom.v_mps, u.w_radps - u_nom.w_radps);
    w[0] * dv * dv + w[1] * dw * dw
}

fn box_rows(l: &InputLimits) -> [Row; 4] {
    [
        row([-1.0, 0.0], -l.v_max_mps),   // v <= v_max
        row([1.0, 0.0], -l.v_max_mps),    // v >= -v_max
        row([0.0, -1.0], -l.w_max_radps), // w <= w_max
        row([0.0, 1.0], -l.w_max_radps),  // w >= -w_max
    ]
}

fn max_violation(u: Command, rows: &[Row]) -> f64 {
    rows.iter()
        .chain(box_rows(&LIM).iter())
        .map(|r| -r.residual(u))
        .fold(0.0, f64::max)
}

/// The hard optimum by enumeration: every candidate that meets all constraints within
/// `tol`, the cheapest.
fn brute_force(u_nom: Command, rows: &[Row], w: [f64; 2], tol: f64) -> Option<Command> {
    let lines: Vec<Row> = rows.iter().chain(box_rows(&LIM).iter()).copied().collect();
    let mut cands = vec![u_nom];
    for (i, r) in lines.iter().enumerate() {
        let wa = [r.a[0] / w[0], r.a[1] / w[1]];
        let awa = r.a[0] * wa[0] + r.a[1] * wa[1];
        if awa > 0.0 {
            let l = -r.residual(u_nom) / awa;
            cands.push(Command::new(
                u_nom.v_mps + l * wa[0],
                u_nom.w_radps + l * wa[1],
            ));
        }
        for s in &lines[i + 1..] {
            let det = r.a[0] * s.a[1] - r.a[1] * s.a[0];
            if det.abs() > 1e-9 {
                cands.push(Command::new(
                    (r.b * s.a[1] - r.a[1] * s.b) / det,
                    (r.a[0] * s.b - r.b * s.a[0]) / det,
                ));
            }
        }
    }
    cands
        .into_iter()
        .filter(|&u| u.is_finite() && max_violation(u, rows) <= tol)
        .min_by(|&a, &b| cost(a, u_nom, w).total_cmp(&cost(b, u_nom, w)))
}

fn arb_rows(max: usize) -> impl Strategy<Value = Vec<Row>> {
    proptest::collection::vec((0.0..std::f64::consts::TAU, -4.0..1.5f64), 1..=max).prop_map(|v| {
        v.into_iter()
            .map(|(t, b)| row([t.cos(), t.sin()], b))
            .collect()
    })
}

fn arb_weights() -> impl Strategy<Value = [f64; 2]> {
    (-2.0..3.0f64).prop_map(|e| [10f64.powf(e), 1.0])
}

fn arb_nominal() -> impl Strategy<Value = Command> {
    (-10.0..10.0f64, -6.0..6.0f64).prop_map(|(v, w)| Command::new(v, w))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    /// Seidel's optimum is the enumeration's: same feasibility, same point.
    #[test]
    fn seidel_equals_brute_force(
        rows in arb_rows(12),
        w in arb_weights(),
        u_nom in arb_nominal(),
    ) {
        let ex = ExactQp::new(rows.len(), w, 1e4, LIM);
        match ex.hard_optimum(u_nom, &rows) {
            Some(u) => {
                prop_assert!(u.within(&LIM));
                prop_assert!(max_violation(u, &rows) <= 1e-11, "{:?} {}", u, max_violation(u, &rows));
                let b = brute_force(u_nom, &rows, w, 1e-9).expect("enumeration finds it too");
                let (cu, cb) = (cost(u, u_nom, w), cost(b, u_nom, w));
                prop_assert!(cu <= cb + 1e-9 * (1.0 + cb), "seidel {:?} {} brute {:?} {}", u, cu, b, cb);
                prop_assert!(close(u, b, 1e-6), "seidel {:?} brute {:?}", u, b);
            }
            None => {
                let b = brute_force(u_nom, &rows, w, 1e-13);
                prop_assert!(b.is_none(), "seidel: infeasible, brute: {:?}", b);
            }
        }
    }

    /// The filter's slack problem: where the exact solver answers, clarabel agrees
    /// within 1e-6; where it defers, clarabel's answer really is not the hard optimum.
    #[test]
    fn exact_equals_clarabel(
        rows in arb_rows(10),
        w in arb_weights(),
        slack in (0.0..6.0f64).prop_map(|e| 10f64.powf(e)),
        u_nom in arb_nominal(),
    ) {
        let ex = ExactQp::new(rows.len(), w, slack, LIM);
        let q = CbfQp::solve_fresh(w, slack, LIM, u_nom, &rows).unwrap();
        match ex.solve(u_nom, &rows) {
            Exact::Optimal(u) if !(close(u, q.u, 1e-6) && q.max_violation < 1e-6) => {
                // A multiplier within ~1e-4 of rho (found by proptest: weights [9.67, 1],
                // slack weight 4.25): clarabel's interior point stops off the optimum by
                // its tolerance, using a little slack. The exact answer must still be the
                // optimum of the slack problem: no dearer than clarabel's, and near it.
                let rho = (slack / w[0].max(w[1])).min(1e3) * w[0].max(w[1]);
                let total = |x: Command| {
                    cost(x, u_nom, w)
                        + rho * rows.iter().map(|r| (-r.residual(x)).max(0.0)).sum::<f64>()
                };
                prop_assert!(total(u) <= total(q.u) * (1.0 + 1e-6) + 1e-12, "exact {:?} clarabel {:?}", u, q);
                prop_assert!(close(u, q.u, 1e-4) && q.max_violation < 1e-4, "exact {:?} clarabel {:?}", u, q);
            }
            Exact::Optimal(_) => {}
            Exact::Infeasible => {
                prop_assert!(!q.polished);
                prop_assert!(q.max_violation > 0.0, "{:?}", q);
            }
            Exact::UsesSlack(u) => {
                // clarabel's optimum is cheaper in W than the hard one, using slack,
                // unless it is cheaper by no more than the polish's 1e-6 relative
                // tolerance: then the polish returns the hard optimum itself (found by
                // proptest: weights [874, 1], slack weight 3.8, a gain of 3.1e-7 relative).
                let (hard, raw) = (cost(u, u_nom, w), cost(q.raw, u_nom, w));
                if q.polished {
                    prop_assert!(close(q.u, u, 1e-9), "{:?} hard {:?}", q, u);
                    prop_assert!(raw >= hard * (1.0 - 1e-6), "{:?} hard {:?}", q, u);
                } else {
                    prop_assert!(cost(q.u, u_nom, w) < hard, "{:?} hard {:?}", q, u);
                    prop_assert!(q.max_violation > 0.0);
                }
            }
            Exact::Degenerate(u) => {
                prop_assert!(u.within(&LIM) && max_violation(u, &rows) <= 1e-11);
            }
        }
    }
}

#[test]
fn a_row_count_other_than_the_built_one_is_solved_too() {
    let rows = [row([1.0, 0.0], 1.0), row([0.0, 1.0], 0.5)];
    let ex = ExactQp::new(5, [10.0, 1.0], 1e4, LIM);
    assert_eq!(
        ex.solve(Command::new(0.0, 0.0), &rows),
        Exact::Optimal(Command::new(1.0, 0.5))
    );
}

#[test]
fn the_row_order_is_a_fixed_permutation() {
    for n in [0, 1, 2, 5, 16, 64, 200] {
        let p = permutation(n);
        let mut s = p.clone();
        s.sort_unstable();
        assert_eq!(s, (0..n).collect::<Vec<_>>());
        assert_eq!(p, permutation(n), "n = {n}");
    }
    // shuffled, not the identity
    assert_ne!(permutation(64), (0..64).collect::<Vec<_>>());
}

#[test]
fn infeasible_rows_are_reported_and_a_unit_gradient_conflict_found() {
    // v >= 4 cannot be met inside |v| <= 3.5
    let rows = [row([1.0, 0.0], 4.0)];
    let ex = ExactQp::new(1, [10.0, 1.0], 1e4, LIM);
    assert_eq!(ex.solve(Command::new(0.0, 0.0), &rows), Exact::Infeasible);
    // two rows that exclude each other: v >= 1 and v <= 0.5
    let rows = [row([1.0, 0.0], 1.0), row([-1.0, 0.0], -0.5)];
    let ex = ExactQp::new(2, [10.0, 1.0], 1e4, LIM);
    assert_eq!(ex.solve(Command::new(0.0, 0.0), &rows), Exact::Infeasible);
    // and a point where both are met: v = 1 exactly
    let rows = [row([1.0, 0.0], 1.0), row([-1.0, 0.0], -1.0)];
    match ex.solve(Command::new(0.0, 0.3), &rows) {
        Exact::Optimal(u) | Exact::Degenerate(u) => {
            assert!(close(u, Command::new(1.0, 0.3), 1e-12), "{u:?}")
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_multiplier_above_rho_defers_to_clarabel() {
    // One row v >= 3 from u_nom = 0 with W = [1e6, 1]: the scaled cost is
    // [1, 1e-6], the multiplier 2 * 3 = 6 against rho = 1e4 / 1e6 = 0.01.
    let rows = [row([1.0, 0.0], 3.0)];
    let w = [1e6, 1.0];
    let ex = ExactQp::new(1, w, 1e4, LIM);
    let u0 = Command::new(0.0, 0.0);
    assert!(matches!(ex.solve(u0, &rows), Exact::UsesSlack(_)));
    let q = CbfQp::solve_fresh(w, 1e4, LIM, u0, &rows).unwrap();
    // slack is far cheaper here
    assert!(q.max_violation > 2.9, "{q:?}");
    // with enough slack weight the hard optimum is the answer
    let ex = ExactQp::new(1, w, 1e12, LIM);
    assert!(
        matches!(ex.solve(u0, &rows), Exact::Optimal(u) if close(u, Command::new(3.0, 0.0), 1e-12))
    );
}

/// A ring of obstacles round the robot: many rows, several active.
fn ring(n: usize) -> Vec<Obstacle> {
    ring_from(n, 1.3)
}

/// `n` circles of radius 0.3 on a golden-angle spiral whose first centre is `d0` from
/// the origin.
fn ring_from(n: usize, d0: f64) -> Vec<Obstacle> {
    (0..n)
        .map(|k| {
            let t = k as f64 * 2.399_963_229_728_653; // golden angle
            let d = d0 + 0.04 * k as f64;
            Obstacle {
                center_x_m: d * t.cos(),
                center_y_m: d * t.sin(),
                radius_m: 0.3,
            }
        })
        .collect()
}

/// First centre of the property test's ring, m: close enough that the product filter's
/// rows bind for much of the sampled box ([`the_near_ring_reaches_every_path`]).
const NEAR_RING_M: f64 = 0.85;

#[test]
fn the_near_ring_reaches_every_path() {
    // The property test below is only as strong as the paths its samples reach: over a
    // grid of the same box, the product filter must take the unconstrained step, the
    // closed form and the QP each in a good share of the steps.
    let o = ring_from(MAX_OBSTACLES, NEAR_RING_M);
    let mut f = SafetyFilter::new(&CbfConfig::default(), &o, LIM).unwrap();
    let mut count = std::collections::BTreeMap::new();
    let n = 12;
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                let g = |m: usize, lo: f64, hi: f64| lo + (hi - lo) * m as f64 / (n - 1) as f64;
                let pose = Pose::new(g(i, -0.4, 0.4), g(j, -0.4, 0.4), g(k, -3.2, 3.2));
                let out = f.filter(&pose, Command::new(g(k, -5.0, 5.0), g(i, -3.0, 3.0)));
                *count.entry(format!("{:?}", out.path)).or_insert(0usize) += 1;
            }
        }
    }
    let total = n * n * n;
    for path in ["Unconstrained", "ClosedForm", "Qp"] {
        let c = count.get(path).copied().unwrap_or(0);
        assert!(c * 20 >= total, "{path}: {c} of {total} steps ({count:?})");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// A filter with MAX_OBSTACLES rows: the fast path (closed form, exact solver,
    /// clarabel for slack) and clarabel alone agree.
    #[test]
    fn max_obstacles_fast_and_clarabel_filters_agree(
        x in -0.4..0.4f64, y in -0.4..0.4f64, th in -3.2..3.2f64,
        v in -5.0..5.0f64, w in -3.0..3.0f64,
    ) {
        let o = ring_from(MAX_OBSTACLES, NEAR_RING_M);
        let cfg = CbfConfig::default();
        let mut fast = SafetyFilter::new(&cfg, &o, LIM).unwrap();
        let mut slow = SafetyFilter::new(&cfg, &o, LIM).unwrap();
        slow.set_fast_path(false);
        let pose = Pose::new(x, y, th);
        let u = Command::new(v, w);
        let a = fast.filter(&pose, u);
        let b = slow.filter(&pose, u);
        prop_assert!(close(a.u, b.u, 1e-6), "fast {:?} clarabel {:?}", a, b);
        prop_assert_eq!(a.infeasible, b.infeasible);
        prop_assert!(a.solver_error.is_none() && b.solver_error.is_none());
        prop_assert_eq!(a.n_obstacles, MAX_OBSTACLES);
        if a.path == FilterPath::Qp && !a.infeasible {
            // the filter's own rows: robust, distance form (no reference: e = 0)
            let d = barrier::Disturbance { bound: fast.robustness().bound, err_m: [0.0; 2] };
            let margin = cfg.margin_m + fast.robustness().sensor_margin_m;
            for ob in &o {
                let (_, row, _) = barrier::lookahead_robust(
                    &pose, ob, cfg.alpha, cfg.lookahead_m, margin, &d, cfg.distance_barrier,
                );
                prop_assert!(row.normalized().residual(a.u) >= -1e-9);
            }
        }
    }
}

#[test]
fn the_exact_solver_is_repeatable_bit_for_bit() {
    // Two filters, the same inputs: identical bits (the row order is fixed).
    let o = ring(MAX_OBSTACLES);
    // The plain look-ahead rows (no robust tightening): this sequence keeps them
    // feasible, so many steps reach the exact solver.
    let cfg = CbfConfig::paper();
    let mut f1 = SafetyFilter::new(&cfg, &o, LIM).unwrap();
    let mut f2 = SafetyFilter::new(&cfg, &o, LIM).unwrap();
    let mut qp = 0;
    for i in 0..200 {
        let t = i as f64 * 0.173;
        let pose = Pose::new(0.3 * t.sin(), 0.3 * (1.7 * t).cos(), t);
        let u = Command::new(3.0 * (0.9 * t).cos(), 2.0 * (1.3 * t).sin());
        let (a, b) = (f1.filter(&pose, u), f2.filter(&pose, u));
        assert_eq!(a.u.v_mps.to_bits(), b.u.v_mps.to_bits());
        assert_eq!(a.u.w_radps.to_bits(), b.u.w_radps.to_bits());
        qp += usize::from(a.path == FilterPath::Qp);
    }
    assert!(qp > 10, "the sequence must reach the QP path ({qp})");
}
