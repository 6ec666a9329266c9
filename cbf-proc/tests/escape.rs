//! The escape (`cbf.escape`, cbf-proc `filter.rs`): a nominal command that pursues a
//! goal straight behind an obstacle makes a one-step filter brake to a stop in front of
//! it (the stop is a stable equilibrium of pursuit and filter). With the escape the
//! filter turns away, the robot goes round and reaches the goal, and it never enters
//! the obstacle; without it the robot is still in front of the obstacle at the end.
//! Backing into an obstacle behind it, the robot turns with the escape (a tracking law
//! whose reference lies straight behind dithers at the heading error's wrap there, and
//! the turn breaks that; suite seed 55, case 656 in lab's `tests/suite.rs`), and stands
//! without it (`cbf.escape_backing = false`).

mod common;

use asmc_cbf::config::CbfConfig;
use asmc_cbf::{Command, Obstacle, Pose};
use cbf_proc::SafetyFilter;
use common::{advance, goal_pursuit, DT_S, LIM, SUBSTEPS};

/// Pursuit of `goal` backwards at `v_mps`: the robot's rear is steered at the goal.
fn backing_pursuit(goal: [f64; 2], p: &Pose, v_mps: f64) -> Command {
    let rear = Pose::new(p.x_m, p.y_m, p.theta_rad + std::f64::consts::PI);
    let ahead = goal_pursuit(goal, &rear, v_mps);
    Command::new(-ahead.v_mps, ahead.w_radps)
}

/// 10 s of pursuit of `goal` from `start`; the final pose and the smallest clearance.
fn pursue(escape: bool, start: Pose, goal: [f64; 2], o: &Obstacle) -> (Pose, f64) {
    let cfg = CbfConfig {
        escape,
        ..CbfConfig::default()
    };
    drive(&cfg, start, o, |p| goal_pursuit(goal, p, 2.0))
}

/// 10 s of `nominal` from `start` through the filter; the final pose and the smallest
/// clearance.
fn drive(
    cfg: &CbfConfig,
    start: Pose,
    o: &Obstacle,
    nominal: impl Fn(&Pose) -> Command,
) -> (Pose, f64) {
    let mut f = SafetyFilter::new(cfg, std::slice::from_ref(o), LIM).unwrap();
    let (mut p, mut min) = (start, f64::INFINITY);
    for _ in 0..500 {
        let out = f.filter(&p, nominal(&p));
        p = advance(&p, out.u, DT_S, SUBSTEPS, |q| {
            min = min.min(o.clearance_m(q.x_m, q.y_m));
        });
    }
    (p, min)
}

const OBSTACLE: Obstacle = Obstacle {
    center_x_m: 0.0,
    center_y_m: 0.0,
    radius_m: 0.5,
};

#[test]
fn a_robot_held_head_on_in_front_of_an_obstacle_turns_away_and_goes_round() {
    let o = OBSTACLE;
    // dead on the axis, and a little to either side of it
    for y0 in [0.0, 0.02, -0.03] {
        let (start, goal) = (Pose::new(-3.0, y0, 0.0), [3.0, 0.0]);
        let (end, min) = pursue(true, start, goal, &o);
        let left = (end.x_m - goal[0]).hypot(end.y_m - goal[1]);
        assert!(
            min > 0.0,
            "y0 {y0}: entered the obstacle (clearance {min} m)"
        );
        assert!(
            left < 0.5,
            "y0 {y0}: with the escape, ended {left} m from the goal"
        );
        let (held, min) = pursue(false, start, goal, &o);
        assert!(min > 0.0, "y0 {y0}: without the escape, clearance {min} m");
        assert!(
            held.x_m < o.center_x_m,
            "y0 {y0}: without the escape the robot passed ({held:?}): the case does not \
             test the deadlock"
        );
    }
}

#[test]
fn a_robot_backing_head_on_into_an_obstacle_turns_away_instead_of_standing() {
    let o = OBSTACLE;
    for y0 in [0.0, 0.02, -0.03] {
        // facing away from the goal, which lies straight behind the obstacle
        let start = Pose::new(-3.0, y0, std::f64::consts::PI);
        let back = |p: &Pose| backing_pursuit([3.0, 0.0], p, 2.0);
        let turned = |p: &Pose| asmc_cbf::geometry::wrap_angle(p.theta_rad - start.theta_rad).abs();
        let (end, min) = drive(&CbfConfig::default(), start, &o, back);
        assert!(
            min > 0.0,
            "y0 {y0}: entered the obstacle (clearance {min} m)"
        );
        assert!(
            turned(&end) > 0.5,
            "y0 {y0}: with the escape, it turned only {} rad ({end:?})",
            turned(&end)
        );
        let forwards_only = CbfConfig {
            escape_backing: false,
            ..CbfConfig::default()
        };
        let (held, min) = drive(&forwards_only, start, &o, back);
        assert!(
            min > 0.0,
            "y0 {y0}: escaping forwards only, clearance {min} m"
        );
        assert!(
            held.x_m < o.center_x_m && turned(&held) < 0.1,
            "y0 {y0}: escaping forwards only, the robot was not held facing away ({held:?}): \
             the case does not test the deadlock"
        );
    }
}

/// A tracking law whose reference lies far behind the robot asks to back at many times
/// the box (eq. 43 asked -16 to -32 m/s in held-out seed 3's `h0031`). The escape's
/// turn is then asked at the speed the rows allow: at the nominal's, the filter's
/// projection buys a sliver of that speed back with the turn rate (the cheap component
/// of its cost), the turn comes out a fraction of `w_max` or of the other sign, and
/// the robot creeps backwards along the circle instead of getting round it.
#[test]
fn a_robot_backing_into_an_obstacle_at_far_beyond_the_box_still_turns_and_gets_round() {
    let o = OBSTACLE;
    // the rear aimed a little off the obstacle's centre, to either side
    for (y0, th0) in [(0.3, 0.4), (-0.3, -0.5), (0.2, 0.5)] {
        let start = Pose::new(-3.0, y0, std::f64::consts::PI + th0);
        let far_back = |p: &Pose| {
            let c = backing_pursuit([3.0, 0.0], p, 2.0);
            Command::new(-16.0, c.w_radps)
        };
        let (end, min) = drive(&CbfConfig::default(), start, &o, far_back);
        assert!(
            min > 0.0,
            "start {y0}, {th0}: entered the obstacle (clearance {min} m)"
        );
        assert!(
            end.x_m > o.center_x_m + o.radius_m,
            "start {y0}, {th0}: still in front of the obstacle at the end ({end:?})"
        );
        let forwards_only = CbfConfig {
            escape_backing: false,
            ..CbfConfig::default()
        };
        let (held, min) = drive(&forwards_only, start, &o, far_back);
        assert!(
            min > 0.0,
            "start {y0}, {th0}: escaping forwards only, clearance {min} m"
        );
        assert!(
            held.x_m < o.center_x_m,
            "start {y0}, {th0}: escaping forwards only, the robot got round ({held:?}): \
             the case does not test the deadlock"
        );
    }
}
