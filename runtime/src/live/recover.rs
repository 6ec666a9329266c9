//! `runtime recover DIR`: rebuild `report.json` of a live run whose supervisor was
//! killed, from the rows that reached the disk (the plant streams `log.csv` and
//! `live.csv`, and logs its stop row when it sees the supervisor gone; see
//! [`super::rows`]).
//!
//! The rebuilt report has the metrics of the rows on disk, the fault and failsafe
//! counts of `live.csv`, `live.lost_rows` (gaps in the seqs), `live.last_command` and
//! `live.last_u_applied`, and `live.outcome = "recovered"`. The latency histograms are
//! not rebuilt (they lived in the supervisor); `live.csv` keeps every period's stamps.

use super::lock::FolderLock;
use super::rows;
use anyhow::{bail, Context, Result};
use asmc_cbf::metrics::Metrics;
use asmc_cbf::msg::Fault;
use asmc_cbf::Scenario;
use serde_json::{json, Map, Value};
use std::path::PathBuf;

/// `runtime recover` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct RecoverArgs {
    /// The run folder (it holds config.toml, log.csv and live.csv).
    pub dir: PathBuf,
    /// Rebuild even when the folder already has a report.json.
    #[arg(long)]
    pub force: bool,
}

/// Rebuild the report; returns the number of rows recovered.
pub fn run(args: &RecoverArgs) -> Result<usize> {
    let dir = &args.dir;
    let cfg = dir.join(crate::report::CONFIG_FILE);
    if !cfg.is_file() {
        bail!(
            "{} is not a run folder: no {}",
            dir.display(),
            cfg.display()
        );
    }
    let _lock = FolderLock::take(dir)?;
    let report_path = dir.join(crate::report::REPORT_FILE);
    if report_path.exists() && !args.force {
        bail!(
            "{} already exists (the run ended under supervision); add --force to rebuild it \
             from the rows",
            report_path.display()
        );
    }
    let s = Scenario::load(&cfg).with_context(|| format!("the config of {}", dir.display()))?;
    let (all_rows, live) = rows::read_back(dir)?;
    let mut report = rebuild(&s, &all_rows, &live);
    // The dead supervisor's iceoryx2 node (its stages cleaned up after themselves).
    let (cleaned, failed) = super::supervisor::clean_dead_nodes();
    if cleaned > 0 {
        eprintln!("note: removed the iceoryx2 resources of {cleaned} dead node(s)");
    }
    super::supervisor::report_uncleaned(&failed);
    if let Ok(id) = std::fs::read_to_string(dir.join(super::supervisor::RUN_ID_FILE)) {
        let run = crate::services::RunId::parse(id.trim())?;
        let left = crate::services::leftovers(&run).unwrap_or_else(|e| vec![format!("{e:#}")]);
        report.insert("live.run_id".into(), json!(run.as_str()));
        report.insert("live.leftover_resources".into(), json!(left));
    }
    crate::report::write_report_json(&report_path, &report)?;
    let steps: Vec<_> = all_rows
        .iter()
        .filter(|r| (r.seq as usize) < s.steps())
        .cloned()
        .collect();
    print!("{}", Metrics::from_rows(&steps, s.dt_s(), &[]).table());
    println!(
        "recovered {} rows ({} lost), last command {} applied ({}, {}); wrote {}",
        all_rows.len(),
        report["live.lost_rows"],
        report["live.last_command"],
        all_rows.last().map_or(f64::NAN, |r| r.u_applied.v_mps),
        all_rows.last().map_or(f64::NAN, |r| r.u_applied.w_radps),
        report_path.display()
    );
    Ok(all_rows.len())
}

/// The report of rows read back from disk.
pub fn rebuild(
    s: &Scenario,
    all_rows: &[asmc_cbf::log::LogRow],
    live: &[rows::LiveRow],
) -> Map<String, Value> {
    let steps: Vec<_> = all_rows
        .iter()
        .filter(|r| (r.seq as usize) < s.steps())
        .cloned()
        .collect();
    let metrics = Metrics::from_rows(&steps, s.dt_s(), &[]);
    let mut m = metrics.to_json(s.name(), &s.controller().to_string(), s.seed());
    m.insert("executor".into(), json!("live"));
    m.insert("live.outcome".into(), json!("recovered"));
    m.insert("live.completed".into(), json!(false));
    let expected = all_rows.last().map_or(0, |r| r.seq + 1);
    m.insert(
        "live.lost_rows".into(),
        json!(expected - all_rows.len() as u64),
    );
    m.insert("live.periods".into(), json!(live.len()));
    let count = |f: &dyn Fn(&rows::LiveRow) -> bool| live.iter().filter(|r| f(r)).count();
    m.insert(
        "live.failsafe_hold_periods".into(),
        json!(count(&|r| r.command == "hold")),
    );
    m.insert(
        "live.failsafe_brake_periods".into(),
        json!(count(&|r| r.command == "brake")),
    );
    let mut total = 0;
    for f in Fault::ALL.iter().skip(1) {
        let n = count(&|r| r.fault == f.as_str());
        total += n;
        m.insert(format!("faults.{}", f.as_str()), json!(n));
    }
    m.insert("faults.total".into(), json!(total));
    m.extend(super::supervisor::last_row_keys(all_rows, live));
    m
}
