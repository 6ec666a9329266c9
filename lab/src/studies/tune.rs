//! `lab tune`: joint PSO of the ASMC parameters `(lambda1, lambda2, c, gamma1, gamma2)`
//! and the CBF parameters `(alpha, W_v / W_w)` (paper section 3.3 and its contribution
//! list), over the paper's cost eq. 63 plus a safety penalty (`asmc_cbf::config::TuneConfig`
//! documents the cost and every setting).
//!
//! One evaluation = one lock-step run of the whole scenario ([`crate::simulate`], the
//! same loop as `lab sim`) with the particle's parameters. The swarm is argmin's
//! ([`super::pso`]): seeded, evaluated in parallel with rayon, reduced in particle
//! order, so a seeded run repeats exactly. The tuned values are written as a complete,
//! validated scenario TOML that `lab sim` runs as is.

use super::pso::{self, PsoResult, PsoSettings};
use anyhow::Context;
use asmc_cbf::config::{RawScenario, TuneBounds, TuneConfig};
use asmc_cbf::log::LogRow;
use asmc_cbf::Scenario;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Parameter names, in the order of a particle's position.
pub const NAMES: [&str; 9] = TuneBounds::NAMES;

/// The parts of the cost of one run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CostParts {
    /// `sum (q1 ex^2 + q2 ey^2 + q3 eth^2) dt`.
    pub tracking: f64,
    /// `sum (b1 v^2 + b2 w^2) dt`.
    pub effort: f64,
    /// Margin violation and collision penalty.
    pub penalty: f64,
    pub total: f64,
}

/// Eq. 63 plus the safety penalty, from the rows of a run (body-frame errors of the
/// true pose, applied command, step clearance).
pub fn cost_of_rows(rows: &[LogRow], dt_s: f64, t: &TuneConfig, collision: bool) -> CostParts {
    let [q1, q2, q3] = t.q;
    let [b1, b2] = t.b;
    let mut p = CostParts::default();
    for r in rows {
        let e = r.body;
        p.tracking +=
            (q1 * e.ex_m * e.ex_m + q2 * e.ey_m * e.ey_m + q3 * e.eth_rad * e.eth_rad) * dt_s;
        let u = r.u_applied;
        p.effort += (b1 * u.v_mps * u.v_mps + b2 * u.w_radps * u.w_radps) * dt_s;
        let c = r.clearance().iter().copied().fold(f64::INFINITY, f64::min);
        if c < t.safety_margin_m {
            p.penalty += t.penalty_weight * (t.safety_margin_m - c) * dt_s;
        }
    }
    if collision {
        p.penalty += t.collision_penalty;
    }
    p.total = p.tracking + p.effort + p.penalty;
    if !p.total.is_finite() {
        p.total = f64::INFINITY;
    }
    p
}

/// The particle position of the scenario's own parameters.
pub fn position_of(s: &Scenario) -> [f64; 9] {
    let a = &s.controllers().asmc;
    [
        a.lambda1,
        a.lambda2,
        a.c,
        a.gamma1,
        a.gamma2,
        s.cbf().alpha,
        s.cbf().weights[0] / s.cbf().weights[1],
        s.cbf().lookahead_m,
        s.cbf().shaping.width_m,
    ]
}

fn set_raw(raw: &mut RawScenario, x: &[f64]) {
    let a = &mut raw.controller.asmc;
    a.lambda1 = x[0];
    a.lambda2 = x[1];
    a.c = x[2];
    a.gamma1 = x[3];
    a.gamma2 = x[4];
    raw.cbf.alpha = x[5];
    raw.cbf.weights = [x[6], 1.0];
    raw.cbf.lookahead_m = x[7];
    raw.cbf.shaping.width_m = x[8];
}

/// `s` with the parameters `x` (order [`NAMES`]), validated again (the safety layer's
/// look-ahead and shaping width change what validation derives: the shaped
/// reference, the sensor margin, the rejectability check); `None` when the scenario
/// is refused.
pub fn try_apply(s: &Scenario, x: &[f64]) -> Option<Scenario> {
    s.with(|raw| set_raw(raw, x)).ok()
}

/// Simulate `s` with parameters `x` and score it; an error scores `+inf`.
pub fn evaluate(s: &Scenario, x: &[f64]) -> CostParts {
    let Some(s2) = try_apply(s, x) else {
        return CostParts {
            total: f64::INFINITY,
            ..CostParts::default()
        };
    };
    match crate::simulate(&s2) {
        Ok(r) => cost_of_rows(&r.rows, s2.dt_s(), s2.tune(), r.metrics.collision),
        Err(_) => CostParts {
            total: f64::INFINITY,
            ..CostParts::default()
        },
    }
}

/// Settings of a tuning run: the config's `[tune]` with command-line overrides.
pub fn settings(
    s: &Scenario,
    particles: Option<usize>,
    iterations: Option<u64>,
    seed: Option<u64>,
) -> PsoSettings {
    PsoSettings {
        particles: particles.unwrap_or(s.tune().particles),
        iterations: iterations.unwrap_or(s.tune().iterations),
        seed: seed.unwrap_or(s.tune().seed),
    }
}

/// Everything a tuning run produces.
#[derive(Clone, Debug)]
pub struct TuneOutcome {
    pub settings: PsoSettings,
    pub pso: PsoResult,
    /// Cost of the config's own parameters (Table 1 for the paper's configs).
    pub initial: CostParts,
    pub initial_position: [f64; 9],
    /// Cost of the best position (re-evaluated, with its parts).
    pub best: CostParts,
    /// The tuned, validated scenario.
    pub tuned: Scenario,
    /// Wall time of the swarm (all evaluations), s.
    pub elapsed_s: f64,
    /// rayon threads used.
    pub threads: usize,
}

/// Run the PSO on `s` (see the module docs). `progress` shows a bar on stderr.
pub fn tune(s: &Scenario, settings: PsoSettings, progress: bool) -> anyhow::Result<TuneOutcome> {
    let bounds = s.tune().bounds.as_array();
    let lower: Vec<f64> = bounds.iter().map(|b| b[0]).collect();
    let upper: Vec<f64> = bounds.iter().map(|b| b[1]).collect();
    let bar = progress.then(|| {
        let b = ProgressBar::new(settings.iterations);
        b.set_style(
            ProgressStyle::with_template(
                "tune [{elapsed_precise}] {bar:40} {pos}/{len} iterations  {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b
    });
    let start = Instant::now();
    let result = pso::minimize(
        |x| evaluate(s, x).total,
        &lower,
        &upper,
        &NAMES,
        settings,
        bar.clone(),
    )?;
    let elapsed_s = start.elapsed().as_secs_f64();
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let initial_position = position_of(s);
    let initial = evaluate(s, &initial_position);
    let best = evaluate(s, &result.best);
    let tuned = s
        .with(|raw| {
            set_raw(raw, &result.best);
            raw.run.name = format!("{}-tuned", raw.run.name);
        })
        .context("the tuned parameters do not validate (a bug)")?;
    Ok(TuneOutcome {
        settings,
        pso: result,
        initial,
        initial_position,
        best,
        tuned,
        elapsed_s,
        threads: rayon::current_num_threads(),
    })
}

/// The tuned config as a commented, ready-to-run TOML.
pub fn tuned_toml(o: &TuneOutcome, source: &str) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "# Tuned by `lab tune {source}`: PSO, {} particles x {} iterations, seed {}.\n",
        o.settings.particles, o.settings.iterations, o.settings.seed
    ));
    s.push_str(&format!(
        "# Cost (eq. 63 + safety penalty): {:.4} with the source parameters -> {:.4} tuned.\n",
        o.initial.total, o.best.total
    ));
    for (i, n) in NAMES.iter().enumerate() {
        s.push_str(&format!(
            "#   {n:<13} {:>10.5} -> {:>10.5}\n",
            o.initial_position[i], o.pso.best[i]
        ));
    }
    s.push_str(&format!(
        "# Run it: cargo run --release --bin lab -- sim {}\n\n",
        "<this file>"
    ));
    s.push_str(&o.tuned.to_toml());
    s
}

/// Names of the tuned parameters that ended on a bound of the search box (within
/// 0.1 % of its width): the optimum may lie beyond it.
pub fn at_bounds(o: &TuneOutcome) -> Vec<&'static str> {
    let b = o.tuned.tune().bounds.as_array();
    NAMES
        .iter()
        .zip(b)
        .zip(&o.pso.best)
        .filter(|((_, [lo, hi]), x)| {
            let tol = 1e-3 * (hi - lo);
            hi > lo && (**x - lo <= tol || hi - **x <= tol)
        })
        .map(|((n, _), _)| *n)
        .collect()
}

/// The table `lab tune` prints.
pub fn table(o: &TuneOutcome) -> String {
    let mut t = String::new();
    t.push_str(&format!(
        "{:<14} {:>12} {:>12} {:>18}\n",
        "parameter", "source", "tuned", "bounds"
    ));
    let bounds = o.tuned.tune().bounds.as_array();
    for (i, n) in NAMES.iter().enumerate() {
        t.push_str(&format!(
            "{n:<14} {:>12.5} {:>12.5} {:>18}\n",
            o.initial_position[i],
            o.pso.best[i],
            format!("[{}, {}]", bounds[i][0], bounds[i][1])
        ));
    }
    for (label, a, b) in [
        ("J tracking", o.initial.tracking, o.best.tracking),
        ("J effort", o.initial.effort, o.best.effort),
        ("J penalty", o.initial.penalty, o.best.penalty),
        ("J total", o.initial.total, o.best.total),
    ] {
        t.push_str(&format!("{label:<14} {a:>12.4} {b:>12.4}\n"));
    }
    t
}

/// Write `tuned.toml`, `tune.json` and (when `plots`) the convergence PNG into `dir`;
/// returns the TOML's path.
pub fn write_outputs(
    dir: &Path,
    o: &TuneOutcome,
    source: &str,
    plots: bool,
) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let toml_path = dir.join("tuned.toml");
    std::fs::write(&toml_path, tuned_toml(o, source))
        .with_context(|| format!("writing {}", toml_path.display()))?;
    let mut j = serde_json::Map::new();
    j.insert("particles".into(), o.settings.particles.into());
    j.insert("iterations".into(), o.settings.iterations.into());
    j.insert("seed".into(), o.settings.seed.into());
    j.insert("evaluations".into(), o.pso.evaluations.into());
    j.insert("elapsed_s".into(), json_num(o.elapsed_s));
    j.insert("threads".into(), o.threads.into());
    j.insert("cost.initial".into(), json_num(o.initial.total));
    j.insert("cost.best".into(), json_num(o.best.total));
    for (i, n) in NAMES.iter().enumerate() {
        j.insert(format!("best.{n}"), json_num(o.pso.best[i]));
    }
    j.insert(
        "history".into(),
        serde_json::Value::Array(o.pso.history.iter().map(|&c| json_num(c)).collect()),
    );
    let jp = dir.join("tune.json");
    std::fs::write(&jp, serde_json::to_string_pretty(&j)?)
        .with_context(|| format!("writing {}", jp.display()))?;
    if plots {
        super::plot::convergence(&dir.join("fig17_pso_convergence.png"), &o.pso.history)?;
    }
    Ok(toml_path)
}

fn json_num(v: f64) -> serde_json::Value {
    serde_json::Number::from_f64(v).map_or(serde_json::Value::Null, serde_json::Value::Number)
}
