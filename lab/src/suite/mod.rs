//! `lab suite`: the avoidance benchmark (issue 8 item 1, issue 14 item 5). Every
//! scenario of [`gen::suite`] (the shipped configs, the fixed blocked and open cases,
//! `--count` generated ones) runs with every chosen controller under the current
//! safety filter, in parallel (rayon), and is scored by [`score`]: collisions, stalls,
//! RMSE, excess clearance, filter activity, and step-time p99s (timing is kept apart:
//! a `timing` key in `suite.json`, the last columns of `suite.csv`, both left out with
//! `--no-timing`, so the rest of both files is the same bytes for the same seed).
//!
//! [`corridor`] decides which scenarios are blocked; for those a safe stop is right,
//! so a stop is not a stall there.

pub mod corridor;
pub mod diff;
pub mod gen;
pub mod output;
pub mod score;

use anyhow::Context;
use asmc_cbf::config::{ControllerKind, DisturbanceFrame};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Instant;

/// Default `--count`: ten full rounds of the generator's (kind, category) pairs; with
/// the fixed and shipped scenarios and four controllers about 220 s of CPU, two
/// minutes on two cores (README `lab suite`).
pub const DEFAULT_COUNT: u64 = 660;

/// `lab suite`.
#[derive(Debug, Args)]
#[command(after_help = "\
Each scenario runs once per controller under the CBF filter. A run collides when the
robot centre enters any circle (clearance < 0 at any RK4 substep). A run stalls when it
ends more than 1.5 m behind the reference along the track, or stops (|v| < 0.05 m/s)
for more than 2 s while the reference moves; blocked scenarios (no collision-free path
within 1 m of the reference, obstacles inflated by cbf.margin_m) never count stalls.
Excess clearance: min clearance - margin, per obstacle the reference itself enters.
Excess clearance is aggregated over the open runs that did not stall.
Writes DIR/suite.json, DIR/suite.csv and DIR/suite.png; the README (`lab suite`)
defines every field. The default (670 scenarios x 4 controllers) takes about 220 s of
CPU, two minutes on two cores (drawing the scenarios, a progress bar of its own,
then the runs); both wall times are printed.

Examples:
  lab suite                                   the benchmark, all four controllers
  lab suite --count 66 --controller asmc,mpc  every (kind, category) pair once
  lab suite --no-timing --seed 3              byte-identical files for seed 3")]
pub struct SuiteArgs {
    /// Generated scenarios, on top of the fixed cases and the shipped configs.
    #[arg(long, value_name = "N", default_value_t = DEFAULT_COUNT,
          value_parser = clap::value_parser!(u64).range(0..=100_000))]
    pub count: u64,
    /// Seed of the generator: the same seed gives the same scenarios and results.
    #[arg(long, value_name = "S", default_value_t = 1)]
    pub seed: u64,
    /// Controllers to run, comma-separated or repeated [default: all four].
    #[arg(long, value_name = "NAME", value_delimiter = ',',
          value_parser = parse_controller)]
    pub controller: Vec<ControllerKind>,
    /// Run only these categories, comma-separated (shipped, head_on, grazing, fastest,
    /// cluster, near, start_offset, aimed_start, mixed, wall, dead_end, narrow_gap)
    /// [default: all]. A generated case keeps its number, so it is the same case as in
    /// the whole suite.
    #[arg(long, value_name = "CATEGORY", value_delimiter = ',')]
    pub only: Vec<gen::Category>,
    /// Output folder [default: runs/suite-seed<S>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Folder of shipped configs whose `*.toml` join the suite.
    #[arg(long, value_name = "DIR", default_value = "configs")]
    pub configs: PathBuf,
    /// Leave the shipped configs out.
    #[arg(long)]
    pub no_configs: bool,
    /// Run the suite without the configs of `--configs` that do not load, naming each
    /// (on stderr, and in suite.json's `suite.left_out`); without it, such a config
    /// stops the suite with an error that names every bad file.
    #[arg(long)]
    pub skip_invalid: bool,
    /// Do not time the steps; suite.json and suite.csv then hold no timing at all.
    #[arg(long)]
    pub no_timing: bool,
    /// Skip suite.png.
    #[arg(long)]
    pub no_plots: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// TOML with a `[cbf]` table (and optionally `[controller.asmc]`) that replaces
    /// every scenario's, so safety-layer candidates are compared on the same suite
    /// (README "Safety layer").
    #[arg(long, value_name = "FILE")]
    pub layer: Option<PathBuf>,
    /// Write every case's config (after `--layer`) as DIR/<case>.toml, so any case
    /// can be rerun alone with `lab sim`.
    #[arg(long, value_name = "DIR")]
    pub dump_configs: Option<PathBuf>,
    /// Where every scenario's disturbance acts: `body` (the default, physical) or
    /// `error` (the paper's eq. 13-15 literally; README "Safety layer").
    #[arg(long, value_name = "FRAME", value_parser = parse_frame)]
    pub disturbance_frame: Option<DisturbanceFrame>,
    /// Turn every scenario's sensor noise on (`[plant.noise] enabled = true`, with each
    /// scenario's variances: 0.002 m^2 and 0.0025 rad^2 unless a config says otherwise).
    /// The filter then runs its rows on its pose observer's estimate and adds the
    /// observer's noise margin (`cbf.robust.estimate_pose`, `noise_sigmas`); Gaussian
    /// noise is unbounded, so the collisions counted are a statistical statement.
    #[arg(long)]
    pub noise: bool,
}

/// `--disturbance-frame`'s name of `f` (the config's spelling).
pub fn frame_name(f: DisturbanceFrame) -> &'static str {
    match f {
        DisturbanceFrame::Body => "body",
        DisturbanceFrame::Error => "error",
    }
}

fn parse_frame(s: &str) -> Result<DisturbanceFrame, String> {
    [DisturbanceFrame::Body, DisturbanceFrame::Error]
        .into_iter()
        .find(|f| frame_name(*f) == s)
        .ok_or_else(|| format!("expected body or error, got {s:?}"))
}

/// The `--layer` file: the filter's and the ASMC's settings every scenario gets.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerOverride {
    pub cbf: asmc_cbf::config::CbfConfig,
    #[serde(default)]
    pub controller: Option<LayerController>,
    /// Whether the file states `cbf.lookahead_m`. One that leaves it out gives each
    /// scenario the lever derived from its own plant, as a config file that leaves it
    /// out does ([`asmc_cbf::config::CbfConfig::default_lookahead_m`]).
    #[serde(skip)]
    pub lookahead_stated: bool,
}

/// `[controller]` of a `--layer` file: only the ASMC.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerController {
    pub asmc: asmc_cbf::config::AsmcConfig,
}

impl LayerOverride {
    /// Read a `--layer` file.
    pub fn load(path: &std::path::Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading --layer {}", path.display()))?;
        Self::from_toml_str(&text).with_context(|| format!("parsing --layer {}", path.display()))
    }

    /// Parse a `--layer` file's text.
    pub fn from_toml_str(text: &str) -> Result<Self, toml::de::Error> {
        let given: toml::Value = toml::from_str(text)?;
        let lookahead_stated = asmc_cbf::config::CbfConfig::states_lookahead(&given);
        Ok(Self {
            lookahead_stated,
            ..given.try_into()?
        })
    }

    /// Put these settings into `raw`.
    pub fn change(&self, raw: &mut asmc_cbf::config::RawScenario) {
        raw.cbf = self.cbf.clone();
        raw.cbf.settle_lookahead(self.lookahead_stated, &raw.plant);
        if let Some(c) = &self.controller {
            raw.controller.asmc = c.asmc.clone();
        }
    }
}

fn parse_controller(s: &str) -> Result<ControllerKind, String> {
    s.parse()
}

/// The four controllers, in table order.
pub const ALL_CONTROLLERS: [ControllerKind; 4] = [
    ControllerKind::Asmc,
    ControllerKind::Pd,
    ControllerKind::Backstepping,
    ControllerKind::Mpc,
];

/// Options of [`run_suite`] (the command line, parsed).
#[derive(Clone, Debug)]
pub struct SuiteOptions {
    pub count: usize,
    pub seed: u64,
    pub controllers: Vec<ControllerKind>,
    pub configs: Option<PathBuf>,
    /// Categories to keep (empty: all).
    pub only: Vec<gen::Category>,
    pub timing: bool,
    pub progress: bool,
    /// Settings every scenario gets (`--layer`).
    pub layer: Option<LayerOverride>,
    /// Disturbance frame every scenario gets (`--disturbance-frame`).
    pub frame: Option<DisturbanceFrame>,
    /// Sensor noise on in every scenario (`--noise`).
    pub noise: bool,
    /// Leave out a shipped config that does not load instead of stopping
    /// (`--skip-invalid`).
    pub skip_invalid: bool,
}

/// One run of the suite: a case with a controller.
#[derive(Clone, Debug)]
pub struct RunResult {
    /// Index into [`Suite::cases`].
    pub case: usize,
    pub controller: ControllerKind,
    pub score: score::Score,
    pub timing: Option<score::Timing>,
    /// Every step's controller and filter time, ns (pooled for the aggregate p99).
    pub step_ns: Option<(Vec<u64>, Vec<u64>)>,
}

/// The suite's cases and runs (case-major, controllers in the given order).
#[derive(Clone, Debug)]
pub struct Suite {
    pub options: SuiteOptions,
    pub cases: Vec<gen::Case>,
    pub runs: Vec<RunResult>,
    /// The cases not run, and why: configs that do not load (`--skip-invalid`) and
    /// cases the settings refuse, in suite order.
    pub left_out: Vec<gen::LeftOut>,
    /// Wall time of the runs (generation excluded), s.
    pub wall_s: f64,
    /// Wall time of drawing the generated scenarios, checking every case's
    /// blockedness and applying `--layer` and the like (validating a scenario plans its
    /// shaped reference), s.
    pub draw_s: f64,
    pub threads: usize,
}

/// Run `case` with `controller` (timed when asked).
pub fn run_case(
    case: &gen::Case,
    controller: ControllerKind,
    timing: bool,
) -> anyhow::Result<crate::SimResult> {
    let s = crate::with_overrides(&case.scenario, Some(controller), None)?;
    crate::simulate_with(
        &s,
        crate::SimOptions {
            fast_path: true,
            timing,
        },
    )
    .with_context(|| format!("running {} with {controller}", case.name))
}

/// A bar over `len` items named `what` when `show`, else a hidden one.
fn progress_bar(show: bool, len: usize, what: &str) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(len as u64);
    b.set_style(
        ProgressStyle::with_template(&format!(
            "suite [{{elapsed_precise}}] {{bar:40}} {{pos}}/{{len}} {what}  eta {{eta}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    b
}

/// Generate the suite and run it.
pub fn run_suite(o: &SuiteOptions) -> anyhow::Result<Suite> {
    let keep = |c: gen::Category| o.only.is_empty() || o.only.contains(&c);
    let shipped = match &o.configs {
        Some(dir) if keep(gen::Category::Shipped) => gen::shipped_paths(dir)?.len(),
        _ => 0,
    };
    let to_draw = shipped + (0..o.count).filter(|&i| keep(gen::category_of(i))).count();
    let drawing = progress_bar(o.progress, to_draw, "scenarios drawn");
    let draw_start = Instant::now();
    let (mut cases, mut left_out) = gen::suite_with(
        o.count,
        o.seed,
        o.configs.as_deref(),
        o.skip_invalid,
        &keep,
        &|| drawing.inc(1),
    )?;
    drawing.finish_and_clear();
    for l in &left_out {
        eprintln!(
            "lab suite: left out (--skip-invalid): {}",
            l.reason_indented()
        );
    }
    // The shipped and fixed cases of other categories, before the settings validate
    // them again.
    cases.retain(|c| keep(c.category));
    if o.layer.is_some() || o.frame.is_some() || o.noise {
        // A case the settings refuse (e.g. a start inside the larger inflated circle of
        // a longer look-ahead or of the noise margin, or a bound the layer cannot
        // reject in the error frame) is left out and counted, so candidates still
        // compare.
        let before = cases.len();
        // One validation per case (it plans the shaped reference again), in parallel;
        // collected in order, so the first refusal is the first case's.
        let settled: Vec<Result<gen::Case, gen::LeftOut>> = cases
            .into_par_iter()
            .map(|mut c| {
                let s = c
                    .scenario
                    .with(|raw| {
                        // The frame first: a layer that leaves the lever out derives
                        // it for the frame the case runs in.
                        if let Some(f) = o.frame {
                            raw.plant.disturbance.frame = f;
                        }
                        if let Some(l) = &o.layer {
                            l.change(raw);
                        }
                        raw.plant.noise.enabled |= o.noise;
                    })
                    .with_context(|| {
                        format!(
                            "{} with the --layer / --disturbance-frame / --noise settings",
                            c.name
                        )
                    })
                    .map_err(|e| gen::LeftOut {
                        case: c.name.clone(),
                        by: gen::LeftOutBy::Settings,
                        reason: format!("{e:#}"),
                    })?;
                c.scenario = s;
                Ok(c)
            })
            .collect();
        let mut kept = Vec::with_capacity(before);
        let refused_from = left_out.len();
        for r in settled {
            match r {
                Ok(c) => kept.push(c),
                Err(l) => left_out.push(l),
            }
        }
        // The first refusal's reason, so a setting every case refuses says why.
        if let Some(why) = left_out.get(refused_from).map(|l| &l.reason) {
            if kept.is_empty() {
                anyhow::bail!(
                    "the --layer / --disturbance-frame / --noise settings refuse every case; \
                     the first, {why}"
                );
            }
            eprintln!(
                "lab suite: the --layer / --disturbance-frame / --noise settings refuse {} of \
                 {before} cases (left out); the first, {why}",
                before - kept.len()
            );
        }
        cases = kept;
    }
    let draw_s = draw_start.elapsed().as_secs_f64();
    if cases.is_empty() {
        anyhow::bail!("no scenario of the categories given to --only (raise --count?)");
    }
    let jobs: Vec<(usize, ControllerKind)> = (0..cases.len())
        .flat_map(|i| o.controllers.iter().map(move |&c| (i, c)))
        .collect();
    let bar = progress_bar(o.progress, jobs.len(), "runs");
    let start = Instant::now();
    let runs: anyhow::Result<Vec<RunResult>> = jobs
        .par_iter()
        .map(|&(i, c)| {
            let case = &cases[i];
            let r = run_case(case, c, o.timing)?;
            let out = RunResult {
                case: i,
                controller: c,
                score: score::score(&case.scenario, case.blocked, &r),
                timing: score::timing(&r),
                step_ns: r.times.map(|t| (t.controller_ns, t.filter_ns)),
            };
            bar.inc(1);
            Ok(out)
        })
        .collect();
    let wall_s = start.elapsed().as_secs_f64();
    bar.finish_and_clear();
    Ok(Suite {
        options: o.clone(),
        cases,
        runs: runs?,
        left_out,
        wall_s,
        draw_s,
        threads: rayon::current_num_threads(),
    })
}

/// `lab suite`.
pub fn run(a: SuiteArgs) -> anyhow::Result<()> {
    let controllers = if a.controller.is_empty() {
        ALL_CONTROLLERS.to_vec()
    } else {
        let mut c = Vec::new();
        for k in a.controller {
            if c.contains(&k) {
                anyhow::bail!("--controller lists {k} twice");
            }
            c.push(k);
        }
        c
    };
    let configs = (!a.no_configs).then_some(a.configs);
    if let Some(dir) = &configs {
        if !dir.is_dir() {
            anyhow::bail!(
                "--configs {}: no such folder (run from the repository root, pass \
                 --configs DIR, or --no-configs)",
                dir.display()
            );
        }
    }
    let o = SuiteOptions {
        count: a.count as usize,
        seed: a.seed,
        controllers,
        configs,
        only: a.only,
        timing: !a.no_timing,
        progress: !a.quiet,
        layer: a.layer.as_deref().map(LayerOverride::load).transpose()?,
        frame: a.disturbance_frame,
        noise: a.noise,
        skip_invalid: a.skip_invalid,
    };
    let dir = a
        .out
        .unwrap_or_else(|| PathBuf::from(format!("runs/suite-seed{}", o.seed)));
    let suite = run_suite(&o)?;
    if let Some(d) = &a.dump_configs {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        for c in &suite.cases {
            let text = toml::to_string(&c.scenario.raw())
                .with_context(|| format!("writing the config of {}", c.name))?;
            std::fs::write(d.join(format!("{}.toml", c.name)), text)?;
        }
    }
    let files = output::write(&suite, &dir, !a.no_plots)?;
    print!("{}", output::summary(&suite));
    println!(
        "{} runs ({} scenarios x {} controllers) in {:.1} s wall time on {} rayon threads, \
         after {:.1} s drawing the scenarios",
        suite.runs.len(),
        suite.cases.len(),
        o.controllers.len(),
        suite.wall_s,
        suite.threads,
        suite.draw_s
    );
    for f in files {
        println!("  {}", f.display());
    }
    Ok(())
}
