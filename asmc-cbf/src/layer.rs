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

use crate::config::{Checker, PlantConfig};
use serde::{Deserialize, Serialize};

/// Eq. 83's peak magnitudes `(|dx|, |dy|, |dth|)` at `scale = 1`: m/s, m/s, rad/s.
pub const EQ83_PEAKS: [f64; 3] = [0.1, 0.05, 0.07];

/// `[cbf.robust]`: tightening of every barrier row (module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobustConfig {
    /// Tighten the rows. Product default true; `configs/paper/` false (the paper's
    /// filter ignores the disturbance).
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Box bound `[dx m/s, dy m/s, dth rad/s]`; absent = derived from
    /// `[plant.disturbance]` (eq. 83 peaks times scale). Each in [0, 100].
    #[serde(default)]
    pub disturbance_bound: Option<[f64; 3]>,
    /// Largest tracking error the guarantee covers, m (module docs). Default 0.5,
    /// range [0, 100].
    #[serde(default = "half")]
    pub error_bound_m: f64,
    /// Standard deviations of sensor noise covered by the noise margin. Default 2,
    /// range [0, 10].
    #[serde(default = "two")]
    pub noise_sigmas: f64,
    /// Run even when the input box cannot reject the bound (no guarantee). Default
    /// false: such a config is refused.
    #[serde(default)]
    pub accept_unguaranteed: bool,
}

fn yes() -> bool {
    true
}
fn half() -> f64 {
    0.5
}
fn two() -> f64 {
    2.0
}

impl Default for RobustConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            disturbance_bound: None,
            error_bound_m: 0.5,
            noise_sigmas: 2.0,
            accept_unguaranteed: false,
        }
    }
}

/// The numbers the filter tightens by, resolved from the scenario.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Robustness {
    /// Box bound `[dx, dy, dth]`, m/s, m/s, rad/s (zeros: no tightening).
    pub bound: [f64; 3],
    /// Extra radius against sensor noise and delay, m.
    pub sensor_margin_m: f64,
}

impl RobustConfig {
    /// The disturbance bound in effect: the override, else eq. 83 times scale (zeros
    /// with the disturbance off or `enabled = false`).
    pub fn bound(&self, plant: &PlantConfig) -> [f64; 3] {
        if !self.enabled {
            return [0.0; 3];
        }
        if let Some(b) = self.disturbance_bound {
            return b;
        }
        if !plant.disturbance.enabled {
            return [0.0; 3];
        }
        EQ83_PEAKS.map(|p| p * plant.disturbance.scale)
    }

    /// The sensor margin for look-ahead `l` (module docs); 0 when disabled.
    pub fn sensor_margin_m(&self, plant: &PlantConfig, lookahead_m: f64) -> f64 {
        if !self.enabled {
            return 0.0;
        }
        let noise = if plant.noise.enabled {
            self.noise_sigmas
                * (std::f64::consts::SQRT_2 * plant.noise.position_variance_m2.sqrt()
                    + lookahead_m * plant.noise.heading_variance_rad2.sqrt())
        } else {
            0.0
        };
        let delay = (plant.v_max_mps + lookahead_m * plant.w_max_radps) * plant.measurement_delay_s;
        noise + delay
    }

    pub fn resolve(&self, plant: &PlantConfig, lookahead_m: f64) -> Robustness {
        Robustness {
            bound: self.bound(plant),
            sensor_margin_m: self.sensor_margin_m(plant, lookahead_m),
        }
    }

    /// Range checks, then the rejectability check of the module docs for look-ahead
    /// `l` (skipped when a field it reads failed, and without obstacles: then no row
    /// exists to guarantee).
    pub fn check(&self, c: &mut Checker, plant: &PlantConfig, lookahead_m: f64, obstacles: bool) {
        if let Some(b) = self.disturbance_bound {
            for (i, v) in b.iter().enumerate() {
                c.range(
                    &format!("cbf.robust.disturbance_bound[{i}]"),
                    *v,
                    0.0,
                    100.0,
                );
            }
        }
        c.range("cbf.robust.error_bound_m", self.error_bound_m, 0.0, 100.0);
        c.range("cbf.robust.noise_sigmas", self.noise_sigmas, 0.0, 10.0);
        if !self.enabled
            || !obstacles
            || self.accept_unguaranteed
            || c.failed("cbf")
            || c.failed("plant")
        {
            return;
        }
        let [dx, dy, dth] = self.bound(plant);
        let (e, l) = (self.error_bound_m, lookahead_m);
        let (vmax, wmax) = (plant.v_max_mps, plant.w_max_radps);
        let along = dx + dth * e;
        let across = dy + dth * (e + l);
        if !(along <= vmax && across <= l * wmax) {
            c.fail(
                "cbf.robust.disturbance_bound",
                format!(
                    "the bound [dx, dy, dth] = [{dx}, {dy}, {dth}] cannot be rejected by the input \
                     box |v| <= {vmax} m/s, |w| <= {wmax} rad/s with lookahead_m = {l} and \
                     error_bound_m = {e}: it needs dx + dth E = {along:.4} <= v_max = {vmax} and \
                     dy + dth (E + l) = {across:.4} <= l w_max = {:.4}; lower the bound or \
                     error_bound_m, raise lookahead_m, or set accept_unguaranteed = true to run \
                     without the guarantee",
                    l * wmax
                ),
            );
        }
    }
}

/// `[cbf.shaping]`: preview deformation of the reference around the obstacles
/// ([`crate::shaping`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShapingConfig {
    /// Shape the reference the controller tracks. Product default true; paper false.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Clearance the shaped path keeps beyond the radius at which the filter's
    /// look-ahead row lets a tangential pass through, m. Default 0.03, range [0, 5].
    #[serde(default = "d_shape_clear")]
    pub clearance_m: f64,
    /// Smoothing length along the path (Gaussian standard deviation), m. Longer is
    /// gentler (lower heading error) but deforms more of the path. Default 0.6,
    /// range (0, 100].
    #[serde(default = "d_shape_width")]
    pub width_m: f64,
    /// Largest sideways deformation, m: an obstacle set that needs more is left to the
    /// filter (which then stops the robot: `blocked`). Default 1.5, range [0, 100].
    #[serde(default = "d_shape_max")]
    pub max_offset_m: f64,
}

fn d_shape_clear() -> f64 {
    0.03
}
fn d_shape_width() -> f64 {
    0.6
}
fn d_shape_max() -> f64 {
    1.5
}

impl Default for ShapingConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            clearance_m: d_shape_clear(),
            width_m: d_shape_width(),
            max_offset_m: d_shape_max(),
        }
    }
}

impl ShapingConfig {
    pub fn check(&self, c: &mut Checker) {
        c.range("cbf.shaping.clearance_m", self.clearance_m, 0.0, 5.0);
        c.range_open_lo("cbf.shaping.width_m", self.width_m, 0.0, 100.0);
        c.range("cbf.shaping.max_offset_m", self.max_offset_m, 0.0, 100.0);
    }
}
