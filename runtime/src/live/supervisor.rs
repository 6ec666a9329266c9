//! `runtime run CONFIG`: the supervisor of a live run, a [`Supervisor`] taken through
//! four steps that every run passes, however it ends:
//!
//! 1. [`Supervisor::start`] loads and validates the scenario (with the command-line
//!    overrides applied) before anything starts, finds the stage binaries beside its
//!    own executable, takes the run folder ([`super::lock`]: `flock`, so two runs into
//!    one folder never both start), removes the resources of dead iceoryx2 nodes left
//!    by crashed earlier runs (or names the exact command that does), makes a fresh run
//!    id (every service and node name starts with it), writes the config as run and
//!    starts `plant-proc`, `controller-proc` and `cbf-proc` in their own process group
//!    (a terminal Ctrl-C reaches only the supervisor, which then stops them in order)
//!    with `PR_SET_PDEATHSIG` = [`super::PARENT_DEATH_SIGNAL`] (a dead supervisor's
//!    stages stop; the plant first logs its stop row).
//! 2. [`Supervisor::watch`] waits (bounded) for the plant's `Started` record, collects
//!    one record per period, shows progress and watches the children every 10 ms. A
//!    stage that dies ends the run (`on_stage_failure = "stop"`) or, for the controller
//!    and the filter, is restarted after its node's resources are cleaned
//!    (`"restart"`; the plant's failsafe covers the gap; a controller resumes from the
//!    gains of the last period logged before its death). The plant cannot be
//!    restarted: it owns the simulated state. A lockstep hang ends the run naming the
//!    stage that did not answer (the plant tells). Every way out of the loop, internal
//!    errors included, is an [`Ending`].
//! 3. [`Supervisor::shutdown`] brakes and stops: in realtime after a stage failure it
//!    first lets the failsafe brake; then the plant is stopped (SIGTERM: it logs a
//!    `stop` row commanding (0, 0) and flushes its rows), then the others; it cleans up
//!    after any stage that had to be killed and checks that no service or node of the
//!    run is left.
//! 4. [`Supervisor::report`] writes the run folder from the rows on disk: the plant
//!    streamed `log.csv` and `live.csv` ([`super::rows`]; the supervisor appends the
//!    records a killed plant had not written), then `report.json` with the metrics,
//!    latency and `live.*` keys, the latency histograms, the plots and `summary.txt`.
//!
//! Exit status: 0 for a completed run (deadline misses are reported, not fatal), 3 for
//! a degraded one (the failsafe held or braked more than `live.degraded_fraction` of
//! the periods), 2 when a stage failed or hung, 130 when interrupted (SIGINT, SIGTERM,
//! SIGHUP), 1 for setup and internal errors (after the stages were stopped and the
//! folder written, when a run had started).
//!
//! A killed supervisor (SIGKILL) writes nothing more, but nothing measured is lost: the
//! rows are on disk (at most [`super::rows::FLUSH_NS`] of them were still in the
//! plant's memory, and the plant flushes them with its stop row), and `runtime recover
//! DIR` rebuilds `report.json` from them ([`super::recover`]).

use super::latency::Latency;
use super::lock::FolderLock;
use super::stages::{spawn, spawn_with, stop_stages, Stage, MAX_RESTARTS};
use super::{clock, rows, stop_flag};
use crate::services::{self, Ipc, RunId};
use crate::view::{Recorder, MCAP_FILE};
use anyhow::{anyhow, bail, Context, Result};
use asmc_cbf::config::{ClockMode, StageFailure};
use asmc_cbf::metrics::Metrics;
use asmc_cbf::msg::{now_ns, CommandSource, HungStage, Record, RecordKind};
use asmc_cbf::Scenario;
use iceoryx2::node::{Node, NodeState, NodeView};
use iceoryx2::prelude::CallbackProgression;
use serde_json::{json, Map, Value};
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::Ordering;

/// `runtime run` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// Scenario file (TOML), e.g. configs/ellipse.toml.
    pub config: PathBuf,
    /// Override `[live] clock`: realtime (absolute deadlines, misses counted) or
    /// lockstep (the plant waits for each command; equals `lab sim`).
    #[arg(long, value_parser = parse_clock, value_name = "realtime|lockstep")]
    pub clock: Option<ClockMode>,
    /// Override `run.duration_s`, s.
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Override `run.rate_hz`; 0 (lockstep only) runs as fast as the ring answers.
    #[arg(long, value_name = "HZ")]
    pub rate_hz: Option<f64>,
    /// Run folder (default `runs/<name>-<controller>-seed<seed>-live`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Override `[live] on_stage_failure`: stop the run when a stage dies, or restart
    /// the controller or filter (the plant's failsafe covers the gap).
    #[arg(long, value_parser = parse_failure, value_name = "stop|restart")]
    pub on_stage_failure: Option<StageFailure>,
    /// Folder of the stage binaries (default: the folder of this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// No progress bar (for scripts and tests).
    #[arg(long)]
    pub quiet: bool,
    /// Skip the PNG plots (faster; tests).
    #[arg(long)]
    pub no_plots: bool,
    /// Serve the run live to Foxglove (Open connection > Foxglove WebSocket >
    /// ws://ADDR). Without ADDR: 127.0.0.1:8765, this machine only. Another address
    /// (e.g. --foxglove=0.0.0.0:8765: anyone on the network, no authentication) is your
    /// explicit choice; a bare PORT means 127.0.0.1:PORT, and port 0 takes a free one
    /// (printed).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, require_equals = true,
          default_missing_value = DEFAULT_FOXGLOVE, value_parser = parse_foxglove)]
    pub foxglove: Option<SocketAddr>,
    /// Run this stage (controller or cbf) in a second iceoryx2 domain, joined to the
    /// ring only by two Zenoh peers (`zenoh-bridge`, built on demand under `cargo
    /// run`): the one-machine demo of a remote stage. `[bridge]` sets the endpoint.
    #[arg(long, value_name = "controller|cbf")]
    pub split: Option<String>,
    /// With `--split`: do not start the remote side here; wait (up to `[live]
    /// connect_timeout_s`) for `runtime stage STAGE --connect ... --run-id ID` on
    /// another host (the command is printed).
    #[arg(long, requires = "split")]
    pub external_remote: bool,
    /// Print the metric, latency and CPU tables at the end (not a flag: `runtime
    /// bench` turns it off so that its own table is the only one it prints).
    #[arg(skip = true)]
    pub print_summary: bool,
}

/// Where `runtime run --foxglove` listens without an address: this machine only.
pub const DEFAULT_FOXGLOVE: &str = "127.0.0.1:8765";

fn parse_foxglove(s: &str) -> Result<SocketAddr, String> {
    if let Ok(port) = s.parse::<u16>() {
        return Ok(SocketAddr::from(([127, 0, 0, 1], port)));
    }
    s.parse().map_err(|_| {
        format!("`{s}` is not an address: give IP:PORT (e.g. 127.0.0.1:8765) or a PORT")
    })
}

fn parse_clock(s: &str) -> Result<ClockMode, String> {
    match s {
        "realtime" => Ok(ClockMode::Realtime),
        "lockstep" => Ok(ClockMode::Lockstep),
        _ => Err(format!(
            "unknown clock `{s}` (expected realtime or lockstep)"
        )),
    }
}

fn parse_failure(s: &str) -> Result<StageFailure, String> {
    match s {
        "stop" => Ok(StageFailure::Stop),
        "restart" => Ok(StageFailure::Restart),
        _ => Err(format!(
            "unknown on_stage_failure `{s}` (expected stop or restart)"
        )),
    }
}

/// How a run ended (`live.outcome`).
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    Completed,
    /// Completed, but the failsafe held or braked more than `live.degraded_fraction`
    /// of the periods.
    Degraded {
        fraction: f64,
    },
    StageFailed {
        stage: String,
        detail: String,
    },
    Interrupted,
    /// A setup or internal error after the stages were started.
    Error {
        detail: String,
    },
}

impl Outcome {
    pub fn exit_code(&self) -> u8 {
        match self {
            Outcome::Completed => 0,
            Outcome::Error { .. } => 1,
            Outcome::StageFailed { .. } => 2,
            Outcome::Degraded { .. } => 3,
            Outcome::Interrupted => 130,
        }
    }
    pub fn as_str(&self) -> &'static str {
        match self {
            Outcome::Completed => "completed",
            Outcome::Degraded { .. } => "degraded",
            Outcome::StageFailed { .. } => "stage_failed",
            Outcome::Interrupted => "interrupted",
            Outcome::Error { .. } => "error",
        }
    }
}

/// The stage binaries, in start order.
pub const STAGES: [&str; 3] = ["cbf-proc", "controller-proc", "plant-proc"];

/// The stages of scenario `s`: with a `[hil]` section, `hil-gateway` (same arguments,
/// same node and services) stands in for `controller-proc` (issue 4).
pub fn stages_of(s: &Scenario) -> Vec<&'static str> {
    STAGES
        .iter()
        .map(|&n| {
            if n == "controller-proc" && s.hil().is_some() {
                "hil-gateway"
            } else {
                n
            }
        })
        .collect()
}

/// Highest control rate of a live run, Hz (the lab simulates up to 10 kHz). The live
/// runtime is designed for 50 Hz and measured up to 1 kHz: the supervisor's record
/// queue holds 4 s at 1 kHz, and above that the ring's three hops (tens of
/// microseconds each on this VM, milliseconds when the host stalls it) use up the
/// period, so most periods would be failsafe periods.
pub const LIVE_RATE_MAX_HZ: f64 = 1000.0;

/// Apply the command-line overrides and validate.
pub fn load_scenario(args: &RunArgs) -> Result<Scenario> {
    let s = Scenario::load(&args.config)?;
    let clock = args.clock.unwrap_or(s.live().clock);
    if args.rate_hz == Some(0.0) && clock != ClockMode::Lockstep {
        bail!(
            "--rate-hz 0 (as fast as possible) needs the lockstep clock: add \
             --clock lockstep"
        );
    }
    let s = s
        .with(|raw| {
            raw.live.clock = clock;
            if let Some(d) = args.duration {
                raw.run.duration_s = d;
            }
            if let Some(f) = args.on_stage_failure {
                raw.live.on_stage_failure = f;
            }
            match args.rate_hz {
                Some(0.0) => raw.live.paced = false,
                Some(r) => raw.run.rate_hz = r,
                None => {}
            }
        })
        .map_err(|e| match e.invalid() {
            Some(errors) => anyhow!(
                "invalid config {} (after command-line overrides): {errors}",
                args.config.display()
            ),
            None => e.into(),
        })?;
    if s.rate_hz() > LIVE_RATE_MAX_HZ {
        bail!(
            "invalid config {} (after command-line overrides): run.rate_hz: a live run must be at most {LIVE_RATE_MAX_HZ} Hz (the runtime is designed for 50 Hz), got {}",
            args.config.display(),
            s.rate_hz()
        );
    }
    Ok(s)
}

/// Find the stage binaries in `dir`; the error names every missing one and how to
/// build them.
pub fn find_stage_binaries(dir: &Path, names: &[&str]) -> Result<Vec<PathBuf>> {
    let mut found = Vec::new();
    let mut missing = Vec::new();
    for name in names {
        let p = dir.join(name);
        if p.is_file() {
            found.push(p);
        } else {
            missing.push(p.display().to_string());
        }
    }
    if !missing.is_empty() {
        bail!(
            "stage binaries not found: {} (they must sit beside the runtime executable; \
             build them with `cargo build --release --workspace`)",
            missing.join(", ")
        );
    }
    Ok(found)
}

/// Variables cargo sets for the crate it runs (`cargo run`, `cargo test`), by prefix.
const CRATE_VARS: [&str; 7] = [
    "CARGO_MANIFEST_",
    "CARGO_PKG_",
    "CARGO_CRATE_",
    "CARGO_BIN_",
    "CARGO_PRIMARY_PACKAGE",
    "CARGO_TARGET_TMPDIR",
    "CARGO_RUSTC_CURRENT_DIR",
];

/// `cargo` for a build started from a process that cargo ran (`cargo run`, a test),
/// without the variables cargo set for that process's own crate. ring's build script
/// (under Zenoh's TLS) declares `CARGO_MANIFEST_DIR` and `CARGO_PKG_*` as inputs, so a
/// nested build that inherits the runner's values rebuilds ring and the TLS stack above
/// it (2-3 min on 2 cores) although the same build from a shell was fresh.
pub fn nested_cargo(cargo: impl AsRef<std::ffi::OsStr>) -> Command {
    let mut cmd = Command::new(cargo);
    for (k, _) in std::env::vars_os() {
        if k.to_str()
            .is_some_and(|k| CRATE_VARS.iter().any(|p| k.starts_with(p)))
        {
            cmd.env_remove(k);
        }
    }
    cmd
}

/// Under `cargo run` (cargo sets `CARGO` and `CARGO_MANIFEST_DIR` for the program it
/// runs), build every workspace binary first, in one invocation and with the profile
/// this executable was built with, so `cargo run --release --bin runtime -- run CONFIG`
/// works on a fresh clone and never runs stale stage binaries. One invocation matters:
/// binaries built by separate `cargo build -p` calls may resolve the shared
/// dependencies' features differently and then differ in the last bits of the QP
/// solver's results. Not done when `--bin-dir` is given (tests, installed binaries).
///
/// The Zenoh bridge (`bridge/`, binary `zenoh-bridge`) is a workspace of its own, so
/// that build never includes Zenoh and its feature resolution is the one without it;
/// `with_bridge` (a split run) builds it after, into the same target folder.
pub(crate) fn build_under_cargo_run(bin_dir: &Path, with_bridge: bool) -> Result<()> {
    let (Ok(cargo), Ok(manifest_dir)) =
        (std::env::var("CARGO"), std::env::var("CARGO_MANIFEST_DIR"))
    else {
        return Ok(());
    };
    let root = Path::new(&manifest_dir)
        .parent()
        .ok_or_else(|| anyhow!("CARGO_MANIFEST_DIR {manifest_dir} has no parent"))?;
    let release = bin_dir.file_name().is_some_and(|n| n == "release");
    let target = bin_dir
        .parent()
        .ok_or_else(|| anyhow!("{} has no parent", bin_dir.display()))?;
    let mut builds = vec![(
        vec![
            "build".to_string(),
            "--workspace".into(),
            "--bins".into(),
            "--manifest-path".into(),
            root.join("Cargo.toml").display().to_string(),
        ],
        "the stage binaries",
    )];
    if with_bridge {
        builds.push((
            vec![
                "build".to_string(),
                "--bins".into(),
                "--manifest-path".into(),
                root.join("bridge/Cargo.toml").display().to_string(),
                "--target-dir".into(),
                target.display().to_string(),
            ],
            "the Zenoh bridge",
        ));
    }
    for (mut args, what) in builds {
        if release {
            args.push("--release".into());
        }
        eprintln!("building {what}: cargo {}", args.join(" "));
        let st = nested_cargo(&cargo)
            .args(&args)
            .status()
            .with_context(|| format!("running {cargo} to build {what}"))?;
        if !st.success() {
            bail!("building {what} failed ({st})");
        }
    }
    Ok(())
}

pub(crate) fn default_bin_dir() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the runtime executable")?;
    Ok(exe
        .parent()
        .ok_or_else(|| anyhow!("executable {} has no folder", exe.display()))?
        .to_path_buf())
}

/// The stages to start, in order: with `--split`, the host's bridge takes the split
/// stage's place and the remote side (unless it starts on another host) comes last.
fn stage_plan(s: &Scenario, split: Option<Split>, external_remote: bool) -> Vec<&'static str> {
    let mut names = stages_of(s);
    if let Some(sp) = split {
        for n in names.iter_mut() {
            if *n == sp.local_name() {
                *n = BRIDGE_STAGE;
            }
        }
        if !external_remote {
            names.push(sp.remote_name());
        }
    }
    names
}

/// Write the run's `config.toml` and run id (for `runtime recover`: the names of its
/// iceoryx2 resources) into `dir`, and remove the rows of an earlier run there, which
/// are not this run's. Returns the config's path.
fn prepare_folder(dir: &Path, s: &Scenario, run: &RunId) -> Result<PathBuf> {
    let cfg_path = dir.join(crate::report::CONFIG_FILE);
    std::fs::write(&cfg_path, s.to_toml())
        .with_context(|| format!("writing {}", cfg_path.display()))?;
    let id_path = dir.join(RUN_ID_FILE);
    std::fs::write(&id_path, run.as_str())
        .with_context(|| format!("writing {}", id_path.display()))?;
    for f in [
        crate::report::LOG_FILE,
        rows::LIVE_FILE,
        crate::report::REPORT_FILE,
    ] {
        let _ = std::fs::remove_file(dir.join(f));
    }
    Ok(cfg_path)
}

/// `--split`: the remote side's own iceoryx2 domain (its config written into `dir`) and
/// the bridge's endpoint.
fn split_link(sp: Split, s: &Scenario, run: &RunId, dir: &Path) -> Result<SplitLink> {
    let listen = s.bridge().listen;
    let domain = format!("r{}", run.as_str().replace(['-', '_'], ""));
    let iox2_config = dir.join("iceoryx2-remote.toml");
    services::write_domain_config(&iox2_config, &domain)?;
    Ok(SplitLink {
        split: sp,
        endpoint: resolve_listen(&listen)?,
        iox2_config,
        iox2_root: std::env::temp_dir().join(format!("iceoryx2-{domain}")),
    })
}

/// File in the run folder holding the run id.
pub const RUN_ID_FILE: &str = "run-id.txt";

/// The controller slot's stage name (`hil-gateway` with `[hil]`, the remote side
/// with `--split controller`).
fn controller_stage(s: &Scenario, split: Option<Split>) -> &'static str {
    match (split, s.hil().is_some()) {
        (Some(Split::Controller), _) => Split::Controller.remote_name(),
        (_, true) => "hil-gateway",
        _ => "controller-proc",
    }
}

/// The filter slot's stage name.
fn filter_stage(split: Option<Split>) -> &'static str {
    match split {
        Some(Split::Filter) => Split::Filter.remote_name(),
        _ => "cbf-proc",
    }
}

/// The stage a split run puts behind the Zenoh bridge.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    Controller,
    Filter,
}

/// Name of the host's bridge stage.
pub const BRIDGE_STAGE: &str = "zenoh-bridge";
/// Exit status of a bridge that lost its peer (`bridge::LINK_LOST_EXIT`).
pub const LINK_LOST_EXIT: i32 = 4;

impl Split {
    pub fn parse(s: &str) -> Result<Split> {
        match s {
            "controller" => Ok(Split::Controller),
            "cbf" => Ok(Split::Filter),
            "plant" => bail!(
                "--split plant: the plant cannot run remotely: it owns the clock and the robot \
                 (split the controller or the cbf filter)"
            ),
            other => bail!("--split `{other}`: expected controller or cbf"),
        }
    }
    pub fn stage(self) -> &'static str {
        match self {
            Split::Controller => "controller",
            Split::Filter => "cbf",
        }
    }
    /// The local stage it replaces.
    fn local_name(self) -> &'static str {
        match self {
            Split::Controller => "controller-proc",
            Split::Filter => "cbf-proc",
        }
    }
    /// The supervisor's name of the remote side (`runtime stage STAGE` in an own
    /// iceoryx2 domain).
    fn remote_name(self) -> &'static str {
        match self {
            Split::Controller => "remote-controller",
            Split::Filter => "remote-cbf",
        }
    }
}

/// The split run's link: where the host bridge listens and the remote side's own
/// iceoryx2 config.
#[derive(Debug, Clone)]
struct SplitLink {
    split: Split,
    endpoint: String,
    iox2_config: PathBuf,
    iox2_root: PathBuf,
}

/// The host bridge's endpoint: `bridge.listen`, with port 0 replaced by a free port
/// of this host.
fn resolve_listen(listen: &str) -> Result<String> {
    let ep =
        asmc_cbf::bridge::Endpoint::parse(listen).map_err(|m| anyhow!("bridge.listen: {m}"))?;
    if ep.port != 0 {
        return Ok(listen.to_string());
    }
    let host = if ep.host == "localhost" {
        "127.0.0.1"
    } else {
        ep.host.as_str()
    };
    let l = std::net::TcpListener::bind((host, 0))
        .with_context(|| format!("finding a free port on {host} for the Zenoh bridge"))?;
    let port = l.local_addr().context("the free port")?.port();
    Ok(asmc_cbf::bridge::Endpoint { port, ..ep }.locator())
}

/// Remove the resources of every dead iceoryx2 node on this host (stages that were
/// SIGKILLed, runs that crashed). Returns how many were cleaned and, for each one that
/// could not be, its id, its name (none: the node died while being created) and the
/// exact command that removes its files.
pub fn clean_dead_nodes() -> (u64, Vec<String>) {
    // Bounded like every listing of the host's resources (a broken segment would
    // otherwise hang the run; `services::bounded_listing`).
    let config = iceoryx2::config::Config::global_config();
    services::bounded_listing(config, "cleaning dead iceoryx2 nodes", |config| {
        Ok(clean_dead_nodes_in(config))
    })
    .unwrap_or_else(|e| (0, vec![format!("{e:#}")]))
}

fn clean_dead_nodes_in(config: &iceoryx2::config::Config) -> (u64, Vec<String>) {
    let mut cleaned = 0;
    let mut dead = Vec::new();
    let _ = Node::<Ipc>::list(config, |n| {
        if let NodeState::Dead(d) = n {
            let id = d.id().value();
            let name = d.details().as_ref().map(|x| x.name().to_string());
            match d.try_remove_stale_resources() {
                Ok(()) => cleaned += 1,
                Err(e) => dead.push((id, name, format!("{e:?}"))),
            }
        }
        CallbackProgression::Continue
    });
    let root = PathBuf::from(config.global.root_path().to_string());
    let failed = dead
        .into_iter()
        .map(|(id, name, why)| {
            let files = files_naming(&root, &id.to_string());
            let cmd = if files.is_empty() {
                format!("no files under {} name it", root.display())
            } else {
                format!(
                    "remove it with: rm -rf {}",
                    files
                        .iter()
                        .map(|f| f.display().to_string())
                        .collect::<Vec<_>>()
                        .join(" ")
                )
            };
            format!(
                "node {id} ({}; {why}): {cmd}",
                name.map_or("incomplete: no details".to_string(), |n| format!("`{n}`"))
            )
        })
        .collect();
    (cleaned, failed)
}

/// Name the dead nodes that could not be cleaned (the first three, with their `rm`
/// commands; they do not affect this run).
pub fn report_uncleaned(failed: &[String]) {
    for f in failed.iter().take(3) {
        eprintln!("note: a dead iceoryx2 node could not be cleaned up: {f}");
    }
    if failed.len() > 3 {
        eprintln!(
            "note: {} more dead iceoryx2 node(s) could not be cleaned up (they do not affect \
             this run)",
            failed.len() - 3
        );
    }
}

/// Entries under `root` (two levels) whose file name contains `id`.
fn files_naming(root: &Path, id: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut dirs = vec![(root.to_path_buf(), 0)];
    while let Some((d, depth)) = dirs.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if e.file_name().to_string_lossy().contains(id) {
                out.push(p);
            } else if depth < 2 && p.is_dir() {
                dirs.push((p, depth + 1));
            }
        }
    }
    out.sort();
    out
}

/// What the collector gathered.
struct Collected {
    records: BTreeMap<u64, Record>,
    started: bool,
    finished: bool,
    duplicates: u64,
    hung: Option<HungStage>,
}

/// How [`Supervisor::watch`] ended.
pub enum Ending {
    /// The plant sent `Finished` after its last period.
    Finished,
    /// SIGINT, SIGTERM or SIGHUP.
    Interrupted,
    /// A stage died (or hung, in lockstep) after the ring was up.
    StageFailed {
        stage: String,
        detail: String,
        detected_ns: u64,
    },
    /// Start-up or internal error (the stages did not connect, one died while starting,
    /// an IPC port failed).
    Error(anyhow::Error),
}

/// One supervised run: [`start`](Self::start), [`watch`](Self::watch),
/// [`shutdown`](Self::shutdown), [`report`](Self::report), in that order, for every
/// run ([`run`]).
pub struct Supervisor {
    s: Scenario,
    args: RunArgs,
    dir: PathBuf,
    run: RunId,
    cfg_path: PathBuf,
    stages: Vec<Stage>,
    col: Collected,
    latency: Latency,
    inbox: Vec<Record>,
    bar: indicatif::ProgressBar,
    wall_start: u64,
    wall_ns: u64,
    leftovers: Vec<String>,
    /// A stage that could not be spawned: `watch` ends at once with it.
    spawn_error: Option<anyhow::Error>,
    /// `--split`: the link of the stage behind the Zenoh bridge.
    split: Option<SplitLink>,
    bin_dir: PathBuf,
    /// Times the host bridge ended because its peer went away.
    link_losses: u32,
    record_rx: Option<services::Receiver<Record>>,
    record_ch: Option<services::Channel<Record>>,
    /// `run.mcap`, and the live Foxglove server when asked; fed by [`Self::take`].
    view: Option<Recorder>,
    node: Option<Node<Ipc>>,
    // Last: released when everything else is done.
    _lock: FolderLock,
}

/// Run the supervisor. Errors before any stage started are `Err`; a run that started
/// always stops its stages, writes its folder and returns its outcome.
pub fn run(args: &RunArgs) -> Result<Outcome> {
    let mut sup = Supervisor::start(args)?;
    let ending = sup.watch();
    sup.shutdown(&ending);
    sup.report(ending)
}

impl Supervisor {
    /// Everything up to the started stages. `Err` only when nothing was started.
    pub fn start(args: &RunArgs) -> Result<Supervisor> {
        let s = load_scenario(args)?;
        let split = args.split.as_deref().map(Split::parse).transpose()?;
        if split.is_some() && s.hil().is_some() {
            bail!("--split and [hil] do not go together: the HIL gateway is the controller's link");
        }
        let bin_dir = match &args.bin_dir {
            Some(d) => d.clone(),
            None => {
                let d = default_bin_dir()?;
                build_under_cargo_run(&d, split.is_some())?;
                d
            }
        };
        let names = stage_plan(&s, split, args.external_remote);
        let files: Vec<&str> = names
            .iter()
            .map(|n| {
                if n.starts_with("remote-") {
                    "runtime"
                } else {
                    n
                }
            })
            .collect();
        let bins = find_stage_binaries(&bin_dir, &files)?;
        let dir = args.out.clone().unwrap_or_else(|| {
            let mut d = crate::report::default_run_dir(&s);
            d.set_file_name(format!(
                "{}-live",
                d.file_name().and_then(|n| n.to_str()).unwrap_or("run")
            ));
            d
        });
        let lock = FolderLock::take(&dir)?;
        let _ = stop_flag();
        let run = RunId::generate();
        let node = services::node(&run, "supervisor")?;
        let (cleaned, failed) = clean_dead_nodes();
        if cleaned > 0 {
            eprintln!(
                "note: removed the iceoryx2 resources of {cleaned} dead node(s) left by earlier runs"
            );
        }
        report_uncleaned(&failed);
        let cfg_path = prepare_folder(&dir, &s, &run)?;
        let mut view = Recorder::create(&dir.join(MCAP_FILE), &s, "live")?;
        if let Some(addr) = args.foxglove {
            let port = view.serve(addr, s.name())?;
            eprintln!(
                "foxglove: serving ws://{}:{port} (in Foxglove: Open connection > Foxglove WebSocket)",
                addr.ip()
            );
        }
        let split = split.map(|sp| split_link(sp, &s, &run, &dir)).transpose()?;
        let record_ch = services::record(&node, &run)?;
        let record_rx = record_ch.receiver()?;
        let period_ns = (s.dt_s() * 1e9).round() as u64;
        let bar = progress_bar(args.quiet, s.steps() as u64);
        let mut latency = Latency::new(period_ns);
        if s.hil().is_some() {
            latency.label_hil();
        }
        if let Some(l) = &split {
            latency.label_split(match l.split {
                Split::Controller => super::latency::SplitSpan::Controller,
                Split::Filter => super::latency::SplitSpan::Filter,
            });
        }
        let mut sup = Supervisor {
            latency,
            col: Collected {
                records: BTreeMap::new(),
                started: false,
                finished: false,
                duplicates: 0,
                hung: None,
            },
            inbox: Vec::with_capacity(services::RECORD_BUFFER),
            stages: Vec::new(),
            wall_start: now_ns(),
            wall_ns: 0,
            leftovers: Vec::new(),
            spawn_error: None,
            split,
            bin_dir: bin_dir.clone(),
            link_losses: 0,
            record_rx: Some(record_rx),
            record_ch: Some(record_ch),
            view: Some(view),
            node: Some(node),
            _lock: lock,
            args: args.clone(),
            bar,
            s,
            dir,
            run,
            cfg_path,
        };
        for (name, bin) in names.iter().zip(&bins) {
            match sup.spawn_stage(name, bin, 0, &[]) {
                Ok(st) => sup.stages.push(st),
                Err(e) => {
                    sup.spawn_error = Some(e);
                    break;
                }
            }
        }
        sup.announce();
        Ok(sup)
    }

    /// The run's first lines: what runs where.
    fn announce(&self) {
        eprintln!(
            "live run {} ({} clock, {} Hz, {} periods), run id {}, folder {}",
            self.s.name(),
            clock_name(self.s.live().clock),
            self.s.rate_hz(),
            self.s.steps(),
            self.run,
            self.dir.display()
        );
        if let Some(l) = &self.split {
            if self.args.external_remote {
                eprintln!(
                    "split: waiting up to {} s for the remote {} stage; start it there with:\n  \
                     runtime stage {} --connect {} --run-id {}",
                    self.s.live().connect_timeout_s,
                    l.split.stage(),
                    l.split.stage(),
                    l.endpoint,
                    self.run
                );
            } else {
                eprintln!(
                    "split: the {} runs in its own iceoryx2 domain ({}), joined over Zenoh at {}",
                    l.split.stage(),
                    l.iox2_config.display(),
                    l.endpoint
                );
            }
        }
    }

    fn spawn_stage(
        &self,
        name: &'static str,
        bin: &Path,
        n: u32,
        extra: &[String],
    ) -> Result<Stage> {
        let mut extra = extra.to_vec();
        if name == "plant-proc" {
            extra.push("--rows".into());
            extra.push(self.dir.display().to_string());
        }
        if let Some(l) = &self.split {
            if name == BRIDGE_STAGE {
                extra.extend([
                    "--role".into(),
                    "host".into(),
                    "--stage".into(),
                    l.split.stage().into(),
                    "--listen".into(),
                    l.endpoint.clone(),
                ]);
            } else if name == l.split.remote_name() {
                // `runtime stage STAGE ...` in the remote domain: the env var reaches
                // it and every process it starts.
                let mut args = vec![
                    "stage".to_string(),
                    l.split.stage().into(),
                    "--connect".into(),
                    l.endpoint.clone(),
                    "--run-id".into(),
                    self.run.to_string(),
                    "--config".into(),
                    self.cfg_path.display().to_string(),
                    "--out".into(),
                    self.dir.join("remote").display().to_string(),
                    "--bin-dir".into(),
                    self.bin_dir.display().to_string(),
                    "--connect-timeout-s".into(),
                    self.s.live().connect_timeout_s.to_string(),
                ];
                args.extend(extra);
                let env = [(
                    services::IOX2_CONFIG_ENV.to_string(),
                    l.iox2_config.display().to_string(),
                )];
                return spawn_with(name, bin, &args, &env, &self.dir, n);
            }
        }
        spawn(name, bin, &self.cfg_path, &self.run, &self.dir, n, &extra)
    }

    /// Take every record that arrived.
    fn take(&mut self) -> Result<()> {
        let Some(rx) = &self.record_rx else {
            return Ok(());
        };
        loop {
            self.inbox.clear();
            rx.drain(&mut self.inbox)?;
            if self.inbox.is_empty() {
                return Ok(());
            }
            for r in &self.inbox {
                match r.kind() {
                    Some(RecordKind::Started) => {
                        if !self.col.started {
                            self.bar
                                .suspend(|| eprintln!("all ports connected; running"));
                        }
                        self.col.started = true;
                    }
                    Some(RecordKind::Finished) => self.col.finished = true,
                    Some(RecordKind::Hung) => self.col.hung = HungStage::from_u64(r.seq),
                    Some(RecordKind::Period) => {
                        if self.col.records.insert(r.seq, *r).is_some() {
                            self.col.duplicates += 1;
                        } else {
                            self.latency.add(r);
                            if let Some(v) = &mut self.view {
                                v.period(&r.to_log_row(), Some((r, wall_unix_ns())));
                            }
                        }
                    }
                    None => {}
                }
            }
        }
    }

    fn wait_records(&mut self, ns: u64) -> Result<()> {
        if let Some(rx) = &self.record_rx {
            clock::wait_readable_until(rx.fd(), now_ns() + ns);
        }
        self.take()
    }

    /// Collect records and watch the stages until the run ends, however it ends.
    pub fn watch(&mut self) -> Ending {
        if let Some(e) = self.spawn_error.take() {
            return Ending::Error(e);
        }
        let connect_deadline = now_ns() + ((self.s.live().connect_timeout_s + 10.0) * 1e9) as u64;
        let mut next_ui = 0u64;
        loop {
            if let Err(e) = self.wait_records(10_000_000) {
                return Ending::Error(e.context("reading the plant's records"));
            }
            if let Some(h) = self.col.hung {
                return self.hung(h);
            }
            if self.col.finished {
                return Ending::Finished;
            }
            if stop_flag().load(Ordering::SeqCst) {
                return Ending::Interrupted;
            }
            if !self.col.started && now_ns() > connect_deadline {
                return Ending::Error(anyhow!(
                    "the stages did not connect within live.connect_timeout_s + 10 s ({} s); \
                     see the stage logs in {}",
                    self.s.live().connect_timeout_s + 10.0,
                    self.dir.display()
                ));
            }
            if let Some(i) = self.stages.iter_mut().position(|st| !st.running()) {
                match self.on_death(i) {
                    Ok(None) => continue,
                    Ok(Some(ending)) => return ending,
                    Err(e) => return Ending::Error(e),
                }
            }
            let now = now_ns();
            if now >= next_ui {
                next_ui = now + 200_000_000;
                self.progress();
            }
        }
    }

    fn progress(&mut self) {
        for st in self.stages.iter_mut() {
            st.sample_cpu();
        }
        self.bar.set_position(self.col.records.len() as u64);
        self.bar.set_message(format!(
            "misses {} faults {}",
            self.latency.deadline_misses(),
            self.latency.faults_total()
        ));
    }

    /// The plant reported a lockstep hang: the failed stage is the one that did not
    /// answer.
    fn hung(&mut self, h: HungStage) -> Ending {
        let stage = match h {
            HungStage::Controller => {
                controller_stage(&self.s, self.split.as_ref().map(|l| l.split))
            }
            HungStage::Filter => filter_stage(self.split.as_ref().map(|l| l.split)),
        };
        let detail = format!(
            "{stage} did not answer for live.lockstep_timeout_s = {} s (hung or stopped); the \
             plant braked and ended the run",
            self.s.live().lockstep_timeout_s
        );
        self.bar.suspend(|| eprintln!("stage failed: {detail}"));
        Ending::StageFailed {
            stage: stage.to_string(),
            detail,
            detected_ns: now_ns(),
        }
    }

    /// Stage `i` has exited: end the run, or restart it (`Ok(None)`).
    fn on_death(&mut self, i: usize) -> Result<Option<Ending>> {
        let detected_ns = now_ns();
        // The records it (the plant) sent before it exited.
        self.take()?;
        if let Some(h) = self.col.hung {
            return Ok(Some(self.hung(h)));
        }
        if self.col.finished {
            return Ok(Some(Ending::Finished));
        }
        // The remote side of a split run died: the host bridge sees its peer go (the
        // link loss a real remote host would show) within the lease.
        let bridge_note = match self.is_remote(i) {
            true => self.bridge_link_loss(),
            false => None,
        };
        let st = &self.stages[i];
        if st.name == BRIDGE_STAGE && st.exited.and_then(|e| e.code()) == Some(LINK_LOST_EXIT) {
            self.link_losses += 1;
        }
        let st = &self.stages[i];
        let mut detail = format!(
            "{} {}; its last output: {}",
            st.name,
            st.describe_exit(),
            st.log_tail()
        );
        if let Some((_, note)) = &bridge_note {
            detail.push_str(&format!("; {BRIDGE_STAGE}: {note}"));
        }
        if !self.col.started {
            return Ok(Some(Ending::Error(anyhow!(
                "{} failed during start-up: {detail}",
                st.name
            ))));
        }
        let restartable = st.name != "plant-proc" && st.restarts < MAX_RESTARTS;
        if self.s.live().on_stage_failure == StageFailure::Restart && restartable {
            self.bar.suspend(|| eprintln!("{detail}; restarting it"));
            if let Some((b, _)) = bridge_note {
                // The host bridge first: the remote connects to it.
                self.restart(b)?;
            }
            self.restart(i)?;
            return Ok(None);
        }
        self.bar.suspend(|| eprintln!("stage failed: {detail}"));
        Ok(Some(Ending::StageFailed {
            stage: st.name.to_string(),
            detail,
            detected_ns,
        }))
    }

    fn is_remote(&self, i: usize) -> bool {
        self.split
            .as_ref()
            .is_some_and(|l| self.stages[i].name == l.split.remote_name())
    }

    /// After the remote side died: wait (bounded by the link lease + 1 s) for the host
    /// bridge to report the lost link; count it. `Some((index, its last output))` when
    /// the bridge ended.
    fn bridge_link_loss(&mut self) -> Option<(usize, String)> {
        let lease_ms = self.s.bridge().lease_ms;
        let until = now_ns() + (lease_ms + 1000) * 1_000_000;
        let b = self.stages.iter().position(|s| s.name == BRIDGE_STAGE)?;
        while self.stages[b].running() && now_ns() < until {
            let _ = self.wait_records(5_000_000);
        }
        if self.stages[b].running() {
            return None;
        }
        let st = &self.stages[b];
        if st.exited.and_then(|e| e.code()) == Some(LINK_LOST_EXIT) {
            self.link_losses += 1;
        }
        let st = &self.stages[b];
        Some((b, format!("{}; {}", st.describe_exit(), st.log_tail())))
    }

    /// Respawn stage `i`; a controller resumes with the gains of the last period logged
    /// before its death, not from 0.
    fn restart(&mut self, i: usize) -> Result<()> {
        let extra = if self.stages[i].name
            == controller_stage(&self.s, self.split.as_ref().map(|l| l.split))
        {
            let rho = self.gains_at_death()?;
            vec![
                "--initial-gains".to_string(),
                rho[0].to_string(),
                rho[1].to_string(),
            ]
        } else {
            vec![]
        };
        clean_dead_nodes();
        let (name, bin, n) = {
            let old = &self.stages[i];
            (old.name, old.bin.clone(), old.restarts + 1)
        };
        self.stages[i] = self.spawn_stage(name, &bin, n, &extra)?;
        Ok(())
    }

    /// The gains of the last period the dead controller answered: wait until the plant
    /// has logged a period without it (a failsafe row) or, in lockstep, until no row came
    /// for three periods (at least 100 ms), then take the last row's. Bounded by
    /// `failsafe_hold_periods + 3` periods + 0.5 s.
    fn gains_at_death(&mut self) -> Result<[f64; 2]> {
        let period_ns = (self.s.dt_s() * 1e9) as u64;
        let quiet_ns = (3 * period_ns).max(100_000_000);
        let until = now_ns()
            + (u64::from(self.s.live().failsafe_hold_periods) + 3) * period_ns
            + 500_000_000;
        let mut last_len = self.col.records.len();
        let mut last_change = now_ns();
        while now_ns() < until {
            self.wait_records(5_000_000)?;
            if self
                .col
                .records
                .values()
                .next_back()
                .is_some_and(|r| r.source() != CommandSource::Fresh)
            {
                break;
            }
            if self.col.records.len() != last_len {
                last_len = self.col.records.len();
                last_change = now_ns();
            } else if now_ns() - last_change >= quiet_ns {
                break;
            }
        }
        Ok(self
            .col
            .records
            .values()
            .next_back()
            .map_or([0.0; 2], |r| r.rho))
    }

    fn plant_running(&mut self) -> bool {
        self.stages
            .iter_mut()
            .any(|st| st.name == "plant-proc" && st.running())
    }

    /// Realtime, after a stage failure: let the plant's failsafe run its course (hold,
    /// then brake) before the plant is stopped, bounded.
    fn wait_for_brake(&mut self) {
        let period_ns = (self.s.dt_s() * 1e9) as u64;
        let seen = self.col.records.keys().next_back().copied().unwrap_or(0);
        let budget = (u64::from(self.s.live().failsafe_hold_periods) + 3) * period_ns + 500_000_000;
        let until = now_ns() + budget;
        while now_ns() < until {
            if self.wait_records(10_000_000).is_err() {
                return;
            }
            let braked = self
                .col
                .records
                .range(seen + 1..)
                .any(|(_, r)| r.source() == CommandSource::Brake);
            if braked || self.col.finished || !self.plant_running() {
                return;
            }
        }
    }

    /// Brake and stop: the plant first (SIGTERM: it logs its stop row and flushes), then
    /// the others; clean up; check what is left in shared memory.
    pub fn shutdown(&mut self, ending: &Ending) {
        self.bar.finish_and_clear();
        if matches!(ending, Ending::StageFailed { .. })
            && self.s.live().clock == ClockMode::Realtime
            && self.plant_running()
        {
            self.wait_for_brake();
        }
        self.wall_ns = now_ns() - self.wall_start;
        let plant_idx = self.stages.iter().position(|s| s.name == "plant-proc");
        let mut plant: Vec<Stage> = plant_idx
            .map(|i| self.stages.remove(i))
            .into_iter()
            .collect();
        // Keep reading the plant's records while it stops (it commands the robot to stop
        // on its way out whatever happens here); a failed read is logged once.
        let mut drain_failed = false;
        let mut killed = stop_stages(&mut plant, 2_000, || {
            if let Err(e) = self.take() {
                if !drain_failed {
                    eprintln!("warning: reading the plant's records while it stops: {e:#}");
                }
                drain_failed = true;
            }
        });
        killed |= stop_stages(&mut self.stages, 2_000, || {});
        self.stages.extend(plant);
        // Records already delivered stay readable after the plant has gone.
        if let Err(e) = self.take() {
            eprintln!("warning: the last records: {e:#}");
        }
        if let Some(v) = self.view.take() {
            if let Err(e) = v.finish() {
                eprintln!("warning: {}: {e:#}", MCAP_FILE);
            }
        }
        let any_died = self.stages.iter().any(|s| {
            use std::os::unix::process::ExitStatusExt;
            s.exited.is_some_and(|e| e.signal() == Some(libc::SIGKILL))
        });
        if killed || any_died || !matches!(ending, Ending::Finished | Ending::Interrupted) {
            clean_dead_nodes();
        }
        self.record_rx = None;
        self.record_ch = None;
        self.node = None;
        self.leftovers = self.check_leftovers();
        if let Some(l) = &self.split {
            // The remote domain's folder (its processes have stopped).
            let _ = std::fs::remove_dir_all(&l.iox2_root);
        }
    }

    fn check_leftovers(&self) -> Vec<String> {
        let list = || services::leftovers(&self.run);
        let mut left = match list() {
            Ok(l) => l,
            // The listing itself failed (bounded: a broken segment on the host); a
            // second try would only wait again.
            Err(e) => {
                eprintln!("warning: {e:#}");
                return vec![format!("{e:#}")];
            }
        };
        if !left.is_empty() {
            // A last attempt (a node killed at the very end may only now be seen dead).
            std::thread::sleep(std::time::Duration::from_millis(50));
            clean_dead_nodes();
            left = list().unwrap_or_else(|e| vec![format!("{e:#}")]);
            if !left.is_empty() {
                eprintln!(
                    "warning: iceoryx2 resources of run {} left behind: {}",
                    self.run,
                    left.join(", ")
                );
            }
        }
        left
    }

    /// The outcome of a finished watch: degraded when the failsafe covered too much.
    fn outcome(&self, ending: Ending) -> Outcome {
        match ending {
            Ending::Finished => {
                let l = &self.latency;
                let fraction = (l.holds + l.brakes) as f64 / l.periods.max(1) as f64;
                if fraction > self.s.live().degraded_fraction {
                    Outcome::Degraded { fraction }
                } else {
                    Outcome::Completed
                }
            }
            Ending::Interrupted => Outcome::Interrupted,
            Ending::StageFailed { stage, detail, .. } => Outcome::StageFailed { stage, detail },
            Ending::Error(e) => Outcome::Error {
                detail: format!("{e:#}"),
            },
        }
    }

    /// Write the run folder from the rows on disk and return the outcome.
    pub fn report(self, ending: Ending) -> Result<Outcome> {
        let detected_ns = match &ending {
            Ending::StageFailed { detected_ns, .. } => Some(*detected_ns),
            _ => None,
        };
        let outcome = self.outcome(ending);
        let s = &self.s;
        let dir = &self.dir;
        let records: Vec<Record> = self.col.records.values().copied().collect();
        let n_obst = s.obstacles().len().min(asmc_cbf::config::MAX_OBSTACLES);
        let appended = rows::append_missing(dir, n_obst, &records)?;
        if appended > 0 {
            eprintln!(
                "note: {appended} row(s) the plant had not written were added from its records"
            );
        }
        let (all_rows, live_rows) = rows::read_back(dir)?;
        let expected = all_rows.last().map_or(0, |r| r.seq + 1);
        let lost = expected - all_rows.len() as u64;
        // The metrics cover the run's periods (the stop row after the last one is not
        // one of them), so a completed run's equal those of `lab sim`.
        let rows: Vec<_> = all_rows
            .iter()
            .filter(|r| (r.seq as usize) < s.steps())
            .cloned()
            .collect();
        let metrics = Metrics::from_rows(&rows, s.dt_s(), &[]);
        let mut report = metrics.to_json(s.name(), &s.controller().to_string(), s.seed());
        report.extend(self.latency.to_json());
        // The HIL gateway's counters (`hil.*`), when it ran.
        if let Ok(hil) = crate::report::read_report_json(&dir.join("hil.json")) {
            report.extend(hil);
        }
        report.extend(self.live_keys(&outcome, lost, detected_ns));
        report.extend(last_row_keys(&all_rows, &live_rows));
        crate::report::write_report_json(&dir.join(crate::report::REPORT_FILE), &report)?;
        self.latency.write_histograms(dir)?;
        if !self.args.no_plots && !rows.is_empty() {
            if let Err(e) = crate::plots::write_all(dir, s, &rows) {
                eprintln!("warning: plots: {e:#}");
            }
            if let Err(e) = super::latency::plot(&self.latency, &dir.join("latency.png")) {
                eprintln!("warning: latency plot: {e:#}");
            }
        }
        self.write_summary(&metrics, &outcome, rows.len())?;
        Ok(outcome)
    }

    /// The summary: printed, and kept in the folder (`summary.txt`) so nothing the
    /// terminal showed is lost.
    fn write_summary(&self, metrics: &Metrics, outcome: &Outcome, n: usize) -> Result<()> {
        let mut summary = format!("{}\n{}\n", metrics.table(), self.latency.table());
        for (name, pct) in self.stages.iter().flat_map(Stage::cpu_rows) {
            summary.push_str(&format!("cpu {name:<16} {pct:>6.2} % of one core\n"));
        }
        if let (Some(l), true) = (&self.split, self.link_losses > 0) {
            summary.push_str(&format!(
                "link to the remote {} lost {} time(s) (the plant's failsafe covered it)\n",
                l.split.stage(),
                self.link_losses
            ));
        }
        summary.push_str(&match outcome {
            Outcome::Completed => format!("run completed: {n} periods\n"),
            Outcome::Degraded { fraction } => format!(
                "run DEGRADED: {n} periods, {:.1} % of them held or braked by the failsafe \
                 (more than live.degraded_fraction = {} %)\n",
                fraction * 100.0,
                self.s.live().degraded_fraction * 100.0
            ),
            Outcome::StageFailed { stage, detail } => {
                let how = if detail.starts_with(&format!("{stage} did not answer")) {
                    "hung"
                } else {
                    "died"
                };
                format!("run FAILED: stage {stage} {how} ({detail})\n")
            }
            Outcome::Interrupted => format!("run interrupted after {n} periods\n"),
            Outcome::Error { detail } => format!("run FAILED: {detail}\n"),
        });
        let summary_path = self.dir.join("summary.txt");
        std::fs::write(&summary_path, &summary)
            .with_context(|| format!("writing {}", summary_path.display()))?;
        if let Outcome::Error { detail } = outcome {
            eprintln!("error: {detail}");
        }
        if self.args.print_summary {
            print!("{summary}");
            println!("run folder: {}", self.dir.display());
        }
        Ok(())
    }

    fn live_keys(
        &self,
        outcome: &Outcome,
        lost: u64,
        detected_ns: Option<u64>,
    ) -> Map<String, Value> {
        let s = &self.s;
        let mut m = Map::new();
        m.insert("executor".into(), json!("live"));
        m.insert("live.run_id".into(), json!(self.run.as_str()));
        m.insert("live.clock".into(), json!(clock_name(s.live().clock)));
        m.insert("live.paced".into(), json!(s.live().paced));
        m.insert("live.outcome".into(), json!(outcome.as_str()));
        m.insert(
            "live.completed".into(),
            json!(*outcome == Outcome::Completed),
        );
        m.insert(
            "live.failed_stage".into(),
            match outcome {
                Outcome::StageFailed { stage, .. } => json!(stage),
                _ => Value::Null,
            },
        );
        let l = &self.latency;
        m.insert(
            "live.failsafe_fraction".into(),
            json!((l.holds + l.brakes) as f64 / l.periods.max(1) as f64),
        );
        m.insert(
            "live.failure_detected_ns".into(),
            detected_ns.map_or(Value::Null, |t| json!(t)),
        );
        m.insert("live.wall_s".into(), json!(self.wall_ns as f64 / 1e9));
        m.insert("live.lost_rows".into(), json!(lost));
        m.insert("live.duplicate_rows".into(), json!(self.col.duplicates));
        m.insert("live.leftover_resources".into(), json!(self.leftovers));
        if let Some(l) = &self.split {
            m.insert("live.split".into(), json!(l.split.stage()));
            m.insert("live.bridge_endpoint".into(), json!(l.endpoint));
            m.insert("live.link_losses".into(), json!(self.link_losses));
        }
        for st in &self.stages {
            let key = st.name.trim_end_matches("-proc");
            m.insert(
                format!("cpu.{key}_pct"),
                st.pct(st.cpu.0).map_or(Value::Null, |p| json!(p)),
            );
            let children: u64 = st.children_cpu.iter().map(|(_, c)| c).sum();
            if let (false, Some(p)) = (st.children_cpu.is_empty(), st.pct(children)) {
                m.insert(format!("cpu.{key}_children_pct"), json!(p));
            }
            m.insert(format!("live.restarts.{key}"), json!(st.restarts));
        }
        m
    }
}

/// `live.last_command` (the last row's command source: `stop` after every controlled
/// way out) and `live.last_u_applied` (what the plant applied in it).
pub fn last_row_keys(rows: &[asmc_cbf::log::LogRow], live: &[rows::LiveRow]) -> Map<String, Value> {
    let mut m = Map::new();
    m.insert(
        "live.last_command".into(),
        live.last().map_or(Value::Null, |r| json!(r.command)),
    );
    m.insert(
        "live.last_u_applied".into(),
        rows.last().map_or(Value::Null, |r| {
            json!([r.u_applied.v_mps, r.u_applied.w_radps])
        }),
    );
    m
}

/// Now, ns since the Unix epoch (the wall stamp of a record in `run.mcap`).
fn wall_unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn clock_name(c: ClockMode) -> &'static str {
    match c {
        ClockMode::Realtime => "realtime",
        ClockMode::Lockstep => "lockstep",
    }
}

fn progress_bar(quiet: bool, len: u64) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(len);
    if let Ok(st) = indicatif::ProgressStyle::default_bar()
        .template("{bar:40} {pos}/{len} periods {elapsed} {msg}")
    {
        b.set_style(st);
    }
    b
}
