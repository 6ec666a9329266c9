//! `[live]`: the multi-process runtime.

use super::check::{Checker, Range};
use super::yes;
use serde::{Deserialize, Serialize};

/// `live.failsafe_hold_periods`, control periods.
pub const FAILSAFE_HOLD_PERIODS: Range = Range::closed(0.0, 1000.0);
/// `live.connect_timeout_s`, s.
pub const CONNECT_TIMEOUT_S: Range = Range::open_lo(0.0, 600.0);
/// `live.lockstep_timeout_s`, s.
pub const LOCKSTEP_TIMEOUT_S: Range = Range::open_lo(0.0, 3600.0);
/// `live.degraded_fraction`.
pub const DEGRADED_FRACTION: Range = Range::closed(0.0, 1.0);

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
    /// zero. Default 3, range [`FAILSAFE_HOLD_PERIODS`].
    #[serde(default = "d_hold")]
    pub failsafe_hold_periods: u32,
    #[serde(default)]
    pub on_stage_failure: StageFailure,
    /// Bounded wait for every port to connect before the first tick, s. Default 10, range
    /// [`CONNECT_TIMEOUT_S`].
    #[serde(default = "d_connect")]
    pub connect_timeout_s: f64,
    /// Lockstep only: pace the ticks at `run.rate_hz` (true, default) or run as fast as
    /// the ring answers (false; `runtime run --rate-hz 0`). Realtime always paces.
    #[serde(default = "yes")]
    pub paced: bool,
    /// Lockstep only: longest wait for one period's command, s. A stage that is alive
    /// but hung (stopped, deadlocked) would otherwise stall the run for ever; after
    /// this the plant commands the robot to stop and ends the run with an error.
    /// Default 10, range [`LOCKSTEP_TIMEOUT_S`].
    #[serde(default = "d_lockstep_timeout")]
    pub lockstep_timeout_s: f64,
    /// A run that completes with more than this fraction of its periods held or braked
    /// by the failsafe ends as `live.outcome = "degraded"` (exit status 3), not
    /// "completed". Default 0.01 (1 %), range [`DEGRADED_FRACTION`].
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

impl LiveConfig {
    /// Range checks of `[live]`.
    pub fn check(&self, c: &mut Checker) {
        c.within_int(
            "live.failsafe_hold_periods",
            self.failsafe_hold_periods.into(),
            FAILSAFE_HOLD_PERIODS,
        );
        c.within(
            "live.connect_timeout_s",
            self.connect_timeout_s,
            CONNECT_TIMEOUT_S,
        );
        c.within(
            "live.lockstep_timeout_s",
            self.lockstep_timeout_s,
            LOCKSTEP_TIMEOUT_S,
        );
        c.within(
            "live.degraded_fraction",
            self.degraded_fraction,
            DEGRADED_FRACTION,
        );
    }
}
