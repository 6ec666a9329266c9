//! `lab replay RUN_DIR`: a realtime run again in the lab, period for period, to debug
//! an incident that only happened live.
//!
//! The run folder's `config.toml` rebuilds the scenario (the noise and disturbance
//! seeds with it), and `live.csv` says, per period, what the live plant found and did:
//! its fault, the command source (fresh, hold, brake, stop), and which earlier ticks'
//! commands arrived late (`stale_seqs`). The replay then runs the live plant's own
//! period logic ([`runtime::live::plant::Periods`]: the failsafe, the advance, the row)
//! with the lab's plant, controller and filter:
//!
//! - the controller and the filter step on exactly the ticks the live ones answered,
//!   in tick order: a period's own tick when its command arrived (fault none, late,
//!   non-finite or out of limits) and every tick of `stale_seqs` (a stalled controller
//!   works off its queue after SIGCONT; its adaptive gains advance on each), each once
//!   (a lockstep re-send answered from cache is no new step);
//! - the command is applied when the record says `fresh`; otherwise the recorded fault
//!   goes to the same failsafe, which holds or brakes as it did live.
//!
//! Each replayed period's `log.csv` line and `live.csv` fault and source are compared
//! with the record's, text for text (floats are written in their shortest round-trip
//! form, so equal text is equal bits). The first period that differs is reported with
//! the columns that differ.
//!
//! **HIL runs** (`[hil]` in the config): the board computed the nominal commands, so
//! the replay takes them from the record (`log.csv`'s `u_nom`, gains and sliding
//! variables of every fresh period) and recomputes the filter and the plant.
//!
//! Not reproducible, and then reported as a difference: a controller restarted by the
//! supervisor (it starts again from the logged gains), and a command lost between two
//! stages (a queue overflowed: the controller stepped on a tick whose answer never
//! reached the plant).

use anyhow::{bail, Context, Result};
use asmc_cbf::config::{ClockMode, MAX_OBSTACLES};
use asmc_cbf::govern::Governor;
use asmc_cbf::log::{csv_header, csv_line, LogRow};
use asmc_cbf::msg::{CommandSource, Fault, Nominal, Record, Safe, State};
use asmc_cbf::Scenario;
use cbf_proc::SafetyFilter;
use controller_proc::Controller;
use plant_proc::Plant;
use runtime::live::failsafe::check;
use runtime::live::plant::{Periods, Tick};
use runtime::live::rows::{read_live, LiveEntry, LIVE_FILE};
use runtime::report::LOG_FILE;
use std::path::{Path, PathBuf};

#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The run folder of a live run (`runtime run`): config.toml, log.csv, live.csv.
    pub run_dir: PathBuf,
}

/// The first period where replay and record differ.
#[derive(Debug, Clone, PartialEq)]
pub struct Divergence {
    pub seq: u64,
    pub t_s: f64,
    /// `column: recorded X, replayed Y`, one per differing column.
    pub columns: Vec<String>,
}

/// What a replay found.
#[derive(Debug, Clone, PartialEq)]
pub struct Replay {
    pub periods: usize,
    /// Periods per fault code ([`Fault`] order), as recorded.
    pub faults: [u64; 6],
    /// Periods per command source (fresh, hold, brake, stop), as recorded.
    pub sources: [u64; 4],
    /// The board's commands were replayed (HIL run) instead of recomputed.
    pub board: bool,
    pub divergence: Option<Divergence>,
}

/// Where the nominal commands come from.
enum Nominals {
    /// The lab's controller and the run's reference governor, stepped as the live
    /// ones were.
    Recompute(Controller, Governor),
    /// The board's, from the record (HIL).
    Board(Vec<LogRow>),
}

/// The recorded `log.csv` of `dir`: its data lines (header checked against `s`).
fn recorded_log(dir: &Path, n_obst: usize) -> Result<Vec<String>> {
    let path = dir.join(LOG_FILE);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or("");
    let want = csv_header(n_obst);
    if header != want {
        bail!(
            "{}: the header does not match the run's config ({n_obst} obstacle(s)) or this \
             version\n  found:    {header}\n  expected: {want}",
            path.display()
        );
    }
    Ok(lines.map(str::to_string).collect())
}

/// The columns in which two `log.csv` lines differ.
fn differing_columns(header: &str, recorded: &str, replayed: &str) -> Vec<String> {
    let (a, b): (Vec<&str>, Vec<&str>) =
        (recorded.split(',').collect(), replayed.split(',').collect());
    let names: Vec<&str> = header.split(',').collect();
    let mut out = Vec::new();
    for i in 0..a.len().max(b.len()) {
        let (x, y) = (a.get(i).copied(), b.get(i).copied());
        if x != y {
            out.push(format!(
                "{}: recorded {}, replayed {}",
                names.get(i).copied().unwrap_or("(extra column)"),
                x.unwrap_or("(none)"),
                y.unwrap_or("(none)")
            ));
        }
    }
    out
}

/// Check that `live` belongs to `s`: seqs contiguous from 0, each at the config's time,
/// no more periods than the config has (plus the stop row).
fn check_live(s: &Scenario, live: &[LiveEntry], log_rows: usize) -> Result<()> {
    if live.is_empty() {
        bail!("{LIVE_FILE} has no rows: the run never started a period");
    }
    if live.len() != log_rows {
        bail!(
            "{LIVE_FILE} has {} rows and {LOG_FILE} {log_rows}: the folder is incomplete \
             (try `runtime recover` first) or one file was edited",
            live.len()
        );
    }
    if live.len() > s.steps() + 1 {
        bail!(
            "{LIVE_FILE} has {} rows, more than the {} periods (+ the stop row) of the run's \
             config: it is from another config",
            live.len(),
            s.steps()
        );
    }
    for (k, e) in live.iter().enumerate() {
        if e.seq != k as u64 {
            bail!(
                "{LIVE_FILE} row {k} has seq {}: rows must run from 0 without a gap",
                e.seq
            );
        }
        let t = s.t_of(k);
        if e.t_s.to_bits() != t.to_bits() {
            bail!(
                "{LIVE_FILE} period {k} is at t = {} s, the run's config puts it at {t} s \
                 (period {} s): it is from another config",
                e.t_s,
                s.dt_s()
            );
        }
        if e.source == CommandSource::Stop && k + 1 != live.len() {
            bail!("{LIVE_FILE} period {k} is a `stop` row but not the last");
        }
    }
    Ok(())
}

/// Replay the run in `dir` (see the module docs).
pub fn replay(dir: &Path) -> Result<Replay> {
    let cfg = dir.join(runtime::report::CONFIG_FILE);
    let s = Scenario::load(&cfg).with_context(|| format!("loading {}", cfg.display()))?;
    let n_obst = s.obstacles().len().min(MAX_OBSTACLES);
    let live = read_live(dir)?;
    let log = recorded_log(dir, n_obst)?;
    check_live(&s, &live, log.len())?;
    let header = csv_header(n_obst);

    let board = s.hil().is_some();
    let mut nominals = if board {
        let rows = asmc_cbf::log::read_csv(dir.join(LOG_FILE))
            .with_context(|| format!("reading {}", dir.join(LOG_FILE).display()))?;
        Nominals::Board(rows)
    } else {
        Nominals::Recompute(Controller::from_scenario(&s), s.governor())
    };
    let mut filter = SafetyFilter::from_scenario(&s)
        .map_err(|e| anyhow::anyhow!("building the safety filter: {e}"))?;
    let mut plant = Plant::new(&s);
    let mut periods = Periods::new(&s);
    let mut tick = Tick::first(&mut plant);
    let mut states: Vec<State> = Vec::with_capacity(live.len());
    // The last tick the controller stepped on (it steps on each once, in order).
    let mut stepped: Option<u64> = None;
    let mut out = Replay {
        periods: live.len(),
        faults: [0; 6],
        sources: [0; 4],
        board,
        divergence: None,
    };
    let lockstep = s.live().clock == ClockMode::Lockstep;
    let mut line = String::new();
    for (k, e) in live.iter().enumerate() {
        out.faults[e.fault as usize] += 1;
        out.sources[e.source as usize] += 1;
        if out.divergence.is_some() {
            continue;
        }
        states.push(tick.state(&s));
        let last = k + 1 == live.len();
        let hung = last && lockstep && e.source == CommandSource::Brake;
        let rec: Record = if e.source == CommandSource::Stop || hung {
            periods.stop(&s, &mut plant, &tick, hung)
        } else {
            let mut step = |j: u64| -> Option<Safe> {
                if stepped.is_some_and(|l| j <= l) {
                    return None;
                }
                stepped = Some(j);
                let state = &states[j as usize];
                let n = match &mut nominals {
                    Nominals::Recompute(c, g) => c.answer(&s, g, state),
                    Nominals::Board(rows) => {
                        let row = &rows[j as usize];
                        if live[j as usize].source != CommandSource::Fresh {
                            // The board's late answer was never logged, so the
                            // filter skips this tick. Its state (the escape's side,
                            // and with sensor noise the pose observer, which restarts
                            // at the gap) may then differ from the live filter's,
                            // which answered it: such a replay can diverge here.
                            return None;
                        }
                        let r = s.reference().sample(state.t_s);
                        Nominal::reply(state, &r, row.u_nom, row.rho, row.s)
                    }
                };
                Some(filter.answer(&n))
            };
            for &j in &e.stale {
                step(j);
            }
            let answered = matches!(
                e.fault,
                Fault::None | Fault::Late | Fault::NonFinite | Fault::OutOfLimits
            );
            let got = if answered { step(k as u64) } else { None };
            let checked = match (e.fault, &got) {
                (Fault::None, Some(m)) => check(m, k as u64, None, &s.limits()),
                (Fault::None, None) => Err(Fault::Missing),
                (f, _) => Err(f),
            };
            periods.apply(&s, &mut plant, &mut tick, checked, got)
        };
        line.clear();
        csv_line(&rec.to_log_row(), n_obst, &mut line);
        let mut columns = Vec::new();
        if rec.fault() != e.fault {
            columns.push(format!(
                "live.csv fault: recorded {}, replayed {}",
                e.fault.as_str(),
                rec.fault().as_str()
            ));
        }
        if rec.source() != e.source {
            columns.push(format!(
                "live.csv command: recorded {}, replayed {}",
                e.source.as_str(),
                rec.source().as_str()
            ));
        }
        if line != log[k] {
            columns.extend(differing_columns(&header, &log[k], &line));
        }
        if !columns.is_empty() {
            out.divergence = Some(Divergence {
                seq: k as u64,
                t_s: e.t_s,
                columns,
            });
            continue;
        }
        tick.next(&mut plant);
    }
    Ok(out)
}

/// `lab replay`: print what the replay found; a difference is an error (exit 1).
pub fn run(a: ReplayArgs) -> Result<()> {
    let r = replay(&a.run_dir).with_context(|| format!("replaying {}", a.run_dir.display()))?;
    let f = &r.faults;
    println!(
        "lab replay: {} | {} periods | {} | fresh {}, hold {}, brake {}, stop {} | faults: \
         missing {}, late {}, stale {}, non_finite {}, out_of_limits {}",
        a.run_dir.display(),
        r.periods,
        if r.board {
            "the board's recorded commands"
        } else {
            "commands recomputed"
        },
        r.sources[0],
        r.sources[1],
        r.sources[2],
        r.sources[3],
        f[1],
        f[2],
        f[3],
        f[4],
        f[5]
    );
    match &r.divergence {
        None => {
            println!("replayed bit for bit: every period equals the record");
            Ok(())
        }
        Some(d) => {
            let mut msg = format!(
                "replay and record differ first at period {} (t = {} s):",
                d.seq, d.t_s
            );
            for c in &d.columns {
                msg.push_str("\n  ");
                msg.push_str(c);
            }
            bail!(msg)
        }
    }
}
