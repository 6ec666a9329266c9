//! Why the default cost weights are `W = [10, 1]` (see the crate docs): with equal
//! weights the filter brakes to a stop in front of an obstacle; with the default it
//! steers around it and keeps moving.
//!
//! Scenario 1 is the paper's: the ellipse of eq. 81-82 (`Xd = 6 cos 0.5t`,
//! `Yd = 3 sin 0.5t`), which comes within 0.215 m of the centre of the obstacle (-4, 2),
//! radius 0.4, around t = 4.6 s at a reference speed of 2.45 m/s, tracked by the
//! Kanayama law (a simple stand-in for the ASMC). Scenario 2 drives at 1.5 m/s at a
//! goal straight behind an obstacle set `offset` off the line.
//!
//! Run with `--nocapture` to see the numbers quoted in the crate docs.

mod common;

use asmc_cbf::config::CbfConfig;
use asmc_cbf::{InputLimits, Obstacle, Pose, Reference};
use cbf_proc::SafetyFilter;

const DT_S: f64 = 0.02;

#[derive(Debug)]
struct Pass {
    /// Smallest commanded speed over reference (or nominal) speed while the robot is
    /// within 1 m of the obstacle's edge.
    min_speed_ratio: f64,
    /// Time spent below 30 % of that speed near the obstacle, s.
    slow_s: f64,
    /// Smallest robot-centre clearance over all substeps, m.
    min_clearance_m: f64,
    /// The robot got past the obstacle.
    passed: bool,
    /// RMS position error against the reference after t = 7 s (ellipse only), m.
    rmse_after_m: f64,
    /// Total variation of the safe yaw rate over the run, rad/s.
    tv_w_radps: f64,
}

fn ellipse(cfg: &CbfConfig) -> Pass {
    let obs = Obstacle {
        center_x_m: -4.0,
        center_y_m: 2.0,
        radius_m: 0.4,
    };
    let mut f = SafetyFilter::new(cfg, &[obs], InputLimits::default()).unwrap();
    let r = Reference::paper_ellipse();
    let s0 = r.sample(0.0);
    let mut p = Pose::new(s0.x_m, s0.y_m, s0.theta_rad);
    let mut res = Pass {
        min_speed_ratio: f64::INFINITY,
        slow_s: 0.0,
        min_clearance_m: f64::INFINITY,
        passed: false,
        rmse_after_m: 0.0,
        tv_w_radps: 0.0,
    };
    let mut last_w = 0.0;
    let (mut se, mut ne) = (0.0, 0);
    for k in 0..750 {
        let t = k as f64 * DT_S;
        let rs = r.sample(t);
        let out = f.filter(&p, common::kanayama(&rs, &p));
        assert!(!out.infeasible);
        res.tv_w_radps += (out.u.w_radps - last_w).abs();
        last_w = out.u.w_radps;
        if obs.clearance_m(p.x_m, p.y_m) < 1.0 {
            res.min_speed_ratio = res.min_speed_ratio.min(out.u.v_mps / rs.v_mps);
            if out.u.v_mps < 0.3 * rs.v_mps {
                res.slow_s += DT_S;
            }
        }
        p = common::advance(&p, out.u, DT_S, 10, |q| {
            res.min_clearance_m = res.min_clearance_m.min(obs.clearance_m(q.x_m, q.y_m));
        });
        if t > 7.0 {
            let rn = r.sample(t + DT_S);
            se += (p.x_m - rn.x_m).powi(2) + (p.y_m - rn.y_m).powi(2);
            ne += 1;
        }
        // the ellipse runs counter-clockwise: past the obstacle means left of and below it
        if p.x_m < -4.5 && p.y_m < 1.5 {
            res.passed = true;
        }
    }
    res.rmse_after_m = (se / ne as f64).sqrt();
    res
}

fn straight(cfg: &CbfConfig, offset_m: f64) -> Pass {
    let obs = Obstacle {
        center_x_m: 0.0,
        center_y_m: offset_m,
        radius_m: 0.4,
    };
    let mut f = SafetyFilter::new(cfg, &[obs], InputLimits::default()).unwrap();
    let mut p = Pose::new(-3.0, 0.0, 0.0);
    let mut res = Pass {
        min_speed_ratio: f64::INFINITY,
        slow_s: 0.0,
        min_clearance_m: f64::INFINITY,
        passed: false,
        rmse_after_m: 0.0,
        tv_w_radps: 0.0,
    };
    let mut last_w = 0.0;
    for _ in 0..500 {
        let out = f.filter(&p, common::goal_pursuit([6.0, 0.0], &p, 1.5));
        res.tv_w_radps += (out.u.w_radps - last_w).abs();
        last_w = out.u.w_radps;
        if obs.clearance_m(p.x_m, p.y_m) < 1.0 {
            res.min_speed_ratio = res.min_speed_ratio.min(out.u.v_mps / 1.5);
            if out.u.v_mps < 0.3 * 1.5 {
                res.slow_s += DT_S;
            }
        }
        p = common::advance(&p, out.u, DT_S, 10, |q| {
            res.min_clearance_m = res.min_clearance_m.min(obs.clearance_m(q.x_m, q.y_m));
        });
        if p.x_m > 1.0 {
            res.passed = true;
        }
    }
    res
}

fn weights(wv: f64, ww: f64) -> CbfConfig {
    CbfConfig {
        weights: [wv, ww],
        ..CbfConfig::paper()
    }
}

#[test]
fn default_weights_steer_around_the_paper_obstacle_equal_weights_brake() {
    let chosen = ellipse(&CbfConfig::paper());
    let equal = ellipse(&weights(1.0, 1.0));
    println!("default {chosen:?}\nequal   {equal:?}");
    // chosen: keeps well over half the reference speed, never crawls, gets past and
    // is back on the reference afterwards
    assert!(chosen.passed, "{chosen:?}");
    assert!(chosen.min_speed_ratio > 0.5, "{chosen:?}");
    assert_eq!(chosen.slow_s, 0.0, "{chosen:?}");
    assert!(chosen.rmse_after_m < 0.05, "{chosen:?}");
    assert!(chosen.min_clearance_m > 0.0, "{chosen:?}");
    // equal weights: brakes to under 10 % of the reference speed for seconds, does
    // not get round in the 15 s and is far off the reference afterwards
    assert!(equal.min_speed_ratio < 0.1, "{equal:?}");
    assert!(equal.slow_s > 1.0, "{equal:?}");
    assert!(!equal.passed, "{equal:?}");
    assert!(equal.rmse_after_m > 0.5, "{equal:?}");
    assert!(equal.min_clearance_m > 0.0, "{equal:?}");
}

#[test]
fn default_weights_pass_an_obstacle_on_the_line_equal_weights_stop_in_front() {
    for offset in [0.01, 0.05, 0.1, 0.2, 0.3] {
        let chosen = straight(&CbfConfig::paper(), offset);
        let equal = straight(&weights(1.0, 1.0), offset);
        println!("offset {offset}: default {chosen:?}\n            equal   {equal:?}");
        assert!(
            chosen.passed && chosen.min_clearance_m > 0.0,
            "{offset}: {chosen:?}"
        );
        assert!(chosen.min_speed_ratio > 0.05, "{offset}: {chosen:?}");
        // equal weights come to a dead stop and stay there
        assert!(
            !equal.passed && equal.min_speed_ratio < 1e-3,
            "{offset}: {equal:?}"
        );
    }
}

#[test]
fn exactly_head_on_every_weight_stops_short_a_known_cbf_deadlock() {
    // With the obstacle centre exactly on the line of travel the steering column of
    // the row is 0 (`(p - c) . e2 = 0`), so no weight can make the filter turn: it
    // brakes and waits. A symmetric deadlock of every CBF-QP, left to the nominal
    // controller (or to any asymmetry: 1 cm of offset is enough, test above).
    for wv in [1.0, 10.0, 100.0] {
        let r = straight(&weights(wv, 1.0), 0.0);
        assert!(!r.passed && r.min_clearance_m > 0.0, "{wv}: {r:?}");
    }
}

#[test]
fn weight_sweep_speed_rises_with_the_ratio_and_ten_to_one_turns_least() {
    // The table in the crate docs. Steering weights ([10, 1] and up) all get round;
    // the kept speed rises with W_v / W_w, and so does the yaw-rate activity, least at
    // [10, 1] among the weights that steer.
    let mut rows = Vec::new();
    for wv in [1.0, 3.0, 10.0, 30.0, 100.0] {
        let e = ellipse(&weights(wv, 1.0));
        let s = straight(&weights(wv, 1.0), 0.05);
        println!(
            "W=[{wv}, 1]: ellipse min v/vd {:.3}, slow {:.2} s, clearance {:.3} m, passed {}, \
             rmse(t>7) {:.3} m, TV(w) {:.2} rad/s | line 0.05: min v/v {:.3}, passed {}",
            e.min_speed_ratio,
            e.slow_s,
            e.min_clearance_m,
            e.passed,
            e.rmse_after_m,
            e.tv_w_radps,
            s.min_speed_ratio,
            s.passed
        );
        rows.push((wv, e, s));
    }
    for pair in rows.windows(2) {
        assert!(
            pair[1].1.min_speed_ratio > pair[0].1.min_speed_ratio,
            "{pair:?}"
        );
    }
    let tv = |wv: f64| rows.iter().find(|r| r.0 == wv).unwrap().1.tv_w_radps;
    assert!(tv(10.0) < tv(30.0) && tv(10.0) < tv(100.0), "{rows:?}");
    for (wv, e, s) in &rows {
        if *wv >= 10.0 {
            assert!(e.passed && s.passed && e.slow_s == 0.0, "{wv}: {e:?} {s:?}");
        }
    }
}
