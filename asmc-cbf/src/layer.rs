//! Settings of the safety layer beyond the barrier rows themselves: the robust
//! tightening against the disturbance and the sensor (`[cbf.robust]`, issue 14) and the
//! preview shaping of the reference (`[cbf.shaping]`, issue 8), with the numbers both
//! derive from the rest of the scenario.
//!
//! # Robust rows: the bound and why the input box must be able to reject it
//!
//! The plant (`plant-proc`, `disturbed_rates`) moves the robot with body-frame rates
//! `p = v - dx - dth ey`, `q = dth ex - dy`, `r = w - dth`, where `(ex, ey)` is the
//! tracking error against the scenario's reference. So the disturbance enters the state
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
//! cover (the yaw disturbance couples to the error through the plant). A bound that
//! fails either inequality is refused at load time, naming the bound and the limits,
//! unless `accept_unguaranteed = true`. Beyond `E` the filter still tightens by the
//! actual error, and a row it cannot meet takes the QP's slack: counted as infeasible.
//!
//! # Sensor noise and measurement delay
//!
//! The filter evaluates its barriers at the measured pose. If the barrier point's
//! measured position is within `m` of the true one, inflating every radius by `m`
//! keeps the true `h >= 0` whenever the measured one is. With per-axis position
//! variance `s_p^2`, heading variance `s_th^2` and delay `tau`:
//! `m = n_sigma (sqrt(2) s_p + l s_th) + (v_max + l w_max) tau`; `n_sigma =
//! robust.noise_sigmas` (default 2). Gaussian noise is unbounded, so this is a
//! statistical statement, not a guarantee: `cbf-proc/tests/robust.rs` measures the
//! violation rate at the default.
//!
//! # Preview shaping
//!
//! See [`crate::shaping`].

pub use crate::config::{RobustConfig, ShapingConfig};

/// Eq. 83's peak magnitudes `(|dx|, |dy|, |dth|)` at `scale = 1`: m/s, m/s, rad/s.
pub const EQ83_PEAKS: [f64; 3] = [0.1, 0.05, 0.07];

/// The numbers the filter tightens by, resolved from the scenario.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Robustness {
    /// Box bound `[dx, dy, dth]`, m/s, m/s, rad/s (zeros: no tightening).
    pub bound: [f64; 3],
    /// Extra radius against sensor noise and delay, m.
    pub sensor_margin_m: f64,
}
