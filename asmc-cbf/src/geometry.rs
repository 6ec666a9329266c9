//! Plain value types shared by every stage: poses, commands, circular obstacles and the
//! body-frame tracking errors of the paper (eq. 7-8). No I/O, no allocation.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Planar pose of the robot in the world (Earth) frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// World X position, m.
    pub x_m: f64,
    /// World Y position, m.
    pub y_m: f64,
    /// Heading, rad, measured from the world X axis (not necessarily wrapped).
    pub theta_rad: f64,
}

impl Pose {
    pub const fn new(x_m: f64, y_m: f64, theta_rad: f64) -> Self {
        Self {
            x_m,
            y_m,
            theta_rad,
        }
    }

    pub fn is_finite(&self) -> bool {
        self.x_m.is_finite() && self.y_m.is_finite() && self.theta_rad.is_finite()
    }
}

/// Unicycle command `u = [v, w]` (eq. 1).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Command {
    /// Forward speed, m/s.
    pub v_mps: f64,
    /// Yaw rate, rad/s.
    pub w_radps: f64,
}

impl Command {
    pub const ZERO: Command = Command {
        v_mps: 0.0,
        w_radps: 0.0,
    };

    pub const fn new(v_mps: f64, w_radps: f64) -> Self {
        Self { v_mps, w_radps }
    }

    pub fn is_finite(&self) -> bool {
        self.v_mps.is_finite() && self.w_radps.is_finite()
    }

    /// True when `|v| <= v_max` and `|w| <= w_max` (NaN is never within limits).
    pub fn within(&self, limits: &InputLimits) -> bool {
        self.v_mps.abs() <= limits.v_max_mps && self.w_radps.abs() <= limits.w_max_radps
    }

    /// Clamp each component into the input box. NaN components become 0 (a stop), so
    /// the result is always finite and within limits.
    pub fn saturate(&self, limits: &InputLimits) -> Command {
        let clamp = |x: f64, m: f64| if x.is_nan() { 0.0 } else { x.clamp(-m, m) };
        Command {
            v_mps: clamp(self.v_mps, limits.v_max_mps),
            w_radps: clamp(self.w_radps, limits.w_max_radps),
        }
    }
}

/// Input box `|v| <= v_max`, `|w| <= w_max` (paper section 5: 3.5 m/s, 2 rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct InputLimits {
    pub v_max_mps: f64,
    pub w_max_radps: f64,
}

impl InputLimits {
    /// Each limit inside [`crate::config::plant::LIMIT`] (NaN fails), for the
    /// constructors that take raw limits (the filter, the MPC).
    pub fn check(&self, c: &mut crate::config::Checker) {
        let range = crate::config::plant::LIMIT;
        c.within("limits.v_max_mps", self.v_max_mps, range);
        c.within("limits.w_max_radps", self.w_max_radps, range);
    }
}

impl Default for InputLimits {
    fn default() -> Self {
        Self {
            v_max_mps: 3.5,
            w_max_radps: 2.0,
        }
    }
}

/// A circular obstacle (paper: centre (-4, 2), radius 0.4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Obstacle {
    pub center_x_m: f64,
    pub center_y_m: f64,
    pub radius_m: f64,
}

impl Obstacle {
    /// Distance from a point to the circle's edge, m; negative inside the circle.
    pub fn clearance_m(&self, x_m: f64, y_m: f64) -> f64 {
        (x_m - self.center_x_m).hypot(y_m - self.center_y_m) - self.radius_m
    }

    /// The paper's barrier `h = (X-Xc)^2 + (Y-Yc)^2 - R^2` (eq. 64), m^2.
    pub fn h_paper(&self, x_m: f64, y_m: f64) -> f64 {
        let dx = x_m - self.center_x_m;
        let dy = y_m - self.center_y_m;
        dx * dx + dy * dy - self.radius_m * self.radius_m
    }
}

/// The box `([x0, y0], [x1, y1])` holding every point of `points` grown by `pad` on
/// each side (a grid laid over a path and its surroundings).
pub fn padded_bounds(points: &[[f64; 2]], pad: f64) -> ([f64; 2], [f64; 2]) {
    let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
    for p in points {
        for c in 0..2 {
            lo[c] = lo[c].min(p[c] - pad);
            hi[c] = hi[c].max(p[c] + pad);
        }
    }
    (lo, hi)
}

/// Where segment `p0 p1` crosses segment `q0 q1`: the fractions `(a, b)` in `[0, 1)`
/// along each (`p0 + a (p1 - p0) = q0 + b (q1 - q0)`), or `None` when they do not
/// cross (parallel segments never do).
pub fn segments_cross(
    p0: [f64; 2],
    p1: [f64; 2],
    q0: [f64; 2],
    q1: [f64; 2],
) -> Option<(f64, f64)> {
    let r = [p1[0] - p0[0], p1[1] - p0[1]];
    let s = [q1[0] - q0[0], q1[1] - q0[1]];
    let den = r[0] * s[1] - r[1] * s[0];
    if den.abs() < 1e-15 {
        return None;
    }
    let w = [q0[0] - p0[0], q0[1] - p0[1]];
    let a = (w[0] * s[1] - w[1] * s[0]) / den;
    let b = (w[0] * r[1] - w[1] * r[0]) / den;
    ((0.0..1.0).contains(&a) && (0.0..1.0).contains(&b)).then_some((a, b))
}

/// Unwrap an angle sequence so consecutive values differ by less than pi.
pub fn unwrap_angles(a: impl IntoIterator<Item = f64>) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::new();
    for v in a {
        match out.last() {
            Some(&p) if p.is_finite() && v.is_finite() => out.push(p + wrap_angle(v - p)),
            _ => out.push(v),
        }
    }
    out
}

/// Wrap an angle to `[-pi, pi)`.
pub fn wrap_angle(a: f64) -> f64 {
    let mut r = (a + PI).rem_euclid(2.0 * PI) - PI;
    if r >= PI {
        r -= 2.0 * PI;
    }
    r
}

/// Body-frame tracking errors of eq. 7-8 and the wrapped heading error.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BodyError {
    /// Along-heading error `ex`, m (eq. 7).
    pub ex_m: f64,
    /// Across-heading error `ey`, m (eq. 8).
    pub ey_m: f64,
    /// Heading error `eth = thd - th`, wrapped to [-pi, pi), rad.
    pub eth_rad: f64,
}

impl BodyError {
    /// Errors of `pose` against the desired pose `(xd, yd, thd)`.
    pub fn between(xd_m: f64, yd_m: f64, thd_rad: f64, pose: &Pose) -> Self {
        let (s, c) = pose.theta_rad.sin_cos();
        let dx = xd_m - pose.x_m;
        let dy = yd_m - pose.y_m;
        Self {
            ex_m: dx * c + dy * s,  // eq. 7
            ey_m: -dx * s + dy * c, // eq. 8
            eth_rad: wrap_angle(thd_rad - pose.theta_rad),
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn segments_cross_where_they_cross_and_nowhere_else() {
        let (a, b) = segments_cross([0.0, 0.0], [2.0, 0.0], [1.5, -1.0], [1.5, 3.0]).unwrap();
        assert!((a - 0.75).abs() < 1e-12 && (b - 0.25).abs() < 1e-12);
        // apart, parallel, or meeting beyond an end
        assert!(segments_cross([0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]).is_none());
        assert!(segments_cross([0.0, 0.0], [1.0, 0.0], [2.0, -1.0], [2.0, 1.0]).is_none());
        assert!(segments_cross([0.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.4, 0.7]).is_none());
    }

    use super::*;

    #[test]
    fn wrap_angle_maps_into_half_open_interval() {
        assert!((wrap_angle(3.0 * PI) - (-PI)).abs() < 1e-12);
        assert!((wrap_angle(-3.0 * PI) - (-PI)).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-15);
        assert!((wrap_angle(2.0 * PI + 0.25) - 0.25).abs() < 1e-12);
        assert!((wrap_angle(-0.25 - 4.0 * PI) + 0.25).abs() < 1e-12);
    }

    #[test]
    fn body_error_rotates_world_error_into_robot_frame() {
        // Robot at origin facing +Y; target 1 m ahead (world +Y) and 2 m to its right (world +X).
        let pose = Pose::new(0.0, 0.0, PI / 2.0);
        let e = BodyError::between(2.0, 1.0, PI / 2.0, &pose);
        assert!((e.ex_m - 1.0).abs() < 1e-12, "{e:?}");
        assert!((e.ey_m + 2.0).abs() < 1e-12, "{e:?}");
        assert_eq!(e.eth_rad, 0.0);
    }

    #[test]
    fn saturate_clamps_and_turns_nan_into_stop() {
        let lim = InputLimits::default();
        let u = Command::new(10.0, f64::NAN).saturate(&lim);
        assert_eq!(u, Command::new(3.5, 0.0));
        assert!(!Command::new(f64::NAN, 0.0).within(&lim));
        assert!(Command::new(-3.5, 2.0).within(&lim));
    }

    #[test]
    fn clearance_is_negative_inside_circle() {
        let o = Obstacle {
            center_x_m: -4.0,
            center_y_m: 2.0,
            radius_m: 0.4,
        };
        assert!((o.clearance_m(-4.0, 3.0) - 0.6).abs() < 1e-12);
        assert!((o.clearance_m(-4.0, 2.1) + 0.3).abs() < 1e-12);
        assert!((o.h_paper(-4.0, 3.0) - (1.0 - 0.16)).abs() < 1e-12);
    }
}
