//! The stage processes of a live run as the supervisor sees them: spawning (own
//! process group, `PR_SET_PDEATHSIG` = [`super::PARENT_DEATH_SIGNAL`] so that a dead supervisor's
//! stages stop,
//! the plant with its stop row), watching, CPU sampling and stopping.

use crate::services::RunId;
use anyhow::{Context, Result};
use asmc_cbf::msg::now_ns;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};

/// Most restarts of one stage in a run (then its failure ends the run); also the
/// most reconnects of a remote stage (`runtime stage`).
pub(crate) const MAX_RESTARTS: u32 = 5;

/// One running stage process.
pub(crate) struct Stage {
    pub(crate) name: &'static str,
    pub(crate) bin: PathBuf,
    pub(crate) child: Child,
    pub(crate) log: PathBuf,
    pub(crate) spawned_ns: u64,
    /// Last CPU sample: (cpu ns, wall ns since spawn).
    pub(crate) cpu: (u64, u64),
    /// Last CPU sample of the stage's own children (e.g. the gateway's board
    /// emulator): (name, cpu ns), same wall time as `cpu`.
    pub(crate) children_cpu: Vec<(String, u64)>,
    pub(crate) restarts: u32,
    pub(crate) exited: Option<ExitStatus>,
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

pub(crate) fn spawn(
    name: &'static str,
    bin: &Path,
    cfg: &Path,
    run: &RunId,
    dir: &Path,
    n: u32,
    extra: &[String],
) -> Result<Stage> {
    let mut args = vec![
        "--config".to_string(),
        cfg.display().to_string(),
        "--run-id".to_string(),
        run.as_str().to_string(),
    ];
    args.extend_from_slice(extra);
    spawn_with(name, bin, &args, &[], dir, n)
}

/// Spawn `bin args` with `env` added, as a stage (own process group,
/// `PR_SET_PDEATHSIG`, output into `<dir>/<name>[.<n>].log`).
pub(crate) fn spawn_with(
    name: &'static str,
    bin: &Path,
    args: &[String],
    env: &[(String, String)],
    dir: &Path,
    n: u32,
) -> Result<Stage> {
    let log = dir.join(if n == 0 {
        format!("{name}.log")
    } else {
        format!("{name}.{n}.log")
    });
    let out = std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
    let err = out.try_clone().context("duplicating a log handle")?;
    let mut cmd = Command::new(bin);
    cmd.args(args)
        .envs(env.iter().map(|(k, v)| (k.as_str(), v.as_str())))
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .process_group(0);
    let parent = std::process::id() as i32;
    // SAFETY: prctl and getppid are async-signal-safe; nothing else runs between fork
    // and exec.
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, super::PARENT_DEATH_SIGNAL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The supervisor died between fork and prctl: no signal would come.
            if libc::getppid() != parent {
                return Err(std::io::Error::other("the supervisor is gone"));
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
    pub(crate) fn running(&mut self) -> bool {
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

    pub(crate) fn sample_cpu(&mut self) {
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
    pub(crate) fn pct(&self, cpu_ns: u64) -> Option<f64> {
        let wall = self.cpu.1;
        (wall > 0).then(|| cpu_ns as f64 / wall as f64 * 100.0)
    }

    /// `(label, % of one core)` for the stage and each child it started.
    pub(crate) fn cpu_rows(&self) -> Vec<(String, f64)> {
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

    pub(crate) fn signal(&self, sig: i32) {
        if self.exited.is_none() {
            // SAFETY: sending a signal to our own child.
            unsafe { libc::kill(self.child.id() as i32, sig) };
        }
    }

    /// Tail of the stage's own output, for error messages.
    pub(crate) fn log_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
        lines[lines.len().saturating_sub(5)..].join(" | ")
    }

    pub(crate) fn describe_exit(&self) -> String {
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
pub(crate) fn stop_stages(stages: &mut [Stage], grace_ms: u64, mut pump: impl FnMut()) -> bool {
    for st in stages.iter_mut() {
        st.sample_cpu();
        st.signal(libc::SIGTERM);
        // A stopped (SIGSTOP) stage handles its SIGTERM only once it runs again.
        st.signal(libc::SIGCONT);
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
