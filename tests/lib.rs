//! Shared parts of the system tests (`tests/*.rs`): where the repository and the
//! binaries are, and scratch folders.
//!
//! **The binaries.** Every system test runs the workspace's real binaries (`runtime`,
//! `plant-proc`, `controller-proc`, `cbf-proc`, `hil-gateway`, `lab`, `zenoh-bridge`) from the target
//! folder this test executable was built into. [`bin_dir`] is the one way they are found:
//! it checks that each exists and is not older than any source file it was built from
//! (cargo's dep-info file beside it lists them). A missing or stale binary is rebuilt with
//! one `cargo build --workspace --bins` (one invocation, so the stage binaries and `lab`
//! share one feature resolution: the lockstep equality test compares their numerics bit
//! for bit). `cargo test --workspace --release` leaves the binaries in place but writes
//! no `<bin>.d` beside them (only `cargo build` does), so in a fresh target folder the
//! first system test runs that build once. It compiles nothing: `tests/Cargo.toml`
//! names the features the dev-dependencies (proptest, criterion) add to shared crates
//! (bitflags `std`, zerocopy `derive`), so `cargo build --workspace --bins` resolves the
//! same features as `cargo test --workspace` and finds every artifact fresh (without
//! that, it compiled a second variant of 20 crates, 1 min 44 s on 2 cores).
//! `zenoh-bridge` is built apart: the bridge (`bridge/`) is a workspace of its own,
//! which `tests/run` builds before the tests; run alone, a test builds it here into the
//! same target folder when it is missing or stale (and only it).

/// The emulated board for the HIL tests (the same file hil-gateway's own tests use).
#[path = "../hil-gateway/tests/support/mod.rs"]
pub mod support;

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::sync::OnceLock;
use std::time::{Duration, Instant, SystemTime};

/// The binaries the system tests start.
pub const BINARIES: [&str; 7] = [
    "runtime",
    "plant-proc",
    "controller-proc",
    "cbf-proc",
    "hil-gateway",
    "lab",
    "zenoh-bridge",
];

/// The repository's root folder.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// A shipped config, `configs/NAME`.
pub fn config(name: &str) -> PathBuf {
    repo().join("configs").join(name)
}

/// A fresh, empty scratch folder for one test (`<tmp>/<prefix>-<pid>-<name>`).
pub fn scratch(prefix: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("{prefix}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("creating a scratch folder");
    d
}

/// The target folder of this test executable's profile (`target/release` under
/// `cargo test --release`).
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("the test executable's path");
    // target/<profile>/deps/<test>-<hash>
    exe.parent()
        .and_then(Path::parent)
        .expect("a test executable lives in target/<profile>/deps")
        .to_path_buf()
}

/// Why `bin` in `dir` cannot be used as it is, if it cannot.
fn stale(dir: &Path, bin: &str) -> Option<String> {
    let exe = dir.join(bin);
    let built = match std::fs::metadata(&exe).and_then(|m| m.modified()) {
        Ok(t) => t,
        Err(_) => return Some(format!("{} is missing", exe.display())),
    };
    let Ok(depinfo) = std::fs::read_to_string(dir.join(format!("{bin}.d"))) else {
        return Some(format!("{}.d (cargo's dep-info) is missing", exe.display()));
    };
    // `target: src1 src2 ...`, spaces in paths escaped as `\ `.
    let (_, sources) = depinfo.split_once(": ")?;
    let sources = sources.replace("\\ ", "\u{0}");
    for src in sources.split_whitespace() {
        let src = src.replace('\u{0}', " ");
        let newer = std::fs::metadata(&src)
            .and_then(|m| m.modified())
            .map_or(true, |t: SystemTime| t > built);
        if newer {
            return Some(format!("{} is older than {src}", exe.display()));
        }
    }
    None
}

/// The folder of the workspace's binaries, fresh (see the module docs).
pub fn bin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = profile_dir();
        let release = dir.file_name().is_some_and(|n| n == "release");
        let stale_of =
            |bins: &[&str]| -> Vec<String> { bins.iter().filter_map(|b| stale(&dir, b)).collect() };
        let (bridge, workspace): (Vec<&str>, Vec<&str>) =
            BINARIES.iter().partition(|b| **b == "zenoh-bridge");
        // Each build runs only for its own stale binaries: a missing `zenoh-bridge`
        // alone must not run the workspace build (and the other way round).
        let reasons = stale_of(&workspace);
        if !reasons.is_empty() {
            eprintln!(
                "system tests: building the workspace binaries ({})",
                reasons.join("; ")
            );
            let mut cmd = nested_cargo();
            cmd.args(["build", "--workspace", "--bins"])
                .current_dir(repo());
            if release {
                cmd.arg("--release");
            }
            let st = cmd.status().expect("running cargo build");
            assert!(
                st.success(),
                "`cargo build --workspace --bins{}` failed",
                if release { " --release" } else { "" }
            );
        }
        // The Zenoh bridge is a workspace of its own (Zenoh stays out of this one's
        // feature resolution): built into the same target folder, as `runtime run
        // --split` does under cargo. `tests/run` builds it before the tests.
        let reasons = stale_of(&bridge);
        if !reasons.is_empty() {
            eprintln!(
                "system tests: building the Zenoh bridge ({})",
                reasons.join("; ")
            );
            let target = dir.parent().expect("target/<profile> has a parent");
            let mut cmd = nested_cargo();
            cmd.args(["build", "--bins", "--manifest-path"])
                .arg(repo().join("bridge/Cargo.toml"))
                .arg("--target-dir")
                .arg(target);
            if release {
                cmd.arg("--release");
            }
            let st = cmd.status().expect("running cargo build");
            assert!(st.success(), "building the Zenoh bridge (bridge/) failed");
        }
        let left = stale_of(&BINARIES);
        assert!(left.is_empty(), "still not fresh after the build: {left:?}");
        dir
    })
}

/// `cargo`, without the variables cargo set for this test executable
/// ([`runtime::live::supervisor::nested_cargo`]: otherwise the bridge's build
/// rebuilds ring and the TLS stack above it).
fn nested_cargo() -> Command {
    runtime::live::supervisor::nested_cargo(env!("CARGO"))
}

/// Path of one binary, fresh.
pub fn bin(name: &str) -> PathBuf {
    bin_dir().join(name)
}

/// Pid of the child of `parent` whose command name is `comm` (a stage the supervisor
/// started). Panics naming the children when there is none.
pub fn child_pid(parent: u32, comm: &str) -> i32 {
    let kids = std::fs::read_to_string(format!("/proc/{parent}/task/{parent}/children"))
        .unwrap_or_default();
    for k in kids.split_whitespace() {
        let name = std::fs::read_to_string(format!("/proc/{k}/comm")).unwrap_or_default();
        if name.trim() == comm {
            return k.parse().expect("a pid");
        }
    }
    panic!("no child process {comm} of {parent} (children: {kids})");
}

/// Send `sig` to `pid` (a process the test started, directly or through the
/// supervisor); panics when that fails.
pub fn signal(pid: i32, sig: i32) {
    // SAFETY: kill(2) with a pid and a signal number; no memory is shared.
    assert_eq!(unsafe { libc::kill(pid, sig) }, 0, "kill({pid}, {sig})");
}

/// Longest a system test waits for a supervisor run (then it kills it and fails).
pub const WATCHDOG: Duration = Duration::from_secs(120);

/// A supervisor (`runtime run`) in the background, its stdout and stderr lines on a
/// channel: the one way the fault matrix and the live tests start a run.
pub struct Run {
    pub child: Child,
    lines: mpsc::Receiver<String>,
    /// Everything read so far.
    seen: String,
    started: Instant,
}

impl Run {
    /// `runtime run ARGS --out OUT --quiet --no-plots --bin-dir BIN` (`ARGS` start with
    /// the config), with `env` added to the environment.
    pub fn start(out: &Path, args: &[&str], env: &[(&str, &str)]) -> Run {
        let mut cmd = Command::new(bin("runtime"));
        cmd.arg("run")
            .args(args)
            .arg("--out")
            .arg(out)
            .args(["--quiet", "--no-plots", "--bin-dir"])
            .arg(bin_dir())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        for (k, v) in env {
            cmd.env(k, v);
        }
        let mut child = cmd.spawn().expect("starting runtime run");
        let (tx, rx) = mpsc::channel();
        let err = child.stderr.take().expect("piped stderr");
        let so = child.stdout.take().expect("piped stdout");
        let tx2 = tx.clone();
        std::thread::spawn(move || {
            for l in std::io::BufReader::new(err).lines().map_while(Result::ok) {
                let _ = tx2.send(l);
            }
        });
        std::thread::spawn(move || {
            for l in std::io::BufReader::new(so).lines().map_while(Result::ok) {
                let _ = tx.send(l);
            }
        });
        Run {
            child,
            lines: rx,
            seen: String::new(),
            started: Instant::now(),
        }
    }

    /// Wait until the output so far contains `needle` (panics after [`WATCHDOG`]);
    /// returns the output so far.
    pub fn wait_for(&mut self, needle: &str) -> String {
        while !self.seen.contains(needle) {
            let left = WATCHDOG.saturating_sub(self.started.elapsed());
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    self.seen += &l;
                    self.seen.push('\n');
                }
                Err(_) => panic!("no `{needle}`; the supervisor said:\n{}", self.seen),
            }
        }
        self.seen.clone()
    }

    /// Wait for the exit (after [`WATCHDOG`]: kill it and fail, naming the process
    /// tree's states). Returns the status and all output.
    pub fn finish(mut self) -> (ExitStatus, String) {
        let status = loop {
            if let Some(s) = self.child.try_wait().expect("waiting for runtime run") {
                break s;
            }
            if self.started.elapsed() > WATCHDOG {
                let stuck = describe_tree(self.child.id());
                let _ = self.child.kill();
                panic!("runtime run did not finish within {WATCHDOG:?}; processes: {stuck}");
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        std::thread::sleep(Duration::from_millis(50));
        self.seen.extend(self.lines.try_iter().map(|l| l + "\n"));
        (status, self.seen)
    }

    /// Time since the run started (for a test's own loop under [`WATCHDOG`]).
    pub fn elapsed(&self) -> Duration {
        self.started.elapsed()
    }

    /// Pid of the supervisor's child running `stage`.
    pub fn stage_pid(&self, stage: &str) -> i32 {
        child_pid(self.child.id(), stage)
    }
}

/// A run folder's `live.csv` as (seq, fault, command) rows, the columns found by name in
/// its header.
pub fn live_rows(dir: &Path) -> Vec<(u64, String, String)> {
    let path = dir.join("live.csv");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let col = |n: &str| {
        header
            .iter()
            .position(|h| *h == n)
            .unwrap_or_else(|| panic!("no column {n} in {path:?}"))
    };
    let (s, f, c) = (col("seq"), col("fault"), col("command"));
    lines
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (v[s].parse().unwrap(), v[f].to_string(), v[c].to_string())
        })
        .collect()
}

/// The failsafe after the last fresh command of `rows` (from [`live_rows`]): the last
/// good command held for `live.failsafe_hold_periods` (its default, 3: no shipped config
/// sets it), then a brake, with no period skipped in between.
pub fn assert_holds_then_brakes(rows: &[(u64, String, String)]) {
    let last_fresh = rows
        .iter()
        .rposition(|r| r.2 == "fresh")
        .expect("fresh periods before the failure");
    let after: Vec<&str> = rows[last_fresh + 1..]
        .iter()
        .map(|r| r.2.as_str())
        .collect();
    assert!(after.len() >= 4, "{after:?}");
    assert_eq!(&after[..4], &["hold", "hold", "hold", "brake"], "{after:?}");
    let seqs: Vec<u64> = rows[last_fresh..last_fresh + 5]
        .iter()
        .map(|r| r.0)
        .collect();
    let first = seqs[0];
    assert_eq!(
        seqs,
        (first..first + 5).collect::<Vec<_>>(),
        "a period skipped"
    );
}

/// The process and its children with their states and kernel wait channels, for a
/// watchdog's message.
pub fn describe_tree(pid: u32) -> String {
    let one = |p: &str| {
        let stat = std::fs::read_to_string(format!("/proc/{p}/stat")).unwrap_or_default();
        let wchan = std::fs::read_to_string(format!("/proc/{p}/wchan")).unwrap_or_default();
        format!(
            "[{p} {} wchan {wchan}]",
            stat.split(") ")
                .nth(1)
                .unwrap_or("?")
                .chars()
                .take(1)
                .collect::<String>()
                + " "
                + stat
                    .split(" (")
                    .nth(1)
                    .and_then(|s| s.split(')').next())
                    .unwrap_or("?")
        )
    };
    let kids =
        std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children")).unwrap_or_default();
    std::iter::once(pid.to_string())
        .chain(kids.split_whitespace().map(str::to_string))
        .map(|p| one(&p))
        .collect::<Vec<_>>()
        .join(" ")
}

/// What a `run.mcap` holds, read back with the `mcap` crate.
pub struct McapContents {
    /// Topic -> (schema name, schema encoding, message encoding).
    pub channels: std::collections::BTreeMap<String, (String, String, String)>,
    /// Log times per topic, in file order.
    pub log_ns: std::collections::BTreeMap<String, Vec<u64>>,
    /// All log times, in file order.
    pub all_log_ns: Vec<u64>,
    /// Attachment names.
    pub attachments: Vec<String>,
    /// The `config.toml` attachment.
    pub config: Option<String>,
    /// Metadata `run`.
    pub run: std::collections::BTreeMap<String, String>,
}

/// Read `path` (a `run.mcap`) with the `mcap` crate: every message, the summary's
/// channels and schemas, the attachments and the metadata.
pub fn read_mcap(path: &Path) -> McapContents {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut c = McapContents {
        channels: Default::default(),
        log_ns: Default::default(),
        all_log_ns: Vec::new(),
        attachments: Vec::new(),
        config: None,
        run: Default::default(),
    };
    for m in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let m = m.expect("a readable message");
        c.log_ns
            .entry(m.channel.topic.clone())
            .or_default()
            .push(m.log_time);
        c.all_log_ns.push(m.log_time);
    }
    let summary = mcap::Summary::read(&bytes)
        .expect("a readable summary")
        .expect("a summary section");
    for ch in summary.channels.values() {
        let schema = ch.schema.as_ref().expect("every channel has a schema");
        c.channels.insert(
            ch.topic.clone(),
            (
                schema.name.clone(),
                schema.encoding.clone(),
                ch.message_encoding.clone(),
            ),
        );
    }
    for i in &summary.attachment_indexes {
        let a = mcap::read::attachment(&bytes, i).expect("a readable attachment");
        if a.name == "config.toml" {
            c.config = Some(String::from_utf8(a.data.to_vec()).expect("UTF-8 config"));
        }
        c.attachments.push(a.name);
    }
    for i in &summary.metadata_indexes {
        let m = mcap::read::metadata(&bytes, i).expect("readable metadata");
        if m.name == "run" {
            c.run = m.metadata;
        }
    }
    c
}

/// The checks every `run.mcap` passes: the channels with Foxglove's schemas, exactly
/// `periods` messages on each per-period channel (at the rows' times), log times that
/// never go back, the config attached. `live` runs also have `/live`.
pub fn assert_run_mcap(dir: &Path, live: bool) {
    use runtime::view::topic;
    let rows = asmc_cbf::log::read_csv(dir.join("log.csv")).expect("log.csv");
    let c = read_mcap(&dir.join(runtime::view::MCAP_FILE));
    let expect = [
        (topic::TF, "foxglove.FrameTransforms", "protobuf"),
        (topic::ROBOT, "foxglove.PoseInFrame", "protobuf"),
        (topic::REFERENCE, "foxglove.PoseInFrame", "protobuf"),
        (topic::SCENE, "foxglove.SceneUpdate", "protobuf"),
        (topic::DRIVEN, "foxglove.SceneUpdate", "protobuf"),
        (topic::COMMANDS, "asmc_cbf.Commands", "json"),
        (topic::BARRIERS, "asmc_cbf.Barriers", "json"),
        (topic::CONTROLLER, "asmc_cbf.Controller", "json"),
    ];
    for (t, schema, enc) in expect {
        let (s, _, e) = c
            .channels
            .get(t)
            .unwrap_or_else(|| panic!("no channel {t}: {:?}", c.channels.keys()));
        assert_eq!((s.as_str(), e.as_str()), (schema, enc), "{t}");
    }
    assert_eq!(c.channels.contains_key(topic::LIVE), live, "/live");
    let times: Vec<u64> = rows.iter().map(|r| (r.t_s * 1e9).round() as u64).collect();
    let mut per_period = topic::PER_PERIOD.to_vec();
    if live {
        per_period.push(topic::LIVE);
    }
    for t in per_period {
        assert_eq!(
            c.log_ns.get(t),
            Some(&times),
            "{t}: one message per period of log.csv ({} rows), at its t_s",
            rows.len()
        );
    }
    let scenes = c.count(topic::SCENE);
    // One at the start, then one every 50 periods.
    assert!(scenes > rows.len() / 50, "{scenes} /scene messages");
    assert!(
        c.all_log_ns.windows(2).all(|w| w[0] <= w[1]),
        "log times go back"
    );
    let config = c.config.as_deref().expect("config.toml attached");
    let on_disk = std::fs::read_to_string(dir.join("config.toml")).expect("config.toml");
    assert_eq!(config, on_disk, "the attached config is the run's");
    assert_eq!(
        c.run.get("executor").map(String::as_str),
        Some(if live { "live" } else { "lab" })
    );
}

impl McapContents {
    /// Messages on `topic`.
    pub fn count(&self, topic: &str) -> usize {
        self.log_ns.get(topic).map_or(0, Vec::len)
    }
}
