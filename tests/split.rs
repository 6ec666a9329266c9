//! Split runs (issue 13): the controller in a second iceoryx2 domain, joined to the
//! ring only by two `zenoh-bridge` peers over 127.0.0.1. Real processes, real shared
//! memory, real Zenoh sessions over loopback TCP/TLS:
//!
//! - a lockstep split run writes the same `log.csv` as `lab sim`, bit for bit;
//! - a realtime split run reports the bridge hop, and the controller is not in the
//!   host's domain (the host's State service has the bridge as its only subscriber);
//! - killing the remote side: the plant's failsafe holds, then brakes, the run reports
//!   the link loss; with `restart` the remote side comes back and drives the plant;
//! - bad input: an unreachable endpoint, a version-mismatched peer, a remote built from
//!   another config, a peer without the right certificate: each a clear error, the
//!   process ends (never a hang).
//!
//! No wall-clock bound is asserted (the VM stalls); every run has a 120 s watchdog.

use runtime::services::RunId;
use serde_json::Value;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use system_tests::{bin, bin_dir, child_pid, config, scratch, signal};

const WATCHDOG: Duration = Duration::from_secs(120);

/// A supervisor run in the background, its output forwarded to a channel.
struct Run {
    child: Child,
    lines: mpsc::Receiver<String>,
    started: Instant,
}

fn start(out: &Path, args: &[&str]) -> Run {
    let mut child = Command::new(bin("runtime"))
        .arg("run")
        .args(args)
        .arg("--out")
        .arg(out)
        .args(["--quiet", "--no-plots", "--bin-dir"])
        .arg(bin_dir())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting runtime run");
    let (tx, rx) = mpsc::channel();
    let err = child.stderr.take().unwrap();
    let tx2 = tx.clone();
    std::thread::spawn(move || {
        for l in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            let _ = tx2.send(l);
        }
    });
    let so = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for l in std::io::BufReader::new(so).lines().map_while(Result::ok) {
            let _ = tx.send(l);
        }
    });
    Run {
        child,
        lines: rx,
        started: Instant::now(),
    }
}

impl Run {
    fn wait_for(&self, needle: &str) -> String {
        let mut seen = String::new();
        loop {
            let left = WATCHDOG.saturating_sub(self.started.elapsed());
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    seen += &l;
                    seen.push('\n');
                    if l.contains(needle) {
                        return seen;
                    }
                }
                Err(_) => panic!("no `{needle}` from the supervisor; it said:\n{seen}"),
            }
        }
    }

    fn finish(mut self) -> (ExitStatus, String) {
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            if self.started.elapsed() > WATCHDOG {
                let _ = self.child.kill();
                panic!("runtime run did not finish within {WATCHDOG:?}");
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        std::thread::sleep(Duration::from_millis(50));
        let text: Vec<String> = self.lines.try_iter().collect();
        (status, text.join("\n"))
    }
}

fn report(dir: &Path) -> serde_json::Map<String, Value> {
    runtime::report::read_report_json(&dir.join("report.json")).unwrap()
}

/// (seq, fault, command source) of each row of live.csv.
fn live_rows(dir: &Path) -> Vec<(u64, String, String)> {
    let text = std::fs::read_to_string(dir.join("live.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (s, f, c) = (col("seq"), col("fault"), col("command"));
    lines
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (v[s].parse().unwrap(), v[f].to_string(), v[c].to_string())
        })
        .collect()
}

fn run_id(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("run-id.txt")).unwrap()
}

#[test]
fn a_lockstep_split_run_equals_lab_sim_bit_for_bit() {
    let d = scratch("split", "lockstep");
    let run = start(
        &d.join("live"),
        &[
            config("ellipse.toml").to_str().unwrap(),
            "--clock",
            "lockstep",
            "--rate-hz",
            "0",
            "--split",
            "controller",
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
    // Every period's row, as text (the log writes every float exactly): equal.
    for (i, (a, b)) in lab.lines().zip(live.lines()).enumerate() {
        assert_eq!(a, b, "row {i} differs");
    }
    let r = report(&d.join("live"));
    assert_eq!(r["live.split"], "controller");
    assert_eq!(r["live.outcome"], "completed");
    assert_eq!(r["live.link_losses"], 0);
    // The remote side ran its own bridge and controller from the host's config.
    let remote = d.join("live/remote");
    let cfg = std::fs::read_to_string(remote.join("config.toml")).unwrap();
    assert_eq!(
        cfg,
        std::fs::read_to_string(d.join("live/config.toml")).unwrap()
    );
    assert!(remote.join("controller-proc.log").is_file());
}

#[test]
fn a_realtime_split_run_reports_the_bridge_hop_and_keeps_the_domains_apart() {
    let d = scratch("split", "realtime");
    let dir = d.join("live");
    let run = start(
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

#[test]
fn killing_the_remote_side_brakes_and_reports_the_link_loss() {
    let d = scratch("split", "kill");
    let dir = d.join("live");
    let run = start(
        &dir,
        &[
            config("ellipse.toml").to_str().unwrap(),
            "--duration",
            "10",
            "--split",
            "controller",
        ],
    );
    run.wait_for("all ports connected");
    std::thread::sleep(Duration::from_millis(1000));
    kill_remote_side(&run.child);
    let (st, out) = run.finish();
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
    let rows = live_rows(&dir);
    let last_fresh = rows.iter().rposition(|r| r.2 == "fresh").unwrap();
    let after: Vec<&str> = rows[last_fresh + 1..]
        .iter()
        .map(|r| r.2.as_str())
        .collect();
    assert!(after.len() >= 4, "{after:?}");
    assert_eq!(&after[..4], &["hold", "hold", "hold", "brake"], "{after:?}");
    for w in rows.windows(2) {
        assert_eq!(w[1].0, w[0].0 + 1, "every period has its row");
    }
    let log = asmc_cbf::log::read_csv(dir.join("log.csv")).unwrap();
    assert_eq!(log.last().unwrap().u_applied, asmc_cbf::Command::ZERO);
}

#[test]
fn with_restart_the_remote_side_reconnects_and_drives_the_plant_again() {
    let d = scratch("split", "restart");
    let dir = d.join("live");
    let run = start(
        &dir,
        &[
            config("ellipse.toml").to_str().unwrap(),
            "--duration",
            "10",
            "--split",
            "controller",
            "--on-stage-failure",
            "restart",
        ],
    );
    run.wait_for("all ports connected");
    std::thread::sleep(Duration::from_millis(1000));
    kill_remote_side(&run.child);
    let (st, out) = run.finish();
    assert!(matches!(st.code(), Some(0) | Some(3)), "{out}");
    let r = report(&dir);
    assert_eq!(r["live.link_losses"], 1, "{out}");
    assert_eq!(r["live.restarts.remote-controller"], 1);
    assert_eq!(r["live.restarts.zenoh-bridge"], 1);
    let rows = live_rows(&dir);
    let first_bad = rows
        .iter()
        .position(|r| r.2 == "hold" || r.2 == "brake")
        .expect("the failsafe covered the gap");
    assert!(
        rows[first_bad..].iter().any(|r| r.2 == "fresh"),
        "the reconnected controller drives the plant again"
    );
    assert_eq!(rows.len(), 501, "500 periods and the stop row");
    // The restarted remote controller resumed from the logged gains.
    let second = std::fs::read_to_string(dir.join("remote/controller-proc.1.log")).unwrap();
    assert!(second.contains("starting with gains"), "{second}");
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
