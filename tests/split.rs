//! Split runs (issue 13): the controller (or the cbf filter) in a second iceoryx2
//! domain, joined to the ring only by two `zenoh-bridge` peers over 127.0.0.1. Real
//! processes, real shared memory, real Zenoh sessions over loopback TCP/TLS:
//!
//! - a lockstep split run (controller or cbf) writes the same `log.csv` as `lab sim`,
//!   bit for bit;
//! - a realtime split run reports the bridge hop, and the remote stage is not in the
//!   host's domain (the host's State service has the bridge as its only subscriber);
//! - killing the remote side, or blocking the link (a relay that stops forwarding):
//!   the plant's failsafe holds, then brakes, the run reports the link loss; with
//!   `restart` the link comes back and the remote stage drives the plant again;
//! - a remote stage on "another host" (`runtime stage`, started by the test)
//!   reconnects on its own after the host's bridge is restarted, ends when the host
//!   ends the run, and ends with a clear error when it cannot reconnect;
//! - bad input: an unreachable endpoint, a version-mismatched peer, a remote built from
//!   another config, a peer without the right certificate: each a clear error, the
//!   process ends (never a hang).
//!
//! No wall-clock bound is asserted (the VM stalls); every run has a 120 s watchdog.

use runtime::services::RunId;
use serde_json::Value;
use std::io::{Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use system_tests::{
    assert_holds_then_brakes, bin, bin_dir, child_pid, config, live_rows, scratch, signal, Run,
    WATCHDOG,
};

/// `runtime run CONFIG ARGS` (into `out`), the shared system-test run.
fn start(out: &Path, args: &[&str]) -> Run {
    Run::start(out, args, &[])
}

fn report(dir: &Path) -> serde_json::Map<String, Value> {
    runtime::report::read_report_json(&dir.join("report.json")).unwrap()
}

fn run_id(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("run-id.txt")).unwrap()
}

/// A lockstep run with `--split STAGE` writes `lab sim`'s `log.csv`, row for row.
fn lockstep_split_equals_lab_sim(stage: &str, stage_bin: &str) {
    let d = scratch("split", &format!("lockstep-{stage}"));
    let run = start(
        &d.join("live"),
        &[
            config("ellipse.toml").to_str().unwrap(),
            "--clock",
            "lockstep",
            "--rate-hz",
            "0",
            "--split",
            stage,
        ],
    );
    let (st, out) = run.finish();
    assert!(st.success(), "{out}");
    let st = Command::new(bin("lab"))
        .arg("sim")
        .arg(config("ellipse.toml"))
        .arg("--out")
        .arg(d.join("lab"))
        .args(["--no-plots"])
        .status()
        .unwrap();
    assert!(st.success(), "lab sim failed");
    let lab = std::fs::read_to_string(d.join("lab/log.csv")).unwrap();
    let live = std::fs::read_to_string(d.join("live/log.csv")).unwrap();
    let n = lab.lines().count();
    assert!(n > 700, "{n} rows");
    assert_eq!(
        live.lines().count(),
        n + 1,
        "lab sim's rows and the stop row"
    );
    // Every period's row, as text (the log writes every float exactly): equal.
    for (i, (a, b)) in lab.lines().zip(live.lines()).enumerate() {
        assert_eq!(a, b, "row {i} differs");
    }
    let r = report(&d.join("live"));
    assert_eq!(r["live.split"], stage);
    assert_eq!(r["live.outcome"], "completed");
    assert_eq!(r["live.link_losses"], 0);
    // The remote side ran its own bridge and stage from the host's config.
    let remote = d.join("live/remote");
    let cfg = std::fs::read_to_string(remote.join("config.toml")).unwrap();
    assert_eq!(
        cfg,
        std::fs::read_to_string(d.join("live/config.toml")).unwrap()
    );
    assert!(remote.join(format!("{stage_bin}.log")).is_file());
    // ...and not in the host's folder: the host ran no such stage.
    assert!(!d.join(format!("live/{stage_bin}.log")).exists());
}

#[test]
fn a_lockstep_split_run_equals_lab_sim_bit_for_bit() {
    lockstep_split_equals_lab_sim("controller", "controller-proc");
}

#[test]
fn a_lockstep_run_with_the_cbf_filter_split_off_equals_lab_sim_bit_for_bit() {
    lockstep_split_equals_lab_sim("cbf", "cbf-proc");
}

#[test]
fn a_realtime_split_run_reports_the_bridge_hop_and_keeps_the_domains_apart() {
    let d = scratch("split", "realtime");
    let dir = d.join("live");
    let mut run = start(
        &dir,
        &[
            config("ellipse.toml").to_str().unwrap(),
            "--duration",
            "4",
            "--split",
            "controller",
        ],
    );
    run.wait_for("all ports connected");
    // The host's State service: the plant publishes, the host bridge is the only
    // subscriber. The controller-proc of this run subscribes in the other domain.
    let id = RunId::parse(&run_id(&dir)).unwrap();
    let node = runtime::services::node(&id, "test-watch").unwrap();
    let state = runtime::services::state(&node, &id).unwrap();
    assert_eq!(state.counts(), (1, 1), "(publishers, subscribers) of State");
    let remote_pid = child_pid(run.child.id(), "runtime");
    // ...and it runs: a controller-proc under the remote side.
    child_pid(remote_pid as u32, "controller-proc");
    drop(state);
    drop(node);
    let (st, out) = run.finish();
    // Completed, or degraded when the VM stalled the ring for more than 1 %.
    assert!(matches!(st.code(), Some(0) | Some(3)), "{out}");
    let r = report(&dir);
    assert!(r["latency.bridge.count"].as_u64().unwrap() > 100, "{r:?}");
    assert!(r["latency.bridge.p50"].as_u64().unwrap() > 0);
    let summary = std::fs::read_to_string(dir.join("summary.txt")).unwrap();
    assert!(
        summary.contains("hop bridge (Zenoh, both ways)"),
        "{summary}"
    );
    assert!(
        summary.contains("remote-controller > controller-proc"),
        "{summary}"
    );
    assert_eq!(r["live.leftover_resources"], serde_json::json!([]));
}

/// SIGKILL the whole remote side (as if its host died): the `runtime stage` process
/// and the bridge and controller it started.
fn kill_remote_side(sup: &Child) {
    let remote = child_pid(sup.id(), "runtime");
    let bridge = child_pid(remote as u32, "zenoh-bridge");
    let ctrl = child_pid(remote as u32, "controller-proc");
    for p in [remote, bridge, ctrl] {
        signal(p, libc::SIGKILL);
    }
}

/// A 10 s realtime split run (500 periods) with `extra` arguments: the remote side is
/// killed 1 s after the ring is up. Returns the run folder, the status and the output.
fn run_and_kill_the_remote_side(name: &str, extra: &[&str]) -> (PathBuf, ExitStatus, String) {
    let dir = scratch("split", name).join("live");
    let cfg = config("ellipse.toml");
    let mut args = vec![
        cfg.to_str().unwrap(),
        "--duration",
        "10",
        "--split",
        "controller",
    ];
    args.extend_from_slice(extra);
    let mut run = start(&dir, &args);
    run.wait_for("all ports connected");
    std::thread::sleep(Duration::from_millis(1000));
    kill_remote_side(&run.child);
    let (st, out) = run.finish();
    (dir, st, out)
}

/// The failsafe over the gaps in the commands (runs of periods without a fresh one;
/// the stop row that ends every run left out): each holds the last command for
/// `failsafe_hold_periods` (3), then brakes until a fresh command comes. The longest
/// gap is the fault's (a late period on a loaded VM makes a shorter one) and has at
/// least `min_len` periods. Returns the index of the first period after it.
fn assert_failsafe_covers_the_gaps(rows: &[(u64, String, String)], min_len: usize) -> usize {
    let mut longest = (0, 0);
    let mut i = 0;
    while i < rows.len() {
        if rows[i].2 == "fresh" {
            i += 1;
            continue;
        }
        let end = rows[i..]
            .iter()
            .position(|r| r.2 == "fresh")
            .map_or(rows.len(), |n| i + n);
        let gap: Vec<&str> = rows[i..end]
            .iter()
            .map(|r| r.2.as_str())
            .filter(|c| *c != "stop")
            .collect();
        for (k, c) in gap.iter().enumerate() {
            let want = if k < 3 { "hold" } else { "brake" };
            assert_eq!(*c, want, "period {k} of the gap at row {i}: {gap:?}");
        }
        if gap.len() > longest.1 {
            longest = (end, gap.len());
        }
        i = end;
    }
    assert!(
        longest.1 >= min_len,
        "the longest gap without a fresh command has {} periods, expected >= {min_len}",
        longest.1
    );
    longest.0
}

#[test]
fn killing_the_remote_side_brakes_and_reports_the_link_loss() {
    let (dir, st, out) = run_and_kill_the_remote_side("kill", &[]);
    assert_eq!(st.code(), Some(2), "the lost stage fails the run: {out}");
    assert!(out.contains("link lost"), "{out}");
    let r = report(&dir);
    assert_eq!(r["live.outcome"], "stage_failed");
    assert_eq!(r["live.failed_stage"], "remote-controller");
    assert_eq!(r["live.link_losses"], 1);
    let summary = std::fs::read_to_string(dir.join("summary.txt")).unwrap();
    assert!(
        summary.contains("link to the remote controller lost 1 time"),
        "{summary}"
    );
    // The failsafe: hold for failsafe_hold_periods (3), then brake; no period skipped.
    assert_holds_then_brakes(&live_rows(&dir));
    let log = asmc_cbf::log::read_csv(dir.join("log.csv")).unwrap();
    assert_eq!(log.last().unwrap().u_applied, asmc_cbf::Command::ZERO);
}

#[test]
fn with_restart_the_remote_side_reconnects_and_drives_the_plant_again() {
    let (dir, st, out) =
        run_and_kill_the_remote_side("restart", &["--on-stage-failure", "restart"]);
    assert!(matches!(st.code(), Some(0) | Some(3)), "{out}");
    let r = report(&dir);
    assert_eq!(r["live.link_losses"], 1, "{out}");
    assert_eq!(r["live.restarts.remote-controller"], 1);
    assert_eq!(r["live.restarts.zenoh-bridge"], 1);
    let rows = live_rows(&dir);
    // The gap lasts as long as the restart and the reconnect take (wall time): any
    // length, covered by the failsafe (the kill test above sees the brake itself).
    let after = assert_failsafe_covers_the_gaps(&rows, 1);
    assert!(
        rows[after..].iter().any(|r| r.2 == "fresh"),
        "the reconnected controller drives the plant again"
    );
    assert_eq!(rows.len(), 501, "500 periods and the stop row");
    // The restarted remote controller resumed from the logged gains.
    let second = std::fs::read_to_string(dir.join("remote/controller-proc.1.log")).unwrap();
    assert!(second.contains("starting with gains"), "{second}");
}

/// A TCP relay on 127.0.0.1 between a remote side and the host's bridge, that the
/// test can block: it models a firewall that starts dropping the link's traffic while
/// both hosts keep running. Blocked, it forwards no byte in either direction on the
/// open connections (their sockets stay open; what the peers send waits in the
/// kernel's buffers) and accepts no new connection (connection attempts wait in the
/// listen backlog, unanswered). Unblocked, it forwards again.
struct Relay {
    port: u16,
    blocked: Arc<AtomicBool>,
    closed: Arc<AtomicBool>,
}

impl Relay {
    fn start(upstream: std::net::SocketAddr) -> Relay {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        listener.set_nonblocking(true).unwrap();
        let port = listener.local_addr().unwrap().port();
        let blocked = Arc::new(AtomicBool::new(false));
        let closed = Arc::new(AtomicBool::new(false));
        let (b, c) = (blocked.clone(), closed.clone());
        std::thread::spawn(move || {
            while !c.load(Ordering::SeqCst) {
                if b.load(Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_millis(2));
                    continue;
                }
                let Ok((down, _)) = listener.accept() else {
                    std::thread::sleep(Duration::from_millis(2));
                    continue;
                };
                down.set_nonblocking(false).unwrap();
                let Ok(up) = TcpStream::connect(upstream) else {
                    continue; // the host is not listening: the peer sees its link end
                };
                // As Zenoh's own sockets: without it Nagle's algorithm held some small
                // messages for a period or more (the answers came a period late).
                for s in [&down, &up] {
                    s.set_nodelay(true).unwrap();
                }
                for (from, to) in [
                    (down.try_clone().unwrap(), up.try_clone().unwrap()),
                    (up, down),
                ] {
                    let (b, c) = (b.clone(), c.clone());
                    std::thread::spawn(move || pump(from, to, &b, &c));
                }
            }
        });
        Relay {
            port,
            blocked,
            closed,
        }
    }

    fn endpoint(&self) -> String {
        format!("tcp/127.0.0.1:{}", self.port)
    }

    fn block(&self, on: bool) {
        self.blocked.store(on, Ordering::SeqCst);
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.closed.store(true, Ordering::SeqCst);
    }
}

/// Copy `from` to `to` until either ends; nothing moves while `blocked`.
fn pump(mut from: TcpStream, mut to: TcpStream, blocked: &AtomicBool, closed: &AtomicBool) {
    from.set_read_timeout(Some(Duration::from_millis(5)))
        .unwrap();
    let mut buf = [0u8; 16 * 1024];
    while !closed.load(Ordering::SeqCst) {
        if blocked.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(2));
            continue;
        }
        match from.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                if to.write_all(&buf[..n]).is_err() {
                    break;
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => break,
        }
    }
    let _ = to.shutdown(Shutdown::Both);
    let _ = from.shutdown(Shutdown::Both);
}

/// `runtime stage controller --connect EP --run-id ID` as on another host, started by
/// the test: in an iceoryx2 domain of its own (`<out>/iceoryx2-remote.toml`), so
/// only the Zenoh link joins it to the host's ring. Its stderr goes to
/// `<out>/stage.txt`. Killed when dropped.
struct RemoteStage {
    child: Child,
    stderr: PathBuf,
    started: Instant,
}

impl RemoteStage {
    fn start(endpoint: &str, run_id: &str, out: &Path) -> RemoteStage {
        std::fs::create_dir_all(out).unwrap();
        static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let domain = format!(
            "t{}n{}",
            std::process::id(),
            N.fetch_add(1, Ordering::SeqCst)
        );
        let iox2 = out.join("iceoryx2-remote.toml");
        runtime::services::write_domain_config(&iox2, &domain).unwrap();
        let stderr = out.join("stage.txt");
        let mut cmd = Command::new(bin("runtime"));
        cmd.args([
            "stage",
            "controller",
            "--connect",
            endpoint,
            "--run-id",
            run_id,
        ])
        .args(["--connect-timeout-s", "5", "--bin-dir"])
        .arg(bin_dir())
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&stderr).unwrap())
        .env(runtime::services::IOX2_CONFIG_ENV, &iox2);
        RemoteStage {
            child: cmd.spawn().expect("starting runtime stage"),
            stderr,
            started: Instant::now(),
        }
    }

    fn said(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    /// Wait until its stderr says `needle` (panics after [`WATCHDOG`]).
    fn wait_for(&self, needle: &str) {
        while !self.said().contains(needle) {
            assert!(
                self.started.elapsed() < WATCHDOG,
                "the remote stage never said `{needle}`; it said:\n{}",
                self.said()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Wait for its exit (panics after [`WATCHDOG`]): the status and its stderr.
    fn finish(mut self) -> (ExitStatus, String) {
        loop {
            if let Some(st) = self.child.try_wait().unwrap() {
                return (st, self.said());
            }
            assert!(
                self.started.elapsed() < WATCHDOG,
                "the remote stage did not end; it said:\n{}",
                self.said()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for RemoteStage {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A 10 s realtime run with `--split controller --external-remote --on-stage-failure
/// restart`: the supervisor waits for a remote stage. Returns the run, its folder,
/// the host bridge's endpoint (from the command it prints) and the run id.
fn start_external(name: &str) -> (Run, PathBuf, String, String) {
    let dir = scratch("split", name).join("live");
    let mut run = start(
        &dir,
        &[
            config("ellipse.toml").to_str().unwrap(),
            "--duration",
            "10",
            "--split",
            "controller",
            "--external-remote",
            "--on-stage-failure",
            "restart",
        ],
    );
    let said = run.wait_for("--run-id");
    let command = said
        .lines()
        .find(|l| l.contains("runtime stage controller --connect"))
        .unwrap_or_else(|| panic!("no command for the other side in:\n{said}"));
    let words: Vec<&str> = command.split_whitespace().collect();
    let after = |flag: &str| {
        let i = words.iter().position(|w| *w == flag).unwrap();
        words[i + 1].to_string()
    };
    let (endpoint, id) = (after("--connect"), after("--run-id"));
    assert_eq!(id, run_id(&dir));
    (run, dir, endpoint, id)
}

/// The socket address of a `tcp/127.0.0.1:PORT` endpoint.
fn socket(endpoint: &str) -> std::net::SocketAddr {
    endpoint.strip_prefix("tcp/").unwrap().parse().unwrap()
}

#[test]
fn blocking_the_link_brakes_reports_the_loss_and_with_restart_both_sides_reconnect() {
    let (mut run, dir, endpoint, id) = start_external("block");
    let relay = Relay::start(socket(&endpoint));
    let remote = RemoteStage::start(&relay.endpoint(), &id, &dir.join("../remote"));
    run.wait_for("all ports connected");
    std::thread::sleep(Duration::from_millis(1000));
    // The link goes silent: both bridges' leases run out. The supervisor counts the
    // loss and restarts the host bridge; the remote side starts a new bridge, whose
    // connection waits until the link carries again.
    relay.block(true);
    run.wait_for("link lost");
    run.wait_for("restarting it");
    remote.wait_for("reconnecting to");
    relay.block(false);
    let (st, out) = run.finish();
    assert!(matches!(st.code(), Some(0) | Some(3)), "{out}");
    let r = report(&dir);
    assert_eq!(r["live.link_losses"], 1, "{out}");
    assert_eq!(r["live.restarts.zenoh-bridge"], 1, "{out}");
    let rows = live_rows(&dir);
    let after = assert_failsafe_covers_the_gaps(&rows, 10);
    assert!(
        rows[after..].iter().any(|r| r.2 == "fresh"),
        "the reconnected controller drives the plant again"
    );
    assert_eq!(rows.len(), 501, "500 periods and the stop row");
    // The remote side reconnected on its own, with the same controller process (its
    // gains carried on), and ended when the host ended the run.
    let (st, said) = remote.finish();
    assert_eq!(st.code(), Some(0), "{said}");
    assert!(!dir.join("../remote/controller-proc.1.log").exists());
    let second = std::fs::read_to_string(dir.join("../remote/zenoh-bridge.1.log")).unwrap();
    assert!(second.contains("handshake passed"), "{second}");
    assert!(second.contains("the host ended the run"), "{second}");
}

#[test]
fn a_remote_stage_reconnects_after_the_host_bridge_is_restarted() {
    let (mut run, dir, endpoint, id) = start_external("host-restart");
    let remote = RemoteStage::start(&endpoint, &id, &dir.join("../remote"));
    run.wait_for("all ports connected");
    std::thread::sleep(Duration::from_millis(1000));
    // The robot side's bridge crashes; the supervisor restarts it.
    signal(run.stage_pid("zenoh-bridge"), libc::SIGKILL);
    run.wait_for("restarting it");
    let (st, out) = run.finish();
    assert!(matches!(st.code(), Some(0) | Some(3)), "{out}");
    let r = report(&dir);
    assert_eq!(r["live.restarts.zenoh-bridge"], 1, "{out}");
    let rows = live_rows(&dir);
    // How long the gap lasts is the restart's and the reconnect's wall time (measured
    // 3 periods on one run, more on others): any length, as long as the failsafe
    // covers it (hold, then brake) and fresh commands come back after it.
    let after = assert_failsafe_covers_the_gaps(&rows, 1);
    assert!(
        rows[after..].iter().any(|r| r.2 == "fresh"),
        "the reconnected controller drives the plant again"
    );
    let (st, said) = remote.finish();
    assert_eq!(st.code(), Some(0), "{said}");
    assert!(said.contains("reconnecting to"), "{said}");
}

#[test]
fn a_remote_stage_that_cannot_reconnect_ends_with_a_clear_error() {
    let d = scratch("split", "no-reconnect");
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let cfg = d.join("restart.toml");
    let base = std::fs::read_to_string(config("ellipse.toml")).unwrap();
    std::fs::write(
        &cfg,
        format!("{base}\n[live]\non_stage_failure = \"restart\"\n"),
    )
    .unwrap();
    let h = host(&cfg, "noreconnect", &ep, &d);
    let remote = RemoteStage::start(&ep, "noreconnect", &d.join("remote"));
    let first = d.join("remote/zenoh-bridge.log");
    while !std::fs::read_to_string(&first)
        .unwrap_or_default()
        .contains("forwarding")
    {
        assert!(remote.started.elapsed() < WATCHDOG, "{}", remote.said());
        std::thread::sleep(Duration::from_millis(10));
    }
    // The host goes away for good: the reconnect gives up after its timeout.
    drop(h);
    let (st, said) = remote.finish();
    assert_eq!(st.code(), Some(1), "{said}");
    assert!(said.contains("reconnecting to"), "{said}");
    assert!(
        said.contains(&format!("reconnecting to {ep} failed")),
        "{said}"
    );
    assert!(said.contains("Zenoh session"), "{said}");
}

/// Run `zenoh-bridge ARGS` to its end (watchdog: WATCHDOG).
fn bridge(args: &[&str]) -> Output {
    let mut child = Command::new(bin("zenoh-bridge"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        assert!(t0.elapsed() < WATCHDOG, "zenoh-bridge {args:?} hangs");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A host bridge for run `id` on `endpoint` (it waits for a remote up to the config's
/// connect timeout); killed when dropped.
struct Host(Child);

impl Drop for Host {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn host(cfg: &Path, id: &str, endpoint: &str, dir: &Path) -> Host {
    let log = std::fs::File::create(dir.join("host.log")).unwrap();
    Host(
        Command::new(bin("zenoh-bridge"))
            .args(["--role", "host", "--stage", "controller", "--run-id", id])
            .arg("--config")
            .arg(cfg)
            .args(["--listen", endpoint])
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap(),
    )
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

#[test]
fn an_unreachable_host_is_a_clear_error() {
    let d = scratch("split", "unreachable");
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let o = Command::new(bin("runtime"))
        .args([
            "stage",
            "controller",
            "--connect",
            &ep,
            "--run-id",
            "nobody",
        ])
        .args(["--connect-timeout-s", "2", "--bin-dir"])
        .arg(bin_dir())
        .arg("--out")
        .arg(&d)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let log = std::fs::read_to_string(d.join("zenoh-bridge.log")).unwrap();
    assert!(log.contains(&ep) && log.contains("Zenoh session"), "{log}");
    assert!(stderr(&o).contains("remote bridge"), "{}", stderr(&o));
}

#[test]
fn a_mismatched_version_or_another_config_is_refused_in_the_handshake() {
    let d = scratch("split", "handshake");
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let _h = host(&config("ellipse.toml"), "hs-test", &ep, &d);
    let out = d.join("remote");
    let o = bridge(&[
        "--role",
        "remote",
        "--stage",
        "controller",
        "--run-id",
        "hs-test",
        "--connect",
        &ep,
        "--out",
        out.to_str().unwrap(),
        "--claim-wire-version",
        "9",
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("wire version 9"), "{}", stderr(&o));
    let o = bridge(&[
        "--role",
        "remote",
        "--stage",
        "controller",
        "--run-id",
        "hs-test",
        "--connect",
        &ep,
        "--out",
        out.to_str().unwrap(),
        "--config",
        config("line.toml").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("another config"), "{}", stderr(&o));
    assert!(
        !out.join("config.toml").exists(),
        "nothing passed the handshake"
    );
    let o = bridge(&[
        "--role",
        "remote",
        "--stage",
        "cbf",
        "--run-id",
        "hs-test",
        "--connect",
        &ep,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("expects a remote controller"),
        "{}",
        stderr(&o)
    );
}

/// `openssl` ARGS in `dir`.
fn openssl(dir: &Path, args: &[&str]) {
    let st = Command::new("openssl")
        .args(args)
        .current_dir(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .expect("the TLS test needs the openssl command-line tool");
    assert!(st.success(), "openssl {args:?}");
}

/// A CA `name` and a certificate for 127.0.0.1 signed by it: (ca, cert, key) paths.
fn ca_and_cert(dir: &Path, name: &str) -> (PathBuf, PathBuf, PathBuf) {
    let ca = format!("{name}-ca");
    openssl(
        dir,
        &[
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-days",
            "2",
            "-keyout",
            &format!("{ca}.key"),
            "-out",
            &format!("{ca}.pem"),
            "-subj",
            &format!("/CN={ca}"),
        ],
    );
    std::fs::write(
        dir.join("san.ext"),
        "subjectAltName=IP:127.0.0.1,DNS:localhost\n",
    )
    .unwrap();
    openssl(
        dir,
        &[
            "req",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-keyout",
            &format!("{name}.key"),
            "-out",
            &format!("{name}.csr"),
            "-subj",
            "/CN=127.0.0.1",
        ],
    );
    openssl(
        dir,
        &[
            "x509",
            "-req",
            "-in",
            &format!("{name}.csr"),
            "-CA",
            &format!("{ca}.pem"),
            "-CAkey",
            &format!("{ca}.key"),
            "-CAcreateserial",
            "-days",
            "2",
            "-out",
            &format!("{name}.pem"),
            "-extfile",
            "san.ext",
        ],
    );
    (
        dir.join(format!("{ca}.pem")),
        dir.join(format!("{name}.pem")),
        dir.join(format!("{name}.key")),
    )
}

#[test]
fn tls_lets_in_a_peer_with_the_certificate_and_refuses_one_without() {
    let d = scratch("split", "tls");
    let (ca, cert, key) = ca_and_cert(&d, "good");
    let (_, bad_cert, bad_key) = ca_and_cert(&d, "bad");
    let port = free_port();
    let ep = format!("tls/127.0.0.1:{port}");
    let cfg = d.join("tls.toml");
    let base = std::fs::read_to_string(config("ellipse.toml")).unwrap();
    std::fs::write(
        &cfg,
        format!(
            "{base}\n[bridge]\nlisten = \"{ep}\"\n[bridge.tls]\nroot_ca = \"{}\"\ncert = \"{}\"\nkey = \"{}\"\n",
            ca.display(), cert.display(), key.display()
        ),
    )
    .unwrap();
    let _h = host(&cfg, "tls-test", &ep, &d);
    let remote = |cert: &Path, key: &Path, out: &Path| {
        bridge(&[
            "--role",
            "remote",
            "--stage",
            "controller",
            "--run-id",
            "tls-test",
            "--connect",
            &ep,
            "--out",
            out.to_str().unwrap(),
            "--connect-timeout-s",
            "3",
            "--tls-root-ca",
            ca.to_str().unwrap(),
            "--tls-cert",
            cert.to_str().unwrap(),
            "--tls-key",
            key.to_str().unwrap(),
        ])
    };
    // A certificate another CA signed: refused, nothing passes.
    let o = remote(&bad_cert, &bad_key, &d.join("bad"));
    assert!(!o.status.success());
    assert!(stderr(&o).contains(&ep), "{}", stderr(&o));
    assert!(!d.join("bad/config.toml").exists());
    // Plain TCP to the TLS port: refused too.
    let o = bridge(&[
        "--role",
        "remote",
        "--stage",
        "controller",
        "--run-id",
        "tls-test",
        "--connect",
        &format!("tcp/127.0.0.1:{port}"),
        "--out",
        d.join("plain").to_str().unwrap(),
        "--connect-timeout-s",
        "3",
    ]);
    assert!(!o.status.success());
    assert!(!d.join("plain/config.toml").exists());
    // The right certificate passes the handshake (then waits for its local stage,
    // which this test does not start: it gives up after the timeout).
    let o = remote(&cert, &key, &d.join("good"));
    assert!(d.join("good/config.toml").is_file(), "{}", stderr(&o));
    assert!(stderr(&o).contains("handshake passed"), "{}", stderr(&o));
}

#[test]
fn plain_tcp_on_a_non_local_address_is_refused_unless_insecure() {
    let o = bridge(&[
        "--role",
        "remote",
        "--stage",
        "controller",
        "--run-id",
        "x",
        "--connect",
        "tcp/192.0.2.1:7447",
        "--out",
        "/nonexistent",
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("insecure = true"), "{}", stderr(&o));
}
