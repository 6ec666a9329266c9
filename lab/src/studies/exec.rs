//! The studies' executor: the lab's lock-step loop ([`crate::simulate`]) with any
//! nominal controller of `controller-proc`'s [`Controller`] enum (ASMC, PD,
//! backstepping, MPC), with or without the safety filter, and optionally timing the
//! controller and the filter of every step.
//!
//! Every study run goes through [`crate::simulate_with`], the loop `lab sim` runs, so
//! every study scores the same trajectories `lab sim` writes.

pub use crate::StepTimes;
use asmc_cbf::config::ControllerKind;
use asmc_cbf::log::LogRow;
use asmc_cbf::metrics::Metrics;
use asmc_cbf::Scenario;
use std::fmt;
use std::str::FromStr;

/// A nominal controller the studies compare.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Which {
    /// Adaptive sliding mode control (eq. 27-43), the paper's.
    Asmc,
    /// PD baseline (section 5).
    Pd,
    /// Kanayama backstepping baseline (section 5).
    Backstepping,
    /// Linear MPC with the CBF condition as a constraint (eq. 86-88).
    Mpc,
}

impl Which {
    /// Every controller, in the order tables list them.
    pub const ALL: [Which; 4] = [Which::Asmc, Which::Pd, Which::Backstepping, Which::Mpc];

    /// The `run.controller` value.
    pub fn kind(self) -> ControllerKind {
        match self {
            Which::Asmc => ControllerKind::Asmc,
            Which::Pd => ControllerKind::Pd,
            Which::Backstepping => ControllerKind::Backstepping,
            Which::Mpc => ControllerKind::Mpc,
        }
    }

    /// The paper's label (`ASMCCBF` ...), with or without the filter.
    pub fn label(self, filtered: bool) -> String {
        let base = match self {
            Which::Asmc => "ASMC",
            Which::Pd => "PD",
            Which::Backstepping => "BS",
            Which::Mpc => "MPC",
        };
        if filtered {
            format!("{base}+CBF")
        } else {
            base.to_string()
        }
    }
}

impl fmt::Display for Which {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Which::Asmc => "asmc",
            Which::Pd => "pd",
            Which::Backstepping => "backstepping",
            Which::Mpc => "mpc",
        })
    }
}

impl FromStr for Which {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "asmc" => Ok(Which::Asmc),
            "pd" => Ok(Which::Pd),
            "backstepping" => Ok(Which::Backstepping),
            "mpc" => Ok(Which::Mpc),
            _ => Err(format!(
                "unknown controller `{s}` (expected asmc, pd, backstepping or mpc)"
            )),
        }
    }
}

/// Options of a study run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RunOptions {
    /// Run the safety filter (`cbf.enabled`); false: the nominal command, clipped.
    pub filter: bool,
    /// Record the controller's, the filter's and their sum's time per step.
    pub timing: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            filter: true,
            timing: false,
        }
    }
}

/// One study run.
#[derive(Clone, Debug)]
pub struct StudyRun {
    pub which: Which,
    pub filtered: bool,
    pub rows: Vec<LogRow>,
    pub metrics: Metrics,
    pub min_clearance_m: Vec<f64>,
    /// MPC fallback periods (0 for the other controllers).
    pub mpc_fallbacks: u64,
    pub times: Option<StepTimes>,
}

/// `s` with the controller `which` and the filter switched on or off, validated
/// again. Off also drops the MPC's own CBF constraint
/// (`controller.mpc.cbf_constraint`), so "without the filter" means no barrier
/// anywhere, for every controller.
pub fn configure(s: &Scenario, which: Which, filter: bool) -> anyhow::Result<Scenario> {
    let unchanged = s.controller() == which.kind()
        && s.cbf().enabled == filter
        && (filter || !s.controllers().mpc.cbf_constraint);
    if unchanged {
        return Ok(s.clone());
    }
    let s = s.with(|raw| {
        raw.run.controller = which.kind();
        raw.cbf.enabled = filter;
        if !filter {
            raw.controller.mpc.cbf_constraint = false;
        }
    })?;
    Ok(s)
}

/// Run `s` lock-step with the controller `which`: [`crate::simulate_with`], the one
/// loop `lab sim` runs, on the scenario with that controller and filter setting.
pub fn run(s: &Scenario, which: Which, opts: RunOptions) -> anyhow::Result<StudyRun> {
    let s = configure(s, which, opts.filter)?;
    let r = crate::simulate_with(
        &s,
        crate::SimOptions {
            fast_path: true,
            timing: opts.timing,
        },
    )?;
    Ok(StudyRun {
        which,
        filtered: opts.filter,
        rows: r.rows,
        metrics: r.metrics,
        min_clearance_m: r.min_clearance_m,
        mpc_fallbacks: r.mpc_fallbacks,
        times: r.times,
    })
}
