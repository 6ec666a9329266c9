//! The plant against hand-checked values and exact solutions: the eq. 83 schedule,
//! RK4 against the closed-form constant-command arc, saturation, the measurement
//! delay, and the clearance bookkeeping at substep resolution.

// Index loops over the three pose components read closest to the maths.
#![allow(clippy::needless_range_loop)]

mod common;

use asmc_cbf::{Command, Pose};
use plant_proc::{disturbance, Plant};

const OFF: &str = "[plant.disturbance]\nenabled = false\n";

/// Exact pose of a unicycle under constant `(v, w)` from `p0` after `t` seconds.
fn arc(p0: Pose, v: f64, w: f64, t: f64) -> Pose {
    if w == 0.0 {
        let (s, c) = p0.theta_rad.sin_cos();
        return Pose::new(p0.x_m + v * t * c, p0.y_m + v * t * s, p0.theta_rad);
    }
    let th = p0.theta_rad + w * t;
    Pose::new(
        p0.x_m + v / w * (th.sin() - p0.theta_rad.sin()),
        p0.y_m - v / w * (th.cos() - p0.theta_rad.cos()),
        th,
    )
}

fn dist(a: Pose, b: Pose) -> f64 {
    (a.x_m - b.x_m)
        .abs()
        .max((a.y_m - b.y_m).abs())
        .max((a.theta_rad - b.theta_rad).abs())
}

#[test]
fn disturbance_schedule_matches_eq_83_at_chosen_times() {
    let cases: [(f64, [f64; 3]); 10] = [
        (0.0, [0.1, 0.0, 0.0]),
        (2.0, [0.098_006_657_784_124_17, 0.0, 0.0]), // 0.1 cos(0.2)
        (2.999, [0.1 * (0.2999f64).cos(), 0.0, 0.0]),
        (3.0, [0.0, 0.0, 0.0]), // dx off from t = 3
        (5.999, [0.0, 0.0, 0.0]),
        (6.0, [0.0, 0.05, 0.0]), // dy = 0.05 on [6, 9]
        (9.0, [0.0, 0.05, 0.0]),
        (9.5, [0.0, 0.040_670_775_239_468_69, 0.0]), // 0.05 sin(0.95)
        (10.0, [0.0, 0.042_073_549_240_394_83, 0.07]), // dth on from t = 10
        (15.0, [0.0, 0.05 * (1.5f64).sin(), 0.07]),
    ];
    for (t, want) in cases {
        let got = disturbance(t, 1.0);
        for i in 0..3 {
            assert!(
                (got[i] - want[i]).abs() < 1e-15,
                "t = {t}: {got:?} vs {want:?}"
            );
        }
        let scaled = disturbance(t, 2.5);
        for i in 0..3 {
            assert!(
                (scaled[i] - 2.5 * want[i]).abs() < 1e-15,
                "scale at t = {t}"
            );
        }
    }
}

#[test]
fn disabled_or_zero_scale_disturbance_leaves_eq_1() {
    for extra in [OFF, "[plant.disturbance]\nscale = 0.0\n"] {
        let s = common::scenario(50.0, common::ELLIPSE, extra);
        let mut plant = Plant::new(&s);
        assert_eq!(plant.disturbance_at(1.0), [0.0; 3]);
        assert_eq!(plant.disturbance_at(12.0), [0.0; 3]);
        let p0 = plant.true_pose();
        for _ in 0..750 {
            plant.advance(Command::new(1.0, 0.5));
        }
        let exact = arc(p0, 1.0, 0.5, 15.0);
        assert!(dist(plant.true_pose(), exact) < 1e-10, "{extra}");
    }
}

#[test]
fn longitudinal_push_slows_the_robot_along_its_heading() {
    // For t < 3 only dx = 0.1 cos(0.1 t) acts: p = v - dx, q = 0, r = w. Driving
    // straight for 2 s the robot covers 2 - integral(dx) = 2 - sin(0.2) m along its
    // unchanged heading.
    let s = common::scenario(50.0, common::ELLIPSE, "");
    let mut plant = Plant::new(&s);
    let p0 = plant.true_pose();
    for _ in 0..100 {
        plant.advance(Command::new(1.0, 0.0));
    }
    let want = arc(p0, 2.0 - (0.2f64).sin(), 0.0, 1.0);
    let got = plant.true_pose();
    assert!(dist(got, want) < 1e-12, "{got:?} vs {want:?}");
    assert!(dist(got, arc(p0, 1.0, 0.0, 2.0)) > 0.19);
}

#[test]
fn rk4_matches_the_exact_constant_command_arc() {
    let extra = format!("{OFF}[initial]\npose = [1.0, 2.0, 0.3]\n");
    for (v, w) in [(1.3, 0.7), (-0.8, -1.9), (2.0, 0.0), (0.0, 1.5)] {
        let s = common::scenario(50.0, common::ELLIPSE, &extra);
        let mut plant = Plant::new(&s);
        let p0 = plant.true_pose();
        assert_eq!(p0, Pose::new(1.0, 2.0, 0.3));
        for k in 1..=250u64 {
            let applied = plant.advance(Command::new(v, w));
            assert_eq!(applied, Command::new(v, w));
            assert_eq!(plant.tick(), k);
            let exact = arc(p0, v, w, plant.time_s());
            assert!(
                dist(plant.true_pose(), exact) < 1e-11,
                "v={v} w={w} k={k}: {:?} vs {exact:?}",
                plant.true_pose()
            );
        }
        assert!((plant.time_s() - 5.0).abs() < 1e-12);
    }
}

#[test]
fn one_substep_is_fourth_order_and_ten_are_far_more_accurate() {
    let err = |substeps: u32| {
        let extra = format!("{OFF}[plant]\nsubsteps = {substeps}\n");
        let s = common::scenario(50.0, common::ELLIPSE, &extra);
        let mut plant = Plant::new(&s);
        let p0 = plant.true_pose();
        for _ in 0..50 {
            plant.advance(Command::new(2.0, 1.9));
        }
        dist(plant.true_pose(), arc(p0, 2.0, 1.9, 1.0))
    };
    let (e1, e10) = (err(1), err(10));
    // Global RK4 error ~ h^4: ten times smaller steps, ~1e4 times smaller error.
    assert!(e1 < 1e-6, "{e1}");
    assert!(e10 < e1 * 1e-3, "{e10} vs {e1}");
}

#[test]
fn commands_are_saturated_and_nan_is_a_stop() {
    let s = common::scenario(50.0, common::ELLIPSE, OFF);
    let mut plant = Plant::new(&s);
    assert_eq!(
        plant.advance(Command::new(10.0, -5.0)),
        Command::new(3.5, -2.0)
    );
    assert_eq!(plant.last_applied(), Command::new(3.5, -2.0));
    assert_eq!(
        plant.advance(Command::new(f64::NEG_INFINITY, f64::INFINITY)),
        Command::new(-3.5, 2.0)
    );
    let before = plant.true_pose();
    assert_eq!(
        plant.advance(Command::new(f64::NAN, f64::NAN)),
        Command::ZERO
    );
    assert_eq!(plant.true_pose(), before, "a NaN command stops the robot");
    assert!(plant.true_pose().is_finite());
}

#[test]
fn saturation_limits_come_from_the_config() {
    let s = common::scenario(
        50.0,
        common::ELLIPSE,
        "[plant]\nv_max_mps = 1.0\nw_max_radps = 0.5\n",
    );
    let mut plant = Plant::new(&s);
    assert_eq!(
        plant.advance(Command::new(3.0, -3.0)),
        Command::new(1.0, -0.5)
    );
}

#[test]
fn zero_delay_measures_the_current_true_pose_exactly() {
    let s = common::scenario(50.0, common::ELLIPSE, "");
    let mut plant = Plant::new(&s);
    for k in 0..300 {
        assert_eq!(plant.measure(), plant.true_pose(), "tick {k}");
        plant.advance(Command::new(1.4, 0.9));
    }
}

#[test]
fn delayed_measurement_is_the_exact_pose_at_t_minus_delay() {
    // Undisturbed arc: the pose at t_k - delay is known in closed form. Linear
    // interpolation between ticks would be off by the arc's sagitta, ~1e-4 m here.
    // Delays: inside a substep, exactly one substep (2 ms), just under a period.
    for delay in [0.007, 0.002, 0.0199] {
        let extra = format!("{OFF}[plant]\nmeasurement_delay_s = {delay}\n");
        let s = common::scenario(50.0, common::ELLIPSE, &extra);
        let mut plant = Plant::new(&s);
        let p0 = plant.true_pose();
        let (v, w) = (2.5, 1.8);
        assert_eq!(plant.measure(), p0, "tick 0: at rest before t = 0");
        let mut worst = 0.0f64;
        for _ in 0..100 {
            plant.advance(Command::new(v, w));
            let exact = arc(p0, v, w, plant.time_s() - delay);
            let got = plant.measure();
            worst = worst.max(dist(got, exact));
            assert!(
                dist(got, exact) < 1e-11,
                "delay {delay}, tick {}: {got:?} vs {exact:?}",
                plant.tick()
            );
            assert!(dist(got, plant.true_pose()) > 1e-3, "the delay is visible");
        }
        eprintln!("delay {delay}: worst delayed-measurement error on the arc {worst:.2e}");
    }
}

#[test]
fn delayed_measurement_equals_a_finer_plant_sampled_at_that_instant() {
    // Plant A: 50 Hz, delay 5 ms. Plant B: 200 Hz, no delay, same piecewise-constant
    // commands. A's measurement at tick k is B's true pose at B-tick 4k - 1, through
    // every piece of eq. 83 and with the robot off the reference (dth ex, dth ey live).
    let a_s = common::scenario(
        50.0,
        common::ELLIPSE,
        "[initial]\noffset = [0.3, -0.4, 0.2]\n[plant]\nmeasurement_delay_s = 0.005\n",
    );
    let b_s = common::scenario(
        200.0,
        common::ELLIPSE,
        "[initial]\noffset = [0.3, -0.4, 0.2]\n[plant]\nsubsteps = 5\n",
    );
    let mut a = Plant::new(&a_s);
    let mut b = Plant::new(&b_s);
    let mut worst = 0.0f64;
    for k in 0..700u64 {
        let t = k as f64 * 0.02;
        let u = Command::new(1.5 + 0.5 * (0.9 * t).sin(), 0.8 * (0.4 * t).cos());
        a.advance(u);
        let mut b_prev = b.true_pose();
        for _ in 0..4 {
            b_prev = b.true_pose();
            b.advance(u);
        }
        let got = a.measure();
        worst = worst.max(dist(got, b_prev));
        assert!(
            dist(got, b_prev) < 1e-9,
            "tick {}: {got:?} vs {b_prev:?}",
            k + 1
        );
        assert!(dist(a.true_pose(), b.true_pose()) < 1e-9);
    }
    eprintln!("worst |A measured - B true|: {worst:.2e}");
}

#[test]
fn clearance_is_checked_at_substeps_not_only_at_ticks() {
    // Straight line y = 0 at 1 m/s from x = -0.5; obstacle centre (0.01, 0.2),
    // radius 0.1. Closest approach x = 0.01 falls on a substep (h = 2 mm) between
    // ticks x = 0.0 and x = 0.02, where the clearance is 0.1 exactly; at the ticks
    // it is hypot(0.01, 0.2) - 0.1 = 0.10025.
    let s = common::scenario(
        50.0,
        "kind = \"line\"\nstart_m = [-0.5, 0.0]\nvelocity_mps = [1.0, 0.0]",
        &format!("{OFF}[[obstacles]]\ncenter_m = [0.01, 0.2]\nradius_m = 0.1\n"),
    );
    let mut plant = Plant::new(&s);
    let initial = (0.51f64).hypot(0.2) - 0.1;
    assert!((plant.min_clearance_m()[0] - initial).abs() < 1e-12);
    assert!((plant.step_clearance_m()[0] - initial).abs() < 1e-12);
    let mut tick_min = f64::INFINITY;
    for _ in 0..50 {
        plant.advance(Command::new(1.0, 0.0));
        let p = plant.true_pose();
        tick_min = tick_min.min(s.obstacles()[0].clearance_m(p.x_m, p.y_m));
        assert!(plant.step_clearance_m()[0] >= plant.min_clearance_m()[0]);
    }
    assert!(
        (plant.min_clearance_m()[0] - 0.1).abs() < 1e-12,
        "{:?}",
        plant.min_clearance_m()
    );
    assert!(
        tick_min > 0.1002,
        "tick-rate sampling misses the closest point: {tick_min}"
    );
    // The last advance went from x = 0.48 to 0.5: its own minimum is at its start.
    let p = plant.true_pose();
    let start = (p.x_m - 0.02 - 0.01).hypot(0.2) - 0.1;
    assert!((plant.step_clearance_m()[0] - start).abs() < 1e-12);
}

#[test]
fn time_and_tick_count_periods_without_drift() {
    let s = common::scenario(50.0, common::ELLIPSE, "");
    let mut plant = Plant::new(&s);
    assert_eq!((plant.tick(), plant.time_s()), (0, 0.0));
    for _ in 0..750 {
        plant.advance(Command::ZERO);
    }
    assert_eq!(plant.tick(), 750);
    assert_eq!(plant.time_s(), 750.0 * s.dt_s());
    assert!((plant.time_s() - 15.0).abs() < 1e-12);
}

#[test]
fn substeps_are_split_at_the_switching_times_of_eq_83() {
    // 2.3 Hz with one substep: the step from t = 2.61 to 3.04 straddles the end of
    // dx at t = 3. Unsplit, RK4 would smear the jump (an error of ~0.02 m); split,
    // the straight-line displacement is exactly T - integral_0^3 dx = T - sin(0.3).
    let s = common::scenario(2.3, common::ELLIPSE, "[plant]\nsubsteps = 1\n");
    let mut plant = Plant::new(&s);
    let p0 = plant.true_pose();
    for _ in 0..11 {
        plant.advance(Command::new(1.0, 0.0));
    }
    let t = plant.time_s();
    assert!(t > 3.0 && t < 6.0);
    let want = arc(p0, t - (0.3f64).sin(), 0.0, 1.0);
    assert!(
        dist(plant.true_pose(), want) < 1e-9,
        "{:?} vs {want:?}",
        plant.true_pose()
    );
}

proptest::proptest! {
    #[test]
    fn any_command_sequence_keeps_the_state_finite_and_the_input_in_the_box(
        cmds in proptest::collection::vec(
            (proptest::num::f64::ANY, proptest::num::f64::ANY), 1..200),
        delay in 0.0f64..0.0199,
    ) {
        let extra = format!(
            "[plant]\nmeasurement_delay_s = {delay:?}\n[plant.noise]\nenabled = true\n\
             [[obstacles]]\ncenter_m = [-4.0, 2.0]\nradius_m = 0.4\n"
        );
        let s = common::scenario(50.0, common::ELLIPSE, &extra);
        let mut plant = Plant::new(&s);
        for (v, w) in cmds {
            proptest::prop_assert!(plant.measure().is_finite());
            let applied = plant.advance(Command::new(v, w));
            proptest::prop_assert!(applied.is_finite() && applied.within(&s.limits()));
            proptest::prop_assert!(plant.true_pose().is_finite());
            proptest::prop_assert!(plant.step_clearance_m()[0].is_finite());
            proptest::prop_assert!(plant.min_clearance_m()[0] <= plant.step_clearance_m()[0]);
        }
    }
}
