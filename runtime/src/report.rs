//! The run folder: everything one run leaves behind, in the same layout whichever
//! executor ran it (the lab or the live runtime):
//!
//! - `config.toml`: the scenario exactly as run (after command-line overrides);
//! - `log.csv`: one [`LogRow`] per control period (see [`asmc_cbf::log`]);
//! - `report.json`: one flat JSON object with dotted keys ([`asmc_cbf::metrics`]), into
//!   which other writers merge their own keys (e.g. `latency.e2e.p50`) with
//!   [`merge_report_json`];
//! - `run.mcap`: the run for Foxglove ([`crate::view`]);
//! - PNG plots ([`crate::plots::PLOT_FILES`]).

use crate::plots::{self, PlotError};
use asmc_cbf::config::Scenario;
use asmc_cbf::log::{self, LogError, LogRow};
use serde_json::{Map, Value};
use std::path::{Path, PathBuf};

/// What went wrong writing or reading a run folder.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a JSON object: {message}")]
    Json { path: String, message: String },
    #[error(transparent)]
    Log(#[from] LogError),
    #[error(transparent)]
    Plot(#[from] PlotError),
    #[error("{path}: {message}")]
    Mcap { path: String, message: String },
}

/// Paths of a written run folder.
#[derive(Debug, Clone, PartialEq)]
pub struct RunFolder {
    pub dir: PathBuf,
    pub config: PathBuf,
    pub log: PathBuf,
    pub report: PathBuf,
    pub mcap: PathBuf,
    pub plots: Vec<PathBuf>,
}

/// File names inside a run folder.
pub const CONFIG_FILE: &str = "config.toml";
pub const LOG_FILE: &str = "log.csv";
pub const REPORT_FILE: &str = "report.json";

/// The default folder of a run: `runs/<name>-<controller>-seed<seed>`.
pub fn default_run_dir(s: &Scenario) -> PathBuf {
    PathBuf::from("runs").join(format!("{}-{}-seed{}", s.name(), s.controller(), s.seed()))
}

fn io_at(path: &Path) -> impl Fn(std::io::Error) -> ReportError + '_ {
    move |source| ReportError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Write a whole run folder into `dir` (created if needed; files in it are replaced):
/// the config as run, the log, `report` as `report.json`, `run.mcap` and, when
/// `with_plots`, the PNG plots.
pub fn write_run(
    dir: &Path,
    s: &Scenario,
    rows: &[LogRow],
    report: &Map<String, Value>,
    with_plots: bool,
) -> Result<RunFolder, ReportError> {
    std::fs::create_dir_all(dir).map_err(io_at(dir))?;
    let config = dir.join(CONFIG_FILE);
    std::fs::write(&config, s.to_toml()).map_err(io_at(&config))?;
    let log_path = dir.join(LOG_FILE);
    log::write_csv(rows, &log_path)?;
    let report_path = dir.join(REPORT_FILE);
    write_report_json(&report_path, report)?;
    let mcap = dir.join(crate::view::MCAP_FILE);
    crate::view::write_mcap(&mcap, s, rows).map_err(|e| ReportError::Mcap {
        path: mcap.display().to_string(),
        message: format!("{e:#}"),
    })?;
    let plots = if with_plots {
        plots::write_all(dir, s, rows)?
    } else {
        Vec::new()
    };
    Ok(RunFolder {
        dir: dir.to_path_buf(),
        config,
        log: log_path,
        report: report_path,
        mcap,
        plots,
    })
}

/// Write a report object as pretty-printed JSON (keys in sorted order).
pub fn write_report_json(path: &Path, report: &Map<String, Value>) -> Result<(), ReportError> {
    // Sort explicitly so the file is stable whatever serde_json's map ordering is.
    let sorted: std::collections::BTreeMap<&String, &Value> = report.iter().collect();
    let mut text = serde_json::to_string_pretty(&sorted).map_err(|e| ReportError::Json {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    text.push('\n');
    std::fs::write(path, text).map_err(io_at(path))
}

/// Read a `report.json` written by [`write_report_json`].
pub fn read_report_json(path: &Path) -> Result<Map<String, Value>, ReportError> {
    let text = std::fs::read_to_string(path).map_err(io_at(path))?;
    match serde_json::from_str::<Value>(&text) {
        Ok(Value::Object(m)) => Ok(m),
        Ok(other) => Err(ReportError::Json {
            path: path.display().to_string(),
            message: format!("top level is {other}"),
        }),
        Err(e) => Err(ReportError::Json {
            path: path.display().to_string(),
            message: e.to_string(),
        }),
    }
}

/// Add (or replace) keys in an existing `report.json`.
pub fn merge_report_json(path: &Path, extra: Map<String, Value>) -> Result<(), ReportError> {
    let mut m = read_report_json(path)?;
    m.extend(extra);
    write_report_json(path, &m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use asmc_cbf::metrics::{Metrics, REPORT_KEYS};

    fn scenario() -> Scenario {
        let text = r#"
[run]
name = "unit"
duration_s = 2.0
[reference]
kind = "paper_ellipse"
[[obstacles]]
center_m = [-4.0, 2.0]
radius_m = 0.4
"#;
        Scenario::from_toml_str(text, "unit").unwrap()
    }

    fn rows(s: &Scenario) -> Vec<LogRow> {
        (0..s.steps())
            .map(|k| {
                let t = s.t_of(k);
                let r = s.reference().sample(t);
                let pose = asmc_cbf::geometry::Pose::new(r.x_m + 0.1, r.y_m, r.theta_rad);
                let mut row = LogRow::new(k as u64, t, pose, pose, &r);
                row.n_obstacles = 1;
                row.h[0] = s.obstacles()[0].h_paper(pose.x_m, pose.y_m);
                row.clearance_m[0] = s.obstacles()[0].clearance_m(pose.x_m, pose.y_m);
                row.rho = [0.01 * t, 0.02 * t];
                row
            })
            .collect()
    }

    #[test]
    fn run_folder_holds_config_log_report_and_plots() {
        let s = scenario();
        let rows = rows(&s);
        let m = Metrics::from_rows(&rows, s.dt_s(), &[]);
        let dir = std::env::temp_dir().join(format!("runtime-report-{}", std::process::id()));
        let f = write_run(
            &dir,
            &s,
            &rows,
            &m.to_json(s.name(), "asmc", s.seed()),
            true,
        )
        .unwrap();
        let back = Scenario::load(&f.config).unwrap();
        assert_eq!(back.raw(), s.raw());
        assert_eq!(log::read_csv(&f.log).unwrap(), rows);
        let j = read_report_json(&f.report).unwrap();
        for k in REPORT_KEYS {
            assert!(j.contains_key(k), "{k}");
        }
        assert_eq!(f.plots.len(), plots::PLOT_FILES.len());
        for p in &f.plots {
            let len = std::fs::metadata(p).unwrap().len();
            assert!(len > 10_000, "{} is only {len} bytes", p.display());
        }
        let mut extra = Map::new();
        extra.insert("latency.e2e.p50".into(), 0.25.into());
        merge_report_json(&f.report, extra).unwrap();
        let j2 = read_report_json(&f.report).unwrap();
        assert_eq!(j2.len(), j.len() + 1);
        assert_eq!(j2["rmse.x"], j["rmse.x"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn default_dir_names_scenario_controller_and_seed() {
        assert_eq!(
            default_run_dir(&scenario()),
            PathBuf::from("runs/unit-asmc-seed1")
        );
    }
}
