//! `runtime stage STAGE --connect tcp/HOST:PORT --run-id ID`: the remote side of a split
//! run (issue 13). Starts `zenoh-bridge --role remote`, which reaches the host's bridge
//! and passes the handshake (same wire version; with `--config`, the same config by
//! hash; without, it takes the host's config as run), then the stage process on the
//! config the bridge wrote, and watches both.
//!
//! - The link lost (the bridge ends with status 4: the host's bridge went away, or the
//!   link was silent for the lease): with the run's `on_stage_failure = "restart"` (the
//!   host's config as run says which) a new bridge reconnects, up to
//!   [`MAX_RESTARTS`] times, each within `--connect-timeout-s` and refused by the host
//!   unless it runs the same config; the stage keeps running meanwhile (its adaptive
//!   gains carry on). With `stop`, or when reconnecting fails, this command ends (4, or
//!   the bridge's status, with its reason).
//! - The host ends the run (its bridge sends the end notice): the bridge ends with 0,
//!   and so does this command.
//! - Otherwise, when either process ends, the other is stopped and this command exits
//!   with its status.
//!
//! The host's supervisor runs this same command, in an own iceoryx2 domain, for
//! `runtime run --split`.

use super::stages::{spawn_with, stop_stages, Stage, MAX_RESTARTS};
use super::stop_flag;
use crate::services::RunId;
use anyhow::{bail, Context, Result};
use asmc_cbf::config::StageFailure;
use asmc_cbf::msg::now_ns;
use asmc_cbf::Scenario;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;

/// `runtime stage` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct RemoteArgs {
    /// The stage to run here: controller or cbf.
    pub stage: String,
    /// The host bridge's endpoint (`tcp/HOST:PORT`, or `tls/HOST:PORT` with the
    /// `--tls-*` files).
    #[arg(long)]
    pub connect: String,
    /// The host run's id (the host prints it, and writes it to `run-id.txt`).
    #[arg(long)]
    pub run_id: String,
    /// This side's own copy of the config: refused unless it equals the host's config
    /// as run (by hash). Without it the stage runs on the host's.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Folder for the logs and the received config (default `runs/remote-<run id>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Folder of the binaries (default: beside this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Give up reaching the host after this long, s.
    #[arg(long, default_value_t = 10.0)]
    pub connect_timeout_s: f64,
    /// Allow plain tcp/ to a non-local address.
    #[arg(long)]
    pub insecure: bool,
    /// TLS: the CA of the host's certificate, this side's certificate and key (PEM).
    #[arg(long, requires_all = ["tls_cert", "tls_key"])]
    pub tls_root_ca: Option<String>,
    #[arg(long)]
    pub tls_cert: Option<String>,
    #[arg(long)]
    pub tls_key: Option<String>,
    /// Zenoh link lease, ms (a silent host counts as gone after it).
    #[arg(long, default_value_t = 1000)]
    pub lease_ms: u64,
    /// Controller: start the adaptive gains here (the host's supervisor passes the last
    /// logged ones when it restarts this side).
    #[arg(long, num_args = 2, value_names = ["RHO1", "RHO2"])]
    pub initial_gains: Option<Vec<f64>>,
}

/// The stage binary of a remote stage.
pub fn stage_binary(stage: &str) -> Result<&'static str> {
    match stage {
        "controller" => Ok("controller-proc"),
        "cbf" => Ok("cbf-proc"),
        "plant" => bail!(
            "the plant cannot run remotely: it owns the clock and the robot (split the \
             controller or the cbf filter)"
        ),
        other => bail!("unknown stage `{other}` (controller or cbf)"),
    }
}

/// Run the remote side until it ends; the exit status.
pub fn run(a: &RemoteArgs) -> Result<u8> {
    let run = RunId::parse(&a.run_id)?;
    let stage_bin = stage_binary(&a.stage)?;
    let bin_dir = match &a.bin_dir {
        Some(d) => d.clone(),
        None => {
            let d = super::supervisor::default_bin_dir()?;
            super::supervisor::build_under_cargo_run(&d, true)?;
            d
        }
    };
    let bins = super::supervisor::find_stage_binaries(&bin_dir, &["zenoh-bridge", stage_bin])?;
    let dir = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("remote-{run}")));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let cfg = dir.join("config.toml");
    let _ = std::fs::remove_file(&cfg);
    let _ = stop_flag();
    let restarts = restart_number(&dir);
    let mut stages = vec![spawn_with(
        "zenoh-bridge",
        &bins[0],
        &bridge_args(a, &run, &dir, a.config.as_deref()),
        &[],
        &dir,
        restarts,
    )?];
    eprintln!(
        "remote {} of run {run}: connecting to {} (logs in {})",
        a.stage,
        a.connect,
        dir.display()
    );
    let result = watch(a, &run, &bins, &cfg, &dir, restarts, &mut stages);
    stop_stages(&mut stages, 2_000, || {});
    result
}

/// `zenoh-bridge --role remote ...` of this side; `config`: the config the handshake
/// compares with the host's by hash.
fn bridge_args(a: &RemoteArgs, run: &RunId, dir: &Path, config: Option<&Path>) -> Vec<String> {
    let mut args: Vec<String> = vec![
        "--role".into(),
        "remote".into(),
        "--stage".into(),
        a.stage.clone(),
        "--run-id".into(),
        run.to_string(),
        "--connect".into(),
        a.connect.clone(),
        "--out".into(),
        dir.display().to_string(),
        "--connect-timeout-s".into(),
        a.connect_timeout_s.to_string(),
        "--lease-ms".into(),
        a.lease_ms.to_string(),
    ];
    if let Some(c) = config {
        args.extend(["--config".into(), c.display().to_string()]);
    }
    if a.insecure {
        args.push("--insecure".into());
    }
    for (flag, v) in [
        ("--tls-root-ca", &a.tls_root_ca),
        ("--tls-cert", &a.tls_cert),
        ("--tls-key", &a.tls_key),
    ] {
        if let Some(v) = v {
            args.extend([flag.to_string(), v.clone()]);
        }
    }
    args
}

/// Exit status of a bridge whose peer went away (`bridge::LINK_LOST_EXIT`).
const LINK_LOST_EXIT: i32 = super::supervisor::LINK_LOST_EXIT;

/// The n-th start of the remote side into one folder (its logs do not overwrite the
/// earlier ones).
fn restart_number(dir: &Path) -> u32 {
    (0..)
        .find(|n| {
            let name = if *n == 0 {
                "zenoh-bridge.log".to_string()
            } else {
                format!("zenoh-bridge.{n}.log")
            };
            !dir.join(name).exists()
        })
        .unwrap_or(0)
}

/// `bins`: the bridge's and the stage's binaries; `stages[0]`: the bridge, started.
fn watch(
    a: &RemoteArgs,
    run: &RunId,
    bins: &[PathBuf],
    cfg: &Path,
    dir: &Path,
    n: u32,
    stages: &mut Vec<Stage>,
) -> Result<u8> {
    let stop = stop_flag();
    // The handshake: the bridge writes the host's config once it passed.
    let until = now_ns() + ((a.connect_timeout_s + 5.0) * 1e9) as u64;
    while !cfg.is_file() {
        if stop.load(Ordering::SeqCst) {
            return Ok(130);
        }
        if !stages[0].running() {
            bail!(
                "the remote bridge {}: {}",
                stages[0].describe_exit(),
                stages[0].log_tail()
            );
        }
        if now_ns() > until {
            bail!("the remote bridge did not pass the handshake in time");
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let policy = Scenario::load(cfg)
        .with_context(|| format!("the host's config as run ({})", cfg.display()))?
        .live()
        .on_stage_failure;
    let name = stage_binary(&a.stage)?;
    let mut args = vec![
        "--config".to_string(),
        cfg.display().to_string(),
        "--run-id".to_string(),
        run.to_string(),
    ];
    if let (Some(g), "controller") = (&a.initial_gains, a.stage.as_str()) {
        args.push("--initial-gains".into());
        args.extend(g.iter().map(|x| x.to_string()));
    }
    stages.push(spawn_with(name, &bins[1], &args, &[], dir, n)?);
    let mut reconnects = 0;
    loop {
        if stop.load(Ordering::SeqCst) {
            return Ok(130);
        }
        if let Some(i) = stages.iter_mut().position(|s| !s.running()) {
            let st = &stages[i];
            let lost = i == 0 && st.exited.and_then(|e| e.code()) == Some(LINK_LOST_EXIT);
            if lost && policy == StageFailure::Restart && reconnects < MAX_RESTARTS {
                reconnects += 1;
                eprintln!(
                    "remote {}: {}; reconnecting to {} ({reconnects} of {MAX_RESTARTS}, \
                     within {} s)",
                    a.stage,
                    st.log_tail(),
                    a.connect,
                    a.connect_timeout_s
                );
                // The host must still run the config this stage runs on.
                let args = bridge_args(a, run, dir, Some(cfg));
                stages[0] = spawn_with("zenoh-bridge", &bins[0], &args, &[], dir, n + reconnects)?;
                continue;
            }
            let st = &stages[i];
            use std::os::unix::process::ExitStatusExt;
            let code = st
                .exited
                .and_then(|e| e.code())
                .map_or(1, |c| c.clamp(1, 255) as u8);
            let ok = st
                .exited
                .is_some_and(|e| e.success() && e.signal().is_none());
            let mut msg = format!("{} {}: {}", st.name, st.describe_exit(), st.log_tail());
            let connected =
                std::fs::read_to_string(&st.log).is_ok_and(|l| l.contains("handshake passed"));
            if i == 0 && reconnects > 0 && !connected {
                msg = format!("reconnecting to {} failed: {msg}", a.connect);
            }
            if ok {
                eprintln!("remote side ends: {msg}");
                return Ok(0);
            }
            eprintln!("error: remote side ends: {msg}");
            return Ok(code);
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}
