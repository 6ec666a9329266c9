//! Settings of the safety layer beyond the barrier rows themselves: the robust
//! tightening against the disturbance and the sensor (`[cbf.robust]`, issue 14) and the
//! preview shaping of the reference (`[cbf.shaping]`, issue 8), with the numbers both
//! derive from the rest of the scenario.
//!
//! # Robust rows: the bound and why the input box must be able to reject it
//!
//! The plant (`plant-proc`, `disturbed_rates`) moves the robot with body-frame rates
//! `p = v - dx - dth ey`, `q = dth ex - dy`, `r = w - dth`, where `(ex, ey)` is the
//! tracking error against the scenario's reference in the paper's error frame
//! (`plant.disturbance.frame = "error"`) and `(0, 0)` in the default body frame. So the
//! disturbance enters the state
//! `x = (X, Y, th)` as `x' = f(x, u) + G(x, e) d` with `d = (dx, dy, dth)` and the
//! columns `-e1`, `-e2` and `(-ey e1 + ex e2, -1)` (`e1`, `e2` the body axes). A box
//! bound `|d_i| <= dbar_i` is what `[cbf.robust]` states: by default eq. 83's peak
//! values `(0.1, 0.05, 0.07)` times `plant.disturbance.scale` (zero when the
//! disturbance is off), or `disturbance_bound` when given.
//!
//! A barrier row `a . u >= -alpha h` is tightened to `a . u >= -alpha h + kappa` with
//! `kappa = sum_i |dhdot/dd_i| dbar_i = sup_{|d_i| <= dbar_i} (-dhdot/dd . d)`, the
//! worst case of the disturbance's contribution to `hdot` over the box (cbf-proc
//! `barrier.rs` writes out the gradient of each row). Then `hdot >= -alpha h` holds for
//! every disturbance inside the bound, whatever its direction (Jankovic 2018), and
//! `h >= 0` stays forward invariant *provided the tightened row can be met inside the
//! input box* at `h = 0`. For the look-ahead row, whose gradient is
//! `(2 (p-c).e1, 2 l (p-c).e2)`, that is true in every orientation iff
//!
//! ```text
//! dx + dth E       <= v_max          (along the heading)
//! dy + dth (E + l) <= l w_max        (across it, through the look-ahead lever l)
//! ```
//!
//! with `E = robust.error_bound_m` the largest tracking error the guarantee is meant to
//! cover in the error frame (the yaw disturbance couples to the error through the
//! plant there); in the body frame `E = 0`, nothing couples, and the guarantee holds
//! whatever the tracking error, a robot held for seconds behind an obstacle included.
//! With eq. 83 at scale 1 and `w_max = 2` the second inequality needs
//! `l >= 0.05 / 1.93 = 0.026 m` in the body frame and `0.044 m` in the error frame
//! with `E = 0.5`: the default `l = 0.03` is for the body frame. A config file that
//! leaves `cbf.lookahead_m` out gets the least lever meeting the second inequality
//! when 0.03 does not (`CbfConfig::default_lookahead_m`). A bound that
//! fails either inequality is refused at load time, naming the bound and the limits,
//! unless `accept_unguaranteed = true`. Beyond `E` the filter still tightens by the
//! actual error, and a row it cannot meet takes the QP's slack: counted as infeasible.
//!
//! # Squeezes: where the robust rows would deadlock, input-to-state safety
//!
//! Two obstacles facing each other across a gap each tighten their row by `kappa`.
//! At the gap's middle both rows ask the look-ahead point to move away from both
//! obstacles at once, `a . u >= -alpha h + kappa` and `-a . u >= -alpha h + kappa`:
//! both can be met only if `alpha h >= kappa`. So the robust rows pass a gap only if
//! it is at least `2 (margin + l + kappa / alpha)` wide (0.170 m with the defaults:
//! margin 0.05, l 0.03, kappa about 0.052 across the gap, alpha 10), and in front of
//! a narrower one the filter's answer is `u = 0`, held as a stable equilibrium
//! (a deadlock, not a block: the untightened rows fit through anything wider than
//! `2 (margin + l)` = 0.16 m).
//!
//! cbf-proc (`filter.rs`, `mark_squeezes`) finds that situation geometrically at each
//! step: two obstacles `i`, `j` whose untightened passage is open,
//! `g = (|c_i - c_j| - R_i - R_j) / 2 - (margin + l) > 0`, but whose tightened one is
//! not, `2 alpha g < kappa_i + kappa_j`, with the look-ahead point near both (each
//! distance-form barrier below `2 kappa / alpha`) and between them (its projection onto
//! the segment of the centres inside it). For those two rows alone the tightening is
//! dropped this step. What remains is input-to-state safety (Kolathaya and Ames 2019):
//! an untightened row met gives `hdot >= -alpha h - kappa` for every disturbance in
//! the box, so the distance-form `h` never falls below `-kappa / alpha`, about 5 mm with
//! the defaults: the robot may enter the margin by that much while it passes, and never
//! the obstacle while `kappa / alpha < margin`. Everywhere else the rows stay robust
//! (`h >= 0`); `barrier_violations` counts the periods with `h < 0`. A gap the
//! untightened rows do not fit through (`g <= 0`) is never relaxed: the robot stops in
//! front of it, robustly.
//!
//! # Sensor noise and measurement delay
//!
//! The filter evaluates its barriers at the measured pose. If the barrier point's
//! measured position is within `m` of the true one, inflating every radius by `m`
//! keeps the true `h >= 0` whenever the measured one is. With per-axis position
//! variance `s_p^2`, heading variance `s_th^2` and delay `tau`:
//! `m = n_sigma (sqrt(2) s_p + l s_th) + (v_max + l w_max) tau`; `n_sigma =
//! robust.noise_sigmas` (default 2). Gaussian noise is unbounded, so this is a
//! statistical statement, not a guarantee: `lab/tests/layer.rs` measures the
//! violation rate at the default.
//!
//! That is the margin at the raw measurement. By default (`estimate_pose`) the filter
//! runs a pose observer that predicts with the applied command and blends the
//! measurement in, and its rows use the estimate with the observer's own margin:
//! the raw one in the first period, falling to about half of it within a few tenths
//! of a second ([`crate::estimate`] derives it).
//!
//! # Preview shaping
//!
//! See [`crate::shaping`].

pub use crate::config::{RobustConfig, ShapingConfig};
use crate::estimate::ObserverDesign;

/// Eq. 83's peak magnitudes `(|dx|, |dy|, |dth|)` at `scale = 1`: m/s, m/s, rad/s.
pub const EQ83_PEAKS: [f64; 3] = [0.1, 0.05, 0.07];

/// The numbers the filter tightens by, resolved from the scenario.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Robustness {
    /// Box bound `[dx, dy, dth]`, m/s, m/s, rad/s (zeros: no tightening).
    pub bound: [f64; 3],
    /// Extra radius against sensor noise and delay at the raw measurement, m (the
    /// observer's first period, and the whole run without it).
    pub sensor_margin_m: f64,
    /// The plant's yaw disturbance moves the robot by `dth x e` (the paper's error
    /// frame, `plant.disturbance.frame = "error"`): the rows then tighten by the
    /// tracking error too. `false` (the body frame): the error does not enter.
    pub error_coupling: bool,
    /// The pose observer the filter runs under sensor noise ([`crate::estimate`]);
    /// `None`: the rows use the raw measurement and `sensor_margin_m`.
    pub observer: Option<ObserverDesign>,
}

impl Robustness {
    /// The sensor margin once the observer has settled (`sensor_margin_m` without
    /// one), m: what the preview plans round and a view draws.
    pub fn settled_margin_m(&self) -> f64 {
        self.observer
            .map_or(self.sensor_margin_m, |o| o.stationary_margin_m())
    }
}

/// Softness `sigma` of the heading barrier's offset `L Psi(c)` (module docs of
/// [`heading`]): the offset falls from `L` (heading at the obstacle) to
/// `L sigma ln 2` (passing tangentially) to about 0 (heading away) over a band of
/// `|c| ~ 2 sigma`.
pub const HEADING_SOFTNESS: f64 = 0.15;

/// The heading-aware barrier of [`crate::config::CbfFormulation::Heading`] (issue 8):
///
/// ```text
/// h = d - r_c - L Psi(c),  d = |q - c_o|,  n = (q - c_o) / d,  c = n . e1,
/// Psi(c) = sigma ln(1 + exp(-c / sigma))   (a softplus of -c)
/// ```
///
/// `q` the robot centre, `e1` its heading, `r_c` the radius it must keep
/// (`R + margin + sensor margin`), `L` the lever (`cbf.lookahead_m`).
///
/// **Safe.** `Psi > 0`, so `h >= 0` implies `d >= r_c + L Psi(c) > r_c`: exact, no
/// triangle inequality. **Why it is tighter than the look-ahead point.** The look-ahead
/// barrier `|q + l e1 - c_o| - (r_c + l)` is, to first order in `l / d`,
/// `d - r_c - l (1 - c)`: the same shape with `Psi = 1 - c`, so it keeps `l` of extra
/// berth when passing tangentially (`c = 0`) and needs a gap of `2 (r_c - R + l)` to
/// drive through. The softplus keeps the look-ahead's `L` heading at the obstacle
/// (`c = -1`, where braking is due anyway) but only `L sigma ln 2` tangentially (0.015 m
/// at `L = 0.14`, `sigma = 0.15`) and about 0 heading away.
///
/// **Relative degree 1 in both inputs, braking admissible.** With `q' = v e1`,
/// `th' = w`: `n' = v (e1 - c n) / d` and `c' = v (1 - c^2) / d + w (n . e2)`, so
/// `hdot = a_v v + a_w w` with `a_v = c - L Psi'(c) (1 - c^2) / d` and
/// `a_w = -L Psi'(c) (n . e2)`; `Psi' = -1 / (1 + exp(c / sigma)) < 0`. At `u = 0`,
/// `hdot = 0`: a stop is always admissible from a safe state (undisturbed). Where the
/// robot passes tangentially, `|a_w| = L / 2`: the filter steers with the lever `L / 2`
/// as the look-ahead row steers with `l`.
///
/// **Robust.** The disturbance enters as `q' += -dx e1 - dy e2 + dth (-ey e1 + ex e2)`,
/// `th' += -dth` (module docs above), so with `g_q = dh/dq = n - L Psi' (e1 - c n) / d`
/// and `g_th = a_w`: `dhdot/ddx = -a_v`, `dhdot/ddy = -g_q . e2`,
/// `dhdot/ddth = g_q . (-ey e1 + ex e2) - g_th`, and the row is tightened by
/// `kappa = sum_i |dhdot/dd_i| dbar_i` (cbf-proc `barrier::heading_robust`). The
/// tightened row can be met in the box at `h = 0` iff
/// `|a_v| v_max + |a_w| w_max >= kappa`; [`heading_unrejectable`] checks that over every
/// heading at load time.
///
/// **Per obstacle.** That check, and so the robust guarantee, is for one row at a time.
/// Two rows can be unmeetable together: between two circles, one ahead (`c` near -1,
/// the row asks `v` to fall) and one beside and behind (`c` a little above 0, where the
/// turning lever `L |Psi'|` is small and the sideways push must be met by driving on),
/// the rows' `(a_v, a_w)` point nearly opposite ways, and with both tightened no input in
/// the box meets both. The QP then takes its slack, the step is reported `infeasible`,
/// and the push may carry the robot in (cbf-proc `tests/robust.rs`, the wedge test:
/// inside a circle within 12 s, in the body frame and in the error frame). The
/// look-ahead rows do not have this: they
/// act on one fully actuated point, so their half-planes in that point's velocity
/// share a side unless the two normals oppose, the squeeze the filter relaxes. One
/// reason the heading rows are a candidate, not the default.
pub fn heading(pose: &crate::Pose, center_m: [f64; 2], r_c: f64, lever_m: f64) -> HeadingBarrier {
    let (s, co) = pose.theta_rad.sin_cos();
    let w = [pose.x_m - center_m[0], pose.y_m - center_m[1]];
    let d = w[0].hypot(w[1]).max(1e-9);
    let n = [w[0] / d, w[1] / d];
    let c = n[0] * co + n[1] * s;
    let sp = -n[0] * s + n[1] * co;
    let (psi, _) = softplus_psi(c);
    let h = d - r_c - lever_m * psi;
    let [a_v, a_w, gq_e2] = heading_gradients(c, sp, d, lever_m);
    HeadingBarrier {
        h,
        dist_m: d,
        a_v,
        a_w,
        gq_e2,
    }
}

/// [`heading`]'s value and gradients at one pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingBarrier {
    /// `h = d - r_c - L Psi(c)`, m.
    pub h: f64,
    /// `d = |q - c_o|`, m.
    pub dist_m: f64,
    /// `dhdot/dv = g_q . e1`.
    pub a_v: f64,
    /// `dhdot/dw = dh/dth`, m/rad.
    pub a_w: f64,
    /// `g_q . e2`.
    pub gq_e2: f64,
}

/// `[a_v, a_w, g_q . e2]` of [`heading`] at `c = n . e1`, `sp = n . e2`, distance `d`.
fn heading_gradients(c: f64, sp: f64, d: f64, lever_m: f64) -> [f64; 3] {
    let dpsi = softplus_psi(c).1;
    [
        c - lever_m * dpsi * (1.0 - c * c) / d,
        -lever_m * dpsi * sp,
        sp * (1.0 + lever_m * dpsi * c / d),
    ]
}

/// `(Psi(c), Psi'(c))` of [`heading`], numerically stable.
pub fn softplus_psi(c: f64) -> (f64, f64) {
    let s = HEADING_SOFTNESS;
    let x = -c / s;
    let sp = x.max(0.0) + (-x.abs()).exp().ln_1p();
    let sig = 1.0 / (1.0 + (-x).exp());
    (s * sp, -sig)
}

/// The offset `L Psi(0)` of [`heading`] when passing tangentially, m.
pub fn heading_tangent_offset_m(lever_m: f64) -> f64 {
    lever_m * HEADING_SOFTNESS * std::f64::consts::LN_2
}

/// The first heading (cos of the angle to the outward normal, and the shortfall, m/s)
/// at which [`heading`]'s tightened row cannot be met in the box at `h = 0`, for an
/// obstacle of keep radius `r_c`, the bound `[dx, dy, dth]` and tracking errors up to
/// `e_max` in any direction; `None` when every heading is fine.
pub fn heading_unrejectable(
    bound: [f64; 3],
    e_max: f64,
    r_c: f64,
    lever_m: f64,
    v_max: f64,
    w_max: f64,
) -> Option<(f64, f64)> {
    let [dxb, dyb, dthb] = bound;
    for k in 0..=400 {
        let c = -1.0 + k as f64 / 200.0;
        let sp = (1.0 - c * c).max(0.0).sqrt();
        let d = r_c + lever_m * softplus_psi(c).0;
        let [a_v, a_w, gq_e2] = heading_gradients(c, sp, d, lever_m);
        let kappa =
            a_v.abs() * dxb + gq_e2.abs() * dyb + (e_max * a_v.hypot(gq_e2) + a_w.abs()) * dthb;
        let have = a_v.abs() * v_max + a_w.abs() * w_max;
        if have < kappa {
            return Some((c, kappa - have));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Pose;

    /// `h` along the disturbed unicycle's flow for a short time `dt`, from `pose`.
    fn h_after(pose: &Pose, u: [f64; 2], d: [f64; 3], e: [f64; 2], dt: f64) -> f64 {
        let (s, c) = pose.theta_rad.sin_cos();
        // q' = v e1 - dx e1 - dy e2 + dth (-ey e1 + ex e2), th' = w - dth
        let along = u[0] - d[0] - d[2] * e[1];
        let across = -d[1] + d[2] * e[0];
        let q = Pose::new(
            pose.x_m + dt * (along * c - across * s),
            pose.y_m + dt * (along * s + across * c),
            pose.theta_rad + dt * (u[1] - d[2]),
        );
        heading(&q, [0.0, 0.0], 0.5, 0.14).h
    }

    #[test]
    fn the_heading_rows_gradients_are_the_derivative_along_the_flow() {
        // Central differences of h along the flow against a_v v + a_w w and the
        // disturbance terms the robust row is tightened by, over poses around the circle.
        let dt = 1e-6;
        for k in 0..24 {
            let a = k as f64 * 0.26;
            let pose = Pose::new(0.6 * a.cos(), 0.6 * a.sin(), 0.7 * a + 0.3);
            let b = heading(&pose, [0.0, 0.0], 0.5, 0.14);
            let e = [0.3, -0.2];
            let rate = |u: [f64; 2], d: [f64; 3]| {
                (h_after(&pose, u, d, e, dt) - h_after(&pose, u, d, e, -dt)) / (2.0 * dt)
            };
            let tol = 1e-6;
            assert!(
                (rate([1.0, 0.0], [0.0; 3]) - b.a_v).abs() < tol,
                "a_v at {k}"
            );
            assert!(
                (rate([0.0, 1.0], [0.0; 3]) - b.a_w).abs() < tol,
                "a_w at {k}"
            );
            assert!(
                (rate([0.0, 0.0], [1.0, 0.0, 0.0]) + b.a_v).abs() < tol,
                "dx at {k}"
            );
            assert!(
                (rate([0.0, 0.0], [0.0, 1.0, 0.0]) + b.gq_e2).abs() < tol,
                "dy at {k}"
            );
            let dth = -e[1] * b.a_v + e[0] * b.gq_e2 - b.a_w;
            assert!(
                (rate([0.0, 0.0], [0.0, 0.0, 1.0]) - dth).abs() < tol,
                "dth at {k}"
            );
            // the safe set: h >= 0 only outside the keep radius
            assert!(b.h < 0.0 || b.dist_m > 0.5);
        }
    }

    #[test]
    fn the_default_bound_is_rejectable_and_a_large_one_is_not() {
        let (v, w) = (3.5, 2.0);
        assert_eq!(
            heading_unrejectable(EQ83_PEAKS, 0.5, 0.25, 0.14, v, w),
            None
        );
        assert!(heading_unrejectable([0.1, 0.5, 0.07], 0.5, 0.25, 0.14, v, w).is_some());
    }
}
