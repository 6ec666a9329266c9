//! Scenario configuration in two stages (STYLE 6): a raw serde schema that refuses
//! unknown keys, then [`RawScenario::validate`] into a typed [`Scenario`] whose every
//! number has been checked. Range checks are written as "value is inside the range", so
//! NaN always fails; each message names the field, the allowed range and the value.
//!
//! Every parameter documents its unit, default, valid range and source.

// `!(x > lo)` is deliberate throughout: unlike `x <= lo` it is true for NaN, so a NaN
// can never pass a range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::geometry::{InputLimits, Obstacle, Pose};
use crate::reference::{Reference, Segment};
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
}

/// One or more validation failures, each naming its field.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid(pub Vec<FieldError>);

impl fmt::Display for Invalid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, e) in self.0.iter().enumerate() {
            if i > 0 {
                write!(f, "; ")?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

impl std::error::Error for Invalid {}

/// A single field that failed validation.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldError {
    /// Dotted path of the field, e.g. `obstacles[0].radius_m`.
    pub field: String,
    pub message: String,
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

/// Collects field errors while validating.
#[derive(Default)]
pub struct Checker {
    errors: Vec<FieldError>,
}

impl Checker {
    /// Some error so far is on `field` or on a field under it (`field.` / `field[`).
    pub fn failed(&self, field: &str) -> bool {
        self.errors.iter().any(|e| {
            e.field == field
                || e.field
                    .strip_prefix(field)
                    .is_some_and(|rest| rest.starts_with('.') || rest.starts_with('['))
        })
    }

    pub fn fail(&mut self, field: impl Into<String>, message: impl Into<String>) {
        self.errors.push(FieldError {
            field: field.into(),
            message: message.into(),
        });
    }

    /// `lo <= value <= hi`; NaN fails.
    pub fn range(&mut self, field: &str, value: f64, lo: f64, hi: f64) {
        if !(value >= lo && value <= hi) {
            self.fail(
                field,
                format!(
                    "must be in [{}, {}], got {}",
                    show(lo),
                    show(hi),
                    show(value)
                ),
            );
        }
    }

    /// `lo < value <= hi`; NaN fails.
    pub fn range_open_lo(&mut self, field: &str, value: f64, lo: f64, hi: f64) {
        if !(value > lo && value <= hi) {
            self.fail(
                field,
                format!(
                    "must be in ({}, {}], got {}",
                    show(lo),
                    show(hi),
                    show(value)
                ),
            );
        }
    }

    /// Finite value; NaN and infinities fail.
    pub fn finite(&mut self, field: &str, value: f64) {
        if !value.is_finite() {
            self.fail(
                field,
                format!("must be a finite number, got {}", show(value)),
            );
        }
    }

    /// A position coordinate: within the workspace ([`WORKSPACE_M`]).
    pub fn position(&mut self, field: &str, value: f64) {
        self.range(field, value, -WORKSPACE_M, WORKSPACE_M);
    }

    /// A heading: within [`HEADING_MAX_RAD`] in magnitude.
    pub fn heading(&mut self, field: &str, value: f64) {
        self.range(field, value, -HEADING_MAX_RAD, HEADING_MAX_RAD);
    }

    /// `run.name`: it names the run's folder, so a plain file name.
    pub fn file_name(&mut self, field: &str, name: &str) {
        let plain = name
            .chars()
            .all(|ch| ch.is_ascii_alphanumeric() || matches!(ch, '-' | '_' | '.'));
        let problem = if name.trim().is_empty() {
            Some("must not be empty".to_string())
        } else if name.chars().count() > NAME_MAX {
            Some(format!(
                "must be at most {NAME_MAX} characters (it names the run's folder), got {}",
                name.chars().count()
            ))
        } else if !plain || name.starts_with('.') {
            Some(format!(
                "must be a plain file name (letters, digits, `-`, `_`, `.`, not starting with `.`): it names the run's folder under runs/, got \"{}\"",
                clip(&name.escape_default().to_string(), ECHO_MAX)
            ))
        } else {
            None
        };
        if let Some(m) = problem {
            self.fail(field, m);
        }
    }

    pub fn finish(self) -> Result<(), Invalid> {
        if self.errors.is_empty() {
            Ok(())
        } else {
            Err(Invalid(self.errors))
        }
    }
}

/// A number as a message shows it: short (`1e308`, not 309 digits).
fn show(v: f64) -> String {
    if v.is_nan() {
        "NaN".to_string()
    } else if v != 0.0 && v.is_finite() && !(1e-4..1e7).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// `text` cut to at most `max` characters (with how much was cut).
pub fn clip(text: &str, max: usize) -> String {
    let n = text.chars().count();
    if n <= max {
        return text.to_string();
    }
    let kept: String = text.chars().take(max).collect();
    format!("{kept}... ({} more characters)", n - max)
}

/// A parse error's message with every line cut to [`ECHO_MAX`] characters, at most
/// 20 lines (TOML errors quote the offending line, which may be huge).
fn clip_message(message: &str) -> String {
    let mut lines: Vec<String> = message
        .lines()
        .take(20)
        .map(|l| clip(l, ECHO_MAX))
        .collect();
    if message.lines().count() > 20 {
        lines.push("...".into());
    }
    lines.join("\n")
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

/// `[run]`: what to run and for how long.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Scenario name, used in reports and as the run folder's name.
    pub name: String,
    /// Run length, s. Paper: 15. Range (0, 3600].
    pub duration_s: f64,
    /// Control rate, Hz. Paper: 50. Range [1, 10000].
    #[serde(default = "default_rate_hz")]
    pub rate_hz: f64,
    /// Seed of the sensor noise (and of anything else random).
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Nominal controller.
    #[serde(default)]
    pub controller: ControllerKind,
}

fn default_rate_hz() -> f64 {
    50.0
}
fn default_seed() -> u64 {
    1
}

/// Which nominal controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControllerKind {
    /// Adaptive sliding mode control, eq. 27-43.
    #[default]
    Asmc,
    /// PD on body-frame errors (section 5).
    Pd,
    /// Kanayama backstepping (section 5).
    Backstepping,
    /// Linear MPC with the CBF condition as a constraint (eq. 86-88; `[controller.mpc]`).
    Mpc,
}

impl std::str::FromStr for ControllerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "asmc" => Ok(Self::Asmc),
            "pd" => Ok(Self::Pd),
            "backstepping" => Ok(Self::Backstepping),
            "mpc" => Ok(Self::Mpc),
            _ => Err(format!(
                "unknown controller `{s}` (expected asmc, pd, backstepping or mpc)"
            )),
        }
    }
}

impl fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Asmc => "asmc",
            Self::Pd => "pd",
            Self::Backstepping => "backstepping",
            Self::Mpc => "mpc",
        })
    }
}

/// `[reference]`: the trajectory to track; `kind` picks the shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum RawReference {
    /// The paper's ellipse, eq. 81-82 (no parameters).
    PaperEllipse {},
    /// The paper's line, eq. 84-85, corner smoothed over `corner_blend_s` (default 0.5 s).
    PaperLine {
        #[serde(default = "default_blend")]
        corner_blend_s: f64,
    },
    /// `X = cx + a cos(w t + phase)`, `Y = cy + b sin(w t + phase)`.
    Ellipse {
        #[serde(default)]
        center_m: [f64; 2],
        semi_axes_m: [f64; 2],
        omega_radps: f64,
        #[serde(default)]
        phase_rad: f64,
    },
    /// `X = start + velocity t`.
    Line {
        #[serde(default)]
        start_m: [f64; 2],
        velocity_mps: [f64; 2],
    },
    /// `X = cx + a sin(w t)`, `Y = cy + b sin(2 w t)`.
    FigureEight {
        #[serde(default)]
        center_m: [f64; 2],
        amplitude_m: [f64; 2],
        omega_radps: f64,
    },
    /// Piecewise-linear path through `points_m` at `speed_mps`, corners smoothed.
    Waypoints {
        points_m: Vec<[f64; 2]>,
        speed_mps: f64,
        #[serde(default = "default_blend")]
        corner_blend_s: f64,
    },
}

fn default_blend() -> f64 {
    0.5
}

/// `[initial]`: the start pose. Default: on the reference at t = 0 with zero error.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialConfig {
    /// Absolute start pose `[x_m, y_m, theta_rad]`; overrides `offset`.
    #[serde(default)]
    pub pose: Option<[f64; 3]>,
    /// Offset `[dx_m, dy_m, dtheta_rad]` from the reference's start pose.
    #[serde(default)]
    pub offset: [f64; 3],
}

/// `[plant]`: the simulated robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// RK4 substeps per control period. Default 10, range [1, 1000].
    #[serde(default = "default_substeps")]
    pub substeps: u32,
    /// Forward-speed limit, m/s. Paper: 3.5. Range (0, 100].
    #[serde(default = "default_v_max")]
    pub v_max_mps: f64,
    /// Yaw-rate limit, rad/s. Paper: 2. Range (0, 100].
    #[serde(default = "default_w_max")]
    pub w_max_radps: f64,
    #[serde(default)]
    pub disturbance: DisturbanceConfig,
    #[serde(default)]
    pub noise: NoiseConfig,
    /// Measurement delay, s: the pose measured at tick k is the true pose at
    /// `t_k - delay`. Paper HIL: 0.001. Default 0. Range [0, period).
    #[serde(default)]
    pub measurement_delay_s: f64,
}

fn default_substeps() -> u32 {
    10
}
fn default_v_max() -> f64 {
    3.5
}
fn default_w_max() -> f64 {
    2.0
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            substeps: default_substeps(),
            v_max_mps: default_v_max(),
            w_max_radps: default_w_max(),
            disturbance: DisturbanceConfig::default(),
            noise: NoiseConfig::default(),
            measurement_delay_s: 0.0,
        }
    }
}

/// `[plant.disturbance]`: the paper's schedule of eq. 83, scaled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DisturbanceConfig {
    /// Apply the eq. 83 disturbances. Default true (the paper's scenario).
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Multiplier on every disturbance term. Default 1, range [0, 100].
    #[serde(default = "one")]
    pub scale: f64,
}

impl Default for DisturbanceConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            scale: 1.0,
        }
    }
}

/// `[plant.noise]`: zero-mean white Gaussian sensor noise (paper section 7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    /// Add noise to the measured pose. Default false (the paper's simulation section
    /// has none; its HIL section does).
    #[serde(default)]
    pub enabled: bool,
    /// Position ("GPS") noise variance per axis, m^2. Paper: 0.002. Range [0, 1].
    #[serde(default = "default_pos_var")]
    pub position_variance_m2: f64,
    /// Heading ("encoder") noise variance, rad^2. Paper: 0.0025. Range [0, 1].
    #[serde(default = "default_head_var")]
    pub heading_variance_rad2: f64,
}

fn default_pos_var() -> f64 {
    0.002
}
fn default_head_var() -> f64 {
    0.0025
}

impl Default for NoiseConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            position_variance_m2: default_pos_var(),
            heading_variance_rad2: default_head_var(),
        }
    }
}

/// `[controller]`: parameters of every nominal controller; `run.controller` picks one.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    #[serde(default)]
    pub asmc: AsmcConfig,
    #[serde(default)]
    pub pd: PdConfig,
    #[serde(default)]
    pub backstepping: BacksteppingConfig,
    #[serde(default)]
    pub mpc: MpcConfig,
}

/// `[controller.asmc]`: adaptive sliding mode control, eq. 27-43. Defaults: Table 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AsmcConfig {
    /// lambda1, 1/s (eq. 37). Table 1: 0.2862. Range (0, 100].
    #[serde(default = "d_l1")]
    pub lambda1: f64,
    /// lambda2, 1/s (eq. 36). Table 1: 1. Range (0, 100].
    #[serde(default = "one")]
    pub lambda2: f64,
    /// c, m/rad (eq. 28). Table 1: 1. Range (0, 100].
    #[serde(default = "one")]
    pub c: f64,
    /// gamma1, adaptation rate of rho1 (eq. 40). Table 1: 0.5. Range [0, 100].
    #[serde(default = "d_g1")]
    pub gamma1: f64,
    /// gamma2, adaptation rate of rho2 (eq. 41). Table 1: 1. Range [0, 100].
    #[serde(default = "one")]
    pub gamma2: f64,
    /// Smallest `|c + ex|` used in eq. 42, m; the divisor is held at this magnitude
    /// (keeping its sign) when `c + ex` comes closer to 0. Default 0.05, range (0, c).
    #[serde(default = "d_guard")]
    pub c_ex_min: f64,
    /// Boundary-layer width phi: `sign(s)` becomes `sat(s/phi)`. 0 = off (the paper).
    /// Product default 0.05, range [0, 10].
    #[serde(default = "d_phi")]
    pub boundary_layer: f64,
    /// Leakage sigma: `rho' = gamma |s| - sigma rho`. 0 = off (the paper). Product
    /// default 0.05 1/s, range [0, 100].
    #[serde(default = "d_leak")]
    pub leakage: f64,
    /// Cap on each adaptive gain. Product default 5, range (0, 1000]; `inf` = no cap
    /// (the paper).
    #[serde(default = "d_rho_max")]
    pub rho_max: Option<f64>,
    /// Freeze the adaptation (eq. 40-41) in a period whose previous command was
    /// overridden: the applied command differed from the nominal one (the filter bound
    /// or the box clipped), so the error is not the controller's to learn from
    /// (conditional integration against wind-up). Product default true; the paper
    /// false.
    #[serde(default = "yes")]
    pub freeze_when_overridden: bool,
}

fn d_phi() -> f64 {
    0.05
}
fn d_leak() -> f64 {
    0.05
}
fn d_rho_max() -> Option<f64> {
    Some(5.0)
}

fn d_l1() -> f64 {
    0.2862
}
fn d_g1() -> f64 {
    0.5
}
fn d_guard() -> f64 {
    0.05
}
fn one() -> f64 {
    1.0
}
fn yes() -> bool {
    true
}

impl AsmcConfig {
    /// The paper's law exactly (Table 1, `sign()`, gains that only grow, no freeze):
    /// what `configs/paper/` runs.
    pub fn paper() -> Self {
        Self {
            boundary_layer: 0.0,
            leakage: 0.0,
            rho_max: None,
            freeze_when_overridden: false,
            ..Self::default()
        }
    }
}

impl Default for AsmcConfig {
    fn default() -> Self {
        Self {
            lambda1: d_l1(),
            lambda2: 1.0,
            c: 1.0,
            gamma1: d_g1(),
            gamma2: 1.0,
            c_ex_min: d_guard(),
            boundary_layer: d_phi(),
            leakage: d_leak(),
            rho_max: d_rho_max(),
            freeze_when_overridden: true,
        }
    }
}

/// `[controller.pd]`: PD on body-frame errors (section 5 gains). Structure (the paper
/// gives none): `v = vd cos eth + kpx ex + kdx d(ex)/dt`,
/// `w = wd + kpy ey + kdy d(ey)/dt + kpth eth`, derivatives by backward difference
/// (low-pass filtered with time constant `derivative_filter_s` when it is > 0).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PdConfig {
    #[serde(default = "d_kpx")]
    pub kpx: f64,
    #[serde(default = "d_kdx")]
    pub kdx: f64,
    #[serde(default = "d_kpy")]
    pub kpy: f64,
    #[serde(default = "d_kdy")]
    pub kdy: f64,
    #[serde(default = "d_kpth")]
    pub kpth: f64,
    /// Time constant of the derivative's low-pass filter, s; 0 = the plain backward
    /// difference (default).
    #[serde(default)]
    pub derivative_filter_s: f64,
}

fn d_kpx() -> f64 {
    3.7233
}
fn d_kdx() -> f64 {
    0.8001
}
fn d_kpy() -> f64 {
    1.6151
}
fn d_kdy() -> f64 {
    0.0773
}
fn d_kpth() -> f64 {
    4.0
}

impl Default for PdConfig {
    fn default() -> Self {
        Self {
            kpx: d_kpx(),
            kdx: d_kdx(),
            kpy: d_kpy(),
            kdy: d_kdy(),
            kpth: d_kpth(),
            derivative_filter_s: 0.0,
        }
    }
}

/// `[controller.backstepping]`: Kanayama form, `v = vd cos eth + kx ex`,
/// `w = wd + vd (ky ey + kth sin eth)`. Paper: kx 2, ky 4, kth 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BacksteppingConfig {
    #[serde(default = "d_kx")]
    pub kx: f64,
    #[serde(default = "d_ky")]
    pub ky: f64,
    #[serde(default = "one")]
    pub kth: f64,
}

fn d_kx() -> f64 {
    2.0
}
fn d_ky() -> f64 {
    4.0
}

impl Default for BacksteppingConfig {
    fn default() -> Self {
        Self {
            kx: 2.0,
            ky: 4.0,
            kth: 1.0,
        }
    }
}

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
    /// berth (README "Safety layer"). Range (0, 1000].
    #[serde(default = "d_alpha")]
    pub alpha: f64,
    /// Look-ahead distance l of the barrier point, m. Default 0.07 (product; the paper
    /// configs use 0.3, the filter before the shaping layer), range (0, 5].
    #[serde(default = "d_lookahead")]
    pub lookahead_m: f64,
    /// Extra safety margin added to every radius, m. Default 0.05, range [0, 5].
    #[serde(default = "d_margin")]
    pub margin_m: f64,
    /// Diagonal weights `[W_v, W_w]` of the cost `(u - u_nom)' W (u - u_nom)`.
    /// Default `[10, 1]`: a change of v costs ten times a change of w, so the filter
    /// steers around an obstacle instead of braking in front of it (equal weights,
    /// the paper's cost, make it brake). Range (0, 1e6] each.
    #[serde(default = "d_weights")]
    pub weights: [f64; 2],
    /// Weight of the slack that keeps the QP feasible when the barrier and the input
    /// box conflict. The solver sees `min(slack_weight / max(weights), 1e3)`: larger
    /// values stall clarabel (cbf-proc `qp.rs` explains). Default 1e4 (with the
    /// default weights exactly the cap), range [1, 1e12].
    #[serde(default = "d_slack")]
    pub slack_weight: f64,
    /// Barrier rows in distance form `|p - c| - r` (product default true) instead of
    /// the squared form `|p - c|^2 - r^2` (the paper's eq. 78 shape; `configs/paper/`).
    /// Same safe set; the distance form brakes far less far away (cbf-proc
    /// `barrier::lookahead_robust`).
    #[serde(default = "yes")]
    pub distance_barrier: bool,
    /// `[cbf.robust]`: tightening against the disturbance bound and sensor noise.
    #[serde(default)]
    pub robust: crate::layer::RobustConfig,
    /// `[cbf.shaping]`: preview shaping of the reference around the obstacles.
    #[serde(default)]
    pub shaping: crate::layer::ShapingConfig,
}

fn d_alpha() -> f64 {
    10.0
}
fn d_lookahead() -> f64 {
    0.07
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
    /// The filter as it was before the safety layer (issue 8/14): look-ahead 0.3 m, no
    /// robust tightening, no shaping. `configs/paper/` runs it as the paper's baseline.
    pub fn paper() -> Self {
        Self {
            alpha: 2.25,
            lookahead_m: 0.3,
            distance_barrier: false,
            robust: crate::layer::RobustConfig {
                enabled: false,
                ..Default::default()
            },
            shaping: crate::layer::ShapingConfig {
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
            robust: crate::layer::RobustConfig::default(),
            shaping: crate::layer::ShapingConfig::default(),
        }
    }
}

/// `[[obstacles]]`: one circle each.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleConfig {
    pub center_m: [f64; 2],
    /// Radius, m. Range (0, 1000].
    pub radius_m: f64,
}

/// How the live plant keeps time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClockMode {
    /// Absolute-deadline ticker on the wall clock; misses apply the failsafe.
    #[default]
    Realtime,
    /// Step only when command k has arrived: results equal the lab's.
    Lockstep,
}

/// What the supervisor does when a stage dies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StageFailure {
    #[default]
    Stop,
    Restart,
}

/// `[live]`: the multi-process runtime.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LiveConfig {
    #[serde(default)]
    pub clock: ClockMode,
    /// Periods the plant holds the last good command after a fault before braking to
    /// zero. Default 3, range [0, 1000].
    #[serde(default = "d_hold")]
    pub failsafe_hold_periods: u32,
    #[serde(default)]
    pub on_stage_failure: StageFailure,
    /// Bounded wait for every port to connect before the first tick, s. Default 10.
    #[serde(default = "d_connect")]
    pub connect_timeout_s: f64,
    /// Lockstep only: pace the ticks at `run.rate_hz` (true, default) or run as fast as
    /// the ring answers (false; `runtime run --rate-hz 0`). Realtime always paces.
    #[serde(default = "yes")]
    pub paced: bool,
    /// Lockstep only: longest wait for one period's command, s. A stage that is alive
    /// but hung (stopped, deadlocked) would otherwise stall the run for ever; after
    /// this the plant commands the robot to stop and ends the run with an error.
    /// Default 10, range (0, 3600].
    #[serde(default = "d_lockstep_timeout")]
    pub lockstep_timeout_s: f64,
    /// A run that completes with more than this fraction of its periods held or braked
    /// by the failsafe ends as `live.outcome = "degraded"` (exit status 3), not
    /// "completed". Default 0.01 (1 %), range [0, 1].
    #[serde(default = "d_degraded")]
    pub degraded_fraction: f64,
}

fn d_degraded() -> f64 {
    0.01
}

fn d_lockstep_timeout() -> f64 {
    10.0
}

fn d_hold() -> u32 {
    3
}
fn d_connect() -> f64 {
    10.0
}

impl Default for LiveConfig {
    fn default() -> Self {
        Self {
            clock: ClockMode::Realtime,
            failsafe_hold_periods: d_hold(),
            on_stage_failure: StageFailure::Stop,
            connect_timeout_s: d_connect(),
            paced: true,
            lockstep_timeout_s: d_lockstep_timeout(),
            degraded_fraction: d_degraded(),
        }
    }
}

/// What the HIL gateway does after `link_loss_periods` consecutive lost replies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkLoss {
    /// Stop publishing and exit non-zero: the plant's failsafe holds then brakes, and
    /// the supervisor ends the run naming the gateway.
    #[default]
    Stop,
    /// The host ASMC continues from the board's last reported adaptive gains (no jump);
    /// the gateway keeps trying to reconnect and hands back to the board when it can.
    Takeover,
}

/// `[hil]`: hardware in the loop (paper section 7). The `hil-gateway` process stands in
/// for `controller-proc` and forwards each state to the board over a serial link.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HilConfig {
    /// Serial port of the board, e.g. `/dev/ttyACM0`. Required unless `emulator`.
    #[serde(default)]
    pub port: Option<String>,
    /// UART baud; must equal the firmware's `make BAUD=` (default 1000000, exact at
    /// 16 MHz). The paper used 9600, which the link budget refuses at 50 Hz; the gateway
    /// also refuses a rate the board cannot make within 2.5 %. Range [300, 2000000].
    #[serde(default = "d_baud")]
    pub baud: u32,
    /// Run the firmware on an emulated ATmega328P (simavr) started by the gateway,
    /// instead of a real board on `port`. Default false.
    #[serde(default)]
    pub emulator: bool,
    /// Deadline for the board's reply after the state is sent, ms. Default 15, range
    /// (0, period).
    #[serde(default = "d_reply_timeout")]
    pub reply_timeout_ms: f64,
    /// Consecutive lost replies (timeout, bad frame) that count as a lost link.
    /// Default 3, range [1, 1000].
    #[serde(default = "d_hold")]
    pub link_loss_periods: u32,
    #[serde(default)]
    pub on_link_loss: LinkLoss,
    /// The board zeroes its output when no valid frame arrives for this long, ms.
    /// Default 100, range [1, 65535].
    #[serde(default = "d_board_watchdog")]
    pub board_watchdog_ms: u32,
    /// Largest fraction of the period the serial round trip may use (link budget).
    /// Default 0.5, range (0, 1].
    #[serde(default = "d_budget")]
    pub max_link_load: f64,
    /// Wait for the board's Ack at connect, s (a real UNO resets when the port opens
    /// and its bootloader takes 1-2 s). Default 5, range (0, 600].
    #[serde(default = "d_hil_connect")]
    pub connect_timeout_s: f64,
}

fn d_baud() -> u32 {
    1_000_000
}
fn d_reply_timeout() -> f64 {
    15.0
}
fn d_board_watchdog() -> u32 {
    100
}
fn d_budget() -> f64 {
    0.5
}
fn d_hil_connect() -> f64 {
    5.0
}

impl Default for HilConfig {
    fn default() -> Self {
        Self {
            port: None,
            baud: d_baud(),
            emulator: false,
            reply_timeout_ms: d_reply_timeout(),
            link_loss_periods: d_hold(),
            on_link_loss: LinkLoss::Stop,
            board_watchdog_ms: d_board_watchdog(),
            max_link_load: d_budget(),
            connect_timeout_s: d_hil_connect(),
        }
    }
}

impl HilConfig {
    fn check(&self, c: &mut Checker, period_s: f64) {
        if !(300..=2_000_000).contains(&self.baud) {
            c.fail(
                "hil.baud",
                format!("must be in [300, 2000000], got {}", self.baud),
            );
        }
        let period_ms = period_s * 1e3;
        if !(self.reply_timeout_ms > 0.0 && self.reply_timeout_ms < period_ms) {
            c.fail(
                "hil.reply_timeout_ms",
                format!(
                    "must be in (0, {period_ms}) (one control period), got {}",
                    show(self.reply_timeout_ms)
                ),
            );
        }
        if !(1..=1000).contains(&self.link_loss_periods) {
            c.fail(
                "hil.link_loss_periods",
                format!("must be in [1, 1000], got {}", self.link_loss_periods),
            );
        }
        if !(1..=65_535).contains(&self.board_watchdog_ms) {
            c.fail(
                "hil.board_watchdog_ms",
                format!("must be in [1, 65535], got {}", self.board_watchdog_ms),
            );
        }
        c.range_open_lo("hil.max_link_load", self.max_link_load, 0.0, 1.0);
        c.range_open_lo("hil.connect_timeout_s", self.connect_timeout_s, 0.0, 600.0);
        match (&self.port, self.emulator) {
            (None, false) => c.fail(
                "hil.port",
                "must name the board's serial port (e.g. \"/dev/ttyACM0\") unless hil.emulator = true",
            ),
            (Some(_), true) => c.fail(
                "hil.port",
                "must not be set when hil.emulator = true (the emulator makes its own pty)",
            ),
            (Some(p), false) if p.trim().is_empty() => c.fail("hil.port", "must not be empty"),
            _ => {}
        }
    }
}

// ---------------------------------------------------------------------------------
// Studies (issue 5): the MPC baseline and the PSO tuner. Both sections are optional;
// their defaults are documented field by field.
// ---------------------------------------------------------------------------------

/// `[controller.mpc]`: the linear MPC baseline of the paper's line study (eq. 86-88).
///
/// Each period it minimises, over a horizon of `N` periods,
/// `sum_k e_k' Q e_k + du_k' R du_k + e_N' (terminal_factor Q) e_N` for the body-frame
/// error kinematics (eq. 13-15) linearised about the reference, with `du = u - (vd, wd)`
/// the deviation from the reference's feed-forward, subject to the input box and (when
/// `cbf_constraint`) the look-ahead CBF condition of `[cbf]` at every predicted pose.
/// The paper gives no horizon or weights; the defaults below are ours.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MpcConfig {
    /// Prediction horizon N, control periods. Default 10 (0.2 s at 50 Hz), range
    /// [1, 200]; 0 is refused. Longer horizons see the obstacle earlier and, with the
    /// CBF rows at every predicted pose, swerve wider (measured: N = 25 doubles the
    /// ellipse RMSE).
    #[serde(default = "d_mpc_horizon")]
    pub horizon: usize,
    /// Diagonal error weights Q on `[ex, ey, eth]` (eq. 86), 1/m^2, 1/m^2, 1/rad^2.
    /// Default `[20, 20, 2]`, range [0, 1e6] each.
    #[serde(default = "d_mpc_q")]
    pub q: [f64; 3],
    /// Diagonal input weights R on `[v - vd, w - wd]` (eq. 86). Default `[10, 0.2]`:
    /// changing v costs more than changing w, so the MPC steers around an obstacle
    /// rather than braking in front of it (as the filter's `cbf.weights`; with
    /// `[1, 0.5]` it brakes and falls 1.7 m behind on the ellipse). Range (0, 1e6]
    /// each (R > 0 keeps the QP strictly convex).
    #[serde(default = "d_mpc_r")]
    pub r: [f64; 2],
    /// Terminal weight `Q_N = terminal_factor Q`. Default 5, range [0, 1e6].
    #[serde(default = "d_mpc_terminal")]
    pub terminal_factor: f64,
    /// Impose the CBF condition (eq. 88; our convex look-ahead form with `cbf.alpha`,
    /// `cbf.lookahead_m`, `cbf.margin_m`) at every predicted step. Default true.
    #[serde(default = "yes")]
    pub cbf_constraint: bool,
}

fn d_mpc_horizon() -> usize {
    10
}
fn d_mpc_q() -> [f64; 3] {
    [20.0, 20.0, 2.0]
}
fn d_mpc_r() -> [f64; 2] {
    [10.0, 0.2]
}
fn d_mpc_terminal() -> f64 {
    5.0
}

impl Default for MpcConfig {
    fn default() -> Self {
        Self {
            horizon: d_mpc_horizon(),
            q: d_mpc_q(),
            r: d_mpc_r(),
            terminal_factor: d_mpc_terminal(),
            cbf_constraint: true,
        }
    }
}

impl MpcConfig {
    /// Range checks of `[controller.mpc]`.
    pub fn check(&self, c: &mut Checker) {
        if !(1..=200).contains(&self.horizon) {
            c.fail(
                "controller.mpc.horizon",
                format!("must be in [1, 200] control periods, got {}", self.horizon),
            );
        }
        for (i, v) in self.q.iter().enumerate() {
            c.range(&format!("controller.mpc.q[{i}]"), *v, 0.0, 1e6);
        }
        for (i, v) in self.r.iter().enumerate() {
            c.range_open_lo(&format!("controller.mpc.r[{i}]"), *v, 0.0, 1e6);
        }
        c.range(
            "controller.mpc.terminal_factor",
            self.terminal_factor,
            0.0,
            1e6,
        );
    }
}

/// `[tune]`: particle swarm optimisation of the ASMC parameters jointly with the CBF
/// parameters (`lab tune`), over the paper's cost eq. 63 plus a safety penalty:
///
/// `J = sum_k (q1 ex^2 + q2 ey^2 + q3 eth^2 + b1 v^2 + b2 w^2) dt`
/// `  + penalty_weight * sum_k max(0, safety_margin_m - clearance_k) dt`
/// `  + collision_penalty` (once, if the robot centre entered an obstacle),
///
/// with the body-frame errors of the true pose (eq. 7-8) and the applied command.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TuneConfig {
    /// Swarm size. Paper: not given; default 30. Range [1, 10000]; 0 is refused.
    #[serde(default = "d_particles")]
    pub particles: usize,
    /// PSO iterations. Paper: 50. Range [1, 100000].
    #[serde(default = "d_iterations")]
    pub iterations: u64,
    /// Seed of the swarm's random numbers; the same seed repeats the run exactly.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Error weights `[q1, q2, q3]` of eq. 63. Paper: 5, 5, 5. Range [0, 1e6].
    #[serde(default = "d_tune_q")]
    pub q: [f64; 3],
    /// Input weights `[b1, b2]` of eq. 63. Paper: 2, 10. Range [0, 1e6].
    #[serde(default = "d_tune_b")]
    pub b: [f64; 2],
    /// Clearance below which the penalty applies, m. Default 0.05 (the default
    /// `cbf.margin_m`). Range [0, 10].
    #[serde(default = "d_margin")]
    pub safety_margin_m: f64,
    /// Weight of the margin violation, per m s. Default 1e4. Range [0, 1e12].
    #[serde(default = "d_penalty")]
    pub penalty_weight: f64,
    /// Added once when the run collides. Default 1e6. Range [0, 1e12].
    #[serde(default = "d_collision_penalty")]
    pub collision_penalty: f64,
    #[serde(default)]
    pub bounds: TuneBounds,
}

fn d_particles() -> usize {
    30
}
fn d_iterations() -> u64 {
    50
}
fn d_tune_q() -> [f64; 3] {
    [5.0, 5.0, 5.0]
}
fn d_tune_b() -> [f64; 2] {
    [2.0, 10.0]
}
fn d_penalty() -> f64 {
    1e4
}
fn d_collision_penalty() -> f64 {
    1e6
}

impl Default for TuneConfig {
    fn default() -> Self {
        Self {
            particles: d_particles(),
            iterations: d_iterations(),
            seed: default_seed(),
            q: d_tune_q(),
            b: d_tune_b(),
            safety_margin_m: d_margin(),
            penalty_weight: d_penalty(),
            collision_penalty: d_collision_penalty(),
            bounds: TuneBounds::default(),
        }
    }
}

/// `[tune.bounds]`: the search box, `[lower, upper]` per parameter (lower <= upper;
/// lower = upper fixes a parameter). The filter weights enter as the ratio
/// `weight_ratio = W_v / W_w` (the tuned config gets `weights = [ratio, 1]`): the QP's
/// optimum is unchanged when `W` is scaled, so only the ratio is a real parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TuneBounds {
    /// lambda1, 1/s. Default [0.05, 5].
    #[serde(default = "d_b_lambda")]
    pub lambda1: [f64; 2],
    /// lambda2, 1/s. Default [0.05, 5].
    #[serde(default = "d_b_lambda")]
    pub lambda2: [f64; 2],
    /// c, m/rad. Default [0.2, 5]; the lower bound must exceed `controller.asmc.c_ex_min`.
    #[serde(default = "d_b_c")]
    pub c: [f64; 2],
    /// gamma1. Default [0, 5].
    #[serde(default = "d_b_gamma")]
    pub gamma1: [f64; 2],
    /// gamma2. Default [0, 5].
    #[serde(default = "d_b_gamma")]
    pub gamma2: [f64; 2],
    /// CBF alpha, 1/s. Default [0.25, 10].
    #[serde(default = "d_b_alpha")]
    pub alpha: [f64; 2],
    /// Filter weight ratio W_v / W_w. Default [0.1, 100].
    #[serde(default = "d_b_ratio")]
    pub weight_ratio: [f64; 2],
    /// Look-ahead distance of the safety layer's rows, m. Default [0.05, 0.3].
    #[serde(default = "d_b_look")]
    pub lookahead_m: [f64; 2],
    /// Smoothing length of the preview shaping, m. Default [0.2, 2].
    #[serde(default = "d_b_width")]
    pub shaping_width_m: [f64; 2],
}

fn d_b_look() -> [f64; 2] {
    [0.05, 0.3]
}
fn d_b_width() -> [f64; 2] {
    [0.2, 2.0]
}

fn d_b_lambda() -> [f64; 2] {
    [0.05, 5.0]
}
fn d_b_c() -> [f64; 2] {
    [0.2, 5.0]
}
fn d_b_gamma() -> [f64; 2] {
    [0.0, 5.0]
}
fn d_b_alpha() -> [f64; 2] {
    [0.25, 10.0]
}
fn d_b_ratio() -> [f64; 2] {
    [0.1, 100.0]
}

impl Default for TuneBounds {
    fn default() -> Self {
        Self {
            lambda1: d_b_lambda(),
            lambda2: d_b_lambda(),
            c: d_b_c(),
            gamma1: d_b_gamma(),
            gamma2: d_b_gamma(),
            alpha: d_b_alpha(),
            weight_ratio: d_b_ratio(),
            lookahead_m: d_b_look(),
            shaping_width_m: d_b_width(),
        }
    }
}

impl TuneBounds {
    /// Parameter names in the order of [`TuneBounds::as_array`].
    pub const NAMES: [&'static str; 9] = [
        "lambda1",
        "lambda2",
        "c",
        "gamma1",
        "gamma2",
        "alpha",
        "weight_ratio",
        "lookahead_m",
        "shaping_width_m",
    ];

    /// The bounds in the order of [`TuneBounds::NAMES`].
    pub fn as_array(&self) -> [[f64; 2]; 9] {
        [
            self.lambda1,
            self.lambda2,
            self.c,
            self.gamma1,
            self.gamma2,
            self.alpha,
            self.weight_ratio,
            self.lookahead_m,
            self.shaping_width_m,
        ]
    }
}

impl TuneConfig {
    /// Range checks of `[tune]`. Each bound must lie inside the range its parameter
    /// accepts elsewhere in this schema, with lower <= upper.
    pub fn check(&self, c: &mut Checker) {
        if !(1..=10_000).contains(&self.particles) {
            c.fail(
                "tune.particles",
                format!("must be in [1, 10000], got {}", self.particles),
            );
        }
        if !(1..=100_000).contains(&self.iterations) {
            c.fail(
                "tune.iterations",
                format!("must be in [1, 100000], got {}", self.iterations),
            );
        }
        for (i, v) in self.q.iter().enumerate() {
            c.range(&format!("tune.q[{i}]"), *v, 0.0, 1e6);
        }
        for (i, v) in self.b.iter().enumerate() {
            c.range(&format!("tune.b[{i}]"), *v, 0.0, 1e6);
        }
        c.range("tune.safety_margin_m", self.safety_margin_m, 0.0, 10.0);
        c.range("tune.penalty_weight", self.penalty_weight, 0.0, 1e12);
        c.range("tune.collision_penalty", self.collision_penalty, 0.0, 1e12);
        // (lo_open, lo, hi): the parameter's own range elsewhere in the schema.
        let allowed: [(bool, f64, f64); 9] = [
            (true, 0.0, 100.0),
            (true, 0.0, 100.0),
            (true, 0.0, 100.0),
            (false, 0.0, 100.0),
            (false, 0.0, 100.0),
            (true, 0.0, 1000.0),
            (true, 0.0, 1e6),
            (true, 0.0, 5.0),
            (true, 0.0, 100.0),
        ];
        for ((name, [lo, hi]), (open, min, max)) in TuneBounds::NAMES
            .iter()
            .zip(self.bounds.as_array())
            .zip(allowed)
        {
            let field = format!("tune.bounds.{name}");
            let inside = |v: f64| {
                if open {
                    v > min && v <= max
                } else {
                    v >= min && v <= max
                }
            };
            let shown = if open {
                format!("({min}, {max}]")
            } else {
                format!("[{min}, {max}]")
            };
            if !(inside(lo) && inside(hi)) {
                c.fail(
                    &field,
                    format!(
                        "both bounds must be in {shown}, got [{}, {}]",
                        show(lo),
                        show(hi)
                    ),
                );
            } else if lo > hi {
                c.fail(
                    &field,
                    format!("lower bound {lo} is greater than upper bound {hi}"),
                );
            }
        }
    }
}

// ---------------------------------------------------------------------------------
// Validated scenario.
// ---------------------------------------------------------------------------------

/// A validated scenario: everything a stage needs, every number checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// The raw config as loaded (written into run folders as `config.toml`).
    pub raw: RawScenario,
    pub name: String,
    pub duration_s: f64,
    pub rate_hz: f64,
    /// Control period `1 / rate_hz`, s.
    pub dt_s: f64,
    /// Number of control periods, `round(duration_s * rate_hz)`.
    pub steps: usize,
    pub seed: u64,
    pub controller: ControllerKind,
    pub reference: Reference,
    pub initial: Pose,
    pub limits: InputLimits,
    pub plant: PlantConfig,
    pub controllers: ControllerConfig,
    pub cbf: CbfConfig,
    pub obstacles: Vec<Obstacle>,
    pub live: LiveConfig,
    /// `[tune]`: the PSO study's settings (used by `lab tune` only).
    pub tune: TuneConfig,
    /// Hardware in the loop, when configured.
    pub hil: Option<HilConfig>,
    /// The reference shaped around the obstacles (`[cbf.shaping]`), when there is
    /// anything to shape: the controller tracks it ([`Scenario::tracked_sample`]).
    pub shaped: Option<crate::shaping::Shaped>,
    /// The filter's robust tightening, resolved from `[cbf.robust]` and `[plant]`.
    pub robust: crate::layer::Robustness,
}

impl Scenario {
    /// The reference sample the controller tracks at `t_s`: the shaped reference when
    /// there is one, else the scenario's reference.
    pub fn tracked_sample(&self, t_s: f64) -> crate::reference::RefSample {
        match &self.shaped {
            Some(sh) => sh.sample(t_s),
            None => self.reference.sample(t_s),
        }
    }

    /// Radius at which the filter's row lets the robot centre pass an obstacle of
    /// radius `r` tangentially without acting, m: `r + margin + sensor margin` for the
    /// centre row, and for the look-ahead row (`h_l = |p - c|^2 - (r_c + l)^2`,
    /// `|p - c|^2 = |q - c|^2 + l^2` when passing tangentially)
    /// `sqrt(r_c^2 + 2 l r_c)`.
    pub fn pass_radius_m(cbf: &CbfConfig, robust: &crate::layer::Robustness, r: f64) -> f64 {
        let rc = r + cbf.margin_m + robust.sensor_margin_m;
        let l = cbf.lookahead_m;
        (rc * rc + 2.0 * l * rc).sqrt()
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

    /// Parse and validate TOML text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let parse_error = |e: &dyn fmt::Display| ConfigError::Parse {
            path: origin.to_string(),
            message: clip_message(&e.to_string()),
        };
        let given: toml::Value = toml::from_str(text).map_err(|e| parse_error(&e))?;
        let raw: RawScenario = toml::from_str(text).map_err(|e| parse_error(&e))?;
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
        let mut c = Checker::default();
        let r = &self.run;
        c.file_name("run.name", &r.name);
        c.range_open_lo("run.duration_s", r.duration_s, 0.0, 3600.0);
        c.range("run.rate_hz", r.rate_hz, 1.0, 10_000.0);
        if !c.failed("run.duration_s")
            && !c.failed("run.rate_hz")
            && (r.duration_s * r.rate_hz).round() < 1.0
        {
            c.fail(
                "run.duration_s",
                format!(
                    "must be at least one control period (1 / run.rate_hz = {} s), got {}",
                    show(1.0 / r.rate_hz),
                    show(r.duration_s)
                ),
            );
        }

        let p = &self.plant;
        if !(1..=1000).contains(&p.substeps) {
            c.fail(
                "plant.substeps",
                format!("must be in [1, 1000], got {}", p.substeps),
            );
        }
        c.range_open_lo("plant.v_max_mps", p.v_max_mps, 0.0, 100.0);
        c.range_open_lo("plant.w_max_radps", p.w_max_radps, 0.0, 100.0);
        c.range("plant.disturbance.scale", p.disturbance.scale, 0.0, 100.0);
        c.range(
            "plant.noise.position_variance_m2",
            p.noise.position_variance_m2,
            0.0,
            1.0,
        );
        c.range(
            "plant.noise.heading_variance_rad2",
            p.noise.heading_variance_rad2,
            0.0,
            1.0,
        );
        let period = 1.0 / r.rate_hz;
        let delay_ok = p.measurement_delay_s >= 0.0 && p.measurement_delay_s < period;
        if !c.failed("run.rate_hz") && !delay_ok {
            c.fail(
                "plant.measurement_delay_s",
                format!(
                    "must be in [0, {period}) (one control period), got {}",
                    show(p.measurement_delay_s)
                ),
            );
        }

        let a = &self.controller.asmc;
        c.range_open_lo("controller.asmc.lambda1", a.lambda1, 0.0, 100.0);
        c.range_open_lo("controller.asmc.lambda2", a.lambda2, 0.0, 100.0);
        c.range_open_lo("controller.asmc.c", a.c, 0.0, 100.0);
        c.range("controller.asmc.gamma1", a.gamma1, 0.0, 100.0);
        c.range("controller.asmc.gamma2", a.gamma2, 0.0, 100.0);
        if !(a.c_ex_min > 0.0 && a.c_ex_min < a.c) {
            c.fail(
                "controller.asmc.c_ex_min",
                format!("must be in (0, c = {}), got {}", a.c, show(a.c_ex_min)),
            );
        }
        c.range(
            "controller.asmc.boundary_layer",
            a.boundary_layer,
            0.0,
            10.0,
        );
        c.range("controller.asmc.leakage", a.leakage, 0.0, 100.0);
        // `inf` spells "no cap" in TOML (which has no null), as the paper configs do.
        if let Some(m) = a.rho_max.filter(|m| *m != f64::INFINITY) {
            c.range_open_lo("controller.asmc.rho_max", m, 0.0, 1000.0);
        }
        let pd = &self.controller.pd;
        for (n, v) in [
            ("kpx", pd.kpx),
            ("kdx", pd.kdx),
            ("kpy", pd.kpy),
            ("kdy", pd.kdy),
            ("kpth", pd.kpth),
        ] {
            c.range(&format!("controller.pd.{n}"), v, 0.0, 1000.0);
        }
        c.range(
            "controller.pd.derivative_filter_s",
            pd.derivative_filter_s,
            0.0,
            10.0,
        );
        let bs = &self.controller.backstepping;
        for (n, v) in [("kx", bs.kx), ("ky", bs.ky), ("kth", bs.kth)] {
            c.range(&format!("controller.backstepping.{n}"), v, 0.0, 1000.0);
        }
        self.controller.mpc.check(&mut c);
        self.tune.check(&mut c);
        let c_lo = self.tune.bounds.c[0];
        if c_lo.is_nan() || c_lo <= a.c_ex_min {
            c.fail(
                "tune.bounds.c",
                format!(
                    "lower bound must exceed controller.asmc.c_ex_min = {} (eq. 42's guard \
                     needs c > c_ex_min), got {}",
                    a.c_ex_min,
                    show(self.tune.bounds.c[0])
                ),
            );
        }

        let f = &self.cbf;
        c.range_open_lo("cbf.alpha", f.alpha, 0.0, 1000.0);
        c.range_open_lo("cbf.lookahead_m", f.lookahead_m, 0.0, 5.0);
        c.range("cbf.margin_m", f.margin_m, 0.0, 5.0);
        c.range_open_lo("cbf.weights[0]", f.weights[0], 0.0, 1e6);
        c.range_open_lo("cbf.weights[1]", f.weights[1], 0.0, 1e6);
        c.range("cbf.slack_weight", f.slack_weight, 1.0, 1e12);
        f.shaping.check(&mut c);
        f.robust
            .check(&mut c, p, f.lookahead_m, !self.obstacles.is_empty());

        if self.obstacles.len() > MAX_OBSTACLES {
            c.fail(
                "obstacles",
                format!(
                    "at most {MAX_OBSTACLES} obstacles are supported, got {}",
                    self.obstacles.len()
                ),
            );
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            c.position(&format!("obstacles[{i}].center_m[0]"), o.center_m[0]);
            c.position(&format!("obstacles[{i}].center_m[1]"), o.center_m[1]);
            c.range_open_lo(&format!("obstacles[{i}].radius_m"), o.radius_m, 0.0, 1000.0);
        }

        let l = &self.live;
        if l.failsafe_hold_periods > 1000 {
            c.fail(
                "live.failsafe_hold_periods",
                format!("must be in [0, 1000], got {}", l.failsafe_hold_periods),
            );
        }
        c.range_open_lo("live.connect_timeout_s", l.connect_timeout_s, 0.0, 600.0);
        c.range_open_lo("live.lockstep_timeout_s", l.lockstep_timeout_s, 0.0, 3600.0);
        c.range("live.degraded_fraction", l.degraded_fraction, 0.0, 1.0);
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

        let reference = self.reference_checked(&mut c);
        for (i, v) in self.initial.offset.iter().enumerate() {
            let field = format!("initial.offset[{i}]");
            if i < 2 {
                c.position(&field, *v);
            } else {
                c.heading(&field, *v);
            }
        }
        if let Some(pose) = self.initial.pose {
            for (i, v) in pose.iter().enumerate() {
                let field = format!("initial.pose[{i}]");
                if i < 2 {
                    c.position(&field, *v);
                } else {
                    c.heading(&field, *v);
                }
            }
        }
        // The checks below combine fields; each runs when the fields it reads are sane,
        // so its error is listed together with the field errors.
        if let (Some(reference), false) = (&reference, c.failed("run.duration_s")) {
            let (vmin, tmin) = reference.min_speed(r.duration_s, 20_000);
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
        let obstacles: Vec<Obstacle> = self
            .obstacles
            .iter()
            .map(|o| Obstacle {
                center_x_m: o.center_m[0],
                center_y_m: o.center_m[1],
                radius_m: o.radius_m,
            })
            .collect();
        if let Some(initial) = initial {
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
        let robust = f.robust.resolve(p, f.lookahead_m);
        if let (Some(initial), true) =
            (initial, f.enabled && f.formulation != CbfFormulation::Paper)
        {
            for (i, o) in obstacles.iter().enumerate() {
                if c.failed(&format!("obstacles[{i}]"))
                    || c.failed("cbf")
                    || !(o.clearance_m(initial.x_m, initial.y_m) > 0.0)
                {
                    continue;
                }
                // The filter's barrier at the start: the robot must start inside its safe set.
                let l = if f.formulation == CbfFormulation::Lookahead {
                    f.lookahead_m
                } else {
                    0.0
                };
                let (s, co) = initial.theta_rad.sin_cos();
                let d =
                    (initial.x_m + l * co - o.center_x_m).hypot(initial.y_m + l * s - o.center_y_m);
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
        c.finish()?;
        let (Some(reference), Some(initial)) = (reference, initial) else {
            unreachable!("a missing reference or start pose was reported as an error above");
        };
        let shaped = if f.enabled && f.shaping.enabled && f.formulation != CbfFormulation::Paper {
            let circles: Vec<crate::shaping::PassCircle> = obstacles
                .iter()
                .map(|o| crate::shaping::PassCircle {
                    center_m: [o.center_x_m, o.center_y_m],
                    radius_m: Scenario::pass_radius_m(f, &robust, o.radius_m)
                        + f.shaping.clearance_m,
                })
                .collect();
            crate::shaping::Shaped::build(
                &reference,
                &circles,
                r.duration_s,
                f.shaping.width_m,
                f.shaping.max_offset_m,
            )
        } else {
            None
        };

        Ok(Scenario {
            raw: self.clone(),
            name: r.name.clone(),
            duration_s: r.duration_s,
            rate_hz: r.rate_hz,
            dt_s: period,
            steps: (r.duration_s * r.rate_hz).round() as usize,
            seed: r.seed,
            controller: r.controller,
            reference,
            initial,
            limits: InputLimits {
                v_max_mps: p.v_max_mps,
                w_max_radps: p.w_max_radps,
            },
            plant: p.clone(),
            controllers: self.controller.clone(),
            cbf: f.clone(),
            obstacles,
            live: l.clone(),
            tune: self.tune.clone(),
            hil: self.hil.clone(),
            shaped,
            robust,
        })
    }

    fn reference_checked(&self, c: &mut Checker) -> Option<Reference> {
        let before = c.errors.len();
        let r = match &self.reference {
            RawReference::PaperEllipse {} => Reference::paper_ellipse(),
            RawReference::PaperLine { corner_blend_s } => {
                // Segments of 6 s: the blend window must fit in half of one.
                c.range("reference.corner_blend_s", *corner_blend_s, 0.0, 6.0);
                Reference::paper_line(*corner_blend_s)
            }
            RawReference::Ellipse {
                center_m,
                semi_axes_m,
                omega_radps,
                phase_rad,
            } => {
                c.position("reference.center_m[0]", center_m[0]);
                c.position("reference.center_m[1]", center_m[1]);
                c.range_open_lo("reference.semi_axes_m[0]", semi_axes_m[0], 0.0, 1e4);
                c.range_open_lo("reference.semi_axes_m[1]", semi_axes_m[1], 0.0, 1e4);
                c.finite("reference.omega_radps", *omega_radps);
                c.heading("reference.phase_rad", *phase_rad);
                Reference::Ellipse {
                    center_m: *center_m,
                    semi_axes_m: *semi_axes_m,
                    omega_radps: *omega_radps,
                    phase_rad: *phase_rad,
                }
            }
            RawReference::Line {
                start_m,
                velocity_mps,
            } => {
                for i in 0..2 {
                    c.position(&format!("reference.start_m[{i}]"), start_m[i]);
                    c.range(
                        &format!("reference.velocity_mps[{i}]"),
                        velocity_mps[i],
                        -100.0,
                        100.0,
                    );
                }
                Reference::Piecewise {
                    start_m: *start_m,
                    segments: vec![Segment {
                        duration_s: f64::INFINITY,
                        velocity_mps: *velocity_mps,
                    }],
                    corner_blend_s: 0.0,
                }
            }
            RawReference::FigureEight {
                center_m,
                amplitude_m,
                omega_radps,
            } => {
                c.position("reference.center_m[0]", center_m[0]);
                c.position("reference.center_m[1]", center_m[1]);
                c.range_open_lo("reference.amplitude_m[0]", amplitude_m[0], 0.0, 1e4);
                c.range_open_lo("reference.amplitude_m[1]", amplitude_m[1], 0.0, 1e4);
                c.finite("reference.omega_radps", *omega_radps);
                Reference::FigureEight {
                    center_m: *center_m,
                    amplitude_m: *amplitude_m,
                    omega_radps: *omega_radps,
                }
            }
            RawReference::Waypoints {
                points_m,
                speed_mps,
                corner_blend_s,
            } => {
                if points_m.len() < 2 {
                    c.fail(
                        "reference.points_m",
                        format!("needs at least 2 points, got {}", points_m.len()),
                    );
                }
                for (i, p) in points_m.iter().enumerate() {
                    c.position(&format!("reference.points_m[{i}][0]"), p[0]);
                    c.position(&format!("reference.points_m[{i}][1]"), p[1]);
                }
                for (i, w) in points_m.windows(2).enumerate() {
                    if w[0] == w[1] {
                        c.fail(
                            format!("reference.points_m[{}]", i + 1),
                            "repeats the point before it (a zero-length segment)",
                        );
                    }
                }
                c.range_open_lo("reference.speed_mps", *speed_mps, 0.0, 100.0);
                c.range("reference.corner_blend_s", *corner_blend_s, 0.0, 1e4);
                if c.errors.len() > before {
                    return None;
                }
                let r = Reference::waypoints(points_m, *speed_mps, *corner_blend_s);
                if let Reference::Piecewise { segments, .. } = &r {
                    for (i, s) in segments.iter().enumerate() {
                        if *corner_blend_s > s.duration_s {
                            c.fail(
                                "reference.corner_blend_s",
                                format!(
                                    "must be at most the shortest segment's duration \
                                     ({:.3} s, segment {i}), got {corner_blend_s}",
                                    s.duration_s
                                ),
                            );
                        }
                    }
                }
                r
            }
        };
        (c.errors.len() == before).then_some(r)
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
        assert_eq!(s.steps, 750);
        assert_eq!(s.dt_s, 0.02);
        assert_eq!(s.controllers.asmc, AsmcConfig::default());
        assert_eq!(s.initial, Pose::new(6.0, 0.0, std::f64::consts::FRAC_PI_2));
        assert!(s.obstacles.is_empty());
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
    fn hil_requires_the_controller_the_firmware_runs() {
        let text = format!("{MIN}\n[hil]\nemulator = true\n").replace(
            "[run]\nname = \"t\"",
            "[run]\nname = \"t\"\ncontroller = \"pd\"",
        );
        let e = Scenario::from_toml_str(&text, "x").unwrap_err().to_string();
        assert!(e.contains("run.controller") && e.contains("asmc"), "{e}");
    }
}
