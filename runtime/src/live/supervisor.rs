//! `runtime run CONFIG`: the supervisor of a live run.
//!
//! 1. Loads and validates the scenario (with the command-line overrides applied)
//!    before anything starts; finds the stage binaries beside its own executable.
//! 2. Takes the run folder (a lock file refuses a second run writing the same folder),
//!    removes the resources of dead iceoryx2 nodes left by crashed earlier runs, makes
//!    a fresh run id (every service and node name starts with it), writes the config as
//!    run and starts `plant-proc`, `controller-proc` and `cbf-proc` in their own process
//!    group (a terminal Ctrl-C reaches only the supervisor, which then stops them in
//!    order) with `PR_SET_PDEATHSIG` (they die with the supervisor).
//! 3. Waits (bounded) for the plant's `Started` record: the plant sends it once every
//!    port of the ring is connected.
//! 4. Collects one record per period, shows progress, and watches the children every
//!    10 ms. A stage that dies ends the run (`on_stage_failure = "stop"`) or, for the
//!    controller and the filter, is restarted after its node's resources are cleaned
//!    (`"restart"`; the plant's failsafe covers the gap). The plant cannot be restarted:
//!    it owns the simulated state.
//! 5. At the end (or on Ctrl-C) stops every stage, cleans up after any that had to be
//!    killed, checks that no service or node of the run is left, and writes the run
//!    folder: the same files as `lab sim` plus `live.csv`, the latency histograms and
//!    `latency.png`, with the latency keys merged into `report.json`.
//!
//! Exit status: 0 for a completed run (deadline misses are reported, not fatal), 2 when
//! a stage failed, 130 when interrupted; setup errors exit 1 with a message.

use super::latency::Latency;
use super::{clock, stop_flag};
use crate::services::{self, RunId};
use anyhow::{anyhow, bail, Context, Result};
use asmc_cbf::config::{ClockMode, RawScenario, StageFailure};
use asmc_cbf::log::LogRow;
use asmc_cbf::metrics::Metrics;
use asmc_cbf::msg::{now_ns, Record, RecordKind};
use asmc_cbf::Scenario;
use serde_json::{json, Map, Value};
use std::collections::BTreeMap;
use std::io::Write as _;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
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
    /// Print the metric, latency and CPU tables at the end (not a flag: `runtime
    /// bench` turns it off so that its own table is the only one it prints).
    #[arg(skip = true)]
    pub print_summary: bool,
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

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    Completed,
    StageFailed { stage: String, detail: String },
    Interrupted,
}

impl Outcome {
    pub fn exit_code(&self) -> u8 {
        match self {
            Outcome::Completed => 0,
            Outcome::StageFailed { .. } => 2,
            Outcome::Interrupted => 130,
        }
    }
    fn as_str(&self) -> &'static str {
        match self {
            Outcome::Completed => "completed",
            Outcome::StageFailed { .. } => "stage_failed",
            Outcome::Interrupted => "interrupted",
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
            if n == "controller-proc" && s.hil.is_some() {
                "hil-gateway"
            } else {
                n
            }
        })
        .collect()
}

/// Apply the command-line overrides and validate.
pub fn load_scenario(args: &RunArgs) -> Result<Scenario> {
    let s = Scenario::load(&args.config)?;
    let mut raw: RawScenario = s.raw.clone();
    if let Some(c) = args.clock {
        raw.live.clock = c;
    }
    if let Some(d) = args.duration {
        raw.run.duration_s = d;
    }
    if let Some(f) = args.on_stage_failure {
        raw.live.on_stage_failure = f;
    }
    if let Some(r) = args.rate_hz {
        if r == 0.0 {
            if raw.live.clock != ClockMode::Lockstep {
                bail!(
                    "--rate-hz 0 (as fast as possible) needs the lockstep clock: add \
                     --clock lockstep"
                );
            }
            raw.live.paced = false;
        } else {
            raw.run.rate_hz = r;
        }
    }
    raw.validate().map_err(|errors| {
        anyhow!(
            "invalid config {} (after command-line overrides): {errors}",
            args.config.display()
        )
    })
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

/// Under `cargo run` (cargo sets `CARGO` and `CARGO_MANIFEST_DIR` for the program it
/// runs), build every workspace binary first, in one invocation and with the profile
/// this executable was built with, so `cargo run --release --bin runtime -- run CONFIG`
/// works on a fresh clone and never runs stale stage binaries. One invocation matters:
/// binaries built by separate `cargo build -p` calls may resolve the shared
/// dependencies' features differently and then differ in the last bits of the QP
/// solver's results. Not done when `--bin-dir` is given (tests, installed binaries).
fn build_under_cargo_run(bin_dir: &Path) -> Result<()> {
    let (Ok(cargo), Ok(manifest_dir)) =
        (std::env::var("CARGO"), std::env::var("CARGO_MANIFEST_DIR"))
    else {
        return Ok(());
    };
    let root = Path::new(&manifest_dir)
        .parent()
        .ok_or_else(|| anyhow!("CARGO_MANIFEST_DIR {manifest_dir} has no parent"))?;
    let release = bin_dir.file_name().is_some_and(|n| n == "release");
    let mut cmd = Command::new(&cargo);
    cmd.arg("build")
        .arg("--workspace")
        .arg("--bins")
        .arg("--manifest-path")
        .arg(root.join("Cargo.toml"));
    if release {
        cmd.arg("--release");
    }
    eprintln!(
        "building the stage binaries: cargo build --workspace --bins{}",
        if release { " --release" } else { "" }
    );
    let st = cmd
        .status()
        .with_context(|| format!("running {cargo} to build the stage binaries"))?;
    if !st.success() {
        bail!("building the stage binaries failed ({st})");
    }
    Ok(())
}

fn default_bin_dir() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the runtime executable")?;
    Ok(exe
        .parent()
        .ok_or_else(|| anyhow!("executable {} has no folder", exe.display()))?
        .to_path_buf())
}

/// Exclusive lock on a run folder: `<dir>/.run.lock` holding the owner's pid.
pub struct FolderLock {
    path: PathBuf,
}

fn pid_alive(pid: i32) -> bool {
    // SAFETY: signal 0 only checks that the process exists.
    pid > 0
        && (unsafe { libc::kill(pid, 0) } == 0
            || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM))
}

impl FolderLock {
    pub fn take(dir: &Path) -> Result<FolderLock> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join(".run.lock");
        for _ in 0..2 {
            match std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&path)
            {
                Ok(mut f) => {
                    write!(f, "{}", std::process::id())
                        .with_context(|| format!("writing {}", path.display()))?;
                    return Ok(FolderLock { path });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let pid: i32 = std::fs::read_to_string(&path)
                        .ok()
                        .and_then(|t| t.trim().parse().ok())
                        .unwrap_or(0);
                    if pid_alive(pid) {
                        bail!(
                            "another run (pid {pid}) is writing to {}; wait for it or pick \
                             another folder with --out",
                            dir.display()
                        );
                    }
                    eprintln!(
                        "note: removing the stale lock of a crashed earlier run (pid {pid}) in {}",
                        dir.display()
                    );
                    let _ = std::fs::remove_file(&path);
                }
                Err(e) => return Err(e).with_context(|| format!("creating {}", path.display())),
            }
        }
        bail!("could not take the lock {}", path.display())
    }
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// One running stage process.
struct Stage {
    name: &'static str,
    bin: PathBuf,
    child: Child,
    log: PathBuf,
    spawned_ns: u64,
    /// Last CPU sample: (cpu ns, wall ns since spawn).
    cpu: (u64, u64),
    /// Last CPU sample of the stage's own children (e.g. the gateway's board
    /// emulator): (name, cpu ns), same wall time as `cpu`.
    children_cpu: Vec<(String, u64)>,
    restarts: u32,
    exited: Option<ExitStatus>,
}

fn clk_tck() -> u64 {
    // SAFETY: sysconf has no preconditions.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 {
        t as u64
    } else {
        100
    }
}

/// utime + stime of a process, ns (from /proc/<pid>/stat).
fn proc_cpu_ns(pid: u32) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name; utime, stime are fields 14, 15.
    let rest = &text[text.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ut: u64 = f.get(11)?.parse().ok()?;
    let st: u64 = f.get(12)?.parse().ok()?;
    Some((ut + st) * 1_000_000_000 / clk_tck())
}

fn spawn(
    name: &'static str,
    bin: &Path,
    cfg: &Path,
    run: &RunId,
    dir: &Path,
    n: u32,
    extra: &[String],
) -> Result<Stage> {
    let log = dir.join(if n == 0 {
        format!("{name}.log")
    } else {
        format!("{name}.{n}.log")
    });
    let out = std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
    let err = out.try_clone().context("duplicating a log handle")?;
    let mut cmd = Command::new(bin);
    cmd.arg("--config")
        .arg(cfg)
        .arg("--run-id")
        .arg(run.as_str())
        .args(extra)
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .process_group(0);
    // SAFETY: prctl is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let child = cmd
        .spawn()
        .with_context(|| format!("starting {}", bin.display()))?;
    Ok(Stage {
        name,
        bin: bin.to_path_buf(),
        child,
        log,
        spawned_ns: now_ns(),
        cpu: (0, 0),
        children_cpu: Vec::new(),
        restarts: n,
        exited: None,
    })
}

impl Stage {
    fn running(&mut self) -> bool {
        if self.exited.is_some() {
            return false;
        }
        match self.child.try_wait() {
            Ok(Some(st)) => {
                self.exited = Some(st);
                false
            }
            _ => true,
        }
    }

    fn sample_cpu(&mut self) {
        if self.exited.is_none() {
            let pid = self.child.id();
            if let Some(c) = proc_cpu_ns(pid) {
                self.cpu = (c, now_ns() - self.spawned_ns);
            }
            let kids = std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children"))
                .unwrap_or_default();
            let sampled: Vec<(String, u64)> = kids
                .split_whitespace()
                .filter_map(|k| {
                    let k: u32 = k.parse().ok()?;
                    let comm = std::fs::read_to_string(format!("/proc/{k}/comm")).ok()?;
                    Some((comm.trim().to_string(), proc_cpu_ns(k)?))
                })
                .collect();
            // Keep the last sample of a child that has gone (it ran until then).
            if !sampled.is_empty() {
                self.children_cpu = sampled;
            }
        }
    }

    /// `cpu_ns` as a percentage of one core over the stage's sampled wall time
    /// (`None` before the first sample).
    fn pct(&self, cpu_ns: u64) -> Option<f64> {
        let wall = self.cpu.1;
        (wall > 0).then(|| cpu_ns as f64 / wall as f64 * 100.0)
    }

    /// `(label, % of one core)` for the stage and each child it started.
    fn cpu_rows(&self) -> Vec<(String, f64)> {
        let Some(own) = self.pct(self.cpu.0) else {
            return vec![];
        };
        std::iter::once((self.name.to_string(), own))
            .chain(
                self.children_cpu
                    .iter()
                    .filter_map(|(n, c)| Some((format!("{} > {n}", self.name), self.pct(*c)?))),
            )
            .collect()
    }

    fn signal(&self, sig: i32) {
        if self.exited.is_none() {
            // SAFETY: sending a signal to our own child.
            unsafe { libc::kill(self.child.id() as i32, sig) };
        }
    }

    /// Tail of the stage's own output, for error messages.
    fn log_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
        lines[lines.len().saturating_sub(5)..].join(" | ")
    }

    fn describe_exit(&self) -> String {
        match self.exited {
            Some(st) => {
                use std::os::unix::process::ExitStatusExt;
                match (st.code(), st.signal()) {
                    (_, Some(sig)) => format!("killed by signal {sig}"),
                    (Some(c), _) => format!("exited with status {c}"),
                    _ => "ended".to_string(),
                }
            }
            None => "running".to_string(),
        }
    }
}

/// Stop stages: SIGTERM, wait up to `grace_ms`, then SIGKILL. Returns whether any had
/// to be killed.
fn stop_stages(stages: &mut [Stage], grace_ms: u64, mut pump: impl FnMut()) -> bool {
    for st in stages.iter_mut() {
        st.sample_cpu();
        st.signal(libc::SIGTERM);
    }
    let until = now_ns() + grace_ms * 1_000_000;
    while stages.iter_mut().any(|s| s.running()) && now_ns() < until {
        pump();
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let mut killed = false;
    for st in stages.iter_mut() {
        if st.running() {
            st.signal(libc::SIGKILL);
            let _ = st.child.wait().map(|s| st.exited = Some(s));
            killed = true;
        }
    }
    killed
}

/// What the collector gathered.
struct Collected {
    rows: BTreeMap<u64, Record>,
    started: bool,
    finished: bool,
    duplicates: u64,
}

/// Run the supervisor. Setup errors are `Err`; a run that started always writes its
/// folder and returns its outcome.
pub fn run(args: &RunArgs) -> Result<Outcome> {
    let s = load_scenario(args)?;
    let bin_dir = match &args.bin_dir {
        Some(d) => d.clone(),
        None => {
            let d = default_bin_dir()?;
            build_under_cargo_run(&d)?;
            d
        }
    };
    let names = stages_of(&s);
    let bins = find_stage_binaries(&bin_dir, &names)?;
    let dir = args.out.clone().unwrap_or_else(|| {
        let mut d = crate::report::default_run_dir(&s);
        d.set_file_name(format!(
            "{}-live",
            d.file_name().and_then(|n| n.to_str()).unwrap_or("run")
        ));
        d
    });
    let _lock = FolderLock::take(&dir)?;
    let stop = stop_flag();

    let run = RunId::generate();
    let node = services::node(&run, "supervisor")?;
    let (cleaned, failed) = services::cleanup_dead_nodes(&node);
    if cleaned > 0 {
        eprintln!(
            "note: removed the iceoryx2 resources of {cleaned} dead node(s) left by earlier runs"
        );
    }
    if failed > 0 {
        eprintln!(
            "note: {failed} dead iceoryx2 node(s) of other processes could not be cleaned up \
             (incomplete or in use by another cleaner); they do not affect this run"
        );
    }
    let cfg_path = dir.join(crate::report::CONFIG_FILE);
    std::fs::write(&cfg_path, s.to_toml())
        .with_context(|| format!("writing {}", cfg_path.display()))?;
    let record_ch = services::record(&node, &run)?;
    let record_rx = record_ch.receiver()?;

    let period_ns = (s.dt_s * 1e9).round() as u64;
    let mut latency = Latency::new(period_ns);
    let mut col = Collected {
        rows: BTreeMap::new(),
        started: false,
        finished: false,
        duplicates: 0,
    };
    let mut stages: Vec<Stage> = Vec::new();
    for (name, bin) in names.iter().zip(&bins) {
        stages.push(spawn(name, bin, &cfg_path, &run, &dir, 0, &[])?);
    }
    let wall_start = now_ns();
    eprintln!(
        "live run {} ({} clock, {} Hz, {} periods), run id {run}, folder {}",
        s.name,
        match s.live.clock {
            ClockMode::Realtime => "realtime",
            ClockMode::Lockstep => "lockstep",
        },
        s.rate_hz,
        s.steps,
        dir.display()
    );

    let mut inbox: Vec<Record> = Vec::with_capacity(services::RECORD_BUFFER);
    let mut take = |col: &mut Collected, latency: &mut Latency| -> Result<()> {
        loop {
            inbox.clear();
            record_rx.drain(&mut inbox)?;
            if inbox.is_empty() {
                return Ok(());
            }
            for r in &inbox {
                match r.kind() {
                    Some(RecordKind::Started) => {
                        if !col.started {
                            eprintln!("all ports connected; running");
                        }
                        col.started = true;
                    }
                    Some(RecordKind::Finished) => col.finished = true,
                    Some(RecordKind::Period) => {
                        if col.rows.insert(r.seq, *r).is_some() {
                            col.duplicates += 1;
                        } else {
                            latency.add(r);
                        }
                    }
                    None => {}
                }
            }
        }
    };

    let bar = if args.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new(s.steps as u64);
        if let Ok(st) = indicatif::ProgressStyle::default_bar()
            .template("{bar:40} {pos}/{len} periods {elapsed} {msg}")
        {
            b.set_style(st);
        }
        b
    };

    let connect_deadline = now_ns() + ((s.live.connect_timeout_s + 10.0) * 1e9) as u64;
    let mut outcome = Outcome::Completed;
    let mut failure_detect_ns: Option<u64> = None;
    let mut next_ui = 0u64;
    let mut setup_error: Option<anyhow::Error> = None;
    loop {
        clock::wait_readable_until(record_rx.fd(), now_ns() + 10_000_000);
        take(&mut col, &mut latency)?;
        if col.finished {
            break;
        }
        if stop.load(Ordering::SeqCst) {
            outcome = Outcome::Interrupted;
            break;
        }
        if !col.started && now_ns() > connect_deadline {
            setup_error = Some(anyhow!(
                "the stages did not connect within live.connect_timeout_s + 10 s ({} s); see \
                 the stage logs in {}",
                s.live.connect_timeout_s + 10.0,
                dir.display()
            ));
            break;
        }
        // Watch the children.
        let mut dead: Option<usize> = None;
        for (i, st) in stages.iter_mut().enumerate() {
            if !st.running() {
                dead = Some(i);
                break;
            }
        }
        if let Some(i) = dead {
            let detected = now_ns();
            let st = &stages[i];
            let detail = format!(
                "{} {}; its last output: {}",
                st.name,
                st.describe_exit(),
                st.log_tail()
            );
            if !col.started {
                setup_error = Some(anyhow!("{} failed during start-up: {detail}", st.name));
                break;
            }
            let restartable = st.name != "plant-proc" && st.restarts < 5;
            if s.live.on_stage_failure == StageFailure::Restart && restartable {
                bar.suspend(|| eprintln!("{detail}; restarting it"));
                services::cleanup_dead_nodes(&node);
                let old = &stages[i];
                // A controller resumes with the gains it had learnt (the last logged
                // period's), not from 0.
                let extra = match (old.name, col.rows.values().next_back()) {
                    ("controller-proc", Some(last)) => vec![
                        "--initial-gains".to_string(),
                        last.rho[0].to_string(),
                        last.rho[1].to_string(),
                    ],
                    _ => vec![],
                };
                let fresh = spawn(
                    old.name,
                    &old.bin.clone(),
                    &cfg_path,
                    &run,
                    &dir,
                    old.restarts + 1,
                    &extra,
                )?;
                stages[i] = fresh;
                continue;
            }
            failure_detect_ns = Some(detected);
            bar.suspend(|| eprintln!("stage failed: {detail}"));
            outcome = Outcome::StageFailed {
                stage: st.name.to_string(),
                detail,
            };
            break;
        }
        let now = now_ns();
        if now >= next_ui {
            next_ui = now + 200_000_000;
            for st in stages.iter_mut() {
                st.sample_cpu();
            }
            bar.set_position(col.rows.len() as u64);
            bar.set_message(format!(
                "misses {} faults {}",
                latency.deadline_misses(),
                latency.faults_total()
            ));
        }
    }
    bar.finish_and_clear();
    if matches!(outcome, Outcome::StageFailed { .. })
        && s.live.clock == ClockMode::Realtime
        && stages
            .iter_mut()
            .any(|st| st.name == "plant-proc" && st.running())
    {
        // Controlled stop: let the plant's failsafe run its course (hold, then brake to
        // zero) so the run ends with the robot commanded to a stop, then stop it.
        let seen = col.rows.keys().next_back().copied().unwrap_or(0);
        let budget = (u64::from(s.live.failsafe_hold_periods) + 3) * period_ns + 500_000_000;
        let until = now_ns() + budget;
        while now_ns() < until {
            clock::wait_readable_until(record_rx.fd(), now_ns() + 10_000_000);
            take(&mut col, &mut latency)?;
            let braked = col
                .rows
                .range(seen + 1..)
                .any(|(_, r)| r.source() == asmc_cbf::msg::CommandSource::Brake);
            let plant_gone = !stages
                .iter_mut()
                .any(|st| st.name == "plant-proc" && st.running());
            if braked || plant_gone || col.finished {
                break;
            }
        }
    }
    let wall_ns = now_ns() - wall_start;

    // Stop: the plant first (it sends its last records), then the others.
    let plant_idx = stages
        .iter()
        .position(|s| s.name == "plant-proc")
        .unwrap_or(0);
    let mut plant = vec![stages.remove(plant_idx)];
    let mut killed = stop_stages(&mut plant, 2_000, || {
        let _ = take(&mut col, &mut latency);
    });
    killed |= stop_stages(&mut stages, 2_000, || {});
    stages.extend(plant);
    // Records already delivered stay readable after the plant has gone.
    take(&mut col, &mut latency)?;
    let any_died = stages.iter().any(|s| {
        use std::os::unix::process::ExitStatusExt;
        s.exited.is_some_and(|e| e.signal() == Some(libc::SIGKILL))
    });
    if killed || any_died || matches!(outcome, Outcome::StageFailed { .. }) {
        services::cleanup_dead_nodes(&node);
    }
    drop(record_rx);
    drop(record_ch);
    drop(node);
    let mut leftovers = services::leftovers(&run).unwrap_or_else(|e| vec![format!("{e:#}")]);
    if !leftovers.is_empty() {
        // A last attempt (a node killed at the very end may only now be seen dead).
        if let Ok(n) = services::node(&run, "cleanup") {
            std::thread::sleep(std::time::Duration::from_millis(50));
            services::cleanup_dead_nodes(&n);
        }
        leftovers = services::leftovers(&run).unwrap_or_else(|e| vec![format!("{e:#}")]);
        if !leftovers.is_empty() {
            eprintln!(
                "warning: iceoryx2 resources of run {run} left behind: {}",
                leftovers.join(", ")
            );
        }
    }
    if let Some(e) = setup_error {
        return Err(e);
    }

    // The run folder.
    let records: Vec<Record> = col.rows.values().copied().collect();
    let rows: Vec<LogRow> = records.iter().map(|r| r.to_log_row()).collect();
    let expected = records.last().map_or(0, |r| r.seq + 1);
    let lost = expected - records.len() as u64;
    let metrics = Metrics::from_rows(&rows, s.dt_s, &[]);
    let mut report = metrics.to_json(&s.name, &s.controller.to_string(), s.seed);
    report.extend(latency.to_json());
    // The HIL gateway's counters (`hil.*`), when it ran.
    if let Ok(hil) = crate::report::read_report_json(&dir.join("hil.json")) {
        report.extend(hil);
    }
    report.extend(live_keys(
        &s,
        &run,
        &outcome,
        &stages,
        wall_ns,
        lost,
        col.duplicates,
        failure_detect_ns,
        &leftovers,
    ));
    let folder =
        crate::report::write_run(&dir, &s, &rows, &report, !args.no_plots && !rows.is_empty())?;
    write_live_csv(&dir.join("live.csv"), &records)?;
    latency.write_histograms(&dir)?;
    if !args.no_plots {
        if let Err(e) = super::latency::plot(&latency, &dir.join("latency.png")) {
            eprintln!("warning: latency plot: {e:#}");
        }
    }

    // The summary: printed, and kept in the folder (`summary.txt`) so nothing the
    // terminal showed is lost.
    let mut summary = format!("{}\n{}\n", metrics.table(), latency.table());
    for (name, pct) in stages.iter().flat_map(Stage::cpu_rows) {
        summary.push_str(&format!("cpu {name:<16} {pct:>6.2} % of one core\n"));
    }
    summary.push_str(&match &outcome {
        Outcome::Completed => format!("run completed: {} periods\n", rows.len()),
        Outcome::StageFailed { stage, detail } => {
            format!("run FAILED: stage {stage} died ({detail})\n")
        }
        Outcome::Interrupted => format!("run interrupted after {} periods\n", rows.len()),
    });
    let summary_path = dir.join("summary.txt");
    std::fs::write(&summary_path, &summary)
        .with_context(|| format!("writing {}", summary_path.display()))?;
    if args.print_summary {
        print!("{summary}");
        println!("run folder: {}", folder.dir.display());
    }
    Ok(outcome)
}

#[allow(clippy::too_many_arguments)]
fn live_keys(
    s: &Scenario,
    run: &RunId,
    outcome: &Outcome,
    stages: &[Stage],
    wall_ns: u64,
    lost: u64,
    duplicates: u64,
    failure_detect_ns: Option<u64>,
    leftovers: &[String],
) -> Map<String, Value> {
    let mut m = Map::new();
    m.insert("executor".into(), json!("live"));
    m.insert("live.run_id".into(), json!(run.as_str()));
    m.insert(
        "live.clock".into(),
        json!(match s.live.clock {
            ClockMode::Realtime => "realtime",
            ClockMode::Lockstep => "lockstep",
        }),
    );
    m.insert("live.paced".into(), json!(s.live.paced));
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
    m.insert(
        "live.failure_detected_ns".into(),
        failure_detect_ns.map_or(Value::Null, |t| json!(t)),
    );
    m.insert("live.wall_s".into(), json!(wall_ns as f64 / 1e9));
    m.insert("live.lost_rows".into(), json!(lost));
    m.insert("live.duplicate_rows".into(), json!(duplicates));
    m.insert("live.leftover_resources".into(), json!(leftovers));
    for st in stages {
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

fn write_live_csv(path: &Path, records: &[Record]) -> Result<()> {
    let mut text = String::from(
        "seq,t_s,fault,command,faults_total,e2e_ns,plant_to_controller_ns,controller_to_cbf_ns,\
         cbf_to_plant_ns,controller_compute_ns,cbf_compute_ns,plant_compute_ns,tick_overshoot_ns\n",
    );
    for r in records {
        let s = &r.stamps;
        let d = |a: u64, b: u64| {
            if a != 0 && b >= a {
                (b - a).to_string()
            } else {
                String::new()
            }
        };
        let fresh = r.plant_recv_ns != 0;
        text += &format!(
            "{},{:?},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.seq,
            r.t_s,
            r.fault().as_str(),
            r.source().as_str(),
            r.faults_total,
            d(s.state_pub_ns, r.plant_recv_ns),
            d(s.state_pub_ns, s.ctrl_recv_ns),
            d(s.ctrl_pub_ns, s.cbf_recv_ns),
            d(s.cbf_pub_ns, r.plant_recv_ns),
            if fresh {
                s.ctrl_compute_ns.to_string()
            } else {
                String::new()
            },
            if fresh {
                s.cbf_compute_ns.to_string()
            } else {
                String::new()
            },
            r.plant_compute_ns,
            r.tick_overshoot_ns
        );
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}
