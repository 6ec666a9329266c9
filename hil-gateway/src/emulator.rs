//! The emulated board: builds `firmware/` with make and runs a firmware ELF in the
//! simavr harness (`firmware/sim/hilsim.c`) behind its own pseudo-terminal.
//!
//! Each [`Emulator`] has a fresh `/dev/pts/N` (read from the harness's first line), so
//! several run at once. Dropping it stops the harness with SIGTERM (it exits cleanly
//! and removes its link) and reaps it; the harness also dies with its parent.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// What went wrong with the emulator.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    #[error("emulator toolchain missing: {0}")]
    Missing(String),
    #[error("building the firmware (`make -C {dir}`) failed:\n{output}")]
    Build { dir: String, output: String },
    #[error("starting the emulator {path}: {source}")]
    Spawn {
        path: String,
        source: std::io::Error,
    },
    #[error("the emulator did not report its pty within {0:?}: {1}")]
    NoPty(Duration, String),
}

/// `firmware/` of this checkout (overridable with `HIL_FIRMWARE_DIR`).
pub fn firmware_dir() -> PathBuf {
    std::env::var_os("HIL_FIRMWARE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../firmware"))
}

/// Check that avr-gcc, make, a host C compiler and the simavr headers are present.
pub fn toolchain() -> Result<(), EmulatorError> {
    let mut missing = Vec::new();
    for (tool, pkg) in [("avr-gcc", "gcc-avr"), ("make", "make"), ("cc", "gcc")] {
        let found = std::env::var_os("PATH")
            .map(|p| std::env::split_paths(&p).any(|d| d.join(tool).is_file()))
            .unwrap_or(false);
        if !found {
            missing.push(format!("{tool} (package {pkg})"));
        }
    }
    for (file, pkg) in [
        ("/usr/include/simavr/sim_avr.h", "libsimavr-dev"),
        ("/usr/lib/avr/include/avr/io.h", "avr-libc"),
    ] {
        if !Path::new(file).exists() {
            missing.push(format!("{file} (package {pkg})"));
        }
    }
    if missing.is_empty() {
        Ok(())
    } else {
        Err(EmulatorError::Missing(format!(
            "{}; install: apt-get install gcc-avr avr-libc simavr libsimavr-dev libsimavrparts1",
            missing.join(", ")
        )))
    }
}

/// Paths of a built firmware for one baud.
#[derive(Debug, Clone)]
pub struct Built {
    pub firmware_elf: PathBuf,
    pub codec_test_elf: PathBuf,
    pub hilsim: PathBuf,
}

/// `make -C firmware BAUD=baud BUILD=build/<baud>` (a no-op when up to date). Holds a
/// file lock so parallel tests and gateways never run make in the same folder at once.
pub fn build(baud: u32) -> Result<Built, EmulatorError> {
    toolchain()?;
    let dir = firmware_dir();
    let build_dir = dir.join("build").join(baud.to_string());
    std::fs::create_dir_all(&build_dir).map_err(|e| EmulatorError::Build {
        dir: dir.display().to_string(),
        output: format!("creating {}: {e}", build_dir.display()),
    })?;
    let lock = std::fs::File::create(dir.join("build").join(".make.lock")).map_err(|e| {
        EmulatorError::Build {
            dir: dir.display().to_string(),
            output: format!("lock file: {e}"),
        }
    })?;
    // SAFETY: flock(2) on a file descriptor we own for the duration of the call.
    unsafe { libc::flock(std::os::fd::AsRawFd::as_raw_fd(&lock), libc::LOCK_EX) };
    let out = Command::new("make")
        .arg("-s")
        .arg("-C")
        .arg(&dir)
        .arg(format!("BAUD={baud}"))
        .arg(format!("BUILD=build/{baud}"))
        .arg("all")
        .output()
        .map_err(|e| EmulatorError::Build {
            dir: dir.display().to_string(),
            output: e.to_string(),
        })?;
    drop(lock); // closing the file releases the lock
    if !out.status.success() {
        return Err(EmulatorError::Build {
            dir: dir.display().to_string(),
            output: format!(
                "{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            ),
        });
    }
    Ok(Built {
        firmware_elf: build_dir.join("asmc.elf"),
        codec_test_elf: build_dir.join("codec_test.elf"),
        hilsim: build_dir.join("hilsim"),
    })
}

/// A running emulated board.
pub struct Emulator {
    child: Option<Child>,
    pty: PathBuf,
}

impl Emulator {
    /// Start `hilsim ELF` and wait (up to 10 s) for its pty line.
    pub fn start(hilsim: &Path, elf: &Path) -> Result<Self, EmulatorError> {
        Self::start_linked(hilsim, elf, None)
    }

    /// As [`Emulator::start`], and make `link` a symlink to the pty while it runs (a
    /// stable path, as a real board's port; removed when the harness stops).
    pub fn start_linked(
        hilsim: &Path,
        elf: &Path,
        link: Option<&Path>,
    ) -> Result<Self, EmulatorError> {
        Self::spawn(hilsim, elf, link, None)
    }

    /// As [`Emulator::start`], logging every UART byte with its simulated cycle to
    /// `trace` (`u CYCLE BYTE` host -> board as it enters the UART, `d CYCLE BYTE` board
    /// -> host as the firmware sends it).
    pub fn start_traced(hilsim: &Path, elf: &Path, trace: &Path) -> Result<Self, EmulatorError> {
        Self::spawn(hilsim, elf, None, Some(trace))
    }

    fn spawn(
        hilsim: &Path,
        elf: &Path,
        link: Option<&Path>,
        trace: Option<&Path>,
    ) -> Result<Self, EmulatorError> {
        let mut cmd = Command::new(hilsim);
        cmd.arg("--die-with-parent");
        if let Some(l) = link {
            cmd.arg("--link").arg(l);
        }
        if let Some(t) = trace {
            cmd.arg("--trace").arg(t);
        }
        let mut child = cmd
            .arg(elf)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|source| EmulatorError::Spawn {
                path: hilsim.display().to_string(),
                source,
            })?;
        let stdout = child.stdout.take();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let Some(stdout) = stdout else { return };
            // simavr itself prints lines such as "Loaded 7766 .text"; pass them all
            // and drain until the harness exits.
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        let wait = Duration::from_secs(10);
        let deadline = Instant::now() + wait;
        let mut em = Emulator {
            child: Some(child),
            pty: PathBuf::new(),
        };
        loop {
            match rx.recv_timeout(Duration::from_millis(50)) {
                Ok(line) => {
                    if let Some(p) = line.strip_prefix("hilsim: pty ") {
                        em.pty = PathBuf::from(p.trim());
                        return Ok(em);
                    }
                }
                Err(mpsc::RecvTimeoutError::Timeout) if Instant::now() < deadline => {
                    if let Some(Ok(Some(st))) = em.child.as_mut().map(|c| c.try_wait()) {
                        return Err(EmulatorError::NoPty(
                            wait,
                            format!("harness exited with {st}"),
                        ));
                    }
                }
                Err(_) => return Err(EmulatorError::NoPty(wait, "no output".into())),
            }
        }
    }

    /// The board's serial port (a pty path).
    pub fn pty(&self) -> &Path {
        &self.pty
    }

    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(|c| c.id())
    }

    /// Stop cleanly (SIGTERM, then SIGKILL after 2 s) and reap; returns whether the
    /// harness exited with status 0.
    pub fn stop(&mut self) -> bool {
        let Some(mut child) = self.child.take() else {
            return true;
        };
        // SAFETY: kill(2) on our own child's pid, which has not been reaped yet.
        unsafe {
            libc::kill(child.id() as libc::pid_t, libc::SIGTERM);
        }
        let deadline = Instant::now() + Duration::from_secs(2);
        loop {
            match child.try_wait() {
                Ok(Some(st)) => return st.success(),
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(5))
                }
                _ => {
                    let _ = child.kill();
                    let _ = child.wait();
                    return false;
                }
            }
        }
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        self.stop();
    }
}
