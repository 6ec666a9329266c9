//! `[plant]`: the simulated robot, with `[plant.disturbance]` and `[plant.noise]`.

use super::check::{Checker, Range};
use super::{one, show, yes};
use serde::{Deserialize, Serialize};

/// `plant.substeps`, RK4 substeps per control period.
pub const SUBSTEPS: Range = Range::closed(1.0, 1000.0);
/// `plant.v_max_mps` and `plant.w_max_radps` (m/s, rad/s): the input box.
pub const LIMIT: Range = Range::open_lo(0.0, 100.0);
/// `plant.disturbance.scale`.
pub const DISTURBANCE_SCALE: Range = Range::closed(0.0, 100.0);
/// `plant.noise.position_variance_m2` (m^2) and `heading_variance_rad2` (rad^2).
pub const VARIANCE: Range = Range::closed(0.0, 1.0);

/// `[plant]`: the simulated robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantConfig {
    /// RK4 substeps per control period. Default 10, range [`SUBSTEPS`].
    #[serde(default = "default_substeps")]
    pub substeps: u32,
    /// Forward-speed limit, m/s. Paper: 3.5. Range [`LIMIT`].
    #[serde(default = "default_v_max")]
    pub v_max_mps: f64,
    /// Yaw-rate limit, rad/s. Paper: 2. Range [`LIMIT`].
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

/// Where eq. 83's disturbance acts on the simulated robot (`plant.disturbance.frame`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum DisturbanceFrame {
    /// The paper literally (eq. 13-15): `+dx, +dy, +dth` added to the *error*
    /// dynamics. For eq. 13-14 to hold while the body frame turns at `w - dth`, the
    /// plant must also move the robot by `dth x e` (plant-proc `disturbed_rates`): the
    /// yaw term swings the robot about the reference point, at a speed that grows with
    /// the tracking error (0.7 m/s at 10 m). `configs/paper/` uses this.
    Error,
    /// Physical (the product default): `dx` pushes the robot back along its heading,
    /// `dy` slips it sideways, `dth` disturbs its yaw rate; nothing depends on where
    /// the reference is. The same three signals, bounded by the same box.
    #[default]
    Body,
}

/// `[plant.disturbance]`: the paper's schedule of eq. 83, scaled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DisturbanceConfig {
    /// Apply the eq. 83 disturbances. Default true (the paper's scenario).
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Multiplier on every disturbance term. Default 1, range [`DISTURBANCE_SCALE`].
    #[serde(default = "one")]
    pub scale: f64,
    /// Where the disturbance acts: `body` (default, physical) or `error` (the paper's
    /// eq. 13-15 literally; [`DisturbanceFrame`]).
    #[serde(default)]
    pub frame: DisturbanceFrame,
}

impl Default for DisturbanceConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            scale: 1.0,
            frame: DisturbanceFrame::default(),
        }
    }
}

impl DisturbanceConfig {
    /// The yaw term moves the robot in proportion to its tracking error
    /// ([`DisturbanceFrame::Error`] with the disturbance on).
    pub fn couples_to_error(&self) -> bool {
        self.enabled && self.frame == DisturbanceFrame::Error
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
    /// Position ("GPS") noise variance per axis, m^2. Paper: 0.002. Range [`VARIANCE`].
    #[serde(default = "default_pos_var")]
    pub position_variance_m2: f64,
    /// Heading ("encoder") noise variance, rad^2. Paper: 0.0025. Range [`VARIANCE`].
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

impl PlantConfig {
    /// Range checks of `[plant]`; the measurement delay must stay below one control
    /// period `period_s` (`None`: the rate itself failed, so that check is skipped).
    pub fn check(&self, c: &mut Checker, period_s: Option<f64>) {
        c.within_int("plant.substeps", self.substeps.into(), SUBSTEPS);
        c.within("plant.v_max_mps", self.v_max_mps, LIMIT);
        c.within("plant.w_max_radps", self.w_max_radps, LIMIT);
        c.within(
            "plant.disturbance.scale",
            self.disturbance.scale,
            DISTURBANCE_SCALE,
        );
        c.within(
            "plant.noise.position_variance_m2",
            self.noise.position_variance_m2,
            VARIANCE,
        );
        c.within(
            "plant.noise.heading_variance_rad2",
            self.noise.heading_variance_rad2,
            VARIANCE,
        );
        let Some(period) = period_s else { return };
        let delay = self.measurement_delay_s;
        if !(delay >= 0.0 && delay < period) {
            c.fail(
                "plant.measurement_delay_s",
                format!(
                    "must be in [0, {period}) (one control period), got {}",
                    show(delay)
                ),
            );
        }
    }
}
