//! The lab: all stages (plant, controller, safety filter) in one thread, lock-step, as
//! fast as the CPU goes; and the `lab` command line around it.
//!
//! # The lock-step loop
//!
//! [`simulate`] runs, for each tick `k = 0 .. steps-1`, exactly this order (the live
//! runtime reproduces it across processes, so the two give identical logs):
//!
//! 1. `t = k * dt`
//! 2. `meas = plant.measure()` (true pose at `t - delay`, plus seeded noise)
//! 3. `r = scenario.reference.sample(t)`; `rc = governor.tracked(scenario, t, &meas)`
//!    (the reference shaped around the obstacles, when configured, else `r`; its clock
//!    governed by how far the measured robot is behind it, [`asmc_cbf::govern`])
//! 4. for `k > 0`: `controller.observe_applied(applied_{k-1})`; then
//!    `out = controller.step(&rc, &meas, dt)` (nominal command, gains used, sliding vars)
//! 5. `f = filter.filter_tracking(&meas, Some(r position), out.u)` (safe command,
//!    barrier values, flags; the robust rows couple to the scenario's reference)
//! 6. record row k (true pose at `t`, measurement, reference, errors, commands, ...)
//! 7. `applied = plant.advance(f.u)`; complete row k with the applied command and the
//!    plant's clearance over the substeps of `[t, t + dt]`.
//!
//! The metrics are then computed from the rows and the plant's running minimum
//! clearance ([`asmc_cbf::metrics::Metrics::from_rows`]).

pub mod replay;
pub mod studies;
pub mod suite;

use anyhow::Context;
use asmc_cbf::config::{ConfigError, ControllerKind, RawReference};
use asmc_cbf::log::LogRow;
use asmc_cbf::metrics::Metrics;
use asmc_cbf::Scenario;
use cbf_proc::{FilterOutput, SafetyFilter};
use clap::{Args, Parser, Subcommand};
use controller_proc::{ControlOutput, Controller};
use plant_proc::Plant;
use runtime::report;
use std::path::PathBuf;
use std::time::Instant;

/// Everything one lab run produces.
#[derive(Debug, Clone)]
pub struct SimResult {
    /// One row per control period.
    pub rows: Vec<LogRow>,
    /// Scores of the run.
    pub metrics: Metrics,
    /// The plant's running minimum clearance per obstacle (substeps included), m.
    pub min_clearance_m: Vec<f64>,
    /// Adaptive gains after the last step.
    pub final_gains: [f64; 2],
    /// MPC periods that took the fallback law (0 for the other controllers).
    pub mpc_fallbacks: u64,
    /// Per-step compute times, when [`SimOptions::timing`] asked for them.
    pub times: Option<StepTimes>,
}

/// Per-step compute times of the controller, the filter and their sum, ns.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepTimes {
    pub controller_ns: Vec<u64>,
    pub filter_ns: Vec<u64>,
    pub total_ns: Vec<u64>,
}

/// Options of a lab run beyond the scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimOptions {
    /// Use the filter's fast path, the closed form and the exact QP solver (default).
    /// False: every constrained filter step goes through clarabel (comparisons,
    /// benchmarks).
    pub fast_path: bool,
    /// Time the controller and the filter of every step (the complexity study).
    pub timing: bool,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            fast_path: true,
            timing: false,
        }
    }
}

/// Fill the controller's and filter's parts of a row (shared with the live runtime's
/// logger so both write the same values).
pub fn fill_row(row: &mut LogRow, out: &ControlOutput, f: &FilterOutput) {
    row.u_nom = out.u;
    row.rho = out.gains;
    row.s = out.s;
    row.u_safe = f.u;
    row.n_obstacles = f.n_obstacles;
    row.h = f.h;
    row.filter_path = f.path;
    row.filter_active = f.active;
    row.filter_infeasible = f.infeasible;
    row.filter_pose = f.pose;
    row.sensor_margin_m = f.sensor_margin_m;
}

/// Run the scenario lock-step (see the module docs for the exact order).
pub fn simulate(s: &Scenario) -> anyhow::Result<SimResult> {
    simulate_with(s, SimOptions::default())
}

/// [`simulate`] with options.
pub fn simulate_with(s: &Scenario, opts: SimOptions) -> anyhow::Result<SimResult> {
    let mut plant = Plant::new(s);
    let mut controller = Controller::from_scenario(s);
    let mut filter = SafetyFilter::from_scenario(s)
        .map_err(|e| anyhow::anyhow!("building the safety filter: {e}"))?;
    filter.set_fast_path(opts.fast_path);
    let dt = s.dt_s();
    let mut rows = Vec::with_capacity(s.steps());
    let mut times = opts.timing.then(|| StepTimes {
        controller_ns: Vec::with_capacity(s.steps()),
        filter_ns: Vec::with_capacity(s.steps()),
        total_ns: Vec::with_capacity(s.steps()),
    });
    let mut governor = s.governor();
    for k in 0..s.steps() {
        let t = s.t_of(k);
        let meas = plant.measure();
        let r = s.reference().sample(t);
        let rc = governor.tracked(s, t, &meas);
        let rxy = Some([r.x_m, r.y_m]);
        if k > 0 {
            controller.observe_applied(plant.last_applied());
        }
        let (out, f) = match times.as_mut() {
            None => {
                let out = controller.step(&rc, &meas, dt);
                let f = filter.filter_measured(k as u64, &meas, plant.last_applied(), rxy, out.u);
                (out, f)
            }
            Some(tm) => {
                let t0 = Instant::now();
                let out = controller.step(&rc, &meas, dt);
                let t1 = Instant::now();
                let f = filter.filter_measured(k as u64, &meas, plant.last_applied(), rxy, out.u);
                let t2 = Instant::now();
                tm.controller_ns.push((t1 - t0).as_nanos() as u64);
                tm.filter_ns.push((t2 - t1).as_nanos() as u64);
                tm.total_ns.push((t2 - t0).as_nanos() as u64);
                (out, f)
            }
        };
        let mut row = LogRow::new(k as u64, t, plant.true_pose(), meas, &r);
        fill_row(&mut row, &out, &f);
        row.u_applied = plant.advance(f.u);
        let clear = plant.step_clearance_m();
        row.clearance_m[..clear.len()].copy_from_slice(clear);
        rows.push(row);
    }
    let min_clearance_m = plant.min_clearance_m().to_vec();
    let metrics = Metrics::from_rows(&rows, dt, &min_clearance_m);
    Ok(SimResult {
        rows,
        metrics,
        min_clearance_m,
        final_gains: controller.gains(),
        mpc_fallbacks: match &controller {
            Controller::Mpc(m) => m.fallback_steps(),
            _ => 0,
        },
        times,
    })
}

/// Apply command-line overrides to a scenario and validate it again, so the config
/// written to the run folder is the one that ran.
pub fn with_overrides(
    s: &Scenario,
    controller: Option<ControllerKind>,
    seed: Option<u64>,
) -> anyhow::Result<Scenario> {
    let s = s.with(|raw| {
        if let Some(c) = controller {
            raw.run.controller = c;
        }
        if let Some(seed) = seed {
            raw.run.seed = seed;
        }
    })?;
    Ok(s)
}

// ---------------------------------------------------------------------------------
// Command line.
// ---------------------------------------------------------------------------------

/// Lock-step simulation and studies of the ASMC + CBF unicycle.
#[derive(Debug, Parser)]
#[command(name = "lab", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Simulate one scenario lock-step, print its metrics and write a run folder
    /// (config.toml, log.csv, report.json, PNG plots).
    Sim(SimArgs),
    /// Every controller (ASMC, PD, backstepping, MPC) under the same CBF filter: one
    /// table with the paper's values beside ours, and the paper's Figs. 3-11.
    Compare(studies::CompareArgs),
    /// Joint PSO of the ASMC and CBF parameters over the paper's cost (eq. 63) plus a
    /// safety penalty; writes the tuned config and the convergence plot (Fig. 17).
    Tune(studies::TuneArgs),
    /// lambda1, lambda2, c at -20..+20 % and a grid of start poses (Figs. 18-19).
    Sensitivity(studies::SensitivityArgs),
    /// Step-time distributions (Figs. 12-13) and FLOPs per step, counted.
    Complexity(studies::ComplexityArgs),
    /// All of the studies into one Markdown report with its PNGs.
    Report(studies::ReportArgs),
    /// The avoidance benchmark: the shipped configs, fixed blocked cases (walls, dead
    /// ends, narrow gaps) and seeded generated scenarios, every controller, in
    /// parallel; collisions, stalls, RMSE, excess clearance, step-time p99 into
    /// suite.json, suite.csv and suite.png.
    Suite(suite::SuiteArgs),
    /// What a change did to the suite: two builds' suite.json (or folders of them, one
    /// per seed) run for run; stalls and collisions fixed and new, runs changed, RMSE
    /// and clearance moves, excess clearance before and after.
    Diff(suite::diff::DiffArgs),
    /// Replay a live run (`runtime run`'s folder) period for period: each period's
    /// command source from live.csv (fresh, hold, brake, with the faults) applied in the
    /// same order. Prints the first period where replay and record differ (exit 1).
    Replay(replay::ReplayArgs),
}

#[derive(Debug, Args)]
pub struct SimArgs {
    /// Scenario file (TOML), e.g. configs/ellipse.toml.
    pub config: PathBuf,
    /// Run folder to write [default: runs/<name>-<controller>-seed<seed>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Nominal controller, overriding `run.controller`: asmc, pd, backstepping or mpc.
    #[arg(long, value_name = "NAME")]
    pub controller: Option<ControllerKind>,
    /// Seed of the sensor noise, overriding `run.seed`.
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Skip the PNG plots (config, log and report are still written).
    #[arg(long)]
    pub no_plots: bool,
}

/// Run a parsed command line; what `main` calls.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Sim(a) => sim(a),
        Command::Compare(a) => studies::run_compare(a),
        Command::Tune(a) => studies::run_tune(a),
        Command::Sensitivity(a) => studies::run_sensitivity(a),
        Command::Complexity(a) => studies::run_complexity(a),
        Command::Report(a) => studies::run_report(a),
        Command::Suite(a) => suite::run(a),
        Command::Diff(a) => suite::diff::run(a),
        Command::Replay(a) => replay::run(a),
    }
}

/// Paper Table 2 (ellipse RMSE X, Y, theta) for the controllers it lists.
fn paper_table2(kind: ControllerKind) -> Option<[f64; 3]> {
    match kind {
        ControllerKind::Asmc => Some([0.11772, 0.078428, 0.048034]),
        ControllerKind::Pd => Some([0.12749, 0.13997, 0.060488]),
        ControllerKind::Backstepping | ControllerKind::Mpc => None,
    }
}

fn sim(a: SimArgs) -> anyhow::Result<()> {
    let loaded = Scenario::load(&a.config)?;
    let s = with_overrides(&loaded, a.controller, a.seed)?;
    let res = simulate(&s).with_context(|| format!("simulating {}", a.config.display()))?;
    let dir = a.out.unwrap_or_else(|| report::default_run_dir(&s));
    let json = res
        .metrics
        .to_json(s.name(), &s.controller().to_string(), s.seed());
    let folder = report::write_run(&dir, &s, &res.rows, &json, !a.no_plots)
        .with_context(|| format!("writing run folder {}", dir.display()))?;

    let r = s.robust();
    let sensor = match r.observer {
        _ if !s.cbf().enabled || r.sensor_margin_m == 0.0 => String::new(),
        Some(o) => format!(
            " | pose observer, sensor margin {:.3} m settled ({:.3} m raw)",
            o.stationary_margin_m(),
            r.sensor_margin_m
        ),
        None => format!(" | sensor margin {:.3} m", r.sensor_margin_m),
    };
    println!(
        "lab sim: {} | controller {} | seed {} | {} obstacle(s) | cbf {}{sensor}",
        s.name(),
        s.controller(),
        s.seed(),
        s.obstacles().len(),
        if s.cbf().enabled { "on" } else { "off" }
    );
    print!("{}", res.metrics.table());
    if matches!(s.raw().reference, RawReference::PaperEllipse {}) {
        if let Some(p) = paper_table2(s.controller()) {
            println!(
                "{:<22} {:>10.5} {:>10.5} {:>10.5}   (paper Table 2, {}+CBF; not expected to match exactly)",
                "paper RMSE", p[0], p[1], p[2], s.controller()
            );
        }
    }
    println!("run folder: {}", folder.dir.display());
    Ok(())
}

/// The message `lab` prints for an error: a config error lists each bad field on its
/// own line; anything else is shown with its chain of causes.
pub fn render_error(e: &anyhow::Error) -> String {
    if let Some(ConfigError::Invalid { path, errors }) = e.downcast_ref::<ConfigError>() {
        let mut s = format!("invalid config {path}:");
        for f in &errors.0 {
            s.push_str(&format!("\n  - {f}"));
        }
        return s;
    }
    format!("{e:#}")
}
