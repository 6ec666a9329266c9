//! The disturbance mapping makes the error dynamics of eq. 13-15 hold exactly: the
//! time derivative of the body-frame errors of the *true* pose, taken by central
//! finite differences of the integrated trajectory, equals
//!
//! ```text
//! ex'  = vd cos eth - v + w ey + dx      (eq. 13)
//! ey'  = vd sin eth - w ex + dy          (eq. 14)
//! eth' = wd - w + dth                    (eq. 15)
//! ```
//!
//! in every piece of the eq. 83 schedule, with the robot well off the reference so the
//! coupling terms (`w ey`, `w ex`, and the plant's `dth ey`, `dth ex`) are large. That
//! is `plant.disturbance.frame = "error"`. In the default body frame the same holds with
//! the frame's true turn rate `w - dth` in the coupling terms (the yaw disturbance
//! turns the robot, it does not swing it about the reference).

// Index loops over the three pose components read closest to the maths.
#![allow(clippy::needless_range_loop)]

mod common;

use asmc_cbf::geometry::wrap_angle;
use asmc_cbf::{BodyError, Command};
use plant_proc::Plant;

/// Open-loop command, smooth in time; held constant across each finite-difference
/// window so the derivative at the window centre is well defined.
fn command(t: f64) -> Command {
    Command::new(1.2 + 0.3 * t.sin(), 0.4 * (0.7 * t).cos())
}

fn errors(plant: &Plant, s: &asmc_cbf::Scenario) -> BodyError {
    let r = s.reference().sample(plant.time_s());
    BodyError::between(r.x_m, r.y_m, r.theta_rad, &plant.true_pose())
}

#[test]
fn error_derivatives_of_the_true_pose_match_eq_13_to_15() {
    check_error_dynamics("error");
}

#[test]
fn in_the_body_frame_the_yaw_disturbance_only_turns_the_robot() {
    check_error_dynamics("body");
}

/// The finite-difference check of the module docs, for one `plant.disturbance.frame`.
fn check_error_dynamics(frame: &str) {
    // 10 kHz ticks, 10 RK4 substeps each: the finite-difference step is 1e-4 s.
    let s = common::scenario(
        10_000.0,
        common::ELLIPSE,
        &format!(
            "[initial]\noffset = [0.6, -0.8, 0.5]\n[plant.disturbance]\nframe = \"{frame}\"\n"
        ),
    );
    let dt = s.dt_s();
    // One check point in each piece of eq. 83 (dx on; nothing; dy const; dy sin;
    // dy sin + dth), away from the switching times.
    let checks_s = [1.0, 2.5, 4.5, 7.0, 9.5, 11.0, 12.5];
    let mut plant = Plant::new(&s);
    let mut worst = [0.0f64; 3];
    for &tc in &checks_s {
        let kc = (tc / dt).round() as u64;
        // Drive up to tick kc - 1.
        while plant.tick() + 1 < kc {
            let u = command(plant.time_s());
            plant.advance(u);
        }
        // Window [t_{kc-1}, t_{kc+1}] under one constant command.
        let u = command(tc);
        let e_before = errors(&plant, &s);
        plant.advance(u);
        assert_eq!(plant.tick(), kc);
        let e = errors(&plant, &s);
        assert_eq!(
            plant.true_error(),
            e,
            "true_error() is the error of true_pose()"
        );
        let r = s.reference().sample(plant.time_s());
        let [dx, dy, dth] = plant.disturbance_at(plant.time_s());
        plant.advance(u);
        let e_after = errors(&plant, &s);

        let fd = [
            (e_after.ex_m - e_before.ex_m) / (2.0 * dt),
            (e_after.ey_m - e_before.ey_m) / (2.0 * dt),
            wrap_angle(e_after.eth_rad - e_before.eth_rad) / (2.0 * dt),
        ];
        let (v, w) = (u.v_mps, u.w_radps);
        let (vd, wd) = (r.v_mps, r.w_radps);
        // the turn rate of the body frame in the coupling terms: eq. 13-14 use the
        // commanded w; the physical body frame turns at w - dth
        let wf = if frame == "error" { w } else { w - dth };
        let model = [
            vd * e.eth_rad.cos() - v + wf * e.ey_m + dx, // eq. 13
            vd * e.eth_rad.sin() - wf * e.ex_m + dy,     // eq. 14
            wd - w + dth,                                // eq. 15
        ];
        for i in 0..3 {
            let err = (fd[i] - model[i]).abs();
            worst[i] = worst[i].max(err);
            assert!(
                err < 1e-7,
                "t = {tc}: component {i}: finite difference {} vs eq. 13-15 {} (e = {e:?})",
                fd[i],
                model[i]
            );
        }
        // The check has teeth: dropping d (eq. 10-12) misses by |d|, and the
        // errors are large enough that the coupling terms matter.
        let undisturbed = [model[0] - dx, model[1] - dy, model[2] - dth];
        for i in 0..3 {
            let d = [dx, dy, dth][i];
            if d.abs() > 1e-3 {
                assert!((fd[i] - undisturbed[i]).abs() > 0.5 * d.abs(), "t = {tc}");
            }
        }
        if tc > 10.0 {
            assert!(
                e.ex_m.abs() > 0.3 && e.ey_m.abs() > 0.3,
                "errors too small to exercise dth ex, dth ey at t = {tc}: {e:?}"
            );
        }
    }
    eprintln!("worst |finite difference - eq. 13-15| per component: {worst:?}");
}
