//! Test-local closed loop: unicycle (eq. 1) integrated with RK4 substeps, the command
//! zero-order held over each control period. Kept here rather than using plant-proc so
//! the filter's tests depend on nothing but the filter.

#![allow(dead_code)]

use asmc_cbf::config::CbfConfig;
use asmc_cbf::{BodyError, Command, InputLimits, Obstacle, Pose, RefSample};
use proptest::prelude::*;

/// Control period of the closed-loop tests, s (50 Hz).
pub const DT_S: f64 = 0.02;
/// RK4 substeps per period; clearance is checked at each.
pub const SUBSTEPS: usize = 10;
/// The paper's input box.
pub const LIM: InputLimits = InputLimits {
    v_max_mps: 3.5,
    w_max_radps: 2.0,
};

/// 1 to 3 circles, centres in [-2, 2]^2, radii 0.1 to 0.8 m.
pub fn arb_obstacles() -> impl Strategy<Value = Vec<Obstacle>> {
    proptest::collection::vec(
        (-2.0..2.0f64, -2.0..2.0f64, 0.1..0.8f64).prop_map(|(x, y, r)| Obstacle {
            center_x_m: x,
            center_y_m: y,
            radius_m: r,
        }),
        1..4,
    )
}

/// `start` lies inside `cfg`'s safe set of every obstacle (the property's premise).
pub fn safe_start(cfg: &CbfConfig, obstacles: &[Obstacle], start: &Pose) -> bool {
    obstacles
        .iter()
        .all(|o| cbf_proc::barrier::value(cfg, start, o, cfg.margin_m) >= 0.0)
}

/// The two product barriers the closed-loop properties run on: the look-ahead row
/// at the default lever (`false`) and the heading barrier with L = 0.14 (`true`, as
/// `docs/layer/G-heading.toml`), every other key at its default.
pub fn product_cfg(heading: bool) -> CbfConfig {
    CbfConfig {
        formulation: if heading {
            asmc_cbf::config::CbfFormulation::Heading
        } else {
            asmc_cbf::config::CbfFormulation::Lookahead
        },
        lookahead_m: if heading {
            0.14
        } else {
            CbfConfig::default().lookahead_m
        },
        ..CbfConfig::default()
    }
}

/// Unicycle right-hand side, eq. 1.
fn f(p: &Pose, u: Command) -> [f64; 3] {
    [
        u.v_mps * p.theta_rad.cos(),
        u.v_mps * p.theta_rad.sin(),
        u.w_radps,
    ]
}

fn add(p: &Pose, k: [f64; 3], h: f64) -> Pose {
    Pose::new(p.x_m + h * k[0], p.y_m + h * k[1], p.theta_rad + h * k[2])
}

/// One RK4 step of length `h` with `u` held.
pub fn rk4(p: &Pose, u: Command, h: f64) -> Pose {
    let k1 = f(p, u);
    let k2 = f(&add(p, k1, h / 2.0), u);
    let k3 = f(&add(p, k2, h / 2.0), u);
    let k4 = f(&add(p, k3, h), u);
    Pose::new(
        p.x_m + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        p.y_m + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        p.theta_rad + h / 6.0 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
    )
}

/// Advance one control period `dt` with `substeps` RK4 steps; calls `visit` with every
/// substep pose (not the start).
pub fn advance(
    p: &Pose,
    u: Command,
    dt: f64,
    substeps: usize,
    mut visit: impl FnMut(&Pose),
) -> Pose {
    let h = dt / substeps as f64;
    let mut q = *p;
    for _ in 0..substeps {
        q = rk4(&q, u, h);
        visit(&q);
    }
    q
}

/// Kanayama tracking law (PAPER-NOTES section 4, gains kx 2, ky 4, kth 1): a simple
/// nominal controller that follows the reference and drives straight through the
/// obstacle when unfiltered.
pub fn kanayama(r: &RefSample, p: &Pose) -> Command {
    let e = BodyError::between(r.x_m, r.y_m, r.theta_rad, p);
    Command::new(
        r.v_mps * e.eth_rad.cos() + 2.0 * e.ex_m,
        r.w_radps + r.v_mps * (4.0 * e.ey_m + 1.0 * e.eth_rad.sin()),
    )
}

/// Pure pursuit of a fixed goal at constant nominal speed: `w = k * heading error`.
pub fn goal_pursuit(goal: [f64; 2], p: &Pose, v_mps: f64) -> Command {
    let bearing = (goal[1] - p.y_m).atan2(goal[0] - p.x_m);
    let err = asmc_cbf::geometry::wrap_angle(bearing - p.theta_rad);
    Command::new(v_mps, 3.0 * err)
}
