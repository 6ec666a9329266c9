//! `[cbf]`: the safety filter, with `[cbf.robust]` (tightening against the
//! disturbance bound and sensor noise) and `[cbf.shaping]` (preview shaping of the
//! reference). [`crate::layer`] explains what the robust and shaping numbers mean.

use super::check::{Checker, Invalid, Range};
use super::plant::PlantConfig;
use super::{one, yes};
use crate::estimate::ObserverDesign;
use crate::geometry::{InputLimits, Obstacle};
use crate::layer::{Robustness, EQ83_PEAKS};
use serde::{Deserialize, Serialize};

/// `cbf.alpha`, the class-K gain, 1/s.
pub const ALPHA: Range = Range::open_lo(0.0, 1000.0);
/// `cbf.lookahead_m`, m.
pub const LOOKAHEAD_M: Range = Range::open_lo(0.0, 5.0);
/// `cbf.margin_m`, m.
pub const MARGIN_M: Range = Range::closed(0.0, 5.0);
/// `cbf.weights`, each.
pub const WEIGHT: Range = Range::open_lo(0.0, 1e6);
/// `cbf.slack_weight`.
pub const SLACK_WEIGHT: Range = Range::closed(1.0, 1e12);
/// `cbf.robust.disturbance_bound`, each (m/s, m/s, rad/s).
pub const DISTURBANCE_BOUND: Range = Range::closed(0.0, 100.0);
/// `cbf.robust.error_bound_m`, m.
pub const ERROR_BOUND_M: Range = Range::closed(0.0, 100.0);
/// `cbf.robust.noise_sigmas`.
pub const NOISE_SIGMAS: Range = Range::closed(0.0, 10.0);
/// `cbf.shaping.clearance_m`, m.
pub const SHAPING_CLEARANCE_M: Range = Range::closed(0.0, 5.0);
/// `cbf.shaping.width_m`, m.
pub const SHAPING_WIDTH_M: Range = Range::open_lo(0.0, 100.0);
/// `cbf.shaping.max_offset_m`, m.
pub const SHAPING_MAX_OFFSET_M: Range = Range::closed(0.0, 100.0);
/// `cbf.shaping.retime_turn_fraction` (of `plant.w_max_radps`).
pub const RETIME_TURN_FRACTION: Range = Range::closed(0.1, 10.0);
/// `cbf.shaping.retime_speed_fraction` (of `plant.v_max_mps`).
pub const RETIME_SPEED_FRACTION: Range = Range::closed(0.1, 1.0);

/// Which barrier condition the filter enforces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CbfFormulation {
    /// Convex look-ahead barrier (PAPER-NOTES section 5): a true QP in (v, w).
    #[default]
    Lookahead,
    /// The paper's literal eq. 77/80 condition (bilinear; solved locally from u_nom).
    Paper,
    /// A hard row on the robot centre (`h = |q - c|^2 - (R + margin)^2`, brakes only)
    /// plus the look-ahead row as a soft steering row: dropped when both cannot be met.
    Centre,
    /// The heading-aware barrier `|q - c| - r - L Psi(heading)` on the robot centre
    /// (`asmc_cbf::layer::heading`), `L = lookahead_m`: tight when passing, the
    /// look-ahead's berth when heading at the obstacle.
    Heading,
}

/// `[cbf]`: the safety filter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CbfConfig {
    /// Filter the nominal command. Default true.
    #[serde(default = "yes")]
    pub enabled: bool,
    #[serde(default)]
    pub formulation: CbfFormulation,
    /// Class-K gain alpha, 1/s. Paper: 2.25 (`configs/paper/`). Product default 10:
    /// a first-order row lets the robot close on an obstacle at `alpha` times its gap
    /// at most, and at 2.25 a straight pass at 2.5-3 m/s then needs 0.4-0.5 m of extra
    /// berth (README "Safety layer"). Range [`ALPHA`].
    #[serde(default = "d_alpha")]
    pub alpha: f64,
    /// Look-ahead distance l of the barrier point, m. Default 0.03 (product; the paper
    /// configs use 0.3, the filter before the shaping layer), raised for a config file
    /// that leaves the key out to the least lever that rejects its disturbance bound
    /// when 0.03 cannot ([`CbfConfig::default_lookahead_m`]: a robot turning slower
    /// than 1.74 rad/s, or the error frame), range [`LOOKAHEAD_M`].
    /// Small is tight: the look-ahead point keeps `R + margin + l` and a gap needs
    /// `2 (margin + l)` (with the robust rows, through `relax_squeezes`). The lower
    /// limit is rejecting the disturbance across the heading,
    /// `l w_max >= dy + dth l` ([`crate::layer`]): 0.026 m for eq. 83 at scale 1 and
    /// `w_max = 2`, so 0.03 covers scale <= 1.15; a stated lever too short for the
    /// bound is refused at load time with a message that names the lever it needs.
    #[serde(default = "d_lookahead")]
    pub lookahead_m: f64,
    /// Extra safety margin added to every radius, m. Default 0.05, range [`MARGIN_M`].
    #[serde(default = "d_margin")]
    pub margin_m: f64,
    /// Diagonal weights `[W_v, W_w]` of the cost `(u - u_nom)' W (u - u_nom)`.
    /// Default `[10, 1]`: a change of v costs ten times a change of w, so the filter
    /// steers around an obstacle instead of braking in front of it (equal weights,
    /// the paper's cost, make it brake). Range [`WEIGHT`] each.
    #[serde(default = "d_weights")]
    pub weights: [f64; 2],
    /// Weight of the slack that keeps the QP feasible when the barrier and the input
    /// box conflict. The solver sees `min(slack_weight / max(weights), 1e3)`: larger
    /// values stall clarabel (cbf-proc `qp.rs` explains). Default 1e4 (with the
    /// default weights exactly the cap), range [`SLACK_WEIGHT`].
    #[serde(default = "d_slack")]
    pub slack_weight: f64,
    /// Barrier rows in distance form `|p - c| - r` (product default true) instead of
    /// the squared form `|p - c|^2 - r^2` (the paper's eq. 78 shape; `configs/paper/`).
    /// Same safe set; the distance form brakes far less far away (cbf-proc
    /// `barrier::lookahead_robust`).
    #[serde(default = "yes")]
    pub distance_barrier: bool,
    /// Break the filter's deadlock in front of an obstacle (product default true;
    /// `configs/paper/` false): when the rows take most of the forward speed away and
    /// the binding obstacle lies ahead, the QP's target turn rate becomes a full turn
    /// away from it, kept to one side while that row binds, backing off slowly where
    /// that turn is forbidden too (a V between two circles; cbf-proc `filter.rs`,
    /// "Escape"). The rows still decide what is safe.
    #[serde(default = "yes")]
    pub escape: bool,
    /// The escape for a robot held backing (product default true; `configs/paper/`
    /// false; only with `escape`): when the rows take most of the backing speed away
    /// and the binding obstacle lies behind, the full turn (asked at the speed the
    /// rows allow, not at the nominal's) swings the rear away from it, pulling forward
    /// slowly where that turn is forbidden too. A tracking law
    /// whose reference lies straight behind the robot backs it, its heading error
    /// sitting at the wrap, and held there it stood (cbf-proc `filter.rs`, "Escape").
    #[serde(default = "yes")]
    pub escape_backing: bool,
    /// Let the robot through a gap that the untightened rows fit through but the robust
    /// ones do not (`2 (margin + l) < gap < 2 (margin + l + kappa / alpha)`, 0.16 to
    /// 0.17 m with the defaults), where the robust rows would hold it in front: the two
    /// rows of such a squeeze drop their tightening while the robot is between them,
    /// keeping input-to-state safety (`h >= -kappa / alpha`, about 5 mm into the
    /// margin; [`crate::layer`], "Squeezes"). Product default true; `configs/paper/`
    /// false (it has no robust rows).
    #[serde(default = "yes")]
    pub relax_squeezes: bool,
    /// Bring a nominal command that lies outside the input box into it along its
    /// ray, `v` and `w` scaled by one factor, so the path keeps the curvature `w / v`
    /// the controller asked for, only slower; instead of clipping each axis on its
    /// own, which keeps the speed and turns less than asked. Default false: measured
    /// on the held-out scenarios it helps the ASMC and costs PD and backstepping, whose
    /// yaw rate sits at its limit for long stretches and which then crawl (README
    /// "Safety layer", H16). Only the QP's target changes; the rows decide what is
    /// safe.
    #[serde(default)]
    pub keep_curvature: bool,
    /// `[cbf.robust]`: tightening against the disturbance bound and sensor noise.
    #[serde(default)]
    pub robust: RobustConfig,
    /// `[cbf.shaping]`: preview shaping of the reference around the obstacles.
    #[serde(default)]
    pub shaping: ShapingConfig,
}

fn d_alpha() -> f64 {
    10.0
}
fn d_lookahead() -> f64 {
    0.03
}
fn d_margin() -> f64 {
    0.05
}
fn d_weights() -> [f64; 2] {
    [10.0, 1.0]
}
fn d_slack() -> f64 {
    1e4
}

impl CbfConfig {
    /// The look-ahead a config that leaves `cbf.lookahead_m` out gets: 0.03 m, or, when
    /// that lever cannot reject the disturbance bound across the heading
    /// (`dy + dth (E + l) <= l w_max`, [`crate::layer`]), the least one that can,
    /// `(dy + dth E) / (w_max - dth)`, raised by 1 % and rounded up to the millimetre
    /// (so the inequality holds with room, and the value reads well in the run's
    /// config.toml). 0.03 when no lever can (`w_max <= dth`, or the bound along the
    /// heading exceeds `v_max`; the load-time check then says why), when the guarantee
    /// is off (`robust.enabled = false`, `accept_unguaranteed`), for the heading
    /// formulation (its own check, over every heading), and when the plant's numbers
    /// are out of range (their own errors report it).
    pub fn default_lookahead_m(&self, plant: &PlantConfig) -> f64 {
        let floor = d_lookahead();
        if self.formulation == CbfFormulation::Heading || self.robust.accept_unguaranteed {
            return floor;
        }
        let [dx, dy, dth] = self.robust.bound(plant);
        let e = self.robust.coupled_error_m(plant);
        let (vmax, wmax) = (plant.v_max_mps, plant.w_max_radps);
        if !(wmax > dth && dx + dth * e <= vmax) {
            return floor;
        }
        let least = (dy + dth * e) / (wmax - dth);
        let l = (least * 1.01 * 1000.0).ceil() / 1000.0;
        if l.is_finite() && LOOKAHEAD_M.contains(l) {
            l.max(floor)
        } else {
            floor
        }
    }

    /// Whether a TOML file's text, parsed as `given`, states `cbf.lookahead_m`.
    pub fn states_lookahead(given: &toml::Value) -> bool {
        given
            .get("cbf")
            .and_then(|t| t.get("lookahead_m"))
            .is_some()
    }

    /// Keep a stated look-ahead as it is; give one left out the default for `plant`
    /// ([`Self::default_lookahead_m`]). A config file and a `lab suite --layer` file
    /// both settle theirs this way.
    pub fn settle_lookahead(&mut self, stated: bool, plant: &PlantConfig) {
        if !stated {
            self.lookahead_m = self.default_lookahead_m(plant);
        }
    }

    /// The filter as it was before the safety layer (issue 8/14): look-ahead 0.3 m, no
    /// robust tightening, no shaping. `configs/paper/` runs it as the paper's baseline.
    pub fn paper() -> Self {
        Self {
            alpha: 2.25,
            lookahead_m: 0.3,
            distance_barrier: false,
            escape: false,
            escape_backing: false,
            relax_squeezes: false,
            robust: RobustConfig {
                enabled: false,
                ..Default::default()
            },
            shaping: ShapingConfig {
                enabled: false,
                ..Default::default()
            },
            ..Self::default()
        }
    }
}

impl Default for CbfConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            formulation: CbfFormulation::Lookahead,
            alpha: d_alpha(),
            lookahead_m: d_lookahead(),
            margin_m: d_margin(),
            weights: d_weights(),
            slack_weight: d_slack(),
            distance_barrier: true,
            escape: true,
            escape_backing: true,
            relax_squeezes: true,
            keep_curvature: false,
            robust: RobustConfig::default(),
            shaping: ShapingConfig::default(),
        }
    }
}

/// `[cbf.robust]`: tightening of every barrier row ([`crate::layer`] explains it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobustConfig {
    /// Tighten the rows. Product default true; `configs/paper/` false (the paper's
    /// filter ignores the disturbance).
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Box bound `[dx m/s, dy m/s, dth rad/s]`; absent = derived from
    /// `[plant.disturbance]` (eq. 83 peaks times scale). Each in [`DISTURBANCE_BOUND`].
    #[serde(default)]
    pub disturbance_bound: Option<[f64; 3]>,
    /// Largest tracking error the guarantee covers, m ([`crate::layer`]). Default
    /// 0.5, range [`ERROR_BOUND_M`].
    #[serde(default = "half")]
    pub error_bound_m: f64,
    /// Standard deviations of sensor noise covered by the noise margin. Default 2,
    /// range [`NOISE_SIGMAS`].
    #[serde(default = "two")]
    pub noise_sigmas: f64,
    /// With sensor noise on, the filter's rows use its pose observer's estimate and
    /// margin ([`crate::estimate`]) instead of the raw measurement's. Default true;
    /// false: the raw measurement and `noise_sigmas (sqrt(2) s_p + l s_th)`.
    #[serde(default = "yes")]
    pub estimate_pose: bool,
    /// Run even when the input box cannot reject the bound (no guarantee). Default
    /// false: such a config is refused.
    #[serde(default)]
    pub accept_unguaranteed: bool,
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
            estimate_pose: true,
            accept_unguaranteed: false,
        }
    }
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

    /// The sensor margin for look-ahead `l` ([`crate::layer`]); 0 when disabled.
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
        noise + Self::delay_margin_m(plant, lookahead_m)
    }

    /// The delay term of the sensor margin, `(v_max + l w_max) delay`, m: how far the
    /// barrier point can move while the measurement is in flight.
    pub fn delay_margin_m(plant: &PlantConfig, lookahead_m: f64) -> f64 {
        (plant.v_max_mps + lookahead_m * plant.w_max_radps) * plant.measurement_delay_s
    }

    /// The tracking error the rows' bound covers, m: `error_bound_m` where the plant
    /// couples the yaw disturbance to the error (the paper's error frame), else 0.
    pub fn coupled_error_m(&self, plant: &PlantConfig) -> f64 {
        if plant.disturbance.couples_to_error() {
            self.error_bound_m
        } else {
            0.0
        }
    }

    /// The tightening for look-ahead `l` and control period `period_s` (the observer's
    /// prediction step).
    pub fn resolve(&self, plant: &PlantConfig, lookahead_m: f64, period_s: f64) -> Robustness {
        Robustness {
            bound: self.bound(plant),
            sensor_margin_m: self.sensor_margin_m(plant, lookahead_m),
            error_coupling: plant.disturbance.couples_to_error(),
            observer: self.observer(plant, lookahead_m, period_s),
        }
    }

    /// The pose observer's design ([`crate::estimate`]): with the rows tightened,
    /// `estimate_pose` and sensor noise on; else `None`.
    pub fn observer(
        &self,
        plant: &PlantConfig,
        lookahead_m: f64,
        period_s: f64,
    ) -> Option<ObserverDesign> {
        if !(self.enabled && self.estimate_pose && plant.noise.enabled) {
            return None;
        }
        let [dx, dy, dth] = self.bound(plant);
        let e = self.coupled_error_m(plant);
        Some(ObserverDesign::new(
            period_s,
            plant.measurement_delay_s,
            plant.noise.position_variance_m2.sqrt(),
            plant.noise.heading_variance_rad2.sqrt(),
            self.noise_sigmas,
            dx.hypot(dy),
            if e > 0.0 { dth } else { 0.0 },
            e,
            dth,
            plant.v_max_mps,
            lookahead_m,
            Self::delay_margin_m(plant, lookahead_m),
        ))
    }

    /// Range checks, then the rejectability check of [`crate::layer`] for look-ahead
    /// `l` (skipped when a field it reads failed, and without obstacles: then no row
    /// exists to guarantee).
    ///
    /// `heading_keep_m`: for the heading formulation, the smallest keep radius
    /// `R + margin + sensor margin` among the obstacles; the check is then
    /// [`crate::layer::heading_unrejectable`] over every heading instead of the two
    /// inequalities.
    pub fn check(
        &self,
        c: &mut Checker,
        plant: &PlantConfig,
        lookahead_m: f64,
        obstacles: bool,
        heading_keep_m: Option<f64>,
    ) {
        if let Some(b) = self.disturbance_bound {
            for (i, v) in b.iter().enumerate() {
                c.within(
                    &format!("cbf.robust.disturbance_bound[{i}]"),
                    *v,
                    DISTURBANCE_BOUND,
                );
            }
        }
        c.within(
            "cbf.robust.error_bound_m",
            self.error_bound_m,
            ERROR_BOUND_M,
        );
        c.within("cbf.robust.noise_sigmas", self.noise_sigmas, NOISE_SIGMAS);
        if !self.enabled
            || !obstacles
            || self.accept_unguaranteed
            || c.failed("cbf")
            || c.failed("plant")
        {
            return;
        }
        let [dx, dy, dth] = self.bound(plant);
        // The error enters the bound only where the plant couples the yaw term to it.
        let e = self.coupled_error_m(plant);
        let l = lookahead_m;
        let (vmax, wmax) = (plant.v_max_mps, plant.w_max_radps);
        if let Some(rc) = heading_keep_m {
            let unrejectable =
                crate::layer::heading_unrejectable([dx, dy, dth], e, rc, l, vmax, wmax);
            if let Some((cos, short)) = unrejectable {
                c.fail(
                    "cbf.robust.disturbance_bound",
                    format!(
                        "the bound [dx, dy, dth] = [{dx}, {dy}, {dth}] cannot be rejected by the \
                         input box |v| <= {vmax} m/s, |w| <= {wmax} rad/s by the heading barrier \
                         with lookahead_m = {l}, error_bound_m = {e} and keep radius {rc:.3} m: \
                         at heading cos = {cos:.3} to the obstacle's normal it lacks {short:.4} \
                         m/s; lower the bound or error_bound_m, raise lookahead_m, or set \
                         accept_unguaranteed = true to run without the guarantee"
                    ),
                );
            }
            return;
        }
        let along = dx + dth * e;
        let across = dy + dth * (e + l);
        if !(along <= vmax && across <= l * wmax) {
            // the smallest lever meeting the second inequality, when one exists
            let lever = if wmax > dth && along <= vmax {
                format!("lookahead_m >= {:.4}", (dy + dth * e) / (wmax - dth))
            } else {
                "no lookahead_m can".to_string()
            };
            c.fail(
                "cbf.robust.disturbance_bound",
                format!(
                    "the bound [dx, dy, dth] = [{dx}, {dy}, {dth}] cannot be rejected by the input \
                     box |v| <= {vmax} m/s, |w| <= {wmax} rad/s with lookahead_m = {l} and \
                     error_bound_m = {e}: it needs dx + dth E = {along:.4} <= v_max = {vmax} and \
                     dy + dth (E + l) = {across:.4} <= l w_max = {:.4} ({lever} reject it); \
                     lower the bound or error_bound_m, raise lookahead_m, or set \
                     accept_unguaranteed = true to run without the guarantee",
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
    /// look-ahead row lets a tangential pass through, m. Default 0.03, range
    /// [`SHAPING_CLEARANCE_M`].
    #[serde(default = "d_shape_clear")]
    pub clearance_m: f64,
    /// Smoothing length along the path (Gaussian standard deviation), m. Longer is
    /// gentler (lower heading error) but deforms more of the path. Default 0.6,
    /// range [`SHAPING_WIDTH_M`].
    #[serde(default = "d_shape_width")]
    pub width_m: f64,
    /// Largest sideways deformation, m: an obstacle set that needs more is left to the
    /// filter (which then stops the robot: `blocked`). Default 1.7 (1.5 until
    /// 2026-12-25, which left two open cases to stall in front of a cluster: seed 48's
    /// 205 of the suite, whose way round needs about 1.58 m, and a held-out one;
    /// README "Safety layer"), range [`SHAPING_MAX_OFFSET_M`].
    #[serde(default = "d_shape_max")]
    pub max_offset_m: f64,
    /// Retime the shaped reference in its steep spans ([`crate::retime`]): where the
    /// only clear passage turns sharply off the path, slow the reference's clock until
    /// its yaw rate is within `retime_turn_fraction` of `plant.w_max_radps`, then catch
    /// up at up to `retime_speed_fraction` of `plant.v_max_mps`. Product default true.
    #[serde(default = "yes")]
    pub retime: bool,
    /// Fastest yaw rate the retimed reference asks in a steep span, as a fraction of
    /// `plant.w_max_radps`. Default 1, range [`RETIME_TURN_FRACTION`].
    #[serde(default = "one")]
    pub retime_turn_fraction: f64,
    /// Fastest speed the retimed reference asks (catching up included), and the speed
    /// cap of a detour's search (`detour`), as a fraction of `plant.v_max_mps`.
    /// Default 1, range [`RETIME_SPEED_FRACTION`]: the robot, behind its reference,
    /// needs speed beyond the reference's to close the gap (at 0.75 a clock retimed
    /// round a 3 m/s reference cannot catch up; README, "Safety layer").
    #[serde(default = "d_retime_speed")]
    pub retime_speed_fraction: f64,
    /// Plan a window that no sideways bend passes cleanly and gently (no chain of
    /// normal intervals, each one the smoothing fits goes through a pass circle, or
    /// the only clear one is steep) in the plane instead ([`crate::detour`]), at up
    /// to `retime_speed_fraction` of `plant.v_max_mps`; its turns above
    /// `retime_turn_fraction` of `plant.w_max_radps` (the task's own within the
    /// detour's reach included) are retimed. Off, such a window keeps its steep bend,
    /// or the bend that went least deep, or stays unshaped, and the filter finds the
    /// way. Product default true.
    #[serde(default = "yes")]
    pub detour: bool,
    /// With `detour`, plan a window that nothing else passes through the narrow gaps
    /// between obstacles that the pass circles close but the filter's own pass discs
    /// (about radius + margin + `lookahead_m`) leave open, through the gap's middle
    /// and square to it
    /// ([`crate::detour::plan_narrow`]). Off, such a window stays unshaped and the
    /// filter alone meets the gap. Product default true (since 2026-12-22;
    /// `docs/layer/H9-no-narrow.toml` is the ablation).
    #[serde(default = "yes")]
    pub narrow: bool,
    /// Untie the loops the shaping ties into the path: where an offset on the inside
    /// of a bend folds the shaped path over itself and it crosses itself within 2 m
    /// of path, turning more than half a revolution more than the task's path, the
    /// shaped reference stands at the crossing instead and turns on the spot to the
    /// heading it leaves the loop with ([`crate::shaping::Loop`]; a crossing that
    /// leaves more than a right angle off the way in, a hairpin's, is kept), and
    /// the retiming runs the clock through that stand as fast as the turn allows.
    /// Off, it runs round the loop, and the robot that follows spins at the crossing.
    /// Product default true (since 2026-12-23; `docs/layer/H10-loops-kept.toml` is
    /// the ablation).
    #[serde(default = "yes")]
    pub untie_loops: bool,
    /// Where the shaping turns the reference's start more than 0.8 rad off the
    /// robot's start heading (a window that opens the run and leaves the start at a
    /// steep angle), stand at the start and turn on the spot to the reference's
    /// heading before setting off ([`crate::shaping::Shaped::turn_at_start`]; the
    /// retimed clock starts that much early and catches up). Needs `retime`. Off,
    /// the robot sets off along its own heading and is carried past the turn.
    /// Product default true (since 2026-12-23; `docs/layer/H11-no-start-turn.toml`
    /// is the ablation).
    #[serde(default = "yes")]
    pub turn_at_start: bool,
    /// Also count as steep (so retimed, with `retime`) where a bump's shaped reference
    /// turns faster than `retime_turn_fraction` of `plant.w_max_radps`, not only where
    /// it turns more than 0.8 rad off the path: at 3 m/s a gentle-looking bump asks
    /// 5 rad/s, and the robot loops out of the S-bend. Product default true (since
    /// 2026-12-22: on the suite it fixes more stalls than it makes, README, "Safety
    /// layer"; `docs/layer/H8-no-yaw-spans.toml` is the ablation).
    #[serde(default = "yes")]
    pub retime_yaw_spans: bool,
    /// Govern the tracked reference's clock ([`crate::govern`]): where the robot is more
    /// than 0.25 m behind its tracked sample along the track (the filter braked it at a
    /// circle, a turn cost it ground), the reference slows, down to a quarter of its
    /// pace, and catches up once the robot is back (at most twice its pace and
    /// `retime_speed_fraction` of `v_max`), so a late robot follows the passage in
    /// order instead of cutting across to where the reference is now. A robot that
    /// never falls that far behind tracks exactly the ungoverned reference. Default
    /// false, an experiment (since 2026-12-24): on the suite it fixes wrong-side stalls
    /// but makes more lag stalls on fast references, whose robot follows its passage
    /// and cannot win the time back (README, "Safety layer";
    /// `docs/layer/H12-governor.toml` turns it on).
    #[serde(default)]
    pub govern: bool,
    /// Replan from the robot ([`crate::govern`]): in a period in which the measured
    /// robot is more than 0.5 m (and at most 3 m) from its tracked sample, plan a path
    /// in the plane from where it is, the way it heads, back onto the tracked
    /// reference, round the pass circles (the detour search, [`crate::detour::replan`],
    /// on a thread of its own, taken up 0.1 s on), and track that until it rejoins; at
    /// most once a second, less often while no path is found. A robot that never gets
    /// 0.5 m from its sample tracks the tracked reference exactly. Not with `govern`
    /// (a config error: `govern = true` needs `replan = false`). Default true (since
    /// 2026-12-24: on the suite it fixes stalls and makes none, README, "Safety
    /// layer"; `docs/layer/H13-no-replan.toml` is the ablation).
    #[serde(default = "yes")]
    pub replan: bool,
}

fn d_retime_speed() -> f64 {
    1.0
}

fn d_shape_clear() -> f64 {
    0.03
}
fn d_shape_width() -> f64 {
    0.6
}
fn d_shape_max() -> f64 {
    1.7
}

impl Default for ShapingConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            clearance_m: d_shape_clear(),
            width_m: d_shape_width(),
            max_offset_m: d_shape_max(),
            retime: true,
            retime_turn_fraction: one(),
            retime_speed_fraction: d_retime_speed(),
            detour: true,
            narrow: true,
            untie_loops: true,
            turn_at_start: true,
            retime_yaw_spans: true,
            govern: false,
            replan: true,
        }
    }
}

impl ShapingConfig {
    pub fn check(&self, c: &mut Checker) {
        if self.govern && self.replan {
            c.fail(
                "cbf.shaping.govern",
                "the governor's clock and the replans from the robot are two answers to a \
                 robot off its reference, and only one runs: set cbf.shaping.replan = \
                 false to use govern = true",
            );
        }
        c.within(
            "cbf.shaping.clearance_m",
            self.clearance_m,
            SHAPING_CLEARANCE_M,
        );
        c.within("cbf.shaping.width_m", self.width_m, SHAPING_WIDTH_M);
        c.within(
            "cbf.shaping.max_offset_m",
            self.max_offset_m,
            SHAPING_MAX_OFFSET_M,
        );
        c.within(
            "cbf.shaping.retime_turn_fraction",
            self.retime_turn_fraction,
            RETIME_TURN_FRACTION,
        );
        c.within(
            "cbf.shaping.retime_speed_fraction",
            self.retime_speed_fraction,
            RETIME_SPEED_FRACTION,
        );
    }
}

impl CbfConfig {
    /// The safety layer's preview runs: the filter on, `[cbf.shaping]` on, and a
    /// formulation other than `paper` (the shaping's pass radii, and the governor that
    /// times its reference, need the layer's own rows).
    pub fn previews(&self) -> bool {
        self.enabled && self.shaping.enabled && self.formulation != CbfFormulation::Paper
    }

    /// Range checks of `[cbf]` and `[cbf.shaping]` (`[cbf.robust]` reads the plant and
    /// the obstacles too: [`RobustConfig::check`]).
    pub fn check(&self, c: &mut Checker) {
        c.within("cbf.alpha", self.alpha, ALPHA);
        c.within("cbf.lookahead_m", self.lookahead_m, LOOKAHEAD_M);
        c.within("cbf.margin_m", self.margin_m, MARGIN_M);
        c.within("cbf.weights[0]", self.weights[0], WEIGHT);
        c.within("cbf.weights[1]", self.weights[1], WEIGHT);
        c.within("cbf.slack_weight", self.slack_weight, SLACK_WEIGHT);
        self.shaping.check(c);
    }

    /// What a filter built from parts outside a validated scenario (tests, benchmarks)
    /// needs: `[cbf]` in range, the input box in range, the obstacles valid and at most
    /// [`super::MAX_OBSTACLES`]. A validated scenario has passed the same checks.
    pub fn check_filter(&self, obstacles: &[Obstacle], limits: InputLimits) -> Result<(), Invalid> {
        let mut c = Checker::default();
        self.check(&mut c);
        limits.check(&mut c);
        super::obstacles::check_obstacles(&mut c, obstacles);
        c.finish()
    }
}
