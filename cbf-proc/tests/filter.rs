//! Filter behaviour: fast path against clarabel, the updated solver against a fresh
//! one, several obstacles, non-finite input, the paper's formulation.

use asmc_cbf::config::{CbfConfig, CbfFormulation, MAX_OBSTACLES};
use asmc_cbf::{Command, InputLimits, Obstacle, Pose};
use cbf_proc::barrier::{self, Row};
use cbf_proc::{closed_form, CbfQp, FilterPath, SafetyFilter};
use proptest::prelude::*;

const LIM: InputLimits = InputLimits {
    v_max_mps: 3.5,
    w_max_radps: 2.0,
};

fn obs(x: f64, y: f64, r: f64) -> Obstacle {
    Obstacle {
        center_x_m: x,
        center_y_m: y,
        radius_m: r,
    }
}

fn paper_obstacle() -> Obstacle {
    obs(-4.0, 2.0, 0.4)
}

fn close(a: Command, b: Command, tol: f64) -> bool {
    (a.v_mps - b.v_mps).abs() <= tol && (a.w_radps - b.w_radps).abs() <= tol
}

#[test]
fn far_from_obstacle_the_clipped_nominal_passes_through() {
    let mut f = SafetyFilter::new(&CbfConfig::paper(), &[paper_obstacle()], LIM).unwrap();
    let out = f.filter(&Pose::new(6.0, 0.0, 1.57), Command::new(5.0, -0.5));
    assert_eq!(out.path, FilterPath::Unconstrained);
    assert_eq!(out.u, Command::new(3.5, -0.5));
    assert!(out.active, "clipping changes the command");
    assert!(!out.infeasible);
    assert_eq!(out.n_obstacles, 1);
    let (h, _) = barrier::lookahead(
        &Pose::new(6.0, 0.0, 1.57),
        &paper_obstacle(),
        2.25,
        0.3,
        0.05,
    );
    assert_eq!(out.h[0], h);
    assert!(out.h[1..].iter().all(|&x| x == 0.0));
}

#[test]
fn far_from_obstacle_keep_curvature_scales_the_nominal_into_the_box_along_its_ray() {
    // cbf.keep_curvature: v and w shrink by one factor, so the path's curvature w / v
    // is the nominal's; without it (the default, and the paper's layer) each axis is
    // clipped on its own (the test above).
    assert!(!CbfConfig::default().keep_curvature && !CbfConfig::paper().keep_curvature);
    let cfg = CbfConfig {
        keep_curvature: true,
        ..CbfConfig::default()
    };
    let mut f = SafetyFilter::new(&cfg, &[paper_obstacle()], LIM).unwrap();
    let pose = Pose::new(6.0, 0.0, 1.57);
    for (nominal, want) in [
        // over the speed limit: v at v_max, w by the same factor
        (Command::new(5.0, -0.5), Command::new(3.5, -0.35)),
        // over the yaw limit: w at w_max, v by the same factor
        (Command::new(2.0, 8.0), Command::new(0.5, 2.0)),
        // over both, backing: the tighter of the two factors
        (Command::new(-7.0, -3.0), Command::new(-3.5, -1.5)),
        // inside the box: unchanged
        (Command::new(1.0, 1.0), Command::new(1.0, 1.0)),
    ] {
        let out = f.filter(&pose, nominal);
        assert_eq!(out.path, FilterPath::Unconstrained);
        assert!(close(out.u, want, 1e-12), "{nominal:?} -> {:?}", out.u);
        let curvature = |u: Command| u.w_radps / u.v_mps;
        assert!((curvature(out.u) - curvature(nominal)).abs() < 1e-12);
    }
    // A NaN component counts as 0 and an infinite one as its clamp, as before.
    let out = f.filter(&pose, Command::new(f64::NAN, f64::INFINITY));
    assert!(close(out.u, Command::new(0.0, 2.0), 1e-12));
}

#[test]
fn head_on_approach_takes_the_closed_form_and_meets_the_row_with_equality() {
    let cfg = CbfConfig::paper();
    let mut f = SafetyFilter::new(&cfg, &[paper_obstacle()], LIM).unwrap();
    // 1.2 m from the centre, slightly off axis, driving at it at 2 m/s.
    let pose = Pose::new(-5.2, 1.95, 0.0);
    let out = f.filter(&pose, Command::new(2.0, 0.0));
    assert_eq!(out.path, FilterPath::ClosedForm);
    let (_, row) = barrier::lookahead(
        &pose,
        &paper_obstacle(),
        cfg.alpha,
        cfg.lookahead_m,
        cfg.margin_m,
    );
    assert!(row.residual(out.u).abs() < 1e-12, "{:?}", out.u);
    // the same answer as the hand formula
    let x = barrier::project(Command::new(2.0, 0.0), &row, cfg.weights);
    assert!(close(x, out.u, 1e-15));
    // it both slows and turns away (obstacle is to the left: turn right, w < 0)
    assert!(out.u.v_mps < 2.0 && out.u.w_radps < 0.0, "{:?}", out.u);
}

#[test]
fn updated_solver_equals_a_freshly_built_one() {
    // A sequence of different problems through one solver, each compared with a
    // solver built from scratch for that problem alone.
    let n = 3;
    let cfg = CbfConfig::paper();
    let mut qp = CbfQp::new(n, cfg.weights, cfg.slack_weight, LIM).unwrap();
    let obstacles = [obs(1.0, 0.2, 0.4), obs(1.5, -0.6, 0.3), obs(-2.0, 2.0, 0.5)];
    let mut k = 0;
    for i in 0..40 {
        let t = i as f64 * 0.37;
        let pose = Pose::new(0.2 * t.cos(), 0.1 * t.sin(), 0.3 * t);
        let u_nom = Command::new(3.0 * (0.7 * t).cos(), 2.5 * (1.3 * t).sin());
        let rows: Vec<Row> = obstacles
            .iter()
            .map(|o| {
                barrier::lookahead(&pose, o, cfg.alpha, cfg.lookahead_m, cfg.margin_m)
                    .1
                    .normalized()
            })
            .collect();
        let a = qp.solve(u_nom, &rows).unwrap();
        let b = CbfQp::solve_fresh(cfg.weights, cfg.slack_weight, LIM, u_nom, &rows).unwrap();
        assert!(
            close(a.u, b.u, 1e-8),
            "step {i}: updated {:?} fresh {:?}",
            a.u,
            b.u
        );
        assert!((a.max_violation - b.max_violation).abs() < 1e-8);
        if rows.iter().any(|r| r.residual(u_nom.saturate(&LIM)) < 0.0) {
            k += 1;
        }
    }
    assert!(k > 5, "the sequence must exercise active constraints ({k})");
}

#[test]
fn multiple_obstacles_every_row_is_met() {
    // Two obstacles either side of the heading, both close: no single projection
    // works, clarabel decides; the result meets both rows.
    let cfg = CbfConfig::paper();
    let o = [
        obs(1.0, 0.55, 0.4),
        obs(1.0, -0.55, 0.4),
        obs(9.0, 9.0, 1.0),
    ];
    let mut f = SafetyFilter::new(&cfg, &o, LIM).unwrap();
    let pose = Pose::new(0.0, 0.0, 0.0);
    let out = f.filter(&pose, Command::new(3.0, 0.0));
    assert_eq!(out.n_obstacles, 3);
    assert!(!out.infeasible, "{out:?}");
    assert!(out.active);
    for ob in &o {
        let (_, row) = barrier::lookahead(&pose, ob, cfg.alpha, cfg.lookahead_m, cfg.margin_m);
        assert!(row.normalized().residual(out.u) >= -1e-7, "{ob:?} {out:?}");
    }
    assert!(out.u.v_mps < 3.0);
    assert!(out.h[3..].iter().all(|&x| x == 0.0));
}

#[test]
fn inside_the_inflated_circle_slack_is_used_and_flagged() {
    // Look-ahead point well inside R + l + margin, facing the centre: the row asks
    // for hdot_l >= alpha |h_l| > 0, more than the box allows when |h_l| is large.
    let cfg = CbfConfig::paper();
    let mut f = SafetyFilter::new(&cfg, &[obs(0.0, 0.0, 2.0)], LIM).unwrap();
    let out = f.filter(&Pose::new(-0.8, 0.0, 0.0), Command::new(1.0, 0.0));
    assert!(out.infeasible, "{out:?}");
    assert_eq!(out.path, FilterPath::Qp);
    // the least-violating command backs away at full speed
    assert!((out.u.v_mps + 3.5).abs() < 1e-6, "{out:?}");
}

#[test]
fn non_finite_inputs_never_produce_nan() {
    let cfg = CbfConfig::paper();
    for form in [CbfFormulation::Lookahead, CbfFormulation::Paper] {
        let cfg = CbfConfig {
            formulation: form,
            ..cfg.clone()
        };
        let mut f = SafetyFilter::new(&cfg, &[paper_obstacle(), obs(0.0, 0.0, 1.0)], LIM).unwrap();
        let bad = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300, -1e300];
        for &b in &bad {
            for pose in [
                Pose::new(b, 0.0, 0.0),
                Pose::new(-3.0, b, 0.0),
                Pose::new(-3.0, 2.0, b),
                Pose::new(-4.9, 2.0, 0.0),
            ] {
                for u in [
                    Command::new(b, 0.0),
                    Command::new(1.0, b),
                    Command::new(b, b),
                    Command::new(2.0, 0.0),
                ] {
                    let out = f.filter(&pose, u);
                    assert!(
                        out.u.is_finite() && out.u.within(&LIM),
                        "{pose:?} {u:?} {out:?}"
                    );
                    assert!(out.h.iter().all(|h| !h.is_nan()), "{pose:?} {u:?} {out:?}");
                    if !pose.is_finite() {
                        assert_eq!(out.path, FilterPath::Fallback);
                        assert_eq!(out.u, Command::ZERO);
                        assert!(out.infeasible);
                    }
                }
            }
        }
    }
}

#[test]
fn bad_parameters_are_refused_with_field_and_value() {
    let cfg = CbfConfig {
        alpha: f64::NAN,
        ..CbfConfig::paper()
    };
    let e = SafetyFilter::new(&cfg, &[], LIM).err().unwrap().to_string();
    assert!(e.contains("cbf.alpha") && e.contains("NaN"), "{e}");
    let cfg = CbfConfig {
        weights: [0.0, 1.0],
        ..CbfConfig::paper()
    };
    let e = SafetyFilter::new(&cfg, &[], LIM).err().unwrap().to_string();
    assert!(
        e.contains("cbf.weights[0]") && e.contains("(0, 1e6]"),
        "{e}"
    );
    let e = SafetyFilter::new(&CbfConfig::paper(), &[obs(0.0, 0.0, -1.0)], LIM)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("obstacles[0]") && e.contains("radius"), "{e}");
    let many = vec![obs(0.0, 0.0, 1.0); MAX_OBSTACLES + 1];
    let e = SafetyFilter::new(&CbfConfig::paper(), &many, LIM)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains(&format!("{} obstacles", MAX_OBSTACLES + 1))
            && e.contains(&format!("at most {MAX_OBSTACLES}")),
        "{e}"
    );
}

#[test]
fn disabled_filter_only_clips() {
    let cfg = CbfConfig {
        enabled: false,
        ..CbfConfig::paper()
    };
    let mut f = SafetyFilter::new(&cfg, &[paper_obstacle()], LIM).unwrap();
    let out = f.filter(&Pose::new(-5.0, 2.0, 0.0), Command::new(9.0, 0.0));
    assert_eq!(out.path, FilterPath::Disabled);
    assert_eq!(out.u, Command::new(3.5, 0.0));
    assert!(!out.infeasible);
}

#[test]
fn paper_formulation_meets_its_own_condition_from_a_violating_nominal() {
    let cfg = CbfConfig {
        formulation: CbfFormulation::Paper,
        ..CbfConfig::paper()
    };
    let mut f = SafetyFilter::new(&cfg, &[paper_obstacle()], LIM).unwrap();
    let pose = Pose::new(-5.0, 2.1, 0.0);
    let u_nom = Command::new(3.0, 0.0);
    let b = barrier::paper(&pose, &paper_obstacle(), cfg.alpha);
    assert!(b.g(u_nom) < 0.0);
    let out = f.filter(&pose, u_nom);
    assert!(!out.infeasible, "{out:?}");
    assert!(b.g(out.u) >= -1e-6, "g = {}", b.g(out.u));
    assert!((out.h[0] - b.h).abs() < 1e-15);
}

fn arb_pose() -> impl Strategy<Value = Pose> {
    (-3.0..3.0f64, -3.0..3.0f64, -4.0..4.0f64).prop_map(|(x, y, t)| Pose::new(x, y, t))
}

fn arb_u() -> impl Strategy<Value = Command> {
    (-5.0..5.0f64, -3.0..3.0f64).prop_map(|(v, w)| Command::new(v, w))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    /// Wherever the closed form applies it equals clarabel's optimum within 1e-6.
    #[test]
    fn closed_form_equals_clarabel(
        pose in arb_pose(),
        u in arb_u(),
        wv in 0.5..50.0f64,
        n in 1usize..4,
        centres in proptest::collection::vec((-3.0..3.0f64, -3.0..3.0f64, 0.1..1.0f64), 3),
    ) {
        let cfg = CbfConfig { weights: [wv, 1.0], ..CbfConfig::paper() };
        let rows: Vec<Row> = centres[..n]
            .iter()
            .map(|&(x, y, r)| barrier::lookahead(&pose, &obs(x, y, r), cfg.alpha, cfg.lookahead_m, cfg.margin_m).1.normalized())
            .collect();
        if let Some(x) = closed_form(u, &rows, cfg.weights, &LIM) {
            let q = CbfQp::solve_fresh(cfg.weights, cfg.slack_weight, LIM, u, &rows).unwrap();
            prop_assert!(close(x, q.u, 1e-6), "closed {:?} clarabel {:?}", x, q.u);
            prop_assert!(q.max_violation < 1e-7);
        }
    }

    /// The same through the filter: fast path on and off agree everywhere (also where
    /// clarabel decides in both).
    #[test]
    fn fast_path_and_clarabel_filters_agree(pose in arb_pose(), u in arb_u()) {
        let o = [obs(0.5, 0.3, 0.4), obs(-0.8, -0.2, 0.6)];
        let mut fast = SafetyFilter::new(&CbfConfig::paper(), &o, LIM).unwrap();
        let mut slow = SafetyFilter::new(&CbfConfig::paper(), &o, LIM).unwrap();
        slow.set_fast_path(false);
        let a = fast.filter(&pose, u);
        let b = slow.filter(&pose, u);
        prop_assert!(close(a.u, b.u, 1e-6), "fast {:?} clarabel {:?}", a, b);
        prop_assert_eq!(a.infeasible, b.infeasible);
        prop_assert!(b.path != FilterPath::ClosedForm);
    }
}

/// CI found this case (proptest): three rows, two of them nearly parallel, where
/// clarabel stopped at its iteration limit 0.16 rad/s from the optimum. Polishing over
/// every constraint recovers the exact optimum, so the filter does not brake.
#[test]
fn a_stalled_clarabel_solve_is_polished_to_the_closed_form() {
    let pose = Pose::new(2.034519794098675, -0.833682710206235, 1.889505364773218);
    let u = Command::new(4.23705946430157, -1.3060981761120973);
    let cfg = CbfConfig {
        weights: [5.9069597087910655, 1.0],
        ..CbfConfig::paper()
    };
    let centres = [
        (-1.6642393413390566, -0.4595120508016693, 0.1),
        (0.5628510316412373, 1.874868764546676, 0.6434846289532129),
        (0.21854867586676743, 0.7775003929422736, 0.44487655139097615),
    ];
    let rows: Vec<Row> = centres
        .iter()
        .map(|&(x, y, r)| {
            barrier::lookahead(
                &pose,
                &obs(x, y, r),
                cfg.alpha,
                cfg.lookahead_m,
                cfg.margin_m,
            )
            .1
            .normalized()
        })
        .collect();
    let x = closed_form(u, &rows, cfg.weights, &LIM).expect("one row's projection applies");
    let q = CbfQp::solve_fresh(cfg.weights, cfg.slack_weight, LIM, u, &rows).unwrap();
    assert!(q.polished);
    assert!(
        !close(q.raw, x, 1e-3),
        "clarabel itself stalled: {:?}",
        q.raw
    );
    assert!(close(x, q.u, 1e-12), "closed {x:?} polished {:?}", q.u);
    assert_eq!(q.max_violation, 0.0);
    // The same through the filter with the fast path off: the QP path, no braking.
    let o: Vec<Obstacle> = centres.iter().map(|&(x, y, r)| obs(x, y, r)).collect();
    let mut f = SafetyFilter::new(&cfg, &o, LIM).unwrap();
    f.set_fast_path(false);
    let out = f.filter(&pose, u);
    assert_eq!(out.path, FilterPath::Qp);
    assert!(!out.infeasible);
    assert!(close(x, out.u, 1e-9), "{out:?}");
}
