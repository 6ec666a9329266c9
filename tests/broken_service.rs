//! A service half-created by a SIGKILLed process must not hang later runs.
//!
//! A process killed between creating a service's dynamic segment and sizing it leaves
//! a 0-byte `/dev/shm/<prefix>*.dynamic` (mode 0200, the "not initialized yet" mark).
//! iceoryx2 0.10's `Service::list` then retries opening it every 1 ms, forever, and
//! the supervisor lists the host's services at the end of every run. The test makes
//! that state for real: a `plant-proc` creates its services and is SIGKILLed, then
//! one of its dynamic segments is truncated to 0 bytes and set to mode 0200 (what the
//! kill leaves when it lands between the two steps). A full live run afterwards must
//! finish, and say which file is broken.
//!
//! Everything runs under a private iceoryx2 prefix and root folder (a
//! `config/iceoryx2.toml` in the processes' working folder, iceoryx2's project-local
//! config), so the broken segment is invisible to any other iceoryx2 user of the host,
//! e.g. tests running beside it.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use system_tests::{bin, scratch, signal};

/// Kill the run when it takes longer than this: it hangs (no time is asserted).
const WATCHDOG: Duration = Duration::from_secs(120);

fn prefixed(prefix: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .map(|e| e.path())
        .collect();
    v.sort();
    v
}

/// Removes every shared-memory file of the private prefix, however the test ends.
struct Cleanup(String);
impl Drop for Cleanup {
    fn drop(&mut self) {
        for f in prefixed(&self.0) {
            let _ = std::fs::remove_file(f);
        }
    }
}

/// Wait for `child` at most [`WATCHDOG`]; kill it and panic when it hangs.
fn wait_or_kill(mut child: std::process::Child, what: &str) -> std::process::Output {
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > WATCHDOG {
            signal(child.id() as i32, libc::SIGKILL);
            let _ = child.wait();
            panic!("{what} hung (killed after {WATCHDOG:?})");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}

fn half_created_service(dir: &Path, prefix: &str) -> PathBuf {
    let mut plant = Command::new(bin("plant-proc"))
        .arg("--config")
        .arg(system_tests::config("ellipse.toml"))
        .args(["--run-id", "halfmade"])
        .current_dir(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Its four ring services (data + event each) exist once their segments do.
    let start = Instant::now();
    while prefixed(prefix)
        .iter()
        .filter(|p| p.to_string_lossy().ends_with(".dynamic"))
        .count()
        < 8
    {
        assert!(
            start.elapsed() < WATCHDOG,
            "plant-proc never created its services: {:?}",
            prefixed(prefix)
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    signal(plant.id() as i32, libc::SIGKILL);
    let _ = plant.wait();
    let seg = prefixed(prefix)
        .into_iter()
        .find(|p| p.to_string_lossy().ends_with(".dynamic"))
        .unwrap();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&seg)
        .unwrap()
        .set_len(0)
        .unwrap();
    std::fs::set_permissions(&seg, std::fs::Permissions::from_mode(0o200)).unwrap();
    seg
}

#[test]
fn a_half_created_service_of_a_killed_process_does_not_hang_a_later_run() {
    let d = scratch("broken-svc", "run");
    let prefix = format!("iox2bs{}_", std::process::id());
    let _cleanup = Cleanup(prefix.clone());
    std::fs::create_dir_all(d.join("config")).unwrap();
    std::fs::write(
        d.join("config/iceoryx2.toml"),
        format!(
            "[global]\nroot-path = \"{}/iox2/\"\nprefix = \"{prefix}\"\n",
            d.display()
        ),
    )
    .unwrap();
    let seg = half_created_service(&d, &prefix);
    let seg_name = seg.display().to_string();

    let run = Command::new(bin("runtime"))
        .arg("run")
        .arg(system_tests::config("ellipse.toml"))
        .args(["--clock", "lockstep", "--duration", "0.5", "--out"])
        .arg(d.join("run"))
        .args(["--quiet", "--no-plots", "--bin-dir"])
        .arg(system_tests::bin_dir())
        .current_dir(&d)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = wait_or_kill(run, "runtime run");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    // The run itself is fine; its check for leftovers names the broken segment.
    assert_eq!(out.status.code(), Some(0), "{text}");
    assert!(text.contains(&seg_name), "{text}");
    assert!(text.contains("half-created"), "{text}");
    let rows = std::fs::read_to_string(d.join("run/log.csv")).unwrap();
    assert_eq!(
        rows.lines().count(),
        1 + 25 + 1,
        "header, 25 periods, the stop row"
    );
    let _ = std::fs::remove_dir_all(&d);
}
