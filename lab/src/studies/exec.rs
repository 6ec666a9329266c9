//! The studies' executor: the lab's lock-step loop ([`crate::simulate`]) with any
//! nominal controller of `controller-proc`'s [`Controller`] enum (ASMC, PD,
//! backstepping, MPC), with or without the safety filter, and optionally timing the
//! controller and the filter of every step.
//!
//! The order of a tick is exactly the one of [`crate::simulate`] (measure, reference,
//! controller, filter, record, advance); a test checks that the two give identical
//! rows, so every study scores the same trajectories `lab sim` writes.

use cbf_proc::SafetyFilter;
use controller_proc::{ControlOutput, Controller};
use plant_proc::Plant;
use runtime::config::ControllerKind;
use runtime::log::LogRow;
use runtime::metrics::Metrics;
use runtime::{Pose, RefSample, Scenario};
use std::fmt;
use std::str::FromStr;
use std::time::Instant;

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

/// A nominal controller instance: `controller-proc`'s [`Controller`], built by
/// `Controller::from_scenario` exactly as `lab sim` and the live controller stage do.
pub struct Nominal(pub Controller);

impl Nominal {
    /// The controller `which` with its parameters from `s`.
    pub fn new(s: &Scenario, which: Which) -> anyhow::Result<Nominal> {
        let mut s2 = s.clone();
        s2.controller = which.kind();
        Ok(Nominal(Controller::from_scenario(&s2)))
    }

    #[inline]
    pub fn step(&mut self, r: &RefSample, measured: &Pose, dt_s: f64) -> ControlOutput {
        self.0.step(r, measured, dt_s)
    }

    /// MPC periods that took the fallback law (0 for the others).
    pub fn fallback_steps(&self) -> u64 {
        match &self.0 {
            Controller::Mpc(m) => m.fallback_steps(),
            _ => 0,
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

/// Per-step compute times, ns.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepTimes {
    pub controller_ns: Vec<u64>,
    pub filter_ns: Vec<u64>,
    pub total_ns: Vec<u64>,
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

/// `s` with the filter switched on or off, validated again. Off also drops the MPC's
/// own CBF constraint (`controller.mpc.cbf_constraint`), so "without the filter" means
/// no barrier anywhere, for every controller.
pub fn with_filter(s: &Scenario, enabled: bool) -> anyhow::Result<Scenario> {
    if s.cbf.enabled == enabled && (enabled || !s.controllers.mpc.cbf_constraint) {
        return Ok(s.clone());
    }
    let mut raw = s.raw.clone();
    raw.cbf.enabled = enabled;
    if !enabled {
        raw.controller.mpc.cbf_constraint = false;
    }
    raw.validate()
        .map_err(|e| anyhow::anyhow!("invalid config with cbf.enabled = {enabled}: {e}"))
}

/// Run `s` lock-step with the controller `which` (see the module docs).
pub fn run(s: &Scenario, which: Which, opts: RunOptions) -> anyhow::Result<StudyRun> {
    let s = with_filter(s, opts.filter)?;
    let mut plant = Plant::new(&s);
    let mut ctl = Nominal::new(&s, which)?;
    let mut filter = SafetyFilter::from_scenario(&s)
        .map_err(|e| anyhow::anyhow!("building the safety filter: {e}"))?;
    let dt = s.dt_s;
    let mut rows = Vec::with_capacity(s.steps);
    let mut times = opts.timing.then(|| StepTimes {
        controller_ns: Vec::with_capacity(s.steps),
        filter_ns: Vec::with_capacity(s.steps),
        total_ns: Vec::with_capacity(s.steps),
    });
    for k in 0..s.steps {
        let t = s.t_of(k);
        let meas = plant.measure();
        let r = s.reference.sample(t);
        let (out, f) = if let Some(tm) = times.as_mut() {
            let t0 = Instant::now();
            let out = ctl.step(&r, &meas, dt);
            let t1 = Instant::now();
            let f = filter.filter(&meas, out.u);
            let t2 = Instant::now();
            tm.controller_ns.push((t1 - t0).as_nanos() as u64);
            tm.filter_ns.push((t2 - t1).as_nanos() as u64);
            tm.total_ns.push((t2 - t0).as_nanos() as u64);
            (out, f)
        } else {
            let out = ctl.step(&r, &meas, dt);
            (out, filter.filter(&meas, out.u))
        };
        let mut row = LogRow::new(k as u64, t, plant.true_pose(), meas, &r);
        crate::fill_row(&mut row, &out, &f);
        row.u_applied = plant.advance(f.u);
        let clear = plant.step_clearance_m();
        row.clearance_m[..clear.len()].copy_from_slice(clear);
        rows.push(row);
    }
    let min_clearance_m = plant.min_clearance_m().to_vec();
    let metrics = Metrics::from_rows(&rows, dt, &min_clearance_m);
    Ok(StudyRun {
        which,
        filtered: opts.filter,
        rows,
        metrics,
        min_clearance_m,
        mpc_fallbacks: ctl.fallback_steps(),
        times,
    })
}
