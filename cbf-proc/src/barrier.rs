//! Barrier functions and their constraint rows (paper eq. 64-80, PAPER-NOTES section 5).
//!
//! A *row* is a linear condition `a . u >= b` on the command `u = [v, w]`. Every
//! formulation builds one per obstacle (the centre formulation two):
//!
//! * [`lookahead`]: the convex default. The barrier point sits `l` ahead of the robot
//!   centre, `p = (X + l cos th, Y + l sin th)`, and
//!   `h_l = |p - c|^2 - (R + l + margin)^2`. With `e1 = (cos th, sin th)` and
//!   `e2 = (-sin th, cos th)` the point moves as `p' = v e1 + l w e2` (eq. 1), so
//!   `hdot_l = 2 (p - c) . p' = 2 ((p - c) . e1) v + 2 l ((p - c) . e2) w`, and the
//!   first-order CBF condition of eq. 70, `hdot_l + alpha h_l >= 0`, is *linear* in
//!   `(v, w)`: a true QP. Because `e1` and `l e2` span the plane, the row's gradient
//!   only vanishes when `p = c` (deep inside), so the condition has relative degree 1
//!   in both inputs: the filter can steer (w) as well as brake (v).
//!
//!   Why `h_l >= 0` keeps the robot centre `q = p - l e1` at least `R + margin` from the
//!   obstacle centre: by the triangle inequality
//!   `|q - c| >= |p - c| - |p - q| = |p - c| - l >= (R + l + margin) - l = R + margin`.
//!
//!   At `u = 0` the row reads `0 >= -alpha h_l`, true whenever `h_l >= 0`: braking to a
//!   stop is always admissible from a safe state, so the QP with the input box is
//!   feasible whenever every `h_l >= 0`. It can only be infeasible after the state has
//!   already left the safe set (a disturbance, noise, a start inside the inflated
//!   circle), which the slack of the QP then handles.
//!
//! * [`heading_robust`]: `h = |q - c| - r - L Psi(cos phi)` on the robot centre, with
//!   `Psi` a softplus of the heading's component along the outward normal: exact
//!   (`h >= 0` gives `|q - c| >= r`), tight when passing tangentially, the look-ahead's
//!   berth when heading at the obstacle. Its argument (safe set, relative degree 1 in
//!   both inputs, braking admissible, robust tightening, rejectability) is in
//!   `asmc_cbf::layer::heading`.
//!
//! * [`paper`]: the paper's literal second-order condition, eq. 77 with eq. 78-80:
//!   `h = (X-Xc)^2 + (Y-Yc)^2 - R^2`, `hdot = 2 v dpar` (eq. 79) with
//!   `dpar = (X-Xc) cos th + (Y-Yc) sin th`, the paper's `hddot = 2 v^2 + w hdot`
//!   (eq. 80, as printed: it is wrong, see PAPER-NOTES section 5, the correct one has
//!   `2 v w dperp + 2 vdot dpar`), and the condition
//!   `g(u) = hddot + 2 alpha hdot + alpha^2 h >= 0` (eq. 77). `g` is quadratic and
//!   bilinear in `(v, w)`, so not convex; [`paper`] returns `g` and its gradient so the
//!   filter can linearise it and iterate (see `filter.rs`). No look-ahead and no margin:
//!   it is kept literal, for comparison.

use asmc_cbf::{Command, Obstacle, Pose};

/// A linear condition `a . u >= b` on `u = [v, w]`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Row {
    /// `[d/dv, d/dw]` of the constrained quantity; units depend on the formulation.
    pub a: [f64; 2],
    /// Right-hand side.
    pub b: f64,
}

impl Row {
    /// `a . u - b`: `>= 0` when `u` satisfies the row.
    pub fn residual(&self, u: Command) -> f64 {
        self.a[0] * u.v_mps + self.a[1] * u.w_radps - self.b
    }

    /// The same half-plane with `|a| = 1` (then the residual is in units of command
    /// distance). A row whose gradient is (numerically) zero is returned unchanged.
    pub fn normalized(&self) -> Row {
        let n = self.a[0].hypot(self.a[1]);
        if n > 1e-12 {
            Row {
                a: [self.a[0] / n, self.a[1] / n],
                b: self.b / n,
            }
        } else {
            *self
        }
    }

    pub fn is_finite(&self) -> bool {
        self.a[0].is_finite() && self.a[1].is_finite() && self.b.is_finite()
    }
}

/// Look-ahead barrier value `h_l`, m^2, and its CBF row `hdot_l + alpha h_l >= 0`
/// (eq. 70 applied to `h_l`; see the module docs).
///
/// `l = lookahead_m > 0`, `margin_m >= 0`, `alpha` in 1/s.
pub fn lookahead(
    pose: &Pose,
    obstacle: &Obstacle,
    alpha: f64,
    lookahead_m: f64,
    margin_m: f64,
) -> (f64, Row) {
    let (s, c) = pose.theta_rad.sin_cos();
    // p - c, the look-ahead point relative to the obstacle centre
    let dx = pose.x_m + lookahead_m * c - obstacle.center_x_m;
    let dy = pose.y_m + lookahead_m * s - obstacle.center_y_m;
    let r = obstacle.radius_m + lookahead_m + margin_m;
    let h = dx * dx + dy * dy - r * r;
    let row = Row {
        a: [
            2.0 * (dx * c + dy * s),                // d hdot_l / dv = 2 (p - c) . e1
            2.0 * lookahead_m * (-dx * s + dy * c), // d hdot_l / dw = 2 l (p - c) . e2
        ],
        b: -alpha * h,
    };
    (h, row)
}

/// What the robust tightening needs besides the pose (module docs of
/// `asmc_cbf::layer`): the box bound `[dx, dy, dth]` (m/s, m/s, rad/s) and the
/// body-frame tracking error `[ex, ey]` (m) of the pose against the reference the
/// plant's disturbance couples to.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Disturbance {
    pub bound: [f64; 3],
    pub err_m: [f64; 2],
}

/// [`lookahead`] tightened against every disturbance inside `d`'s box.
///
/// The plant moves the robot with `x' = f(x, u) + G d` (`asmc_cbf::layer` module
/// docs), so the look-ahead point moves as `p' = v e1 + l w e2 - dx e1 - dy e2
/// + dth (-ey e1 + ex e2 - l e2)` and, with `a = (a_v, a_w)` the row's gradient
/// (`a_v = 2 (p-c).e1`, `a_w = 2 l (p-c).e2`),
///
/// ```text
/// dhdot/ddx  = -a_v
/// dhdot/ddy  = -a_w / l
/// dhdot/ddth = -ey a_v + (ex - l) a_w / l
/// kappa = |a_v| dxbar + |a_w / l| dybar + |-ey a_v + (ex - l) a_w / l| dthbar
/// ```
///
/// `kappa` is the largest amount any `|d_i| <= dbar_i` can lower `hdot`, so the row
/// `a . u >= -alpha h + kappa` implies `hdot >= -alpha h` for all of them. It is
/// returned too (in the row's units): the filter drops it for the two rows of a
/// squeeze (`filter.rs`, `mark_squeezes`).
///
/// `distance = true` uses the distance form `h_d = |p - c| - r` instead of
/// `h_l = |p - c|^2 - r^2` (same zero set, so the same guarantee): its row is `h_l`'s
/// divided by `2 |p - c|` except the right-hand side, `-alpha h_d`, which allows a
/// closing speed of `alpha (|p - c| - r)` where `h_l` allows only
/// `alpha (|p - c| - r) (|p - c| + r) / (2 |p - c|)`, about half of it far away: the
/// squared form brakes a robot heading past an obstacle metres before it. The
/// returned barrier value is `h_l` (m^2) in both cases, for the log.
pub fn lookahead_robust(
    pose: &Pose,
    obstacle: &Obstacle,
    alpha: f64,
    lookahead_m: f64,
    margin_m: f64,
    d: &Disturbance,
    distance: bool,
) -> (f64, Row, f64) {
    let (h, mut row) = lookahead(pose, obstacle, alpha, lookahead_m, margin_m);
    if distance {
        let r = obstacle.radius_m + lookahead_m + margin_m;
        to_distance_form(&mut row, h, r, alpha);
    }
    let [av, aw] = row.a;
    let [dxb, dyb, dthb] = d.bound;
    let [ex, ey] = d.err_m;
    let l = lookahead_m;
    let kappa = av.abs() * dxb + (aw / l).abs() * dyb + (-ey * av + (ex - l) * aw / l).abs() * dthb;
    row.b += kappa;
    (h, row, kappa)
}

/// The row of the heading-aware barrier ([`asmc_cbf::layer::heading`], where the
/// argument is written out), tightened against `d`'s box:
/// `a_v v + a_w w >= -alpha h + kappa`. The returned value is `h (|x| + r) ` with
/// `x = d - L Psi`, `r` the keep radius: the sign and zero set of `h`, in m^2 like the
/// other formulations' logged values.
pub fn heading_robust(
    pose: &Pose,
    obstacle: &Obstacle,
    alpha: f64,
    lever_m: f64,
    margin_m: f64,
    d: &Disturbance,
) -> (f64, Row) {
    let r = obstacle.radius_m + margin_m;
    let b = asmc_cbf::layer::heading(pose, [obstacle.center_x_m, obstacle.center_y_m], r, lever_m);
    let [dxb, dyb, dthb] = d.bound;
    let [ex, ey] = d.err_m;
    let kappa =
        b.a_v.abs() * dxb + b.gq_e2.abs() * dyb + (-ey * b.a_v + ex * b.gq_e2 - b.a_w).abs() * dthb;
    let row = Row {
        a: [b.a_v, b.a_w],
        b: -alpha * b.h + kappa,
    };
    (b.h * ((b.h + r).abs() + r), row)
}

/// The hard centre row of [`asmc_cbf::config::CbfFormulation::Centre`]:
/// `h_c = |q - c|^2 - (R + margin)^2` on the robot centre `q`, `hdot_c = 2 v dpar`
/// (it can only brake: the yaw rate does not move the centre), tightened as
/// [`lookahead_robust`] with the centre's disturbance gradient
/// `dhdot/dd = (-2 dpar, -2 dperp, -2 ey dpar + 2 ex dperp)`.
/// At `u = 0` the untightened row reads `0 >= -alpha h_c`: braking is admissible.
pub fn centre(
    pose: &Pose,
    obstacle: &Obstacle,
    alpha: f64,
    margin_m: f64,
    d: &Disturbance,
    distance: bool,
) -> (f64, Row) {
    let (s, c) = pose.theta_rad.sin_cos();
    let dx = pose.x_m - obstacle.center_x_m;
    let dy = pose.y_m - obstacle.center_y_m;
    let r = obstacle.radius_m + margin_m;
    let h = dx * dx + dy * dy - r * r;
    let dpar = dx * c + dy * s;
    let dperp = -dx * s + dy * c;
    let [dxb, dyb, dthb] = d.bound;
    let [ex, ey] = d.err_m;
    let mut row = Row {
        a: [2.0 * dpar, 0.0],
        b: -alpha * h,
    };
    let mut g = 2.0; // the gradient's scale: 2 for h_c, 1 / |q - c| for the distance form
    if distance {
        to_distance_form(&mut row, h, r, alpha);
        g = 1.0 / (h + r * r).sqrt().max(1e-9);
    }
    let kappa = g * (dpar.abs() * dxb + dperp.abs() * dyb + (-ey * dpar + ex * dperp).abs() * dthb);
    row.b += kappa;
    (h, row)
}

/// Turn the row of `h = |x - c|^2 - r^2` into the row of `h_d = |x - c| - r`:
/// gradient divided by `2 |x - c|`, right-hand side `-alpha h_d`.
fn to_distance_form(row: &mut Row, h: f64, r: f64, alpha: f64) {
    let dist = (h + r * r).max(0.0).sqrt().max(1e-9);
    row.a = [row.a[0] / (2.0 * dist), row.a[1] / (2.0 * dist)];
    row.b = -alpha * (dist - r);
}

/// The paper's literal barrier data at one pose: `h` (eq. 78), the along-heading
/// distance `dpar` that eq. 79-80 use.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperBarrier {
    /// `h = (X-Xc)^2 + (Y-Yc)^2 - R^2`, m^2 (eq. 78).
    pub h: f64,
    /// `dpar = (X-Xc) cos th + (Y-Yc) sin th`, m.
    pub dpar_m: f64,
    /// Class-K gain alpha, 1/s.
    pub alpha: f64,
}

/// The paper's barrier at `pose` for one obstacle.
pub fn paper(pose: &Pose, obstacle: &Obstacle, alpha: f64) -> PaperBarrier {
    let (s, c) = pose.theta_rad.sin_cos();
    let dx = pose.x_m - obstacle.center_x_m;
    let dy = pose.y_m - obstacle.center_y_m;
    PaperBarrier {
        h: obstacle.h_paper(pose.x_m, pose.y_m),
        dpar_m: dx * c + dy * s,
        alpha,
    }
}

impl PaperBarrier {
    /// `g(u) = hddot + 2 alpha hdot + alpha^2 h` of eq. 77, with the paper's eq. 79
    /// `hdot = 2 v dpar` and eq. 80 `hddot = 2 v^2 + w hdot`.
    pub fn g(&self, u: Command) -> f64 {
        let (v, w) = (u.v_mps, u.w_radps);
        let hdot = 2.0 * v * self.dpar_m; // eq. 79
        let hddot = 2.0 * v * v + w * hdot; // eq. 80 as printed
        hddot + 2.0 * self.alpha * hdot + self.alpha * self.alpha * self.h // eq. 77
    }

    /// Gradient `[dg/dv, dg/dw]` of [`g`](Self::g).
    pub fn grad(&self, u: Command) -> [f64; 2] {
        let (v, w) = (u.v_mps, u.w_radps);
        [
            4.0 * v + 2.0 * w * self.dpar_m + 4.0 * self.alpha * self.dpar_m,
            2.0 * v * self.dpar_m,
        ]
    }

    /// The row `g(u0) + grad g(u0) . (u - u0) >= 0`: `g` linearised at `u0`.
    pub fn linearized(&self, u0: Command) -> Row {
        let a = self.grad(u0);
        Row {
            a,
            b: a[0] * u0.v_mps + a[1] * u0.w_radps - self.g(u0),
        }
    }
}

/// Projection of `u` onto the half-plane `row` in the metric `W = diag(weights)`:
/// `argmin (x - u)' W (x - u) s.t. a . x >= b`, i.e.
/// `x = u + lambda W^-1 a` with `lambda = max(0, (b - a . u) / (a' W^-1 a))`.
/// A row with zero gradient cannot move `u`, which is returned unchanged.
pub fn project(u: Command, row: &Row, weights: [f64; 2]) -> Command {
    let wa = [row.a[0] / weights[0], row.a[1] / weights[1]]; // W^-1 a
    let awa = row.a[0] * wa[0] + row.a[1] * wa[1]; // a' W^-1 a
    let gap = -row.residual(u); // b - a . u
                                // `awa > 0 && gap > 0`, written so that NaN also leaves `u` unchanged
    if awa.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
        || gap.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
    {
        return u;
    }
    let lambda = gap / awa;
    Command::new(u.v_mps + lambda * wa[0], u.w_radps + lambda * wa[1])
}

/// The barrier value whose sign the filter keeps `>= 0` for `obstacle` at `pose` under
/// `cfg`'s formulation (`margin_m` the full margin, sensor margin included): the
/// look-ahead `h_l`, the heading barrier's `h`, the centre row's `h_c` (the hard one)
/// or the paper's `h`. A start is inside the filter's safe set iff every value is
/// `>= 0`.
pub fn value(
    cfg: &asmc_cbf::config::CbfConfig,
    pose: &Pose,
    obstacle: &Obstacle,
    margin_m: f64,
) -> f64 {
    use asmc_cbf::config::CbfFormulation as F;
    let none = Disturbance::default();
    match cfg.formulation {
        F::Lookahead => lookahead(pose, obstacle, cfg.alpha, cfg.lookahead_m, margin_m).0,
        F::Heading => heading_robust(pose, obstacle, cfg.alpha, cfg.lookahead_m, margin_m, &none).0,
        F::Centre => centre(pose, obstacle, cfg.alpha, margin_m, &none, false).0,
        F::Paper => paper(pose, obstacle, cfg.alpha).h,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    const OBS: Obstacle = Obstacle {
        center_x_m: -4.0,
        center_y_m: 2.0,
        radius_m: 0.4,
    };

    #[test]
    fn lookahead_barrier_matches_hand_computed_values() {
        // Robot at (-5, 2) facing +X (straight at the centre, 1 m away), l = 0.3,
        // margin 0.05: p = (-4.7, 2), p - c = (-0.7, 0), h = 0.49 - 0.75^2 = -0.0725.
        let pose = Pose::new(-5.0, 2.0, 0.0);
        let (h, row) = lookahead(&pose, &OBS, 2.25, 0.3, 0.05);
        assert!((h - (0.49 - 0.5625)).abs() < 1e-12, "{h}");
        // a_v = 2 (p-c).e1 = -1.4; a_w = 2 l (p-c).e2 = 0; b = -alpha h = 0.163125.
        assert!((row.a[0] + 1.4).abs() < 1e-12, "{row:?}");
        assert!(row.a[1].abs() < 1e-12, "{row:?}");
        assert!((row.b - 2.25 * 0.0725).abs() < 1e-12, "{row:?}");
    }

    #[test]
    fn lookahead_row_steering_term_for_an_offset_obstacle() {
        // Robot at (-5, 1.5) facing +Y: p = (-5, 1.8), p - c = (-1, -0.2).
        // h = 1.04 - 0.75^2 = 0.4775; a_v = 2 (p-c).(0,1) = -0.4;
        // a_w = 2 * 0.3 * (p-c).(-1,0) = 0.6; b = -2.25 * 0.4775.
        let pose = Pose::new(-5.0, 1.5, FRAC_PI_2);
        let (h, row) = lookahead(&pose, &OBS, 2.25, 0.3, 0.05);
        assert!((h - 0.4775).abs() < 1e-12, "{h}");
        assert!((row.a[0] + 0.4).abs() < 1e-12, "{row:?}");
        assert!((row.a[1] - 0.6).abs() < 1e-12, "{row:?}");
        assert!((row.b + 2.25 * 0.4775).abs() < 1e-12, "{row:?}");
    }

    #[test]
    fn lookahead_row_is_the_time_derivative_of_h() {
        // Finite-difference check of hdot_l = a . u along the unicycle flow.
        let pose = Pose::new(-5.3, 2.7, 0.4);
        let u = Command::new(1.3, -0.7);
        let (h0, row) = lookahead(&pose, &OBS, 2.25, 0.3, 0.05);
        let dt = 1e-6;
        // exact flow of the unicycle for constant (v, w) over dt
        let th1 = pose.theta_rad + u.w_radps * dt;
        let x1 = pose.x_m + u.v_mps / u.w_radps * (th1.sin() - pose.theta_rad.sin());
        let y1 = pose.y_m - u.v_mps / u.w_radps * (th1.cos() - pose.theta_rad.cos());
        let (h1, _) = lookahead(&Pose::new(x1, y1, th1), &OBS, 2.25, 0.3, 0.05);
        let hdot_fd = (h1 - h0) / dt;
        let hdot = row.a[0] * u.v_mps + row.a[1] * u.w_radps;
        assert!((hdot_fd - hdot).abs() < 1e-5, "{hdot_fd} vs {hdot}");
    }

    #[test]
    fn projection_in_weighted_metric_by_hand() {
        // Row v + w >= 1, u = (0, 0), W = diag(10, 1): W^-1 a = (0.1, 1),
        // a' W^-1 a = 1.1, lambda = 1/1.1, x = (0.1/1.1, 1/1.1).
        let row = Row {
            a: [1.0, 1.0],
            b: 1.0,
        };
        let x = project(Command::ZERO, &row, [10.0, 1.0]);
        assert!((x.v_mps - 0.1 / 1.1).abs() < 1e-15, "{x:?}");
        assert!((x.w_radps - 1.0 / 1.1).abs() < 1e-15, "{x:?}");
        assert!(row.residual(x).abs() < 1e-15);
        // A satisfied row leaves u alone.
        let u = Command::new(2.0, 0.0);
        assert_eq!(project(u, &row, [10.0, 1.0]), u);
    }

    #[test]
    fn paper_condition_matches_eq_77_to_80_by_hand() {
        // Robot at (-5, 2) facing +X: h = 1 - 0.16 = 0.84, dpar = -1.
        let pose = Pose::new(-5.0, 2.0, 0.0);
        let b = paper(&pose, &OBS, 2.25);
        assert!((b.h - 0.84).abs() < 1e-12 && (b.dpar_m + 1.0).abs() < 1e-12);
        // u = (1, 0.5): hdot = -2, hddot = 2 + 0.5 * (-2) = 1,
        // g = 1 + 2 * 2.25 * (-2) + 2.25^2 * 0.84 = 1 - 9 + 4.2525 = -3.7475.
        let u = Command::new(1.0, 0.5);
        assert!((b.g(u) + 3.7475).abs() < 1e-12, "{}", b.g(u));
        // grad: dg/dv = 4 v + 2 w dpar + 4 alpha dpar = 4 - 1 - 9 = -6; dg/dw = 2 v dpar = -2.
        let gr = b.grad(u);
        assert!(
            (gr[0] + 6.0).abs() < 1e-12 && (gr[1] + 2.0).abs() < 1e-12,
            "{gr:?}"
        );
        // At u = 0 the condition reduces to alpha^2 h.
        assert!((b.g(Command::ZERO) - 2.25 * 2.25 * 0.84).abs() < 1e-12);
    }
}
