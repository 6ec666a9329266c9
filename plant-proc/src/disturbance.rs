//! The paper's disturbance schedule (eq. 83): a decaying longitudinal push for the
//! first 3 s, a lateral push from 6 s, and a constant yaw-rate disturbance from 10 s.
//!
//! ```text
//! dx  = 0.1 cos(0.1 t)   t < 3,          0 otherwise                 [m/s]
//! dy  = 0                t < 6,
//!       0.05             6 <= t <= 9,
//!       0.05 sin(0.1 t)  t > 9                                       [m/s]
//! dth = 0                t < 10,         0.07 otherwise              [rad/s]
//! ```
//!
//! How these enter the plant so that eq. 13-15 hold is in
//! [`crate::disturbed_rates`].

/// Times where a component of eq. 83 jumps, s. The plant splits RK4 substeps here.
pub const SWITCH_TIMES_S: [f64; 4] = [3.0, 6.0, 9.0, 10.0];

/// Eq. 83 at `t_s`, every term multiplied by `scale`: `[dx, dy, dth]` in m/s, m/s,
/// rad/s. The boundaries follow the paper: `dx` is off from `t = 3`, `dy = 0.05` on
/// the closed interval `[6, 9]`, `dth` is on from `t = 10`.
///
/// ```
/// let d = plant_proc::disturbance(10.0, 1.0);
/// assert_eq!(d[2], 0.07);
/// assert_eq!(plant_proc::disturbance(3.0, 1.0)[0], 0.0);
/// ```
pub fn disturbance(t_s: f64, scale: f64) -> [f64; 3] {
    disturbance_piece(t_s, t_s, scale)
}

/// Eq. 83 with the piece of each component chosen at `branch_t_s` and its formula
/// evaluated at `t_s`. Inside one RK4 step the plant picks the piece at the step's
/// midpoint, so the stage evaluations at a step's ends see the one-sided limit of
/// the piece that is active inside the step (RK4 then integrates a smooth function).
pub(crate) fn disturbance_piece(t_s: f64, branch_t_s: f64, scale: f64) -> [f64; 3] {
    let b = branch_t_s;
    let dx = if b < 3.0 {
        0.1 * (0.1 * t_s).cos()
    } else {
        0.0
    };
    let dy = if b < 6.0 {
        0.0
    } else if b <= 9.0 {
        0.05
    } else {
        0.05 * (0.1 * t_s).sin()
    };
    let dth = if b < 10.0 { 0.0 } else { 0.07 };
    [scale * dx, scale * dy, scale * dth]
}
