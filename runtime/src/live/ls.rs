//! `runtime ls`: the live runs on this host, for outside iceoryx2 clients that need a
//! run's id (`examples/python/watch.py`).
//!
//! **How a run is found.** Every supervisor owns an iceoryx2 node named
//! `<id>/supervisor` ([`crate::services::node`]), and iceoryx2 tells an alive node
//! from a dead one (its owner lock). So the runs alive are the alive `*/supervisor`
//! nodes of the host's iceoryx2 config; the run id is the node name's prefix. The node
//! id carries the creating process's pid, and `/proc/<pid>` gives the rest: the config
//! file from the command line (`runtime run CONFIG`, relative to the process's working
//! folder) and the age from the process's start time. A run folder lock or a scan of
//! run folders would not do: the folder is anywhere the user said (`--out`).
//! The listing is bounded like every listing ([`crate::services::bounded_listing`]).

use crate::services::{bounded_listing, node_config, Ipc};
use anyhow::Result;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use std::path::PathBuf;

/// One live run.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveRun {
    pub id: String,
    pub pid: i32,
    /// The config argument of `runtime run`, made absolute (None if unreadable).
    pub config: Option<PathBuf>,
    /// Seconds since the supervisor started (None if unreadable).
    pub age_s: Option<f64>,
}

/// The supervisor's suffix of its node name.
const SUPERVISOR: &str = "/supervisor";

/// Every run alive on the host, oldest first.
pub fn live_runs() -> Result<Vec<LiveRun>> {
    let found = bounded_listing(node_config(), "listing the iceoryx2 nodes", |config| {
        let mut v = Vec::new();
        Node::<Ipc>::list(config, |n| {
            if let NodeState::Alive(a) = &n {
                if let Some(d) = a.details().as_ref() {
                    let name = d.name().to_string();
                    if let Some(id) = name.strip_suffix(SUPERVISOR) {
                        let pid = a.id().pid::<Ipc>().map(|p| p.value()).unwrap_or(-1);
                        v.push((id.to_string(), pid));
                    }
                }
            }
            CallbackProgression::Continue
        })
        .map_err(|e| anyhow::anyhow!("listing iceoryx2 nodes: {e:?}"))?;
        Ok(v)
    })?;
    let mut runs: Vec<LiveRun> = found
        .into_iter()
        .map(|(id, pid)| LiveRun {
            config: config_of(pid),
            age_s: age_of(pid),
            id,
            pid,
        })
        .collect();
    runs.sort_by(|a, b| {
        b.age_s
            .partial_cmp(&a.age_s)
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    Ok(runs)
}

/// `runtime run CONFIG ...`: CONFIG, against the process's working folder.
fn config_of(pid: i32) -> Option<PathBuf> {
    let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).ok()?;
    let args: Vec<String> = cmd
        .split(|b| *b == 0)
        .map(|a| String::from_utf8_lossy(a).into_owned())
        .collect();
    let run = args.iter().position(|a| a == "run")?;
    // The first argument after `run` that is neither an option nor an option's value.
    let mut it = args[run + 1..].iter();
    let mut config = None;
    while let Some(a) = it.next() {
        if a.starts_with("--") {
            let takes_value = !matches!(a.as_str(), "--quiet" | "--no-plots") && !a.contains('=');
            if takes_value {
                it.next();
            }
        } else if !a.is_empty() {
            config = Some(PathBuf::from(a));
            break;
        }
    }
    let config = config?;
    if config.is_absolute() {
        return Some(config);
    }
    let cwd = std::fs::read_link(format!("/proc/{pid}/cwd")).ok()?;
    Some(cwd.join(config))
}

/// Seconds since process `pid` started (`/proc/<pid>/stat` field 22, in clock ticks
/// since boot, against `/proc/uptime`).
fn age_of(pid: i32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces.
    let after = &stat[stat.rfind(')')? + 2..];
    let start_ticks: f64 = after.split_whitespace().nth(19)?.parse().ok()?;
    let uptime: f64 = std::fs::read_to_string("/proc/uptime")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    Some((uptime - start_ticks / hz).max(0.0))
}

/// `runtime ls`: one line per live run.
pub fn run() -> Result<()> {
    let runs = live_runs()?;
    if runs.is_empty() {
        println!("no live run on this host");
        return Ok(());
    }
    println!("{:<28} {:>8} {:>9}  config", "run id", "pid", "age");
    for r in &runs {
        println!(
            "{:<28} {:>8} {:>9}  {}",
            r.id,
            r.pid,
            r.age_s.map_or("?".into(), |a| format!("{a:.1} s")),
            r.config
                .as_ref()
                .map_or("?".into(), |c| c.display().to_string())
        );
    }
    Ok(())
}
