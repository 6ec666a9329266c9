//! The adaptive sliding mode controller (eq. 27-43) against hand-computed values,
//! and the behaviour of its guard, boundary layer, leakage and cap.

use asmc_cbf::config::AsmcConfig;
use asmc_cbf::{Command, Pose, RefSample};
use controller_proc::{Asmc, ControlOutput, Controller};
use proptest::prelude::*;

/// `plant.w_max_radps` (its default): eq. 43's clip when `clip_w_in_v` is on.
const W_MAX: f64 = 2.0;

const DT: f64 = 0.02;

/// A reference sample at `(x, y)` with heading `th`, speed `vd`, yaw rate `wd`.
fn reference(x: f64, y: f64, th: f64, vd: f64, wd: f64) -> RefSample {
    RefSample {
        x_m: x,
        y_m: y,
        theta_rad: th,
        v_mps: vd,
        w_radps: wd,
        ..RefSample::default()
    }
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn one_step_matches_eq_42_43_computed_by_hand() {
    // Robot at the origin facing +X; reference at (1, 0.5), heading 0.3, vd 1.2,
    // wd 0.4. Eq. 7-8: ex = 1, ey = 0.5, eth = 0.3. Table 1: l1 0.2862, l2 1, c 1.
    //   s1 = 1, s2 = 0.5 + 0.3 = 0.8                                 (eq. 27-28)
    //   w  = (1.2 sin 0.3 + 0.4 + 0.8 + 0) / (1 + 1)
    //      = (0.354624248 + 1.2) / 2 = 0.777312124                   (eq. 42)
    //   v  = 1.2 cos 0.3 + 0.777312124 * 0.5 + 0.2862 * 1 + 0
    //      = 1.146403787 + 0.388656062 + 0.2862 = 1.821259849        (eq. 43)
    // Then rho1 = 0 + 0.02 * 0.5 * 1 = 0.01, rho2 = 0 + 0.02 * 1 * 0.8 = 0.016.
    let r = reference(1.0, 0.5, 0.3, 1.2, 0.4);
    let pose = Pose::new(0.0, 0.0, 0.0);
    let mut c = Asmc::new(&AsmcConfig::paper(), W_MAX);
    assert_eq!(c.gains(), [0.0, 0.0], "gains start at 0");

    let out = c.step(&r, &pose, DT);
    assert!(close(out.u.w_radps, 0.777_312_124, 1e-9), "{out:?}");
    assert!(close(out.u.v_mps, 1.821_259_849, 1e-9), "{out:?}");
    assert!(close(out.s[0], 1.0, 1e-15) && close(out.s[1], 0.8, 1e-15));
    assert_eq!(out.gains, [0.0, 0.0], "u_k uses rho_k, before the update");
    let g = c.gains();
    assert!(
        close(g[0], 0.01, 1e-15) && close(g[1], 0.016, 1e-15),
        "{g:?}"
    );

    // Second step at the same error: the switching terms are now live.
    //   w = (1.554624248 + 0.016 * 1) / 2 = 0.785312124
    //   v = 1.146403787 + 0.785312124 * 0.5 + 0.2862 + 0.01 = 1.835259849
    let out = c.step(&r, &pose, DT);
    assert!(close(out.u.w_radps, 0.785_312_124, 1e-9), "{out:?}");
    assert!(close(out.u.v_mps, 1.835_259_849, 1e-9), "{out:?}");
    assert_eq!(out.gains, g);
    let g2 = c.gains();
    assert!(
        close(g2[0], 0.02, 1e-15) && close(g2[1], 0.032, 1e-15),
        "{g2:?}"
    );
}

#[test]
fn zero_error_gives_pure_feedforward_and_no_adaptation() {
    let r = reference(2.0, -1.0, 0.7, 1.5, -0.3);
    let pose = Pose::new(2.0, -1.0, 0.7);
    let mut c = Asmc::new(&AsmcConfig::paper(), W_MAX);
    c.set_gains([0.2, 0.3]);
    let out = c.step(&r, &pose, DT);
    // s = 0 and sign(0) = 0: v = vd, w = c wd / c = wd.
    assert_eq!(out.s, [0.0, 0.0]);
    assert!(close(out.u.v_mps, 1.5, 1e-15) && close(out.u.w_radps, -0.3, 1e-15));
    assert_eq!(c.gains(), [0.2, 0.3], "|s| = 0 leaves the gains");
}

#[test]
fn guard_holds_c_plus_ex_at_its_minimum_and_keeps_the_sign() {
    // Robot at the origin facing +X; ex = xd, ey = yd = 0.5, eth = 0.3, c = 1,
    // c_ex_min = 0.05. Numerator of eq. 42: 1.2 sin 0.3 + 0.4 + (0.5 + 0.3).
    let num = 1.2 * (0.3f64).sin() + 0.4 + 0.8;
    let cfg = AsmcConfig::paper();
    assert_eq!(cfg.c_ex_min, 0.05);
    let w_at = |ex: f64| {
        let mut c = Asmc::new(&cfg, W_MAX);
        c.step(&reference(ex, 0.5, 0.3, 1.2, 0.4), &Pose::default(), DT)
    };
    // c + ex = 0 exactly: held at +0.05 (the nominal side, c > 0).
    let out = w_at(-1.0);
    assert!(out.u.is_finite());
    assert!(close(out.u.w_radps, num / 0.05, 1e-9), "{out:?}");
    // Hand check of v at that point: 1.2 cos 0.3 + w * 0.5 + 0.2862 * (-1).
    let v = 1.2 * (0.3f64).cos() + out.u.w_radps * 0.5 - 0.2862;
    assert!(close(out.u.v_mps, v, 1e-9) && close(out.u.v_mps, 16.406_446_267, 1e-6));
    // c + ex = -0.01: held at -0.05 (sign kept).
    let out = w_at(-1.01);
    assert!(
        close(out.u.w_radps, (num - 0.2862 * 0.0) / -0.05, 1e-9),
        "{out:?}"
    );
    // c + ex = +0.01: held at +0.05.
    assert!(close(w_at(-0.99).u.w_radps, num / 0.05, 1e-9));
    // |c + ex| = 0.1 > 0.05: the guard does not act.
    assert!(close(w_at(-0.9).u.w_radps, num / 0.1, 1e-9));
    // Approaching from either side the command stays bounded by num / c_ex_min.
    for i in 0..=200 {
        let ex = -1.1 + 0.001 * i as f64;
        let w = w_at(ex).u.w_radps;
        assert!(
            w.is_finite() && w.abs() <= num / 0.05 + 1e-9,
            "ex = {ex}: w = {w}"
        );
    }
}

#[test]
fn eq_43_uses_the_yaw_rate_the_robot_can_turn_at_when_clip_w_in_v_is_on() {
    // Robot at the origin facing +X, reference at (0.2, 1.5) heading 1.0, vd 1, wd 0:
    // ex = 0.2, ey = 1.5, eth = 1. Eq. 42 asks w = (sin 1 + 1.5 + 1) / 1.2 = 2.78 rad/s,
    // above w_max = 2; eq. 43 then cancels w ey with the clipped w: v loses
    // (2.78 - 2) * 1.5. The yaw rate itself is unchanged.
    let r = reference(0.2, 1.5, 1.0, 1.0, 0.0);
    let pose = Pose::default();
    let product = AsmcConfig {
        clip_w_in_v: true,
        ..AsmcConfig::paper()
    };
    let paper = Asmc::new(&AsmcConfig::paper(), W_MAX).step(&r, &pose, DT).u;
    let clipped = Asmc::new(&product, W_MAX).step(&r, &pose, DT).u;
    let w = (1.0f64.sin() + 1.5 + 1.0) / 1.2;
    assert!(close(paper.w_radps, w, 1e-12) && w > W_MAX);
    assert_eq!(clipped.w_radps, paper.w_radps);
    assert!(close(paper.v_mps - clipped.v_mps, (w - W_MAX) * 1.5, 1e-12));
    // Within the limit the two laws agree exactly.
    let near = reference(0.2, 0.1, 0.1, 1.0, 0.0);
    assert_eq!(
        Asmc::new(&AsmcConfig::paper(), W_MAX).step(&near, &pose, DT),
        Asmc::new(&product, W_MAX).step(&near, &pose, DT)
    );
    // The product default has it on; the paper's settings off.
    assert!(AsmcConfig::default().clip_w_in_v && !AsmcConfig::paper().clip_w_in_v);
}

#[test]
fn boundary_layer_replaces_sign_by_sat_s_over_phi() {
    // ey = 0 so v depends on w only through w * ey = 0: the v-difference is exactly
    // rho1 (sign(s1) - sat(s1/phi)). ex = 0.1, eth = 0.2 -> s1 = 0.1, s2 = 0.2.
    let r = reference(0.1, 0.0, 0.2, 1.0, 0.5);
    let pose = Pose::default();
    let step = |phi: f64| {
        let mut c = Asmc::new(
            &AsmcConfig {
                boundary_layer: phi,
                ..AsmcConfig::paper()
            },
            W_MAX,
        );
        c.set_gains([0.4, 0.6]);
        c.step(&r, &pose, DT)
    };
    let sign = step(0.0);
    let layer = step(0.5);
    // sat(0.1 / 0.5) = 0.2: v loses 0.4 (1 - 0.2) = 0.32.
    assert!(
        close(sign.u.v_mps - layer.u.v_mps, 0.32, 1e-12),
        "{sign:?} {layer:?}"
    );
    // sat(0.2 / 0.5) = 0.4: the numerator of eq. 42 loses 0.6 (1 - 0.4) = 0.36,
    // divided by c + ex = 1.1.
    assert!(close(sign.u.w_radps - layer.u.w_radps, 0.36 / 1.1, 1e-12));
    // Outside the layer sat = sign.
    let wide = reference(0.8, 0.0, 0.7, 1.0, 0.5);
    let mut a = Asmc::new(&AsmcConfig::paper(), W_MAX);
    let mut b = Asmc::new(
        &AsmcConfig {
            boundary_layer: 0.5,
            ..AsmcConfig::paper()
        },
        W_MAX,
    );
    a.set_gains([0.4, 0.6]);
    b.set_gains([0.4, 0.6]);
    assert_eq!(a.step(&wide, &pose, DT), b.step(&wide, &pose, DT));
}

/// `n` steps at a fixed error (ex = 0.5, ey = 0, eth = 0.25 -> |s| = 0.5, 0.25).
fn gains_after(cfg: &AsmcConfig, n: usize) -> ([f64; 2], Vec<ControlOutput>) {
    let r = reference(0.5, 0.0, 0.25, 1.0, 0.0);
    let mut c = Asmc::new(cfg, W_MAX);
    let outs = (0..n).map(|_| c.step(&r, &Pose::default(), DT)).collect();
    (c.gains(), outs)
}

#[test]
fn without_leakage_the_gains_grow_linearly_with_the_error() {
    let (g, _) = gains_after(&AsmcConfig::paper(), 500);
    // rho1 = n dt g1 |s1| = 500 * 0.02 * 0.5 * 0.5; rho2 = 500 * 0.02 * 1 * 0.25.
    assert!(close(g[0], 2.5, 1e-9) && close(g[1], 2.5, 1e-9), "{g:?}");
}

#[test]
fn leakage_makes_the_gains_settle_at_gamma_s_over_sigma() {
    let cfg = AsmcConfig {
        leakage: 0.5,
        ..AsmcConfig::paper()
    };
    let (g, _) = gains_after(&cfg, 2000);
    // Fixed point of rho' = gamma |s| - sigma rho (Euler has the same one):
    // rho1 = 0.5 * 0.5 / 0.5 = 0.5, rho2 = 1 * 0.25 / 0.5 = 0.5. After 40 s at
    // sigma = 0.5 the transient exp(-20) is gone.
    assert!(close(g[0], 0.5, 1e-6) && close(g[1], 0.5, 1e-6), "{g:?}");
    // And a gain set above the fixed point decays back towards it.
    let mut c = Asmc::new(&cfg, W_MAX);
    c.set_gains([5.0, 5.0]);
    let r = reference(0.5, 0.0, 0.25, 1.0, 0.0);
    for _ in 0..2000 {
        c.step(&r, &Pose::default(), DT);
    }
    assert!(close(c.gains()[0], 0.5, 1e-5), "{:?}", c.gains());
}

#[test]
fn cap_bounds_the_gains() {
    let cfg = AsmcConfig {
        rho_max: Some(0.3),
        ..AsmcConfig::paper()
    };
    let (g, outs) = gains_after(&cfg, 500);
    assert_eq!(g, [0.3, 0.3]);
    assert!(outs.iter().all(|o| o.gains[0] <= 0.3 && o.gains[1] <= 0.3));
    let mut c = Asmc::new(&cfg, W_MAX);
    c.set_gains([10.0, -1.0]);
    assert_eq!(c.gains(), [0.3, 0.0], "set_gains clamps to [0, rho_max]");
    c.set_gains([f64::NAN, 0.1]);
    assert_eq!(c.gains(), [0.3, 0.1], "a NaN gain is ignored");
}

#[test]
fn zero_dt_computes_u_without_adapting() {
    let mut c = Asmc::new(&AsmcConfig::paper(), W_MAX);
    let out = c.step(&reference(1.0, 0.5, 0.3, 1.2, 0.4), &Pose::default(), 0.0);
    assert!(close(out.u.v_mps, 1.821_259_849, 1e-9));
    assert_eq!(c.gains(), [0.0, 0.0]);
}

#[test]
fn non_finite_input_gives_a_zero_command_and_keeps_the_gains() {
    let good_r = reference(1.0, 0.5, 0.3, 1.2, 0.4);
    let good_p = Pose::default();
    let bad_refs = [
        reference(f64::NAN, 0.5, 0.3, 1.2, 0.4),
        reference(1.0, 0.5, f64::INFINITY, 1.2, 0.4),
        reference(1.0, 0.5, 0.3, f64::NAN, 0.4),
        reference(1.0, 0.5, 0.3, 1.2, f64::NEG_INFINITY),
    ];
    let mut c = Asmc::new(&AsmcConfig::paper(), W_MAX);
    c.set_gains([0.1, 0.2]);
    for r in &bad_refs {
        let out = c.step(r, &good_p, DT);
        assert_eq!(out.u, Command::ZERO);
        assert_eq!(out.gains, [0.1, 0.2]);
    }
    for p in [
        Pose::new(f64::NAN, 0.0, 0.0),
        Pose::new(0.0, 0.0, f64::INFINITY),
    ] {
        assert_eq!(c.step(&good_r, &p, DT).u, Command::ZERO);
    }
    assert_eq!(c.step(&good_r, &good_p, f64::NAN).u, Command::ZERO);
    assert_eq!(c.gains(), [0.1, 0.2], "bad input never touches the gains");
    // Overflow inside the law (finite but absurd inputs) is also a stop.
    let huge = reference(1e308, 1e308, 0.3, 1e308, 1e308);
    let out = c.step(&huge, &good_p, DT);
    assert!(out.u.is_finite());
}

#[test]
fn controller_enum_exposes_and_sets_the_adaptive_gains() {
    let mut c = Controller::Asmc(Asmc::new(&AsmcConfig::paper(), W_MAX));
    c.step(&reference(1.0, 0.5, 0.3, 1.2, 0.4), &Pose::default(), DT);
    assert!(close(c.gains()[0], 0.01, 1e-15));
    c.set_gains([1.0, 2.0]);
    assert_eq!(c.gains(), [1.0, 2.0]);
    c.reset();
    assert_eq!(c.gains(), [0.0, 0.0]);
}

proptest! {
    #[test]
    fn asmc_output_is_always_finite(
        x in prop::num::f64::ANY, y in -1e6f64..1e6, th in prop::num::f64::ANY,
        rx in -1e6f64..1e6, ry in prop::num::f64::ANY, rth in -10.0f64..10.0,
        vd in prop::num::f64::ANY, wd in -1e3f64..1e3, dt in prop::num::f64::ANY,
        rho in (0.0f64..1e3, 0.0f64..1e3), phi in prop::sample::select(vec![0.0, 0.1]),
    ) {
        let mut c = Asmc::new(&AsmcConfig { boundary_layer: phi, ..AsmcConfig::paper() }, W_MAX);
        c.set_gains([rho.0, rho.1]);
        let out = c.step(&reference(rx, ry, rth, vd, wd), &Pose::new(x, y, th), dt);
        prop_assert!(out.u.is_finite(), "{out:?}");
        prop_assert!(out.s[0].is_finite() && out.s[1].is_finite());
        prop_assert!(c.gains()[0].is_finite() && c.gains()[1].is_finite());
    }
}
