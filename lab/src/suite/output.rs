//! The suite's outputs: aggregates per controller, `suite.json`, `suite.csv`, the
//! printed summary and `suite.png` (the excess-clearance distribution and XY
//! thumbnails of the worst runs).

use super::score::{quantile, quantile_u64, Stall};
use super::{corridor, gen, score, Suite};
use crate::studies::plot::{self, Line, Panel, PALETTE};
use anyhow::Context;
use asmc_cbf::config::ControllerKind;
use runtime::plots::register_font;
use serde::Serialize;
use serde_json::{json, Value};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Runs shown as thumbnails in `suite.png`.
pub const THUMBNAILS: usize = 8;
/// A thumbnail shows what lies within this distance of the robot's path, m.
pub const THUMBNAIL_PAD_M: f64 = 1.5;
/// The excess-clearance axis of `suite.png` ends here; larger values are drawn at it, m.
pub const EXCESS_AXIS_MAX_M: f64 = 3.0;

fn bounds(v: impl Iterator<Item = f64>) -> (f64, f64) {
    v.filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
            (lo.min(x), hi.max(x))
        })
}

/// Excess clearance of one controller's passages (see [`excess_pool`]), m.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ExcessStats {
    /// (run, entered obstacle) pairs.
    pub n: usize,
    pub median_m: Option<f64>,
    pub p95_m: Option<f64>,
    pub min_m: Option<f64>,
    /// Pairs where the robot came closer than the margin (excess < 0).
    pub below_margin: usize,
}

/// The widest 5 % of one controller's passages (those at or above the 95th
/// percentile of excess clearance): how many, how many are of circles in a group
/// (not isolated, [`score::Score::excess_isolated_m`]), and their categories.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TopPassages {
    pub n: usize,
    pub in_groups: usize,
    /// `(category, passages)`, most first.
    pub by_category: Vec<(String, usize)>,
}

impl TopPassages {
    fn of(suite: &Suite, c: ControllerKind, p95: Option<f64>) -> Self {
        let Some(p95) = p95 else {
            return TopPassages {
                n: 0,
                in_groups: 0,
                by_category: Vec::new(),
            };
        };
        let (mut n, mut in_groups) = (0, 0);
        let mut by: std::collections::BTreeMap<&str, usize> = Default::default();
        for r in suite.runs.iter().filter(|r| {
            r.controller == c && !suite.cases[r.case].blocked && !r.score.stall.is_stall()
        }) {
            for (i, _) in r.score.excess_clearance_m.iter().filter(|(_, e)| *e >= p95) {
                n += 1;
                in_groups += usize::from(!r.score.excess_isolated_m.iter().any(|(j, _)| j == i));
                *by.entry(suite.cases[r.case].category.name()).or_default() += 1;
            }
        }
        let mut by_category: Vec<(String, usize)> =
            by.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
        by_category.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        TopPassages {
            n,
            in_groups,
            by_category,
        }
    }
}

/// Medians of the per-run RMSE over the open runs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RmseMedians {
    pub x_m: Option<f64>,
    pub y_m: Option<f64>,
    pub theta_rad: Option<f64>,
}

/// The aggregate of one controller's runs (no timing).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Aggregate {
    pub controller: String,
    pub runs: usize,
    /// Runs of blocked scenarios.
    pub blocked_runs: usize,
    /// Runs that entered a circle, all / of open scenarios / of blocked scenarios.
    pub collisions: usize,
    pub collisions_open: usize,
    pub collisions_blocked: usize,
    /// Blocked runs without a collision: the right outcome there.
    pub safe_stops: usize,
    /// Open runs that stalled, all / by lag / by a stop (a run may have both).
    pub stalls: usize,
    pub stalls_lag: usize,
    pub stalls_stopped: usize,
    pub excess_clearance: ExcessStats,
    /// The same over the passages of isolated circles only
    /// ([`score::Score::excess_isolated_m`]).
    pub excess_clearance_isolated: ExcessStats,
    /// The same with each group of circles one passage
    /// ([`score::Score::excess_groups_m`]; isolated circles are groups of one).
    pub excess_clearance_groups: ExcessStats,
    /// The passages at or above `excess_clearance.p95_m`.
    pub excess_top5: TopPassages,
    pub rmse_median: RmseMedians,
    pub filter_active_fraction_mean: f64,
    pub barrier_active_fraction_mean: f64,
    pub infeasible_steps: usize,
    /// Sum over the runs of [`score::Score::barrier_violations`], the runs with any,
    /// and the deepest value, m^2.
    pub barrier_violations: usize,
    pub barrier_violation_runs: usize,
    pub barrier_deepest_m2: f64,
    pub mpc_fallbacks: u64,
}

/// Step-time percentiles of one controller, pooled over all its steps, us.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TimingAggregate {
    pub controller: String,
    pub steps: usize,
    pub controller_step_p50_us: Option<f64>,
    pub controller_step_p99_us: Option<f64>,
    pub filter_step_p50_us: Option<f64>,
    pub filter_step_p99_us: Option<f64>,
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        0.0
    } else {
        s / n as f64
    }
}

/// The excess clearances the aggregate pools for `c`: every (run, entered obstacle)
/// pair of the passages, the runs of open scenarios that did not stall. A stalled run
/// never reached the obstacles after its stop, so its "clearance" from them says
/// nothing about the filter. Collisions are counted apart ([`Aggregate::collisions`]).
pub fn excess_pool(suite: &Suite, c: ControllerKind) -> Vec<f64> {
    pool(suite, c, |s| &s.excess_clearance_m)
}

/// [`excess_pool`] with the pairs `pick` selects from each run's score.
fn pool(
    suite: &Suite,
    c: ControllerKind,
    pick: fn(&score::Score) -> &Vec<(usize, f64)>,
) -> Vec<f64> {
    suite
        .runs
        .iter()
        .filter(|r| r.controller == c && !suite.cases[r.case].blocked && !r.score.stall.is_stall())
        .flat_map(|r| pick(&r.score).iter().map(|e| e.1))
        .collect()
}

impl ExcessStats {
    fn of(excess: &[f64]) -> Self {
        ExcessStats {
            n: excess.len(),
            median_m: quantile(excess, 0.5),
            p95_m: quantile(excess, 0.95),
            min_m: excess.iter().copied().reduce(f64::min),
            below_margin: excess.iter().filter(|e| **e < 0.0).count(),
        }
    }
}

/// The aggregate of `c`'s runs.
pub fn aggregate(suite: &Suite, c: ControllerKind) -> Aggregate {
    let runs: Vec<&super::RunResult> = suite.runs.iter().filter(|r| r.controller == c).collect();
    let blocked = |r: &super::RunResult| suite.cases[r.case].blocked;
    let open: Vec<&super::RunResult> = runs.iter().copied().filter(|r| !blocked(r)).collect();
    let excess_stats = ExcessStats::of(&excess_pool(suite, c));
    let med = |f: fn(&score::Score) -> f64| {
        quantile(&open.iter().map(|r| f(&r.score)).collect::<Vec<_>>(), 0.5)
    };
    let coll = |want_blocked: bool| {
        runs.iter()
            .filter(|r| r.score.collision && blocked(r) == want_blocked)
            .count()
    };
    Aggregate {
        controller: c.to_string(),
        runs: runs.len(),
        blocked_runs: runs.iter().filter(|r| blocked(r)).count(),
        collisions: runs.iter().filter(|r| r.score.collision).count(),
        collisions_open: coll(false),
        collisions_blocked: coll(true),
        safe_stops: runs
            .iter()
            .filter(|r| blocked(r) && !r.score.collision)
            .count(),
        stalls: open.iter().filter(|r| r.score.stall.is_stall()).count(),
        stalls_lag: open
            .iter()
            .filter(|r| matches!(r.score.stall, Stall::Lag | Stall::LagAndStopped))
            .count(),
        stalls_stopped: open
            .iter()
            .filter(|r| matches!(r.score.stall, Stall::Stopped | Stall::LagAndStopped))
            .count(),
        excess_top5: TopPassages::of(suite, c, excess_stats.p95_m),
        excess_clearance: excess_stats,
        excess_clearance_isolated: ExcessStats::of(&pool(suite, c, |s| &s.excess_isolated_m)),
        excess_clearance_groups: ExcessStats::of(&pool(suite, c, |s| &s.excess_groups_m)),
        rmse_median: RmseMedians {
            x_m: med(|s| s.rmse_x_m),
            y_m: med(|s| s.rmse_y_m),
            theta_rad: med(|s| s.rmse_theta_rad),
        },
        filter_active_fraction_mean: mean(runs.iter().map(|r| r.score.filter_active_fraction)),
        barrier_active_fraction_mean: mean(runs.iter().map(|r| r.score.barrier_active_fraction)),
        infeasible_steps: runs.iter().map(|r| r.score.infeasible_steps).sum(),
        barrier_violations: runs.iter().map(|r| r.score.barrier_violations).sum(),
        barrier_violation_runs: runs
            .iter()
            .filter(|r| r.score.barrier_violations > 0)
            .count(),
        barrier_deepest_m2: runs
            .iter()
            .map(|r| r.score.barrier_deepest_m2)
            .fold(0.0, f64::max),
        mpc_fallbacks: runs.iter().map(|r| r.score.mpc_fallbacks).sum(),
    }
}

/// Pooled step-time percentiles of `c` (`None` when the suite was not timed).
pub fn timing_aggregate(suite: &Suite, c: ControllerKind) -> Option<TimingAggregate> {
    let (mut ctl, mut fil) = (Vec::new(), Vec::new());
    for r in suite.runs.iter().filter(|r| r.controller == c) {
        let (a, b) = r.step_ns.as_ref()?;
        ctl.extend_from_slice(a);
        fil.extend_from_slice(b);
    }
    let us = |v: &mut Vec<u64>, q| quantile_u64(v, q).map(|x| x as f64 / 1e3);
    Some(TimingAggregate {
        controller: c.to_string(),
        steps: ctl.len(),
        controller_step_p50_us: us(&mut ctl, 0.5),
        controller_step_p99_us: us(&mut ctl, 0.99),
        filter_step_p50_us: us(&mut fil, 0.5),
        filter_step_p99_us: us(&mut fil, 0.99),
    })
}

/// Per category and controller: runs, collisions, stalls.
fn by_category(suite: &Suite) -> Vec<Value> {
    let mut cats: Vec<gen::Category> = suite.cases.iter().map(|c| c.category).collect();
    cats.sort();
    cats.dedup();
    let mut out = Vec::new();
    for cat in cats {
        for &c in &suite.options.controllers {
            let rs: Vec<_> = suite
                .runs
                .iter()
                .filter(|r| r.controller == c && suite.cases[r.case].category == cat)
                .collect();
            out.push(json!({
                "category": cat.name(),
                "controller": c.to_string(),
                "runs": rs.len(),
                "blocked_runs": rs.iter().filter(|r| suite.cases[r.case].blocked).count(),
                "collisions": rs.iter().filter(|r| r.score.collision).count(),
                "stalls": rs.iter().filter(|r| r.score.stall.is_stall()).count(),
            }));
        }
    }
    out
}

/// `suite.json` as a value: `suite` (settings), `aggregate`, `by_category`, `runs`, and
/// `timing` only when the suite was timed.
pub fn to_json(suite: &Suite) -> Value {
    let o = &suite.options;
    let runs: Vec<Value> = suite
        .runs
        .iter()
        .map(|r| {
            let case = &suite.cases[r.case];
            let mut v = json!({
                "case": case.name,
                "category": case.category.name(),
                "kind": case.kind,
                "origin": case.origin.to_string(),
                "obstacles": case.scenario.obstacles().len(),
                "blocked": case.blocked,
                "controller": r.controller.to_string(),
            });
            let s = serde_json::to_value(&r.score).expect("a score serialises");
            if let (Value::Object(m), Value::Object(sm)) = (&mut v, s) {
                m.extend(sm);
            }
            v
        })
        .collect();
    let mut v = json!({
        "suite": {
            "seed": o.seed,
            "count": o.count,
            "configs": o.configs.as_ref().map(|p| p.display().to_string()),
            "controllers": o.controllers.iter().map(|c| c.to_string()).collect::<Vec<_>>(),
            "only": o.only.iter().map(|c| c.name()).collect::<Vec<_>>(),
            "layer": o.layer.as_ref().map(|l| serde_json::to_value(l).expect("a layer serialises")),
            "disturbance_frame": o.frame.map(super::frame_name),
            "noise": o.noise,
            "scenarios": suite.cases.len(),
            "blocked_scenarios": suite.cases.iter().filter(|c| c.blocked).count(),
            "runs": suite.runs.len(),
            "duration_s": gen::DURATION_S,
            "corridor_half_width_m": corridor::CORRIDOR_HALF_WIDTH_M,
            "corridor_cell_m": corridor::CELL_M,
            "stall_lag_m": score::STALL_LAG_M,
            "stall_stop_speed_mps": score::STOP_SPEED_MPS,
            "stall_stop_s": score::STALL_STOP_S,
            "left_out": suite.left_out.iter().map(|l| json!({
                "case": l.case,
                "by": l.by.name(),
                "reason": l.reason,
            })).collect::<Vec<_>>(),
        },
        "aggregate": o.controllers.iter().map(|&c| aggregate(suite, c)).collect::<Vec<_>>(),
        "by_category": by_category(suite),
        "runs": runs,
    });
    if o.timing {
        let per_run: Vec<Value> = suite
            .runs
            .iter()
            .filter_map(|r| {
                r.timing.map(|t| {
                    json!({
                        "case": suite.cases[r.case].name,
                        "controller": r.controller.to_string(),
                        "controller_step_p99_ns": t.controller_p99_ns,
                        "filter_step_p99_ns": t.filter_p99_ns,
                    })
                })
            })
            .collect();
        v["timing"] = json!({
            "wall_s": suite.wall_s,
            "rayon_threads": suite.threads,
            "aggregate": o.controllers.iter().filter_map(|&c| timing_aggregate(suite, c)).collect::<Vec<_>>(),
            "runs": per_run,
        });
    }
    v
}

fn opt(v: Option<f64>) -> String {
    v.map_or_else(String::new, |x| format!("{x}"))
}

/// `suite.csv`: one row per run; the timing columns last, and only when timed.
pub fn to_csv(suite: &Suite) -> String {
    let mut s = String::from(
        "case,category,kind,origin,obstacles,blocked,controller,collision,min_clearance_m,\
         closest_obstacle,stall,stall_raw,lag_end_m,error_end_m,longest_stop_s,rmse_x_m,\
         rmse_y_m,rmse_theta_rad,entered_obstacles,excess_clearance_min_m,\
         entered_groups,excess_group_max_m,filter_active_fraction,barrier_active_fraction,infeasible_steps,\
         barrier_violations,barrier_deepest_m2,mpc_fallbacks",
    );
    if suite.options.timing {
        s.push_str(",controller_step_p99_us,filter_step_p99_us");
    }
    s.push('\n');
    for r in &suite.runs {
        let case = &suite.cases[r.case];
        let sc = &r.score;
        let _ = write!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            case.name,
            case.category,
            case.kind,
            case.origin,
            case.scenario.obstacles().len(),
            case.blocked,
            r.controller,
            sc.collision,
            opt(sc.min_clearance_m),
            sc.closest_obstacle
                .map_or_else(String::new, |i| i.to_string()),
            sc.stall.name(),
            sc.stall_raw.name(),
            sc.lag_end_m,
            sc.error_end_m,
            sc.longest_stop_s,
            sc.rmse_x_m,
            sc.rmse_y_m,
            sc.rmse_theta_rad,
            sc.excess_clearance_m.len(),
            opt(sc.excess_clearance_m.iter().map(|e| e.1).reduce(f64::min)),
            sc.excess_groups_m.len(),
            opt(sc.excess_groups_m.iter().map(|e| e.1).reduce(f64::max)),
            sc.filter_active_fraction,
            sc.barrier_active_fraction,
            sc.infeasible_steps,
            sc.barrier_violations,
            sc.barrier_deepest_m2,
            sc.mpc_fallbacks,
        );
        if suite.options.timing {
            let t = r.timing;
            let _ = write!(
                s,
                ",{},{}",
                opt(t.map(|t| t.controller_p99_ns as f64 / 1e3)),
                opt(t.map(|t| t.filter_p99_ns as f64 / 1e3))
            );
        }
        s.push('\n');
    }
    s
}

fn cell(v: Option<f64>, prec: usize) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x:.prec$}"))
}

/// The printed summary: one line per controller.
pub fn summary(suite: &Suite) -> String {
    let n_blocked = suite.cases.iter().filter(|c| c.blocked).count();
    let o = &suite.options;
    // Settings that change every scenario, so a pasted summary says what it measured.
    let mut changed = String::new();
    if o.layer.is_some() {
        changed.push_str(" | --layer");
    }
    if let Some(f) = o.frame {
        let _ = write!(changed, " | disturbance frame {}", super::frame_name(f));
    }
    if o.noise {
        changed.push_str(" | sensor noise on");
    }
    if !suite.left_out.is_empty() {
        let by = |b: gen::LeftOutBy| suite.left_out.iter().filter(|l| l.by == b).count();
        let _ = write!(
            changed,
            " | left out (suite.json suite.left_out): configs that do not load {}, \
             cases the settings refuse {}",
            by(gen::LeftOutBy::Config),
            by(gen::LeftOutBy::Settings)
        );
    }
    // The seed only draws the generated cases: a run of shipped configs alone (the
    // held-out scenarios) says so instead of naming a seed it never used.
    let generated = suite
        .cases
        .iter()
        .filter(|c| matches!(c.origin, gen::Origin::Generated { .. }))
        .count();
    let drawn = if generated == 0 {
        "no generated cases".to_string()
    } else {
        format!("seed {} ({generated} generated)", o.seed)
    };
    let mut s = format!(
        "lab suite: {drawn} | {} scenarios ({} blocked, {} open) | controllers {}{changed}\n\n",
        suite.cases.len(),
        n_blocked,
        suite.cases.len() - n_blocked,
        o.controllers
            .iter()
            .map(|c| c.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        s,
        "{:<13} {:>5} {:>10} {:>10} {:>6} {:>6} {:>24} {:>22} {:>7} {:>17}",
        "controller",
        "runs",
        "coll open",
        "coll blkd",
        "safe",
        "stalls",
        "excess m: med/p95/min",
        "RMSE med x/y/th",
        "filter",
        "p99 us ctl/filt"
    );
    for &c in &suite.options.controllers {
        let a = aggregate(suite, c);
        let t = timing_aggregate(suite, c);
        let e = &a.excess_clearance;
        let r = &a.rmse_median;
        let _ = writeln!(
            s,
            "{:<13} {:>5} {:>10} {:>10} {:>6} {:>6} {:>24} {:>22} {:>6.1}% {:>17}",
            a.controller,
            a.runs,
            a.collisions_open,
            a.collisions_blocked,
            a.safe_stops,
            a.stalls,
            format!(
                "{}/{}/{}",
                cell(e.median_m, 3),
                cell(e.p95_m, 3),
                cell(e.min_m, 3)
            ),
            format!(
                "{}/{}/{}",
                cell(r.x_m, 3),
                cell(r.y_m, 3),
                cell(r.theta_rad, 3)
            ),
            100.0 * a.filter_active_fraction_mean,
            t.map_or_else(
                || "-".to_string(),
                |t| format!(
                    "{}/{}",
                    cell(t.controller_step_p99_us, 1),
                    cell(t.filter_step_p99_us, 1)
                )
            ),
        );
    }
    s.push('\n');
    for &c in &suite.options.controllers {
        let a = aggregate(suite, c);
        for (what, e) in [
            ("of isolated circles", &a.excess_clearance_isolated),
            (
                "per group of circles, one passage each",
                &a.excess_clearance_groups,
            ),
        ] {
            let _ = writeln!(
                s,
                "excess m {what} ({c}): med/p95/min {}/{}/{} over {} passages",
                cell(e.median_m, 3),
                cell(e.p95_m, 3),
                cell(e.min_m, 3),
                e.n
            );
        }
        let t = a.excess_top5;
        let cats: Vec<String> = t
            .by_category
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect();
        let _ = writeln!(
            s,
            "widest 5 % of passages ({c}): {} at >= {} m, {} of circles in a group; {}",
            t.n,
            cell(a.excess_clearance.p95_m, 3),
            t.in_groups,
            if cats.is_empty() {
                "-".to_string()
            } else {
                cats.join(", ")
            }
        );
        let _ = writeln!(
            s,
            "barrier below 0 at the sample ({c}): {} periods in {} runs, deepest {:.2e} m^2",
            a.barrier_violations, a.barrier_violation_runs, a.barrier_deepest_m2
        );
        let _ = writeln!(s, "{}", runs_to_look_at(suite, c));
    }
    if suite.runs.iter().any(|r| look_key(&r.score).0 < 2) {
        s.push_str(
            "(to rerun a case alone: the same lab suite command with --dump-configs DIR, then \
             lab sim DIR/<case>.toml)\n",
        );
    }
    s
}

/// How many of the runs named per kind the summary lists before "and N more".
const NAMED_RUNS: usize = 8;

/// Why a run is worth a look, and its place among those: `0` a collision (smallest
/// clearance first), `1` a stall of an open run (largest lag first; a blocked run never
/// stalls), `2` neither (smallest excess clearance first).
fn look_key(s: &score::Score) -> (u8, f64) {
    if s.collision {
        (0, s.min_clearance_m.unwrap_or(f64::INFINITY))
    } else if s.stall.is_stall() {
        (1, -s.lag_end_m)
    } else {
        let excess = s.excess_clearance_m.iter().map(|e| e.1);
        (2, excess.fold(f64::INFINITY, f64::min))
    }
}

/// Runs `a` and `b` in [`look_key`]'s order (then by index).
fn by_look(suite: &Suite, a: usize, b: usize) -> std::cmp::Ordering {
    let (ka, kb) = (
        look_key(&suite.runs[a].score),
        look_key(&suite.runs[b].score),
    );
    ka.0.cmp(&kb.0).then(ka.1.total_cmp(&kb.1)).then(a.cmp(&b))
}

/// The summary line naming `c`'s collisions and stalls in [`look_key`]'s order, so a
/// failing case can be rerun alone.
pub fn runs_to_look_at(suite: &Suite, c: ControllerKind) -> String {
    let mut bad: Vec<usize> = (0..suite.runs.len())
        .filter(|&i| suite.runs[i].controller == c && look_key(&suite.runs[i].score).0 < 2)
        .collect();
    bad.sort_by(|a, b| by_look(suite, *a, *b));
    let list = |kind: u8| {
        let named: Vec<String> = bad
            .iter()
            .map(|&i| &suite.runs[i])
            .filter(|r| look_key(&r.score).0 == kind)
            .map(|r| {
                let (name, sc) = (&suite.cases[r.case].name, &r.score);
                if kind == 0 {
                    format!("{name} ({:.3} m)", sc.min_clearance_m.unwrap_or(0.0))
                } else {
                    format!(
                        "{name} ({}, lag {:.2} m, stop {:.1} s)",
                        sc.stall.name(),
                        sc.lag_end_m,
                        sc.longest_stop_s
                    )
                }
            })
            .collect();
        match named.len() {
            0 => "none".to_string(),
            n if n > NAMED_RUNS => format!(
                "{n}: {}, and {} more (suite.csv)",
                named[..NAMED_RUNS].join(", "),
                n - NAMED_RUNS
            ),
            n => format!("{n}: {}", named.join(", ")),
        }
    };
    format!(
        "runs to look at ({c}): collisions {}; stalls {}",
        list(0),
        list(1)
    )
}

/// The runs `suite.png` shows, in [`look_key`]'s order: collisions, then stalls of
/// open runs, then the smallest excess clearance.
pub fn worst_runs(suite: &Suite, n: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..suite.runs.len()).collect();
    idx.sort_by(|a, b| by_look(suite, *a, *b));
    idx.truncate(n);
    idx
}

/// Draw `suite.png` at `path`: the empirical distribution of excess clearance per
/// controller on top, thumbnails of the worst runs (run again to get their paths)
/// below.
pub fn figure(suite: &Suite, path: &Path) -> anyhow::Result<()> {
    let lines: Vec<Line> = suite
        .options
        .controllers
        .iter()
        .enumerate()
        .map(|(k, &c)| {
            let mut v: Vec<f64> = excess_pool(suite, c)
                .into_iter()
                .filter(|x| x.is_finite())
                .collect();
            v.sort_by(f64::total_cmp);
            let n = v.len().max(1) as f64;
            let pts = v
                .iter()
                .enumerate()
                .map(|(i, &x)| (x.min(EXCESS_AXIS_MAX_M), (i + 1) as f64 / n))
                .collect();
            Line::new(c.to_string(), pts, PALETTE[k % PALETTE.len()])
        })
        .collect();
    let top = Panel {
        title: format!(
            "excess clearance (min clearance - margin) per obstacle the reference enters, \
             open runs without a stall (values over {EXCESS_AXIS_MAX_M} m drawn at {EXCESS_AXIS_MAX_M} m)"
        ),
        x_label: "excess clearance [m]".into(),
        y_label: "fraction of (run, obstacle) <= x".into(),
        lines,
    };
    let worst = worst_runs(suite, THUMBNAILS);
    let mut thumbs = Vec::new();
    for &i in &worst {
        let r = &suite.runs[i];
        let case = &suite.cases[r.case];
        let res = super::run_case(case, r.controller, false)?;
        let s = &r.score;
        let verdict = if s.collision {
            format!("collision {:.3} m", s.min_clearance_m.unwrap_or(f64::NAN))
        } else if s.stall.is_stall() {
            format!("stall ({}), lag {:.2} m", s.stall.name(), s.lag_end_m)
        } else {
            format!(
                "excess {:.3} m",
                s.excess_clearance_m
                    .iter()
                    .map(|e| e.1)
                    .fold(f64::INFINITY, f64::min)
            )
        };
        let blocked = if case.blocked { " [blocked]" } else { "" };
        // Zoom on the robot's path: the reference and the obstacles within
        // THUMBNAIL_PAD_M of its bounding box.
        let path: Vec<(f64, f64)> = res.rows.iter().map(|w| (w.pose.x_m, w.pose.y_m)).collect();
        let (x0, x1) = bounds(path.iter().map(|p| p.0));
        let (y0, y1) = bounds(path.iter().map(|p| p.1));
        let near = |x: f64, y: f64, r: f64| {
            x + r > x0 - THUMBNAIL_PAD_M
                && x - r < x1 + THUMBNAIL_PAD_M
                && y + r > y0 - THUMBNAIL_PAD_M
                && y - r < y1 + THUMBNAIL_PAD_M
        };
        // The reference in pieces, so that leaving the window and coming back does not
        // draw a chord.
        let mut lines: Vec<Line> = Vec::new();
        let mut piece: Vec<(f64, f64)> = Vec::new();
        for w in &res.rows {
            if near(w.xd_m, w.yd_m, 0.0) {
                piece.push((w.xd_m, w.yd_m));
            } else if !piece.is_empty() {
                lines.push(Line::reference("", std::mem::take(&mut piece)));
            }
        }
        if !piece.is_empty() {
            lines.push(Line::reference("", piece));
        }
        lines.push(Line::new("", path, PALETTE[0]));
        let obstacles = case
            .scenario
            .obstacles()
            .iter()
            .copied()
            .filter(|o| near(o.center_x_m, o.center_y_m, o.radius_m))
            .collect();
        thumbs.push(plot::Thumbnail {
            title: format!("{} {}{blocked}: {verdict}", case.name, r.controller),
            obstacles,
            lines,
        });
    }
    register_font();
    plot::panel_and_thumbnails(path, &top, &thumbs, 4)
}

/// Write `suite.json`, `suite.csv` and (with `plots`) `suite.png` into `dir`.
pub fn write(suite: &Suite, dir: &Path, plots: bool) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let json_path = dir.join("suite.json");
    let text = serde_json::to_string_pretty(&to_json(suite))? + "\n";
    std::fs::write(&json_path, text).with_context(|| format!("writing {}", json_path.display()))?;
    let csv_path = dir.join("suite.csv");
    std::fs::write(&csv_path, to_csv(suite))
        .with_context(|| format!("writing {}", csv_path.display()))?;
    let mut files = vec![json_path, csv_path];
    if plots {
        let png = dir.join("suite.png");
        figure(suite, &png)?;
        files.push(png);
    }
    Ok(files)
}
