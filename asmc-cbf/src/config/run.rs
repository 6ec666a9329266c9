//! `[run]`: what to run and for how long.

use super::check::{Checker, Range};
use super::show;
use serde::{Deserialize, Serialize};
use std::fmt;

/// `run.duration_s`, s.
pub const DURATION_S: Range = Range::open_lo(0.0, 3600.0);
/// `run.rate_hz`, Hz.
pub const RATE_HZ: Range = Range::closed(1.0, 10_000.0);

/// `[run]`: what to run and for how long.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Scenario name, used in reports and as the run folder's name.
    pub name: String,
    /// Run length, s. Paper: 15. Range [`DURATION_S`].
    pub duration_s: f64,
    /// Control rate, Hz. Paper: 50. Range [`RATE_HZ`].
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
pub(super) fn default_seed() -> u64 {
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

impl RunConfig {
    /// Range checks of `[run]`, and that the run is at least one control period.
    pub fn check(&self, c: &mut Checker) {
        c.file_name("run.name", &self.name);
        c.within("run.duration_s", self.duration_s, DURATION_S);
        c.within("run.rate_hz", self.rate_hz, RATE_HZ);
        if !c.failed("run.duration_s")
            && !c.failed("run.rate_hz")
            && (self.duration_s * self.rate_hz).round() < 1.0
        {
            c.fail(
                "run.duration_s",
                format!(
                    "must be at least one control period (1 / run.rate_hz = {} s), got {}",
                    show(1.0 / self.rate_hz),
                    show(self.duration_s)
                ),
            );
        }
    }
}
