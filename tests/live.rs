//! The live runtime with real processes and real shared memory: the supervisor
//! (`runtime run`) starting the three stage binaries, compared with `lab sim`, under
//! faults (SIGKILL, SIGSTOP/SIGCONT, a NaN-emitting controller, Ctrl-C), and with bad
//! input. Every test has its own run folder and its own iceoryx2 run id (the supervisor
//! makes a fresh one), so the tests run in parallel.
//!
//! The binaries come from [`system_tests::bin_dir`]: fresh, and built in one cargo
//! invocation, so the stage binaries and `lab` share one feature resolution (two
//! separately built sets can differ by ~1e-10 in the QP solver's numerics, which the
//! equality test would see).
//!
//! No test asserts wall-clock timing: deadline misses happen on this machine (its host
//! pauses the VM); the realtime equality test compares the rows before the first miss.
//! Each run has a watchdog that kills it (and fails the test) after 120 s.

use asmc_cbf::log::read_csv;
use asmc_cbf::msg::now_ns;
use runtime::services::{leftovers, RunId};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};
use system_tests::{assert_holds_then_brakes, live_rows, signal, Run, WATCHDOG};

fn runtime_exe() -> PathBuf {
    system_tests::bin("runtime")
}

fn bin_dir() -> PathBuf {
    system_tests::bin_dir().to_path_buf()
}

fn repo() -> PathBuf {
    system_tests::repo()
}

fn ellipse() -> PathBuf {
    repo().join("configs/ellipse.toml")
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("live-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn start(out: &Path, args: &[&str], env: &[(&str, &str)]) -> Run {
    Run::start(out, args, env)
}

fn report(dir: &Path) -> serde_json::Map<String, Value> {
    runtime::report::read_report_json(&dir.join("report.json")).unwrap()
}

fn assert_no_leftovers(dir: &Path) {
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    let r = report(dir);
    let run = RunId::parse(r["live.run_id"].as_str().unwrap()).unwrap();
    assert_eq!(r["live.leftover_resources"], serde_json::json!([]));
    assert_eq!(
        leftovers(&run).unwrap(),
        Vec::<String>::new(),
        "iceoryx2 resources of run {run} left behind"
    );
}

/// Seqs are 0, 1, 2, ... with nothing lost.
fn assert_one_row_per_period(dir: &Path) {
    let rows = live_rows(dir);
    for (i, (seq, _, _)) in rows.iter().enumerate() {
        assert_eq!(*seq, i as u64, "row {i} has seq {seq}");
    }
    let log = read_csv(dir.join("log.csv")).unwrap();
    assert_eq!(log.len(), rows.len());
    for (i, r) in log.iter().enumerate() {
        assert_eq!(r.seq, i as u64);
    }
    assert_eq!(report(dir)["live.lost_rows"], serde_json::json!(0));
}

/// Start the ellipse in realtime for `duration` s (plus `extra` arguments) into
/// `d/live` and wait until every port is connected.
fn realtime_ellipse(d: &Path, duration: &str, extra: &[&str]) -> Run {
    let e = ellipse();
    let mut args = vec![
        e.to_str().unwrap(),
        "--clock",
        "realtime",
        "--duration",
        duration,
    ];
    args.extend_from_slice(extra);
    let mut run = start(&d.join("live"), &args, &[]);
    run.wait_for("all ports connected");
    run
}

/// The checks every live run ends with (one row per period, nothing left in shared
/// memory), then remove the scratch folder `d`.
fn assert_clean_end(d: &Path) {
    let dir = d.join("live");
    assert_one_row_per_period(&dir);
    assert_no_leftovers(&dir);
    let _ = std::fs::remove_dir_all(d);
}

fn lab_sim(config: &Path, out: &Path) {
    let st = Command::new(bin_dir().join("lab"))
        .arg("sim")
        .arg(config)
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success(), "lab sim failed");
}

/// Compare two log.csv files field by field (numbers within `tol`), first `n` rows.
fn assert_logs_equal(a: &Path, b: &Path, n: usize, tol: f64) {
    let ta = std::fs::read_to_string(a).unwrap();
    let tb = std::fs::read_to_string(b).unwrap();
    let la: Vec<&str> = ta.lines().collect();
    let lb: Vec<&str> = tb.lines().collect();
    assert_eq!(la[0], lb[0], "different columns");
    let cols: Vec<&str> = la[0].split(',').collect();
    assert!(la.len() > n && lb.len() > n, "fewer than {n} rows");
    let mut worst = 0.0f64;
    for i in 1..=n {
        for (j, (x, y)) in la[i].split(',').zip(lb[i].split(',')).enumerate() {
            match (x.parse::<f64>(), y.parse::<f64>()) {
                (Ok(p), Ok(q)) => {
                    let d = (p - q).abs();
                    worst = worst.max(d);
                    assert!(
                        d <= tol,
                        "row {} column {}: {p} vs {q} (|d| = {d:e})",
                        i - 1,
                        cols[j]
                    );
                }
                _ => assert_eq!(x, y, "row {} column {}", i - 1, cols[j]),
            }
        }
    }
    eprintln!("{n} rows equal, largest difference {worst:e}");
}

#[test]
fn lockstep_live_run_equals_lab_sim() {
    let d = scratch("lockstep");
    let (st, out) = lockstep_to_end(&d.join("live"), &[]);
    assert_eq!(st.code(), Some(0), "{out}");
    lab_sim(&ellipse(), &d.join("lab"));
    assert_logs_equal(&d.join("lab/log.csv"), &d.join("live/log.csv"), 750, 1e-9);
    assert_one_row_per_period(&d.join("live"));
    assert_no_leftovers(&d.join("live"));
    let r = report(&d.join("live"));
    assert_eq!(r["live.outcome"], "completed");
    assert_eq!(r["faults.total"], 0);
    // What the terminal showed is kept in the folder.
    let summary = std::fs::read_to_string(d.join("live/summary.txt")).unwrap();
    for needle in [
        "RMSE",
        "end to end (State -> Safe)",
        "deadline misses",
        "run completed: 750 periods",
    ] {
        assert!(summary.contains(needle), "{needle}: {summary}");
    }
    for k in [
        "latency.e2e.p50",
        "latency.e2e.p99_9",
        "latency.cbf_to_plant.max",
    ] {
        assert!(r[k].as_u64().unwrap() > 0, "{k}");
    }
    assert!(d.join("live/latency/latency.e2e.hdr").is_file());
    // Both executors write run.mcap: every channel, one message per period.
    system_tests::assert_run_mcap(&d.join("live"), true);
    system_tests::assert_run_mcap(&d.join("lab"), false);
    let _ = std::fs::remove_dir_all(&d);
}

/// `tests/data/<file>` run lockstep live equals `lab sim` of it, period for period, and
/// the part of the tracked reference its line `on` switches on acted: with `on` turned
/// off the same run tracks another reference.
fn lockstep_equals_lab_sim_and_acts(name: &str, file: &str, on: &str) {
    let d = scratch(name);
    let cfg = repo().join("tests/data").join(file);
    let args = [
        cfg.to_str().unwrap(),
        "--clock",
        "lockstep",
        "--rate-hz",
        "0",
    ];
    let (st, out) = run_to_end(&args, &d.join("live"));
    assert_eq!(st.code(), Some(0), "{out}");
    lab_sim(&cfg, &d.join("lab"));
    assert_logs_equal(&d.join("lab/log.csv"), &d.join("live/log.csv"), 600, 1e-9);
    let off = d.join("off.toml");
    let text = std::fs::read_to_string(&cfg).unwrap();
    assert!(text.contains(on), "{file} has no line {on}");
    std::fs::write(&off, text.replace(on, &on.replace("true", "false"))).unwrap();
    lab_sim(&off, &d.join("lab-off"));
    let (a, b) = (
        std::fs::read_to_string(d.join("lab/log.csv")).unwrap(),
        std::fs::read_to_string(d.join("lab-off/log.csv")).unwrap(),
    );
    assert_ne!(a, b, "{on}: it never acted");
    assert_clean_end(&d);
}

#[test]
fn a_governed_lockstep_live_run_equals_lab_sim() {
    // tests/data/late-579.toml: the filter brakes the robot at a circle and the
    // reference governor (asmc-cbf `govern`, on in that file) slows the tracked clock
    // until it is back; controller-proc runs the same governor on the same measured
    // poses.
    lockstep_equals_lab_sim_and_acts("governed", "late-579.toml", "govern = true");
}

#[test]
fn a_replanning_lockstep_live_run_equals_lab_sim() {
    // tests/data/late-216.toml: the robot leaves its passage and the governor replans
    // from where it is (asmc-cbf `govern`, `cbf.shaping.replan`, on in that file), in
    // controller-proc as in the lab loop, on the same measured poses.
    lockstep_equals_lab_sim_and_acts("replanned", "late-216.toml", "replan = true");
}

#[test]
fn realtime_live_run_equals_lab_sim_until_the_first_miss() {
    let d = scratch("realtime");
    // One config for both executors, with the run's length in the file (the preview
    // shaping no longer depends on it, asmc-cbf `shaping::Shaped::build`).
    let cfg = d.join("ellipse-4s.toml");
    let text = std::fs::read_to_string(ellipse()).unwrap();
    assert!(
        text.contains("duration_s = 15.0"),
        "configs/ellipse.toml runs 15 s"
    );
    std::fs::write(
        &cfg,
        text.replacen("duration_s = 15.0", "duration_s = 4.0", 1),
    )
    .unwrap();
    let run = start(
        &d.join("live"),
        &[cfg.to_str().unwrap(), "--clock", "realtime"],
        &[],
    );
    let (st, out) = run.finish();
    // Misses are not fatal: the run completes, or is "degraded" (exit 3) when the VM's
    // stalls made the failsafe cover more than 1 % of the periods.
    assert!(matches!(st.code(), Some(0) | Some(3)), "{out}");
    lab_sim(&cfg, &d.join("lab"));
    let rows = live_rows(&d.join("live"));
    assert_eq!(rows.len(), 201, "200 periods and the stop row");
    assert_eq!(rows[200].2, "stop");
    let clean = rows[..200]
        .iter()
        .position(|(_, fault, _)| fault != "none")
        .unwrap_or(200);
    eprintln!("{clean} of {} periods before the first fault", rows.len());
    if clean > 0 {
        assert_logs_equal(&d.join("lab/log.csv"), &d.join("live/log.csv"), clean, 1e-9);
    }
    assert_one_row_per_period(&d.join("live"));
    assert_no_leftovers(&d.join("live"));
    let _ = std::fs::remove_dir_all(&d);
}

fn sigkill_fails_the_run(stage: &str) {
    let d = scratch(&format!("kill-{stage}"));
    let run = realtime_ellipse(&d, "10", &[]);
    std::thread::sleep(Duration::from_millis(1500));
    let killed_ns = now_ns();
    signal(run.stage_pid(stage), libc::SIGKILL);
    let (st, out) = run.finish();
    assert_eq!(st.code(), Some(2), "a dead stage fails the run: {out}");
    assert!(out.contains(stage) && out.contains("signal 9"), "{out}");
    let dir = d.join("live");
    let r = report(&dir);
    assert_eq!(r["live.outcome"], "stage_failed");
    assert_eq!(r["live.failed_stage"], stage);
    let summary = std::fs::read_to_string(dir.join("summary.txt")).unwrap();
    assert!(
        summary.contains(&format!("run FAILED: stage {stage} died")),
        "{summary}"
    );
    let detected = r["live.failure_detected_ns"].as_u64().unwrap();
    eprintln!(
        "supervisor noticed the SIGKILL after {:.1} ms",
        (detected.saturating_sub(killed_ns)) as f64 / 1e6
    );
    // The failsafe engaged at the first period without a command, held the last good
    // command for failsafe_hold_periods (3) and then braked; no period was skipped.
    assert_holds_then_brakes(&live_rows(&dir));
    let log = read_csv(dir.join("log.csv")).unwrap();
    let last = log.last().unwrap();
    assert_eq!(
        last.u_applied,
        asmc_cbf::Command::ZERO,
        "ends commanded to a stop"
    );
    assert_clean_end(&d);
}

#[test]
fn sigkill_of_the_controller_engages_the_failsafe_and_fails_the_run() {
    sigkill_fails_the_run("controller-proc");
}

#[test]
fn sigkill_of_the_cbf_filter_engages_the_failsafe_and_fails_the_run() {
    sigkill_fails_the_run("cbf-proc");
}

#[test]
fn sigstop_of_a_stage_counts_misses_and_the_run_recovers_after_sigcont() {
    let d = scratch("sigstop");
    let run = realtime_ellipse(&d, "6", &[]);
    std::thread::sleep(Duration::from_millis(1500));
    let pid = run.stage_pid("cbf-proc");
    signal(pid, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(400));
    signal(pid, libc::SIGCONT);
    let (st, out) = run.finish();
    // The run recovers and completes; 0.4 s of 6 s under the failsafe is more than
    // live.degraded_fraction (1 %), so it is "degraded".
    assert_eq!(st.code(), Some(3), "{out}");
    let dir = d.join("live");
    let r = report(&dir);
    assert_eq!(r["live.outcome"], "degraded");
    assert!(r["deadline_misses"].as_u64().unwrap() >= 1, "{r:?}");
    let rows = live_rows(&dir);
    let first_bad = rows.iter().position(|(_, f, _)| f != "none").unwrap();
    assert_eq!(rows[first_bad].2, "hold", "failsafe engaged");
    assert!(
        rows[first_bad..].iter().any(|(_, _, c)| c == "fresh"),
        "fresh commands again after SIGCONT"
    );
    assert_clean_end(&d);
}

#[test]
fn restart_policy_respawns_a_killed_controller_and_the_run_completes() {
    let d = scratch("restart");
    let run = realtime_ellipse(&d, "6", &["--on-stage-failure", "restart"]);
    std::thread::sleep(Duration::from_millis(1500));
    signal(run.stage_pid("controller-proc"), libc::SIGKILL);
    let (st, out) = run.finish();
    assert!(out.contains("restarting"), "{out}");
    let dir = d.join("live");
    let r = report(&dir);
    assert_eq!(r["live.restarts.controller"], 1);
    // Completed, or "degraded" (exit 3) when the failsafe covered more than 1 % of the
    // periods while the controller was respawned.
    match st.code() {
        Some(0) => assert_eq!(r["live.outcome"], "completed"),
        Some(3) => assert_eq!(r["live.outcome"], "degraded"),
        c => panic!("exit {c:?}: {out}"),
    }
    let rows = live_rows(&dir);
    // The respawn can beat the next deadline (then no period misses at all); when it
    // does not, the failsafe covers the gap and fresh commands follow.
    if let Some(first_bad) = rows
        .iter()
        .position(|(_, _, c)| c == "hold" || c == "brake")
    {
        assert!(
            rows[first_bad..].iter().any(|(_, _, c)| c == "fresh"),
            "the respawned controller drives the plant again"
        );
    }
    assert_eq!(rows.len(), 301, "300 periods and the stop row");
    // The respawned controller resumes with the gains learnt so far (from 0 it would
    // fall to 0): those of the last period logged before the death (the fault matrix,
    // tests/faults.rs, checks that exactly), so rho1 never falls.
    let log = std::fs::read_to_string(dir.join("log.csv")).unwrap();
    let header: Vec<&str> = log.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|&h| h == "rho1").unwrap();
    let rho1: Vec<f64> = log
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
        .collect();
    assert!(rho1[rho1.len() - 1] > 0.0);
    for w in rho1.windows(2) {
        assert!(w[1] >= 0.9 * w[0], "rho1 fell from {} to {}", w[0], w[1]);
    }
    let second = std::fs::read_to_string(dir.join("controller-proc.1.log")).unwrap();
    assert!(second.contains("starting with gains"), "{second}");
    assert_clean_end(&d);
}

#[test]
fn nan_from_the_controller_is_rejected_counted_and_safe() {
    let d = scratch("nan");
    let run = start(
        &d.join("live"),
        &[
            ellipse().to_str().unwrap(),
            "--clock",
            "lockstep",
            "--rate-hz",
            "0",
        ],
        &[(runtime::live::stage::INJECT_NAN_ENV, "100..110")],
    );
    let (st, out) = run.finish();
    // Rejected commands are counted, not fatal; but 10 failsafe periods of 750 are more
    // than live.degraded_fraction (1 %), so the run is "degraded".
    assert_eq!(st.code(), Some(3), "{out}");
    let dir = d.join("live");
    let r = report(&dir);
    assert_eq!(r["live.outcome"], "degraded");
    assert_eq!(r["faults.non_finite"], 10);
    assert_eq!(r["faults.total"], 10);
    assert_eq!(r["collision"], false);
    let rows = live_rows(&dir);
    let cmds: Vec<&str> = rows[100..110].iter().map(|r| r.2.as_str()).collect();
    assert_eq!(
        cmds,
        ["hold", "hold", "hold", "brake", "brake", "brake", "brake", "brake", "brake", "brake"]
    );
    assert!(rows[..100].iter().all(|r| r.1 == "none"));
    assert_eq!(rows[110].2, "fresh");
    let log = read_csv(dir.join("log.csv")).unwrap();
    for row in &log {
        assert!(row.u_applied.is_finite() && row.u_safe.is_finite() && row.u_nom.is_finite());
    }
    assert_clean_end(&d);
}

#[test]
fn a_hung_stage_in_lockstep_ends_the_run_with_the_robot_stopped() {
    // SIGSTOP keeps the controller alive but silent: without the timeout the lockstep
    // plant would wait for command k for ever.
    let d = scratch("lockstep-hung");
    std::fs::create_dir_all(&d).unwrap();
    let cfg = d.join("ellipse-timeout.toml");
    let text = std::fs::read_to_string(ellipse()).unwrap();
    std::fs::write(&cfg, format!("{text}\n[live]\nlockstep_timeout_s = 1.0\n")).unwrap();
    let mut run = start(
        &d.join("live"),
        &[cfg.to_str().unwrap(), "--clock", "lockstep"],
        &[],
    );
    run.wait_for("all ports connected");
    std::thread::sleep(Duration::from_millis(1000));
    let pid = run.stage_pid("controller-proc");
    signal(pid, libc::SIGSTOP);
    let seen = run.wait_for("did not answer");
    signal(pid, libc::SIGCONT);
    assert!(seen.contains("controller-proc did not answer"), "{seen}");
    let (st, out) = run.finish();
    assert_eq!(st.code(), Some(2), "{seen}\n{out}");
    let dir = d.join("live");
    let r = report(&dir);
    assert_eq!(r["live.outcome"], "stage_failed");
    assert_eq!(
        r["live.failed_stage"], "controller-proc",
        "the stage that hung"
    );
    let plant_log = std::fs::read_to_string(dir.join("plant-proc.log")).unwrap();
    assert!(
        plant_log.contains("robot commanded to stop (v = 0 m/s, w = 0 rad/s)"),
        "{plant_log}"
    );
    assert_clean_end(&d);
}

#[test]
fn ctrl_c_stops_every_stage_and_keeps_every_row() {
    let d = scratch("ctrlc");
    let mut run = start(
        &d.join("live"),
        &[ellipse().to_str().unwrap(), "--clock", "lockstep"],
        &[],
    );
    run.wait_for("all ports connected");
    std::thread::sleep(Duration::from_millis(1000));
    signal(run.child.id() as i32, libc::SIGINT);
    let (st, out) = run.finish();
    assert_eq!(st.code(), Some(130), "{out}");
    let dir = d.join("live");
    assert_eq!(report(&dir)["live.outcome"], "interrupted");
    assert!(!live_rows(&dir).is_empty());
    assert_clean_end(&d);
}

fn run_to_end(args: &[&str], out: &Path) -> (ExitStatus, String) {
    start(out, args, &[]).finish()
}

/// A lock-step run of the ellipse as fast as the stages go (`--clock lockstep
/// --rate-hz 0`), with `extra` arguments, to its end.
fn lockstep_to_end(out: &Path, extra: &[&str]) -> (ExitStatus, String) {
    let cfg = ellipse();
    let mut args = vec![
        cfg.to_str().unwrap(),
        "--clock",
        "lockstep",
        "--rate-hz",
        "0",
    ];
    args.extend_from_slice(extra);
    run_to_end(&args, out)
}

#[test]
fn an_invalid_config_is_refused_before_anything_starts() {
    let d = scratch("badcfg");
    let text = std::fs::read_to_string(ellipse())
        .unwrap()
        .replace("alpha = 10.0", "alpha = nan");
    let cfg = d.join("bad.toml");
    std::fs::write(&cfg, text).unwrap();
    let (st, out) = run_to_end(&[cfg.to_str().unwrap()], &d.join("live"));
    assert_eq!(st.code(), Some(1));
    assert!(out.contains("cbf.alpha") && out.contains("NaN"), "{out}");
    assert!(
        !d.join("live/plant-proc.log").exists(),
        "no stage was started"
    );
    let (st, out) = run_to_end(
        &[ellipse().to_str().unwrap(), "--rate-hz", "0"],
        &d.join("live2"),
    );
    assert_eq!(st.code(), Some(1));
    assert!(out.contains("--clock lockstep"), "{out}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn missing_stage_binaries_are_named_with_how_to_build_them() {
    let d = scratch("nobins");
    let empty = d.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let st = Command::new(runtime_exe())
        .args(["run", ellipse().to_str().unwrap(), "--bin-dir"])
        .arg(&empty)
        .arg("--out")
        .arg(d.join("live"))
        .output()
        .unwrap();
    assert_eq!(st.status.code(), Some(1));
    let err = String::from_utf8_lossy(&st.stderr);
    assert!(
        err.contains("plant-proc") && err.contains("cargo build --release --workspace"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_second_run_into_the_same_folder_is_refused_and_a_parallel_one_works() {
    let d = scratch("parallel");
    let mut first = start(
        &d.join("live"),
        &[
            ellipse().to_str().unwrap(),
            "--clock",
            "lockstep",
            "--duration",
            "3",
        ],
        &[],
    );
    first.wait_for("all ports connected");
    let (st, out) = run_to_end(
        &[ellipse().to_str().unwrap(), "--clock", "lockstep"],
        &d.join("live"),
    );
    assert_eq!(st.code(), Some(1));
    assert!(out.contains("another run (pid"), "{out}");
    // A second run elsewhere, at the same time: its own run id, its own services.
    let (st2, out2) = lockstep_to_end(&d.join("other"), &["--duration", "2"]);
    assert_eq!(st2.code(), Some(0), "{out2}");
    let (st1, out1) = first.finish();
    assert_eq!(st1.code(), Some(0), "{out1}");
    assert_no_leftovers(&d.join("live"));
    assert_no_leftovers(&d.join("other"));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn the_leftovers_of_a_killed_stage_are_cleaned_by_the_next_run() {
    let d = scratch("stale");
    // A "crashed earlier run": a stage process that is SIGKILLed, nobody cleans up.
    let run = RunId::parse(&format!("stale{}", std::process::id())).unwrap();
    let mut orphan = Command::new(bin_dir().join("controller-proc"))
        .arg("--config")
        .arg(ellipse())
        .arg("--run-id")
        .arg(run.as_str())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while leftovers(&run).unwrap().is_empty() {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the stage never came up"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    orphan.kill().unwrap();
    orphan.wait().unwrap();
    // (A supervisor of a test running in parallel may clean it up first: every run
    // removes every dead node it finds.)
    eprintln!("left by the killed stage: {:?}", leftovers(&run).unwrap());
    let (st, out) = lockstep_to_end(&d.join("live"), &["--duration", "1"]);
    assert_eq!(st.code(), Some(0), "{out}");
    assert_eq!(leftovers(&run).unwrap(), Vec::<String>::new());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn bench_measures_floor_bare_ring_and_live_loop_into_bench_json() {
    let d = scratch("bench");
    let mut child = Command::new(runtime_exe())
        .args(["bench", "--duration", "1", "--rate-hz", "50", "--out"])
        .arg(&d)
        .arg("--bin-dir")
        .arg(bin_dir())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > WATCHDOG {
            let _ = child.kill();
            panic!("runtime bench did not finish within {WATCHDOG:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("ratio (c)/(b)"), "{text}");
    // Its own table only: the live run's summary stays in its folder.
    assert!(!text.contains("run completed"), "{text}");
    let b = runtime::report::read_report_json(&d.join("bench.json")).unwrap();
    for part in ["floor.overshoot", "bare.e2e", "live.e2e"] {
        for q in ["p50", "p90", "p99", "p99_9", "max"] {
            assert!(b[&format!("{part}.{q}")].is_u64(), "{part}.{q}");
        }
        // One sample per period, except periods whose reply never came (misses).
        let head = part.split('.').next().unwrap();
        let count = b[&format!("{part}.count")].as_u64().unwrap();
        let misses = b[&format!("{head}.misses")].as_u64().unwrap();
        assert!(
            count <= 50 && count + misses >= 50,
            "{part}: {count} samples, {misses} misses"
        );
    }
    assert_eq!(b["floor.overshoot.count"], 50);
    for m in ["floor.misses", "bare.misses", "live.misses"] {
        assert!(b[m].is_u64(), "{m}");
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// `times` (a client's log times of one topic) is a run of consecutive periods of
/// `rows` (log.csv's t_s): no period missing, none twice.
fn consecutive_periods(times: &[u64], rows: &[u64]) -> bool {
    let Some(first) = times.first() else {
        return false;
    };
    let Some(i) = rows.iter().position(|t| t == first) else {
        return false;
    };
    rows.get(i..i + times.len()) == Some(times)
}

#[test]
fn foxglove_websocket_advertises_every_channel_and_sends_each_period() {
    use runtime::view::{client::Client, topic};
    let d = scratch("foxglove");
    let e = ellipse();
    let args = [
        e.to_str().unwrap(),
        "--clock",
        "realtime",
        "--duration",
        "60",
        "--foxglove=127.0.0.1:0",
    ];
    let mut run = start(&d.join("live"), &args, &[]);
    let said = run.wait_for("foxglove: serving ws://127.0.0.1:");
    let port: u16 = said
        .split("ws://127.0.0.1:")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("no port in: {said}"));
    let addr = std::net::SocketAddr::from(([127, 0, 0, 1], port));
    let mut c = Client::connect(addr, Duration::from_millis(100)).unwrap();
    // At least 100 periods (2 s at 50 Hz) on /tf; the watchdog bounds the wait.
    while c.seen.count(topic::TF) < 100 {
        assert!(run.elapsed() < WATCHDOG, "only {:?}", c.seen.log_ns.keys());
        assert!(c.poll().unwrap(), "the server closed the connection early");
    }
    signal(run.child.id() as i32, libc::SIGINT);
    while c.poll().unwrap() {
        assert!(run.elapsed() < WATCHDOG, "the server never closed");
    }
    let (st, out) = run.finish();
    assert_eq!(st.code(), Some(130), "{out}");
    let dir = d.join("live");
    let rows: Vec<u64> = read_csv(dir.join("log.csv"))
        .unwrap()
        .iter()
        .map(|r| (r.t_s * 1e9).round() as u64)
        .collect();
    let seen = &c.seen;
    for (t, schema) in [
        (topic::TF, "foxglove.FrameTransforms"),
        (topic::SCENE, "foxglove.SceneUpdate"),
        (topic::DRIVEN, "foxglove.SceneUpdate"),
        (topic::ROBOT, "foxglove.PoseInFrame"),
        (topic::LIVE, "asmc_cbf.Live"),
    ] {
        assert_eq!(
            seen.channels.get(t).map(String::as_str),
            Some(schema),
            "{t}"
        );
    }
    let mut per_period = topic::PER_PERIOD.to_vec();
    per_period.push(topic::LIVE);
    for t in per_period {
        let times = seen.log_ns.get(t).map(Vec::as_slice).unwrap_or_default();
        // One message per period for (at least) the 2 s it watched, none lost.
        assert!(times.len() >= 50, "{t}: {} messages", times.len());
        assert!(
            consecutive_periods(times, &rows),
            "{t}: periods missing or repeated"
        );
    }
    // The viewer changed nothing: the folder is a normal live run's, with its run.mcap.
    system_tests::assert_run_mcap(&dir, true);
    assert_clean_end(&d);
}

#[test]
fn a_foxglove_port_in_use_is_refused_before_anything_starts() {
    let d = scratch("foxglove-busy");
    let busy = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = busy.local_addr().unwrap().to_string();
    let (st, out) = run_to_end(
        &[ellipse().to_str().unwrap(), &format!("--foxglove={addr}")],
        &d.join("live"),
    );
    assert_eq!(st.code(), Some(1), "{out}");
    assert!(
        out.contains(&format!("starting the Foxglove WebSocket server on {addr}")),
        "{out}"
    );
    assert!(!out.contains("all ports connected"), "{out}");
    assert!(!d.join("live/log.csv").exists());
    drop(busy);
    let _ = std::fs::remove_dir_all(&d);
}
