//! `lab complexity`, timing half (paper section 6, Figs. 12-13): the distribution of
//! the controller-only, filter-only and total (controller + filter) compute time per
//! control step, for every controller under the CBF filter, measured with
//! `std::time::Instant` around each call inside the lab's lock-step loop (the same
//! code the live stages run). The FLOP half is [`super::flops`].
//!
//! These are wall-clock numbers of this machine (a small VM whose CPUs the host
//! sometimes pauses: single steps can take far longer than the typical one); the table
//! says so next to them. The deadline is one control period.

use super::exec::{self, RunOptions, StepTimes, Which};
use super::plot;
use anyhow::Context;
use asmc_cbf::Scenario;
use std::path::{Path, PathBuf};

/// Percentiles of one set of step times, us.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Stats {
    pub n: usize,
    pub mean_us: f64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

impl Stats {
    pub fn of(ns: &[u64]) -> Stats {
        if ns.is_empty() {
            return Stats::default();
        }
        let mut v: Vec<f64> = ns.iter().map(|&x| x as f64 / 1000.0).collect();
        v.sort_by(f64::total_cmp);
        let q = |p: f64| v[((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1)];
        Stats {
            n: v.len(),
            mean_us: v.iter().sum::<f64>() / v.len() as f64,
            p50_us: q(0.5),
            p90_us: q(0.9),
            p99_us: q(0.99),
            max_us: v[v.len() - 1],
        }
    }
}

/// One controller's timing.
#[derive(Clone, Debug)]
pub struct Timing {
    pub which: Which,
    pub times: StepTimes,
    pub controller: Stats,
    pub filter: Stats,
    pub total: Stats,
    /// Steps whose total exceeded the period.
    pub over_deadline: usize,
}

/// All controllers' timing on one scenario.
#[derive(Clone, Debug)]
pub struct Complexity {
    pub scenario: Scenario,
    pub period_us: f64,
    pub repeats: usize,
    pub timings: Vec<Timing>,
}

/// Time every controller over `repeats` runs of `s`, one after another on one thread
/// (no parallel runs, so they do not compete for the two cores).
pub fn complexity(s: &Scenario, repeats: usize) -> anyhow::Result<Complexity> {
    let repeats = repeats.max(1);
    let period_us = s.dt_s() * 1e6;
    let mut timings = Vec::new();
    for w in Which::ALL {
        let mut all = StepTimes::default();
        for _ in 0..repeats {
            let r = exec::run(
                s,
                w,
                RunOptions {
                    filter: true,
                    timing: true,
                },
            )
            .with_context(|| format!("timing {}", w.label(true)))?;
            let t = r.times.unwrap_or_default();
            all.controller_ns.extend(t.controller_ns);
            all.filter_ns.extend(t.filter_ns);
            all.total_ns.extend(t.total_ns);
        }
        let over = all
            .total_ns
            .iter()
            .filter(|&&t| t as f64 / 1000.0 > period_us)
            .count();
        timings.push(Timing {
            which: w,
            controller: Stats::of(&all.controller_ns),
            filter: Stats::of(&all.filter_ns),
            total: Stats::of(&all.total_ns),
            times: all,
            over_deadline: over,
        });
    }
    Ok(Complexity {
        scenario: s.clone(),
        period_us,
        repeats,
        timings,
    })
}

/// Markdown table of the step times.
pub fn table(c: &Complexity) -> String {
    let mut t = String::from(
        "| controller | steps | controller mean / p99 / max [us] | filter mean / p99 / max [us] | total mean / p50 / p99 / max [us] | over deadline | worst-case margin | mean CPU of one core |\n|---|---|---|---|---|---|---|---|\n",
    );
    for x in &c.timings {
        let f3 = |s: &Stats| format!("{:.2} / {:.2} / {:.1}", s.mean_us, s.p99_us, s.max_us);
        t.push_str(&format!(
            "| {} | {} | {} | {} | {:.2} / {:.2} / {:.2} / {:.1} | {} | {:.2} % | {:.4} % |\n",
            x.which.label(true),
            x.total.n,
            f3(&x.controller),
            f3(&x.filter),
            x.total.mean_us,
            x.total.p50_us,
            x.total.p99_us,
            x.total.max_us,
            x.over_deadline,
            100.0 * (1.0 - x.total.max_us / c.period_us),
            100.0 * x.total.mean_us / c.period_us,
        ));
    }
    t
}

/// Figs. 12 (mean and p99 step time per part, per controller) and 13 (CDF of the
/// total step time against the deadline).
pub fn write_figures(c: &Complexity, dir: &Path) -> anyhow::Result<Vec<(String, PathBuf)>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let n = &c.scenario.name();
    let mut out = Vec::new();
    let groups: Vec<(String, Vec<f64>)> = c
        .timings
        .iter()
        .map(|x| {
            (
                x.which.label(true),
                vec![
                    x.controller.mean_us,
                    x.filter.mean_us,
                    x.total.mean_us,
                    x.total.p99_us,
                ],
            )
        })
        .collect();
    let f = dir.join(format!("{n}_fig12_step_time.png"));
    plot::bars(
        &f,
        &format!("{n}: compute time per 50 Hz step (Fig. 12), this machine"),
        "time per step [us] (log scale)",
        &[
            "controller only, mean",
            "filter only, mean",
            "total, mean",
            "total, p99",
        ],
        &groups,
    )?;
    out.push(("Fig. 12: step time per controller".to_string(), f));
    let curves: Vec<(String, Vec<f64>)> = c
        .timings
        .iter()
        .map(|x| {
            (
                format!("{} total", x.which.label(true)),
                x.times
                    .total_ns
                    .iter()
                    .map(|&t| t as f64 / 1000.0)
                    .collect(),
            )
        })
        .collect();
    let f = dir.join(format!("{n}_fig13_realtime.png"));
    plot::cdf_log(
        &f,
        &format!("{n}: real-time feasibility, total step time vs the deadline (Fig. 13)"),
        &curves,
        c.period_us,
    )?;
    out.push(("Fig. 13: real-time feasibility".to_string(), f));
    Ok(out)
}
