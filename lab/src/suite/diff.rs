//! `lab diff BASE NEW`: what a change did to the suite, run for run. Each side is the
//! `suite.json` of one build (the file, the folder `lab suite --out` wrote, or a folder
//! of such folders, one per seed, matched by name): the comparison counts the runs
//! that changed, the stalls and collisions fixed and new (named, so each can be rerun),
//! the open runs whose RMSE grew or fell by more than a step, the blocked runs that
//! stop further from or nearer to their obstacle, and the excess-clearance figures
//! before and after (the median over the suites when there are several). These are the
//! numbers the README's history of the safety layer quotes for a change.

use anyhow::{bail, Context};
use clap::Args;
use serde_json::Value;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// `lab diff`.
#[derive(Debug, Args)]
#[command(after_help = "\
Both sides must hold the same suites: a folder of per-seed folders is paired by folder
name, and a seed, count, --only, disturbance frame or noise setting that differs is an
error, as is a case blocked in one and open in the other. Runs are paired by (case,
controller); runs in one side only (a shipped config added) are left out and counted.
A run has changed when any of its scores (its `runs` entry but `origin`) differs.

Examples:
  lab suite --seed 3 --no-timing --out runs/before     (on the old build)
  lab suite --seed 3 --no-timing --out runs/after      (on the new build)
  lab diff runs/before runs/after
  lab diff runs/seeds-old runs/seeds-new    folders of s1/ .. s64/, each a suite's --out")]
pub struct DiffArgs {
    /// The earlier build's suite: a suite.json, a folder holding one, or a folder of
    /// such folders (one per seed).
    #[arg(value_name = "BASE")]
    pub base: PathBuf,
    /// The later build's, in the same form.
    #[arg(value_name = "NEW")]
    pub new: PathBuf,
    /// An open run whose RMSE x changed by more than this counts as grown or fallen, m.
    #[arg(long, value_name = "M", default_value_t = 0.02)]
    pub rmse_step_m: f64,
    /// A blocked run whose min clearance changed by more than this counts as stopping
    /// further back or nearer, m.
    #[arg(long, value_name = "M", default_value_t = 0.03)]
    pub clearance_step_m: f64,
}

/// The suites of one side, by name (the folder's name, or "" for a single suite), in
/// [`SuiteName`] order.
pub type Suites = BTreeMap<SuiteName, Value>;

/// A suite's folder name, ordered so that a number in it counts as a number (`s2`
/// before `s10`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SuiteName(pub String);

impl SuiteName {
    /// The name split at its last run of digits: (before, the number, after).
    fn key(&self) -> (&str, Option<u128>, &str) {
        let s = self.0.as_str();
        let Some(end) = s.rfind(|c: char| c.is_ascii_digit()).map(|i| i + 1) else {
            return (s, None, "");
        };
        let start = s[..end]
            .rfind(|c: char| !c.is_ascii_digit())
            .map_or(0, |i| i + 1);
        (&s[..start], s[start..end].parse().ok(), &s[end..])
    }
}

impl Ord for SuiteName {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.key()
            .cmp(&other.key())
            .then_with(|| self.0.cmp(&other.0))
    }
}

impl PartialOrd for SuiteName {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

/// Read one side ([`DiffArgs::base`]).
pub fn load_side(path: &Path) -> anyhow::Result<Suites> {
    let read = |p: &Path| -> anyhow::Result<Value> {
        let text =
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
        let v: Value =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))?;
        if !v["runs"].is_array() || !v["suite"].is_object() {
            bail!(
                "{} is not a lab suite's suite.json (no `suite` and `runs`)",
                p.display()
            );
        }
        Ok(v)
    };
    let mut out = Suites::new();
    if path.is_file() {
        out.insert(SuiteName(String::new()), read(path)?);
        return Ok(out);
    }
    if !path.is_dir() {
        bail!("{}: no such file or folder", path.display());
    }
    let own = path.join("suite.json");
    if own.is_file() {
        out.insert(SuiteName(String::new()), read(&own)?);
        return Ok(out);
    }
    let entries = std::fs::read_dir(path).with_context(|| format!("listing {}", path.display()))?;
    for e in entries {
        let e = e.with_context(|| format!("listing {}", path.display()))?;
        let file = e.path().join("suite.json");
        if file.is_file() {
            out.insert(
                SuiteName(e.file_name().to_string_lossy().into_owned()),
                read(&file)?,
            );
        }
    }
    if out.is_empty() {
        bail!(
            "no suite.json in {} or in any folder inside it (give a `lab suite --out` folder)",
            path.display()
        );
    }
    Ok(out)
}

/// One controller's side-by-side counts.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ControllerDiff {
    pub controller: String,
    pub runs: usize,
    pub changed: usize,
    pub changed_open: usize,
    /// Collisions and open-run stalls, base and new.
    pub collisions: [usize; 2],
    pub stalls: [usize; 2],
    /// Runs (`suite/case`, with the new run's verdict or lag) that stall or collide in
    /// one build and not in the other.
    pub stalls_fixed: Vec<String>,
    pub stalls_new: Vec<String>,
    pub collisions_fixed: Vec<String>,
    pub collisions_new: Vec<String>,
    /// Open runs whose RMSE x grew, fell by more than the step.
    pub rmse_grew: usize,
    pub rmse_fell: usize,
    /// Blocked runs whose min clearance grew (stop further back), fell by more than the
    /// step.
    pub blocked_further: usize,
    pub blocked_nearer: usize,
    /// Median over the suites (nearest rank, as the suite's own percentiles) of the
    /// aggregate's excess figures (per circle median, per circle p95, isolated p95,
    /// per group p95), base and new; `None` where no suite has the figure.
    pub excess: [[Option<f64>; 4]; 2],
}

/// The whole comparison.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Diff {
    pub suites: Vec<String>,
    pub controllers: Vec<ControllerDiff>,
    /// Runs in one side only (a shipped config added or removed).
    pub only_base: usize,
    pub only_new: usize,
}

fn label(suite: &str, case: &str) -> String {
    if suite.is_empty() {
        case.to_string()
    } else {
        format!("{suite}/{case}")
    }
}

fn stalled(r: &Value) -> bool {
    r["stall"].as_str().is_some_and(|s| s != "none") && r["blocked"] == Value::Bool(false)
}

fn collided(r: &Value) -> bool {
    r["collision"] == Value::Bool(true)
}

fn num(r: &Value, key: &str) -> Option<f64> {
    r[key].as_f64()
}

/// What a stall looks like in the list: the case, its verdict and its end lag.
fn stall_note(suite: &str, r: &Value) -> String {
    format!(
        "{} ({}, lag {:.2} m)",
        label(suite, r["case"].as_str().unwrap_or("?")),
        r["stall"].as_str().unwrap_or("?"),
        num(r, "lag_end_m").unwrap_or(f64::NAN)
    )
}

/// The steps above which a change counts ([`DiffArgs`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Steps {
    pub rmse_m: f64,
    pub clearance_m: f64,
}

/// One controller's counts while the suites are read, with its excess figures per
/// side (median, p95 per circle, isolated, per group), one entry per suite.
#[derive(Default)]
struct Tally {
    counts: ControllerDiff,
    excess: [[Vec<f64>; 4]; 2],
}

/// Count a verdict (a stall, a collision) of one pair of runs: `x` and `y` are the
/// BASE and NEW run's note when it has the verdict, `None` when not.
fn before_after(
    count: &mut [usize; 2],
    fixed: &mut Vec<String>,
    new: &mut Vec<String>,
    x: Option<String>,
    y: Option<String>,
) {
    count[0] += usize::from(x.is_some());
    count[1] += usize::from(y.is_some());
    match (x, y) {
        (Some(note), None) => fixed.push(note),
        (None, Some(note)) => new.push(note),
        _ => {}
    }
}

impl Tally {
    /// Count the pair of runs `x` (BASE) and `y` (NEW) of case `case` in suite `suite`.
    fn count(&mut self, suite: &str, case: &str, x: &Value, y: &Value, steps: Steps) {
        let c = &mut self.counts;
        let open = y["blocked"] == Value::Bool(false);
        c.runs += 1;
        if scored(x) != scored(y) {
            c.changed += 1;
            c.changed_open += usize::from(open);
        }
        let stall = |r: &Value| stalled(r).then(|| stall_note(suite, r));
        let collision = |r: &Value| collided(r).then(|| label(suite, case));
        before_after(
            &mut c.stalls,
            &mut c.stalls_fixed,
            &mut c.stalls_new,
            stall(x),
            stall(y),
        );
        before_after(
            &mut c.collisions,
            &mut c.collisions_fixed,
            &mut c.collisions_new,
            collision(x),
            collision(y),
        );
        let step = |k: &str| match (num(x, k), num(y, k)) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        };
        if open {
            let dr = step("rmse_x_m");
            c.rmse_grew += usize::from(dr > steps.rmse_m);
            c.rmse_fell += usize::from(dr < -steps.rmse_m);
        } else {
            let dc = step("min_clearance_m");
            c.blocked_further += usize::from(dc > steps.clearance_m);
            c.blocked_nearer += usize::from(dc < -steps.clearance_m);
        }
    }

    /// Keep one suite's aggregate excess figures `a` for `side` (0 BASE, 1 NEW).
    fn keep_excess(&mut self, side: usize, a: &Value) {
        let figures = [
            a["excess_clearance"]["median_m"].as_f64(),
            a["excess_clearance"]["p95_m"].as_f64(),
            a["excess_clearance_isolated"]["p95_m"].as_f64(),
            a["excess_clearance_groups"]["p95_m"].as_f64(),
        ];
        for (pool, f) in self.excess[side].iter_mut().zip(figures) {
            pool.extend(f);
        }
    }

    fn finish(self) -> ControllerDiff {
        let mut c = self.counts;
        for (side, pools) in self.excess.into_iter().enumerate() {
            for (k, pool) in pools.into_iter().enumerate() {
                c.excess[side][k] = super::score::quantile(&pool, 0.5);
            }
        }
        c
    }
}

/// Where a run's case came from: the path of a shipped config (or the generator's
/// seed and stream), not a score, so two copies of the same configs in two folders
/// compare equal.
const NOT_SCORED: [&str; 1] = ["origin"];

/// A run's entry without the keys that are not scores ([`NOT_SCORED`]).
fn scored(r: &Value) -> Vec<(&String, &Value)> {
    r.as_object()
        .into_iter()
        .flatten()
        .filter(|(k, _)| !NOT_SCORED.contains(&k.as_str()))
        .collect()
}

/// A suite's runs by (case, controller).
fn runs_of(v: &Value) -> BTreeMap<(String, String), &Value> {
    v["runs"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|r| {
            let at = |k: &str| r[k].as_str().unwrap_or_default().to_string();
            ((at("case"), at("controller")), r)
        })
        .collect()
}

/// Refuse two sides that do not hold the same suites, or a pair of suites that were
/// not run on the same cases.
fn check_pairs(base: &Suites, new: &Suites) -> anyhow::Result<()> {
    if !base.keys().eq(new.keys()) {
        let only = |a: &Suites, b: &Suites| {
            a.keys()
                .filter(|k| !b.contains_key(*k))
                .map(|k| {
                    if k.0.is_empty() {
                        "(the suite itself)"
                    } else {
                        k.0.as_str()
                    }
                })
                .collect::<Vec<_>>()
                .join(", ")
        };
        bail!(
            "the two sides hold different suites: only in BASE [{}], only in NEW [{}]",
            only(base, new),
            only(new, base)
        );
    }
    for (key, b) in base {
        let n = &new[key];
        let shown = if key.0.is_empty() {
            "the suites"
        } else {
            &key.0
        };
        for k in ["seed", "count", "only", "disturbance_frame", "noise"] {
            if b["suite"][k] != n["suite"][k] {
                bail!(
                    "{shown}: BASE and NEW were run with a different `{k}` ({} against {}): \
                     their runs are not the same cases",
                    b["suite"][k],
                    n["suite"][k]
                );
            }
        }
    }
    Ok(())
}

/// Compare `base` with `new` (module docs).
pub fn diff(base: &Suites, new: &Suites, steps: Steps) -> anyhow::Result<Diff> {
    check_pairs(base, new)?;
    let mut d = Diff {
        suites: base.keys().map(|k| k.0.clone()).collect(),
        ..Diff::default()
    };
    // in the order of the first suite's table (`suite.controllers`), then as they come
    let mut tallies: Vec<Tally> = Vec::new();
    let listed = base.values().next().map(|b| &b["suite"]["controllers"]);
    for ctl in listed.and_then(Value::as_array).into_iter().flatten() {
        if let Some(ctl) = ctl.as_str() {
            let mut t = Tally::default();
            t.counts.controller = ctl.to_string();
            tallies.push(t);
        }
    }
    for (key, b) in base {
        let n = &new[key];
        let suite = key.0.as_str();
        let (rb, rn) = (runs_of(b), runs_of(n));
        d.only_base += rb.keys().filter(|k| !rn.contains_key(*k)).count();
        d.only_new += rn.keys().filter(|k| !rb.contains_key(*k)).count();
        for ((case, ctl), x) in &rb {
            let Some(y) = rn.get(&(case.clone(), ctl.clone())) else {
                continue;
            };
            if x["blocked"] != y["blocked"] {
                bail!(
                    "{}: blocked in one build and open in the other: the corridor test \
                     changed, so the two suites do not score the same way",
                    label(suite, case)
                );
            }
            let t = match tallies.iter().position(|t| &t.counts.controller == ctl) {
                Some(i) => &mut tallies[i],
                None => {
                    tallies.push(Tally::default());
                    let t = tallies.last_mut().expect("pushed");
                    t.counts.controller = ctl.clone();
                    t
                }
            };
            t.count(suite, case, x, y, steps);
        }
        for (side, v) in [b, n].into_iter().enumerate() {
            for a in v["aggregate"].as_array().into_iter().flatten() {
                if let Some(t) = tallies
                    .iter_mut()
                    .find(|t| a["controller"].as_str() == Some(t.counts.controller.as_str()))
                {
                    t.keep_excess(side, a);
                }
            }
        }
    }
    d.controllers = tallies
        .into_iter()
        .filter(|t| t.counts.runs > 0)
        .map(Tally::finish)
        .collect();
    if d.controllers.is_empty() {
        bail!("BASE and NEW share no run (no case run with the same controller in both)");
    }
    Ok(d)
}

fn list(v: &[String]) -> String {
    if v.is_empty() {
        "none".to_string()
    } else {
        v.join(", ")
    }
}

fn fig(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |x| format!("{x:.3}"))
}

impl Diff {
    /// The printed comparison.
    pub fn render(&self, base: &Path, new: &Path, steps: Steps) -> String {
        let Steps {
            rmse_m: rmse_step_m,
            clearance_m: clearance_step_m,
        } = steps;
        let mut s = String::new();
        let what = match self.suites.len() {
            1 => "1 suite".to_string(),
            n => format!(
                "{n} suites ({} .. {})",
                self.suites.first().map_or("", |x| x),
                self.suites.last().map_or("", |x| x)
            ),
        };
        let _ = writeln!(
            s,
            "lab diff: {what}, BASE {} against NEW {}",
            base.display(),
            new.display()
        );
        if self.only_base + self.only_new > 0 {
            let _ = writeln!(
                s,
                "  runs in one side only (left out): {} in BASE, {} in NEW",
                self.only_base, self.only_new
            );
        }
        let over = if self.suites.len() > 1 {
            " (median over the suites)"
        } else {
            ""
        };
        for c in &self.controllers {
            let _ = writeln!(
                s,
                "{}: {} runs, {} changed ({} of them open)",
                c.controller, c.runs, c.changed, c.changed_open
            );
            for (what, [before, after], fixed, new) in [
                (
                    "collisions   ",
                    c.collisions,
                    &c.collisions_fixed,
                    &c.collisions_new,
                ),
                ("stalls (open)", c.stalls, &c.stalls_fixed, &c.stalls_new),
            ] {
                let _ = writeln!(
                    s,
                    "  {what}     {before} -> {after}; fixed: {}; new: {}",
                    list(fixed),
                    list(new)
                );
            }
            let _ = writeln!(
                s,
                "  open runs         RMSE x grew by more than {rmse_step_m} m in {}, fell by as much in {}",
                c.rmse_grew, c.rmse_fell
            );
            let _ = writeln!(
                s,
                "  blocked runs      min clearance more than {clearance_step_m} m larger in {} (stop further back), smaller in {}",
                c.blocked_further, c.blocked_nearer
            );
            let [b, n] = &c.excess;
            let _ = writeln!(
                s,
                "  excess m{over}: median {} -> {}, p95 per circle {} -> {}, isolated {} -> {}, per group {} -> {}",
                fig(b[0]),
                fig(n[0]),
                fig(b[1]),
                fig(n[1]),
                fig(b[2]),
                fig(n[2]),
                fig(b[3]),
                fig(n[3])
            );
        }
        s
    }
}

/// `lab diff`.
pub fn run(a: DiffArgs) -> anyhow::Result<()> {
    for (name, v) in [
        ("--rmse-step-m", a.rmse_step_m),
        ("--clearance-step-m", a.clearance_step_m),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            bail!("{name} must be a finite number >= 0, got {v}");
        }
    }
    let base = load_side(&a.base).context("BASE")?;
    let new = load_side(&a.new).context("NEW")?;
    let steps = Steps {
        rmse_m: a.rmse_step_m,
        clearance_m: a.clearance_step_m,
    };
    let d = diff(&base, &new, steps)?;
    print!("{}", d.render(&a.base, &a.new, steps));
    Ok(())
}
