//! Scenario configuration in two stages (STYLE 6): a raw serde schema that refuses
//! unknown keys ([`RawScenario`], one module per section), then
//! [`RawScenario::validate`] into a typed [`Scenario`] whose every number has been
//! checked. Range checks are written as "value is inside the range", so NaN always
//! fails; each message names the field, the allowed range and the value.
//!
//! Each section's module holds its raw struct, its defaults, its `check` and its
//! ranges as `const` [`Range`]s: a range is written once, and the validation, its
//! message, the doc comments and the stages' constructors all read that constant.
//!
//! A [`Scenario`] cannot be built or changed outside this module: its fields are
//! private (read them through the getters), and a change goes through
//! [`Scenario::with`], which validates again.
//!
//! Every parameter documents its unit, default, valid range and source.
//!
//! A new section: its module here (struct with `#[serde(deny_unknown_fields)]`,
//! defaults, `const` ranges, `check(&self, &mut Checker)`), a field of
//! [`RawScenario`], one call in [`RawScenario::validate`], and a getter on
//! [`Scenario`].

// `!(x > lo)` is deliberate throughout: unlike `x <= lo` it is true for NaN, so a NaN
// can never pass a range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod cbf;
pub mod check;
pub mod controller;
pub mod hil;
pub mod live;
pub mod obstacles;
pub mod plant;
pub mod reference;
pub mod run;
pub mod tune;

pub use cbf::{CbfConfig, CbfFormulation, RobustConfig, ShapingConfig};
pub(crate) use check::show;
pub use check::{clip, Checker, FieldError, Invalid, Range};
pub use controller::{AsmcConfig, BacksteppingConfig, ControllerConfig, MpcConfig, PdConfig};
pub use hil::{HilConfig, LinkLoss};
pub use live::{ClockMode, LiveConfig, StageFailure};
pub use obstacles::ObstacleConfig;
pub use plant::{DisturbanceConfig, DisturbanceFrame, NoiseConfig, PlantConfig};
pub use reference::{InitialConfig, RawReference};
pub use run::{ControllerKind, RunConfig};
pub use tune::{TuneBounds, TuneConfig};

use crate::detour::DetourLimits;
use crate::geometry::{InputLimits, Obstacle, Pose};
use crate::layer::Robustness;
use crate::reference::{RefSample, Reference};
use crate::retime::{RetimeLimits, Warp};
use crate::shaping::{PassCircle, Shaped};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

/// Most obstacles a scenario may hold. The live messages carry one barrier value per
/// obstacle in a fixed-size array, so this bounds them.
pub const MAX_OBSTACLES: usize = 64;

/// Workspace half-size, m: every position of a scenario (start pose, obstacle
/// centres, reference centres, start points and waypoints) must be within
/// `[-WORKSPACE_M, WORKSPACE_M]` on each axis, far beyond any lab or field robot's
/// workspace and small enough that the metrics (squared errors) stay finite.
pub const WORKSPACE_M: f64 = 1e4;

/// Largest heading (start pose, offset, phase) in magnitude, rad (about 16 turns).
pub const HEADING_MAX_RAD: f64 = 100.0;

/// Longest run name, characters (it is a folder name).
pub const NAME_MAX: usize = 100;

/// Longest piece of the offending input an error message echoes, characters.
pub const ECHO_MAX: usize = 200;

fn one() -> f64 {
    1.0
}
fn yes() -> bool {
    true
}

/// What went wrong while loading a config.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("reading config {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("parsing config {path}: {message}")]
    Parse { path: String, message: String },
    #[error("invalid config {path}: {errors}")]
    Invalid { path: String, errors: Invalid },
    /// [`Scenario::with`]: the changed scenario (`name` = its `run.name`) is invalid.
    #[error("invalid config `{name}` after overrides: {errors}")]
    Override { name: String, errors: Invalid },
}

impl ConfigError {
    /// The per-field errors, when validation (not reading or parsing) failed.
    pub fn invalid(&self) -> Option<&Invalid> {
        match self {
            Self::Invalid { errors, .. } | Self::Override { errors, .. } => Some(errors),
            Self::Read { .. } | Self::Parse { .. } => None,
        }
    }
}

/// Fixed-size arrays given with more (or fewer) elements than the schema holds: serde
/// reads the first N and drops the rest, so compare the file's arrays with the parsed
/// scenario written back, path by path.
fn array_lengths(given: &toml::Value, parsed: &toml::Value, path: &str, c: &mut Checker) {
    match (given, parsed) {
        (toml::Value::Table(g), toml::Value::Table(p)) => {
            for (k, gv) in g {
                if let Some(pv) = p.get(k) {
                    let sub = if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    };
                    array_lengths(gv, pv, &sub, c);
                }
            }
        }
        (toml::Value::Array(g), toml::Value::Array(p)) => {
            if g.len() != p.len() {
                c.fail(
                    path,
                    format!("must have {} elements, got {}", p.len(), g.len()),
                );
                return;
            }
            for (i, (gv, pv)) in g.iter().zip(p).enumerate() {
                array_lengths(gv, pv, &format!("{path}[{i}]"), c);
            }
        }
        _ => {}
    }
}

// ---------------------------------------------------------------------------------
// Raw schema (what the TOML says).
// ---------------------------------------------------------------------------------

/// The whole scenario file, as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawScenario {
    pub run: RunConfig,
    pub reference: RawReference,
    #[serde(default)]
    pub initial: InitialConfig,
    #[serde(default)]
    pub plant: PlantConfig,
    #[serde(default)]
    pub controller: ControllerConfig,
    #[serde(default)]
    pub cbf: CbfConfig,
    #[serde(default)]
    pub obstacles: Vec<ObstacleConfig>,
    #[serde(default)]
    pub tune: TuneConfig,
    #[serde(default)]
    pub live: LiveConfig,
    /// `[hil]`: present = hardware in the loop (hil-gateway replaces controller-proc).
    #[serde(default)]
    pub hil: Option<HilConfig>,
    /// `[bridge]`: the Zenoh link of a split run (`runtime run --split`); see
    /// [`crate::bridge`]. Absent: the loopback-only defaults.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bridge: Option<crate::bridge::BridgeConfig>,
}

// ---------------------------------------------------------------------------------
// Validated scenario.
// ---------------------------------------------------------------------------------

/// A validated scenario: everything a stage needs, every number checked. Only
/// [`RawScenario::validate`] makes one (and [`Scenario::load`],
/// [`Scenario::from_toml_str`] and [`Scenario::with`], which call it); the getters
/// read it.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    raw: RawScenario,
    dt_s: f64,
    steps: usize,
    reference: Reference,
    initial: Pose,
    obstacles: Vec<Obstacle>,
    shaped: Option<Shaped>,
    warp: Option<Warp>,
    robust: Robustness,
}

impl Scenario {
    /// The raw config as validated (written into run folders as `config.toml`).
    pub fn raw(&self) -> &RawScenario {
        &self.raw
    }

    /// `run.name`.
    pub fn name(&self) -> &str {
        &self.raw.run.name
    }

    /// `run.duration_s`, s.
    pub fn duration_s(&self) -> f64 {
        self.raw.run.duration_s
    }

    /// `run.rate_hz`, Hz.
    pub fn rate_hz(&self) -> f64 {
        self.raw.run.rate_hz
    }

    /// Control period `1 / rate_hz`, s.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// Number of control periods, `round(duration_s * rate_hz)`.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// `run.seed`.
    pub fn seed(&self) -> u64 {
        self.raw.run.seed
    }

    /// `run.controller`: the nominal controller that runs.
    pub fn controller(&self) -> ControllerKind {
        self.raw.run.controller
    }

    /// The reference trajectory.
    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    /// The start pose (`[initial]` resolved against the reference).
    pub fn initial(&self) -> Pose {
        self.initial
    }

    /// The input box, from `plant.v_max_mps` and `plant.w_max_radps`.
    pub fn limits(&self) -> InputLimits {
        InputLimits {
            v_max_mps: self.raw.plant.v_max_mps,
            w_max_radps: self.raw.plant.w_max_radps,
        }
    }

    /// `[plant]`.
    pub fn plant(&self) -> &PlantConfig {
        &self.raw.plant
    }

    /// `[controller]`: every nominal controller's parameters.
    pub fn controllers(&self) -> &ControllerConfig {
        &self.raw.controller
    }

    /// `[cbf]`.
    pub fn cbf(&self) -> &CbfConfig {
        &self.raw.cbf
    }

    /// `[[obstacles]]`.
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    /// `[live]`.
    pub fn live(&self) -> &LiveConfig {
        &self.raw.live
    }

    /// `[tune]`: the PSO study's settings (used by `lab tune` only).
    pub fn tune(&self) -> &TuneConfig {
        &self.raw.tune
    }

    /// `[hil]`: hardware in the loop, when configured.
    pub fn hil(&self) -> Option<&HilConfig> {
        self.raw.hil.as_ref()
    }

    /// `[bridge]` of a split run (the loopback-only defaults when absent).
    pub fn bridge(&self) -> crate::bridge::BridgeConfig {
        self.raw.bridge.clone().unwrap_or_default()
    }

    /// The reference shaped around the obstacles (`[cbf.shaping]`), when there is
    /// anything to shape: the controller tracks it ([`Scenario::tracked_sample`]).
    pub fn shaped(&self) -> Option<&Shaped> {
        self.shaped.as_ref()
    }

    /// The filter's robust tightening, resolved from `[cbf.robust]` and `[plant]`.
    pub fn robust(&self) -> Robustness {
        self.robust
    }

    /// This scenario changed by `change` and validated again: the one way to override
    /// a validated scenario (command-line options, studies). The error keeps every
    /// field's failure.
    pub fn with(&self, change: impl FnOnce(&mut RawScenario)) -> Result<Scenario, ConfigError> {
        let mut raw = self.raw.clone();
        change(&mut raw);
        raw.validate_from(Some(self))
            .map_err(|errors| ConfigError::Override {
                name: raw.run.name.clone(),
                errors,
            })
    }

    /// The tracked reference's clock is governed ([`crate::govern`]): the safety
    /// layer's preview runs ([`CbfConfig::previews`]) and `cbf.shaping.govern`.
    pub fn governed(&self) -> bool {
        self.raw.cbf.previews() && self.raw.cbf.shaping.govern
    }

    /// The governor replans from the robot ([`crate::govern`]): the preview runs and
    /// `cbf.shaping.replan`.
    pub fn replans(&self) -> bool {
        self.raw.cbf.previews() && self.raw.cbf.shaping.replan
    }

    /// A fresh governor of this scenario's tracked reference ([`crate::govern`]): each
    /// run's executor keeps one and asks it for the sample to track each period.
    pub fn governor(&self) -> crate::govern::Governor {
        crate::govern::Governor::of(self)
    }

    /// The reference sample the controller tracks at `t_s`: the shaped reference when
    /// there is one (retimed in its steep spans, [`crate::retime`]), else the
    /// scenario's reference.
    pub fn tracked_sample(&self, t_s: f64) -> RefSample {
        match (&self.shaped, &self.warp) {
            (Some(sh), Some(w)) => w.apply(t_s, |t| sh.sample(t)),
            (Some(sh), None) => sh.sample(t_s),
            (None, _) => self.reference.sample(t_s),
        }
    }

    /// Radius at which the filter's row lets the robot centre pass an obstacle of
    /// radius `r` tangentially without acting, m: `r + margin + sensor margin` (the
    /// observer's settled one, [`Robustness::settled_margin_m`]) for the
    /// centre row, and for the look-ahead row (`h_l = |p - c|^2 - (r_c + l)^2`,
    /// `|p - c|^2 = |q - c|^2 + l^2` when passing tangentially)
    /// `sqrt(r_c^2 + 2 l r_c)`; for the heading barrier `r_c + L Psi(0)`.
    pub fn pass_radius_m(cbf: &CbfConfig, robust: &Robustness, r: f64) -> f64 {
        let rc = r + cbf.margin_m + robust.settled_margin_m();
        let l = cbf.lookahead_m;
        match cbf.formulation {
            CbfFormulation::Heading => rc + crate::layer::heading_tangent_offset_m(l),
            _ => (rc * rc + 2.0 * l * rc).sqrt(),
        }
    }

    /// The circles the preview plans round ([`crate::shaping`], and the governor's
    /// replans, [`crate::govern`]): each obstacle's pass radius plus
    /// `cbf.shaping.clearance_m`, keeping the pass radius as `keep_m`.
    pub fn pass_circles(
        cbf: &CbfConfig,
        robust: &Robustness,
        obstacles: &[Obstacle],
    ) -> Vec<PassCircle> {
        obstacles
            .iter()
            .map(|o| {
                let pass = Scenario::pass_radius_m(cbf, robust, o.radius_m);
                PassCircle {
                    center_m: [o.center_x_m, o.center_y_m],
                    radius_m: pass + cbf.shaping.clearance_m,
                    keep_m: pass,
                }
            })
            .collect()
    }

    /// Read, parse and validate a TOML file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: shown.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &shown)
    }

    /// Parse and validate TOML text; `origin` names it in errors. A `cbf.lookahead_m`
    /// the text leaves out is derived from its plant ([`CbfConfig::default_lookahead_m`]).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let parse_error = |e: &dyn fmt::Display| ConfigError::Parse {
            path: origin.to_string(),
            message: check::clip_message(&e.to_string()),
        };
        let given: toml::Value = toml::from_str(text).map_err(|e| parse_error(&e))?;
        let mut raw: RawScenario = toml::from_str(text).map_err(|e| parse_error(&e))?;
        raw.cbf
            .settle_lookahead(CbfConfig::states_lookahead(&given), &raw.plant);
        let mut c = Checker::default();
        if let Ok(parsed) = toml::Value::try_from(&raw) {
            array_lengths(&given, &parsed, "", &mut c);
        }
        c.finish()
            .and_then(|()| raw.validate())
            .map_err(|errors| ConfigError::Invalid {
                path: origin.to_string(),
                errors,
            })
    }

    /// The config as TOML, as it was run (after command-line overrides).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(&self.raw).unwrap_or_else(|e| format!("# not serialisable: {e}\n"))
    }

    /// Time of control period `k`, s.
    pub fn t_of(&self, k: usize) -> f64 {
        k as f64 * self.dt_s
    }
}

impl RawScenario {
    /// Check every field and build the typed scenario. All failures are reported at
    /// once.
    pub fn validate(&self) -> Result<Scenario, Invalid> {
        self.validate_from(None)
    }

    /// [`RawScenario::validate`], taking the shaped reference and its retiming from
    /// `prior` when this raw differs from `prior`'s only in `run.controller` and
    /// `run.seed`, which neither reads: planning them is most of a validation's time
    /// (the suite sets the controller of every case for each run, `lab::with_overrides`).
    fn validate_from(&self, prior: Option<&Scenario>) -> Result<Scenario, Invalid> {
        let mut c = Checker::default();
        let r = &self.run;
        r.check(&mut c);
        let period = 1.0 / r.rate_hz;
        let p = &self.plant;
        let rate_ok = !c.failed("run.rate_hz");
        p.check(&mut c, rate_ok.then_some(period));
        self.controller.check(&mut c);
        self.tune.check(&mut c);
        self.check_tune_c(&mut c);
        let f = &self.cbf;
        f.check(&mut c);
        let keep = (f.formulation == CbfFormulation::Heading).then(|| {
            let sensor = f.robust.sensor_margin_m(p, f.lookahead_m);
            let r_min = self
                .obstacles
                .iter()
                .map(|o| o.radius_m)
                .fold(f64::INFINITY, f64::min);
            r_min + f.margin_m + sensor
        });
        f.robust
            .check(&mut c, p, f.lookahead_m, !self.obstacles.is_empty(), keep);
        let obstacles: Vec<Obstacle> = self.obstacles.iter().map(|o| o.obstacle()).collect();
        obstacles::check_obstacles(&mut c, &obstacles);
        self.live.check(&mut c);
        if let Some(b) = &self.bridge {
            for (field, message) in b.problems() {
                c.fail(field, message);
            }
        }
        if let Some(h) = &self.hil {
            h.check(&mut c, period);
            if r.controller != ControllerKind::Asmc {
                c.fail(
                    "run.controller",
                    format!(
                        "must be \"asmc\" with [hil]: the board's firmware runs the ASMC, got \"{}\"",
                        r.controller
                    ),
                );
            }
        }
        let reference = self.reference.checked(&mut c);
        self.initial.check(&mut c);
        // The checks below combine fields; each runs when the fields it reads are sane,
        // so its error is listed together with the field errors.
        if let (Some(reference), false) = (&reference, c.failed("run.duration_s")) {
            check_speed(&mut c, reference, r.duration_s);
        }
        let initial = match (self.initial.pose, &reference) {
            _ if c.failed("initial") => None,
            (Some([x, y, th]), _) => Some(Pose::new(x, y, th)),
            (None, Some(reference)) => {
                let start = reference.sample(0.0);
                Some(Pose::new(
                    start.x_m + self.initial.offset[0],
                    start.y_m + self.initial.offset[1],
                    start.theta_rad + self.initial.offset[2],
                ))
            }
            (None, None) => None,
        };
        let robust = f.robust.resolve(p, f.lookahead_m, period);
        if let Some(initial) = initial {
            check_start_clear(&mut c, &initial, &obstacles);
            if f.enabled && f.formulation != CbfFormulation::Paper {
                check_start_safe(&mut c, &initial, &obstacles, f, &robust);
            }
        }
        c.finish()?;
        let (Some(reference), Some(initial)) = (reference, initial) else {
            unreachable!("a missing reference or start pose was reported as an error above");
        };
        let same_plan = prior.filter(|p| {
            let mut other = self.clone();
            other.run.controller = p.raw.run.controller;
            other.run.seed = p.raw.run.seed;
            other == p.raw
        });
        let (shaped, warp) = match same_plan {
            Some(p) => (p.shaped.clone(), p.warp.clone()),
            None => {
                let shaped = self.shaped(&reference, &obstacles, &robust).map(|mut sh| {
                    let f = &self.cbf.shaping;
                    if f.turn_at_start && f.retime {
                        let cap = f.retime_turn_fraction * self.plant.w_max_radps;
                        sh.turn_at_start(initial.theta_rad, cap);
                    }
                    sh
                });
                let warp = self.warp(shaped.as_ref());
                (shaped, warp)
            }
        };
        Ok(Scenario {
            raw: self.clone(),
            dt_s: period,
            steps: (r.duration_s * r.rate_hz).round() as usize,
            reference,
            initial,
            obstacles,
            shaped,
            warp,
            robust,
        })
    }

    /// `tune.bounds.c`'s lower bound against eq. 42's guard.
    fn check_tune_c(&self, c: &mut Checker) {
        let c_lo = self.tune.bounds.c[0];
        let c_ex_min = self.controller.asmc.c_ex_min;
        if c_lo.is_nan() || c_lo <= c_ex_min {
            c.fail(
                "tune.bounds.c",
                format!(
                    "lower bound must exceed controller.asmc.c_ex_min = {c_ex_min} (eq. 42's \
                     guard needs c > c_ex_min), got {}",
                    show(c_lo)
                ),
            );
        }
    }

    /// The shaped reference's retiming in its steep spans (`cbf.shaping.retime`), when
    /// it has any and the retimed clock differs from the task's in the run.
    fn warp(&self, shaped: Option<&Shaped>) -> Option<Warp> {
        let f = &self.cbf.shaping;
        let sh = shaped.filter(|sh| f.retime && !sh.steep_s.is_empty())?;
        let lim = RetimeLimits {
            w_max_radps: f.retime_turn_fraction * self.plant.w_max_radps,
            v_max_mps: f.retime_speed_fraction * self.plant.v_max_mps,
        };
        Warp::build_from(
            |t| sh.sample(t),
            self.run.duration_s,
            &lim,
            &sh.steep_s,
            sh.clock_start_s(),
        )
    }

    /// The reference shaped around the obstacles, when `[cbf.shaping]` is on and there
    /// is anything to shape.
    fn shaped(
        &self,
        reference: &Reference,
        obstacles: &[Obstacle],
        robust: &Robustness,
    ) -> Option<Shaped> {
        let f = &self.cbf;
        if !f.previews() {
            return None;
        }
        let circles = Scenario::pass_circles(f, robust, obstacles);
        Shaped::build(
            reference,
            &circles,
            self.run.duration_s,
            f.shaping.width_m,
            f.shaping.max_offset_m,
            f.shaping.detour.then_some(DetourLimits {
                v_max_mps: f.shaping.retime_speed_fraction * self.plant.v_max_mps,
                w_max_radps: f.shaping.retime_turn_fraction * self.plant.w_max_radps,
                narrow: f.shaping.narrow,
            }),
            (f.shaping.retime && f.shaping.retime_yaw_spans)
                .then_some(f.shaping.retime_turn_fraction * self.plant.w_max_radps),
        )
        .map(|mut sh| {
            if f.shaping.untie_loops {
                sh.untie_loops();
            }
            sh
        })
    }
}

/// The desired speed stays above 0.001 m/s over the run (eq. 9 divides by vd^2).
fn check_speed(c: &mut Checker, reference: &Reference, duration_s: f64) {
    let (vmin, tmin) = reference.min_speed(duration_s, 20_000);
    if !(vmin > 1e-3) {
        c.fail(
            "reference",
            format!(
                "desired speed vd must stay above 0.001 m/s over the run (eq. 9 divides \
                 by vd^2), but it is {vmin:.3e} m/s at t = {tmin:.3} s"
            ),
        );
    }
}

/// The start pose is outside every (valid) obstacle.
fn check_start_clear(c: &mut Checker, initial: &Pose, obstacles: &[Obstacle]) {
    for (i, o) in obstacles.iter().enumerate() {
        if c.failed(&format!("obstacles[{i}]")) {
            continue;
        }
        let cl = o.clearance_m(initial.x_m, initial.y_m);
        if !(cl > 0.0) {
            c.fail(
                "initial",
                format!(
                    "start pose ({:.3}, {:.3}) is inside obstacles[{i}] (centre ({}, {}), \
                     radius {}): clearance {cl:.3} m",
                    initial.x_m, initial.y_m, o.center_x_m, o.center_y_m, o.radius_m
                ),
            );
        }
    }
}

/// The filter's barrier at the start: the robot must start inside its safe set.
fn check_start_safe(
    c: &mut Checker,
    initial: &Pose,
    obstacles: &[Obstacle],
    f: &CbfConfig,
    robust: &Robustness,
) {
    for (i, o) in obstacles.iter().enumerate() {
        if c.failed(&format!("obstacles[{i}]"))
            || c.failed("cbf")
            || !(o.clearance_m(initial.x_m, initial.y_m) > 0.0)
        {
            continue;
        }
        if f.formulation == CbfFormulation::Heading {
            let rc = o.radius_m + f.margin_m + robust.sensor_margin_m;
            let h =
                crate::layer::heading(initial, [o.center_x_m, o.center_y_m], rc, f.lookahead_m).h;
            if !(h >= 0.0) {
                c.fail(
                    "initial",
                    format!(
                        "start pose ({:.3}, {:.3}, {:.3} rad) is inside the filter's heading \
                         barrier of obstacles[{i}] (centre ({}, {})): h = {h:.3} m < 0 (radius + \
                         margin = {rc:.3} m plus the heading offset)",
                        initial.x_m, initial.y_m, initial.theta_rad, o.center_x_m, o.center_y_m
                    ),
                );
            }
            continue;
        }
        let l = if f.formulation == CbfFormulation::Lookahead {
            f.lookahead_m
        } else {
            0.0
        };
        let (s, co) = initial.theta_rad.sin_cos();
        let d = (initial.x_m + l * co - o.center_x_m).hypot(initial.y_m + l * s - o.center_y_m);
        let r = o.radius_m + f.margin_m + robust.sensor_margin_m + l;
        if !(d >= r) {
            c.fail(
                "initial",
                format!(
                    "start pose ({:.3}, {:.3}, {:.3} rad) is inside the filter's inflated \
                     obstacles[{i}]: its barrier point is {d:.3} m from the centre ({}, {}), \
                     closer than radius + margin + lookahead = {r:.3} m",
                    initial.x_m, initial.y_m, initial.theta_rad, o.center_x_m, o.center_y_m
                ),
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MIN: &str = r#"
[run]
name = "t"
duration_s = 15.0
[reference]
kind = "paper_ellipse"
"#;

    #[test]
    fn minimal_config_takes_paper_defaults() {
        let s = Scenario::from_toml_str(MIN, "min").unwrap();
        assert_eq!(s.steps(), 750);
        assert_eq!(s.dt_s(), 0.02);
        assert_eq!(s.controllers().asmc, AsmcConfig::default());
        assert_eq!(
            s.initial(),
            Pose::new(6.0, 0.0, std::f64::consts::FRAC_PI_2)
        );
        assert!(s.obstacles().is_empty());
    }

    #[test]
    fn nan_is_refused_with_field_range_and_value() {
        let text = format!("{MIN}\n[cbf]\nalpha = nan\n");
        let e = Scenario::from_toml_str(&text, "x").unwrap_err().to_string();
        assert!(
            e.contains("cbf.alpha") && e.contains("(0, 1000]") && e.contains("NaN"),
            "{e}"
        );
    }

    #[test]
    fn the_governor_and_the_replans_are_refused_together() {
        let text = format!("{MIN}\n[cbf.shaping]\ngovern = true\nreplan = true\n");
        let e = Scenario::from_toml_str(&text, "x").unwrap_err().to_string();
        assert!(
            e.contains("cbf.shaping.govern") && e.contains("replan = false"),
            "{e}"
        );
        for (g, r) in [(true, false), (false, true)] {
            let text = format!("{MIN}\n[cbf.shaping]\ngovern = {g}\nreplan = {r}\n");
            assert!(Scenario::from_toml_str(&text, "x").is_ok(), "{g} {r}");
        }
    }

    #[test]
    fn several_errors_are_reported_together() {
        let text = format!("{MIN}\n[plant]\nv_max_mps = -1\nw_max_radps = 0\n");
        let e = Scenario::from_toml_str(&text, "x").unwrap_err().to_string();
        assert!(
            e.contains("plant.v_max_mps") && e.contains("plant.w_max_radps"),
            "{e}"
        );
    }

    #[test]
    fn unknown_keys_are_refused_everywhere() {
        for extra in ["[run2]\nx = 1\n", "[cbf]\nalfa = 1.0\n"] {
            let text = format!("{MIN}\n{extra}");
            let e = Scenario::from_toml_str(&text, "x").unwrap_err().to_string();
            assert!(e.contains("unknown field"), "{e}");
        }
        let text = MIN.replace(
            "kind = \"paper_ellipse\"",
            "kind = \"paper_line\"\nblend = 1.0",
        );
        let e = Scenario::from_toml_str(&text, "x").unwrap_err().to_string();
        assert!(e.contains("unknown field") && e.contains("blend"), "{e}");
    }

    #[test]
    fn an_override_of_controller_or_seed_keeps_the_plan_and_any_other_replans() {
        let text = format!("{MIN}\n[[obstacles]]\ncenter_m = [-4.0, 2.0]\nradius_m = 0.4\n");
        let s = Scenario::from_toml_str(&text, "x").unwrap();
        assert!(s.shaped().is_some());
        let run = |r: &mut RawScenario| {
            r.run.controller = ControllerKind::Pd;
            r.run.seed = 7;
        };
        let mut raw = s.raw().clone();
        run(&mut raw);
        // The reused plan is the one a validation from scratch makes.
        assert_eq!(s.with(run).unwrap(), raw.validate().unwrap());
        // A plan input changed with them is planned again.
        let wider = |r: &mut RawScenario| {
            run(r);
            r.cbf.shaping.width_m = 1.2;
        };
        let w = s.with(wider).unwrap();
        wider(&mut raw);
        assert_eq!(w, raw.validate().unwrap());
        assert_ne!(w.shaped(), s.shaped());
    }

    #[test]
    fn hil_requires_the_controller_the_firmware_runs() {
        let text = format!("{MIN}\n[hil]\nemulator = true\n").replace(
            "[run]\nname = \"t\"",
            "[run]\nname = \"t\"\ncontroller = \"pd\"",
        );
        let e = Scenario::from_toml_str(&text, "x").unwrap_err().to_string();
        assert!(e.contains("run.controller") && e.contains("asmc"), "{e}");
    }
}
