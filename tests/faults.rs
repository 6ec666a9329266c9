//! The fault matrix: every way a live run can be hurt, with the real processes and real
//! shared memory, and what each must leave behind. Prints its table (run with
//! `cargo test --release -p system-tests --test faults -- --nocapture`).
//!
//! Faults: SIGKILL and SIGSTOP of each stage and of the supervisor, SIGINT and SIGTERM
//! of the supervisor, a hung stage under the lockstep clock, a killed controller under
//! the restart policy, same-folder races, and a corpus of bad configs. For every run:
//! the exit status, the outcome keys, that the last logged command is (0, 0) where a
//! brake is possible (every case but the plant's own death), that the rows are
//! contiguous from 0 with none lost, and that no iceoryx2 resource of the run is left.
//!
//! The cases run a few at a time (the machine has 2 cores), each in its own folder with
//! its own run id. No wall-clock bound is asserted; each run has a watchdog (120 s) that
//! kills it and fails the case.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};
use system_tests::{signal, Run, WATCHDOG};

/// Cases running at once.
const PARALLEL: usize = 3;
/// Same-folder pairs started at the same instant.
const PAIRS: usize = 50;

fn runtime_exe() -> PathBuf {
    system_tests::bin("runtime")
}

fn bin_dir() -> PathBuf {
    system_tests::bin_dir().to_path_buf()
}

fn ellipse_text() -> String {
    std::fs::read_to_string(system_tests::config("ellipse.toml")).unwrap()
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("faults-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The matrix's scenario: the ellipse for `duration` s; the degraded threshold is
/// raised to 20 % so that the VM's own stalls never make a healthy run "degraded".
fn config(d: &Path, duration: f64) -> PathBuf {
    let text = ellipse_text().replace("duration_s = 15.0", &format!("duration_s = {duration}"));
    assert!(
        text.contains(&format!("duration_s = {duration}")),
        "ellipse.toml changed"
    );
    let p = d.join("scenario.toml");
    std::fs::write(
        &p,
        format!("{text}\n[live]\nlockstep_timeout_s = 1.0\ndegraded_fraction = 0.2\n"),
    )
    .unwrap();
    p
}

fn start(cfg: &Path, out: &Path, args: &[&str]) -> Run {
    let cfg = cfg.to_str().expect("a UTF-8 path");
    let all: Vec<&str> = std::iter::once(cfg).chain(args.iter().copied()).collect();
    Run::start(out, &all, &[])
}

/// A process gone or a zombie (an orphan nobody reaps yet).
fn gone(pid: i32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(s) => s[s.rfind(')').unwrap() + 2..].starts_with('Z'),
    }
}

/// What a finished case left behind.
#[derive(Debug, Default)]
struct Seen {
    code: Option<i32>,
    outcome: String,
    failed_stage: String,
    rows: usize,
    last_command: String,
    last_u: (f64, f64),
    lost: u64,
    leftovers: usize,
}

/// Read the folder and check what every run must satisfy: rows contiguous from 0 in
/// both files, report keys consistent with the files, no iceoryx2 resource left.
fn inspect(dir: &Path, code: Option<i32>) -> Seen {
    let report = runtime::report::read_report_json(&dir.join("report.json"))
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    let log = asmc_cbf::log::read_csv(dir.join("log.csv")).unwrap();
    let live = std::fs::read_to_string(dir.join("live.csv")).unwrap();
    let live: Vec<Vec<String>> = live
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    assert!(!log.is_empty(), "{}: no rows", dir.display());
    for (i, r) in log.iter().enumerate() {
        assert_eq!(r.seq, i as u64, "{}: log.csv row {i}", dir.display());
    }
    assert_eq!(live.len(), log.len(), "{}: live.csv rows", dir.display());
    for (i, r) in live.iter().enumerate() {
        assert_eq!(r[0], i.to_string(), "{}: live.csv row {i}", dir.display());
    }
    for r in &log {
        assert!(r.u_applied.is_finite(), "row {}: non-finite command", r.seq);
    }
    assert_eq!(report["live.lost_rows"], 0, "{}", dir.display());
    let id = std::fs::read_to_string(dir.join("run-id.txt")).unwrap();
    let run = runtime::services::RunId::parse(id.trim()).unwrap();
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    let left = runtime::services::leftovers(&run).unwrap();
    let last = log.last().unwrap();
    let last_live = live.last().unwrap();
    assert_eq!(report["live.last_command"], last_live[3].as_str());
    Seen {
        code,
        outcome: report["live.outcome"].as_str().unwrap_or("?").to_string(),
        failed_stage: report
            .get("live.failed_stage")
            .and_then(|v| v.as_str())
            .unwrap_or("-")
            .to_string(),
        rows: log.len(),
        last_command: last_live[3].clone(),
        last_u: (last.u_applied.v_mps, last.u_applied.w_radps),
        lost: report["live.lost_rows"].as_u64().unwrap(),
        leftovers: left.len(),
    }
}

/// One case: a name, and what it does and checks.
struct Case {
    name: &'static str,
    run: fn(&Path) -> Seen,
}

fn braked(s: &Seen) -> bool {
    s.last_u == (0.0, 0.0) && (s.last_command == "stop" || s.last_command == "brake")
}

/// Realtime, 3 s; after 1 s `fault` is applied to `target` (a stage name or
/// "supervisor"), then the run is awaited.
fn realtime_fault(d: &Path, target: &str, fault: &str) -> (Seen, String) {
    let cfg = config(d, 3.0);
    let out = d.join("run");
    let mut run = start(&cfg, &out, &["--clock", "realtime"]);
    run.wait_for("all ports connected");
    std::thread::sleep(Duration::from_millis(1000));
    let pid = if target == "supervisor" {
        run.child.id() as i32
    } else {
        run.stage_pid(target)
    };
    match fault {
        "kill" => signal(pid, libc::SIGKILL),
        "int" => signal(pid, libc::SIGINT),
        "term" => signal(pid, libc::SIGTERM),
        "stop" => {
            signal(pid, libc::SIGSTOP);
            std::thread::sleep(Duration::from_millis(1200));
            signal(pid, libc::SIGCONT);
        }
        _ => unreachable!(),
    }
    let (st, text) = run.finish();
    (inspect(&out, st.code()), text)
}

fn kill_stage(d: &Path, stage: &str) -> Seen {
    let (s, text) = realtime_fault(d, stage, "kill");
    assert_eq!(s.code, Some(2), "{text}");
    assert_eq!(s.outcome, "stage_failed");
    assert_eq!(s.failed_stage, stage);
    if stage != "plant-proc" {
        assert!(braked(&s), "{s:?}");
        let live = std::fs::read_to_string(d.join("run/live.csv")).unwrap();
        assert!(live.contains(",brake,"), "the failsafe braked first");
    }
    s
}

fn stop_stage(d: &Path, stage: &str) -> Seen {
    let (s, text) = realtime_fault(d, stage, "stop");
    // 1.2 s of 3 s without the stage: the failsafe covered more than 20 %.
    assert_eq!(s.code, Some(3), "{text}");
    assert_eq!(s.outcome, "degraded");
    assert!(braked(&s), "{s:?}");
    s
}

fn kill_supervisor(d: &Path) -> Seen {
    let cfg = config(d, 3.0);
    let out = d.join("run");
    let mut run = start(&cfg, &out, &["--clock", "realtime"]);
    run.wait_for("all ports connected");
    std::thread::sleep(Duration::from_millis(1000));
    let stages: Vec<i32> = ["plant-proc", "controller-proc", "cbf-proc"]
        .iter()
        .map(|s| run.stage_pid(s))
        .collect();
    signal(run.child.id() as i32, libc::SIGKILL);
    let (st, _) = run.finish();
    assert_eq!(st.code(), None, "killed");
    let t0 = Instant::now();
    while !stages.iter().all(|p| gone(*p)) {
        assert!(
            t0.elapsed() < WATCHDOG,
            "the stages outlived their supervisor"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(!out.join("report.json").exists());
    let plant_log = std::fs::read_to_string(out.join("plant-proc.log")).unwrap();
    assert!(
        plant_log.contains("the supervisor is gone; robot commanded to stop"),
        "{plant_log}"
    );
    let rec = Command::new(runtime_exe())
        .arg("recover")
        .arg(&out)
        .output()
        .unwrap();
    assert!(rec.status.success(), "{rec:?}");
    let s = inspect(&out, st.code());
    assert_eq!(s.outcome, "recovered");
    assert!(braked(&s), "{s:?}");
    assert!(s.rows > 40, "the rows before the kill are on disk: {s:?}");
    s
}

fn stop_supervisor(d: &Path) -> Seen {
    // The plant queues its records (4 s of them at 1 kHz): nothing is lost.
    let (s, text) = realtime_fault(d, "supervisor", "stop");
    assert!(matches!(s.code, Some(0) | Some(3)), "{text}");
    assert_eq!(
        s.outcome,
        if s.code == Some(0) {
            "completed"
        } else {
            "degraded"
        }
    );
    assert_eq!(s.rows, 151, "150 periods and the stop row");
    assert!(braked(&s), "{s:?}");
    s
}

fn interrupt(d: &Path, fault: &str) -> Seen {
    let (s, text) = realtime_fault(d, "supervisor", fault);
    assert_eq!(s.code, Some(130), "{text}");
    assert_eq!(s.outcome, "interrupted");
    assert_eq!(s.last_command, "stop");
    assert!(braked(&s), "{s:?}");
    s
}

fn lockstep_hang(d: &Path, stage: &str) -> Seen {
    let cfg = config(d, 3.0);
    let out = d.join("run");
    let mut run = start(&cfg, &out, &["--clock", "lockstep"]);
    run.wait_for("all ports connected");
    std::thread::sleep(Duration::from_millis(800));
    let pid = run.stage_pid(stage);
    signal(pid, libc::SIGSTOP);
    let (st, text) = run.finish();
    let s = inspect(&out, st.code());
    assert_eq!(s.code, Some(2), "{text}");
    assert_eq!(s.outcome, "stage_failed");
    assert_eq!(s.failed_stage, stage, "the hung stage is named");
    assert_eq!(s.last_command, "brake");
    assert!(braked(&s), "{s:?}");
    let r = runtime::report::read_report_json(&out.join("report.json")).unwrap();
    assert_eq!(r["faults.missing"], 1, "the hang is a fault");
    assert_eq!(r["live.failsafe_brake_periods"], 1);
    s
}

fn restart_controller(d: &Path) -> Seen {
    let (s, text) = {
        let cfg = config(d, 3.0);
        let out = d.join("run");
        let mut run = start(
            &cfg,
            &out,
            &["--clock", "realtime", "--on-stage-failure", "restart"],
        );
        run.wait_for("all ports connected");
        std::thread::sleep(Duration::from_millis(1000));
        signal(run.stage_pid("controller-proc"), libc::SIGKILL);
        let (st, text) = run.finish();
        (inspect(&out, st.code()), text)
    };
    assert!(matches!(s.code, Some(0) | Some(3)), "{text}");
    assert!(braked(&s), "{s:?}");
    // The respawned controller starts from the gains of the last period logged before
    // the death (the last fresh row before the failsafe's first).
    let out = d.join("run");
    let log1 = std::fs::read_to_string(out.join("controller-proc.1.log")).unwrap();
    let g = log1
        .split("starting with gains [")
        .nth(1)
        .and_then(|t| t.split(']').next())
        .unwrap_or_else(|| panic!("{log1}"));
    let gains: Vec<f64> = g.split(',').map(|x| x.trim().parse().unwrap()).collect();
    let log = asmc_cbf::log::read_csv(out.join("log.csv")).unwrap();
    let live = std::fs::read_to_string(out.join("live.csv")).unwrap();
    // The kill came 1 s (50 periods) after the ports connected: the dead controller's
    // gap is the first failsafe row from then on (the VM's own stalls make short gaps
    // elsewhere). A respawn can also beat the next deadline: then no row is missing and
    // the gains are those of a row from then on.
    let failsafe: Vec<bool> = live
        .lines()
        .skip(1)
        .map(|l| l.contains(",hold,") || l.contains(",brake,"))
        .collect();
    let Some(gap_start) = (45..failsafe.len()).find(|&i| failsafe[i]) else {
        assert!(
            log[45..].iter().any(|r| r.rho.to_vec() == gains),
            "the gains {gains:?} are a logged row's"
        );
        return s;
    };
    let before = &log[gap_start - 1];
    assert_eq!(gains, before.rho.to_vec(), "row {}", before.seq);
    s
}

/// Same folder, same instant: exactly one run of each pair starts.
fn race(d: &Path) -> Seen {
    let cfg = config(d, 0.2);
    let mut last = Seen::default();
    for i in 0..PAIRS {
        let out = d.join(format!("race{i}"));
        let a = start(&cfg, &out, &["--clock", "lockstep", "--rate-hz", "0"]);
        let b = start(&cfg, &out, &["--clock", "lockstep", "--rate-hz", "0"]);
        let (sa, ta) = a.finish();
        let (sb, tb) = b.finish();
        let mut codes = [sa.code(), sb.code()];
        codes.sort();
        assert_eq!(codes, [Some(0), Some(1)], "pair {i}:\n{ta}\n{tb}");
        let loser = if sa.code() == Some(1) { &ta } else { &tb };
        assert!(loser.contains("another run ("), "{loser}");
        last = inspect(&out, Some(0));
        assert_eq!(last.outcome, "completed");
        assert!(braked(&last));
    }
    last
}

const CASES: &[Case] = &[
    Case {
        name: "SIGKILL controller-proc",
        run: |d| kill_stage(d, "controller-proc"),
    },
    Case {
        name: "SIGKILL cbf-proc",
        run: |d| kill_stage(d, "cbf-proc"),
    },
    Case {
        name: "SIGKILL plant-proc",
        run: |d| kill_stage(d, "plant-proc"),
    },
    Case {
        name: "SIGKILL supervisor",
        run: kill_supervisor,
    },
    Case {
        name: "SIGSTOP controller-proc 1.2 s",
        run: |d| stop_stage(d, "controller-proc"),
    },
    Case {
        name: "SIGSTOP cbf-proc 1.2 s",
        run: |d| stop_stage(d, "cbf-proc"),
    },
    Case {
        name: "SIGSTOP plant-proc 1.2 s",
        run: |d| {
            let (s, text) = realtime_fault(d, "plant-proc", "stop");
            assert!(matches!(s.code, Some(0) | Some(3)), "{text}");
            assert_eq!(s.rows, 151, "every period still gets its row");
            assert!(braked(&s), "{s:?}");
            s
        },
    },
    Case {
        name: "SIGSTOP supervisor 1.2 s",
        run: stop_supervisor,
    },
    Case {
        name: "SIGINT supervisor",
        run: |d| interrupt(d, "int"),
    },
    Case {
        name: "SIGTERM supervisor",
        run: |d| interrupt(d, "term"),
    },
    Case {
        name: "lockstep SIGSTOP controller-proc",
        run: |d| lockstep_hang(d, "controller-proc"),
    },
    Case {
        name: "lockstep SIGSTOP cbf-proc",
        run: |d| lockstep_hang(d, "cbf-proc"),
    },
    Case {
        name: "restart: SIGKILL controller-proc",
        run: restart_controller,
    },
    Case {
        name: "50 same-folder pairs",
        run: race,
    },
];

#[test]
fn fault_matrix() {
    let queue = std::sync::Mutex::new(CASES.iter().enumerate().collect::<Vec<_>>());
    let results = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|sc| {
        for _ in 0..PARALLEL {
            sc.spawn(|| loop {
                let Some((i, case)) = queue.lock().unwrap().pop() else {
                    return;
                };
                let d = scratch(&format!("case{i}"));
                let t0 = Instant::now();
                let got = std::panic::catch_unwind(|| (case.run)(&d));
                let secs = t0.elapsed().as_secs_f64();
                if got.is_ok() {
                    let _ = std::fs::remove_dir_all(&d);
                }
                results
                    .lock()
                    .unwrap()
                    .push((i, case.name, got.map_err(panic_text), secs));
            });
        }
    });
    let mut results = results.into_inner().unwrap();
    results.sort_by_key(|r| r.0);
    let mut table = format!(
        "{:<34} {:>4} {:<13} {:<16} {:>5} {:<6} {:<12} {:>4} {:>4} {:>5}\n",
        "fault", "exit", "outcome", "failed stage", "rows", "last", "last u", "lost", "left", "s"
    );
    let mut failed = Vec::new();
    for (_, name, got, secs) in &results {
        match got {
            Ok(s) => {
                let _ = writeln!(
                    table,
                    "{:<34} {:>4} {:<13} {:<16} {:>5} {:<6} {:<12} {:>4} {:>4} {:>5.1}",
                    name,
                    s.code.map_or("sig".to_string(), |c| c.to_string()),
                    s.outcome,
                    s.failed_stage,
                    s.rows,
                    s.last_command,
                    format!("({:.2}, {:.2})", s.last_u.0, s.last_u.1),
                    s.lost,
                    s.leftovers,
                    secs
                );
                if s.leftovers > 0 {
                    failed.push(format!("{name}: iceoryx2 resources left"));
                }
            }
            Err(e) => {
                let _ = writeln!(
                    table,
                    "{name:<34} FAILED: {}",
                    e.lines().next().unwrap_or("")
                );
                failed.push(format!("{name}: {e}"));
            }
        }
    }
    eprintln!("\n{table}");
    assert!(failed.is_empty(), "{}", failed.join("\n\n"));
}

fn panic_text(e: Box<dyn std::any::Any + Send>) -> String {
    e.downcast_ref::<String>()
        .cloned()
        .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "panic".into())
}

/// A bad config: its text (from the ellipse's), the field the message must name and a
/// fragment of the message.
struct Bad {
    what: &'static str,
    edit: Edit,
    field: &'static str,
    says: &'static str,
}

/// How a [`Bad`] config's text is made from the ellipse's.
enum Edit {
    /// The ellipse's `KEY = ...` line replaced by this `KEY = ...` line.
    Line(&'static str),
    /// Any other change.
    Text(fn(String) -> String),
}

impl Bad {
    /// The ellipse with its `KEY = ...` line replaced by `line` (also the case's name).
    const fn line(line: &'static str, field: &'static str, says: &'static str) -> Bad {
        Bad {
            what: line,
            edit: Edit::Line(line),
            field,
            says,
        }
    }

    /// The config's text.
    fn text(&self) -> String {
        match self.edit {
            Edit::Line(line) => {
                let (key, _) = line.split_once(" = ").expect("a `KEY = value` line");
                set(ellipse_text(), key, line)
            }
            Edit::Text(edit) => edit(ellipse_text()),
        }
    }
}

fn set(text: String, key: &str, line: &str) -> String {
    let out: Vec<String> = text
        .lines()
        .map(|l| {
            if l.trim_start().starts_with(&format!("{key} "))
                || l.trim_start().starts_with(&format!("{key}="))
            {
                line.to_string()
            } else {
                l.to_string()
            }
        })
        .collect();
    let out = out.join("\n");
    assert!(out.contains(line), "no `{key}` line to replace");
    out
}

const BAD: &[Bad] = &[
    Bad {
        what: "3 elements for a 2-array",
        edit: Edit::Text(|t| t + "\n[[obstacles]]\ncenter_m = [1.0, 2.0, 3.0]\nradius_m = 0.1\n"),
        field: "obstacles[",
        says: "must have 2 elements, got 3",
    },
    Bad {
        what: "5000-element initial.offset",
        edit: Edit::Text(|t| {
            let big: Vec<String> = (0..5000).map(|i| format!("{i}.0")).collect();
            set(t, "offset", &format!("offset = [{}]", big.join(", ")))
        }),
        field: "initial.offset",
        says: "must have 3 elements, got 5000",
    },
    Bad {
        what: "5000-element cbf.weights",
        edit: Edit::Text(|t| {
            let big: Vec<String> = (0..5000).map(|i| format!("{}.0", i + 1)).collect();
            set(t, "weights", &format!("weights = [{}]", big.join(", ")))
        }),
        field: "cbf.weights",
        says: "must have 2 elements, got 5000",
    },
    Bad::line("name = \"../../escape\"", "run.name", "plain file name"),
    Bad::line("name = \"/srv/abs\"", "run.name", "plain file name"),
    Bad::line("name = \"a\\nb\"", "run.name", "plain file name"),
    Bad {
        what: "run.name of 300 characters",
        edit: Edit::Text(|t| set(t, "name", &format!("name = \"{}\"", "n".repeat(300)))),
        field: "run.name",
        says: "at most 100 characters",
    },
    Bad::line(
        "duration_s = 1e-9",
        "run.duration_s",
        "at least one control period",
    ),
    Bad::line(
        "offset = [1e308, 1e308, 1e308]",
        "initial.offset[0]",
        "got 1e308",
    ),
    Bad::line(
        "rate_hz = 10000.0",
        "run.rate_hz",
        "a live run must be at most 1000 Hz",
    ),
    Bad::line(
        "rate_hz = nan",
        "run.rate_hz",
        "must be in [1, 10000], got NaN",
    ),
    Bad {
        what: "unknown key with a 10 MB string",
        edit: Edit::Text(|t| format!("bogus = \"{}\"\n{t}", "x".repeat(10_000_000))),
        field: "bogus",
        says: "unknown field",
    },
];

#[test]
fn bad_configs_are_refused_naming_the_field_briefly() {
    let d = scratch("bad");
    let mut table = format!("{:<34} {:>4} {:>7}  message\n", "config", "exit", "bytes");
    let mut failed = Vec::new();
    for (i, b) in BAD.iter().enumerate() {
        let cfg = d.join(format!("bad{i}.toml"));
        std::fs::write(&cfg, b.text()).unwrap();
        let out = d.join(format!("out{i}"));
        let o = Command::new(runtime_exe())
            .arg("run")
            .arg(&cfg)
            .arg("--out")
            .arg(&out)
            .args(["--quiet", "--no-plots", "--bin-dir"])
            .arg(bin_dir())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        let msg = err.lines().last().unwrap_or("").to_string();
        let _ = writeln!(
            table,
            "{:<34} {:>4} {:>7}  {}",
            b.what,
            o.status.code().map_or("sig".into(), |c| c.to_string()),
            err.len(),
            msg.chars().take(150).collect::<String>()
        );
        let ok = o.status.code() == Some(1)
            && err.contains(b.field)
            && err.contains(b.says)
            && err.len() < 2000
            && !err.contains("measurement_delay_s")
            && !out.join("plant-proc.log").exists();
        if !ok {
            failed.push(format!("{}: {err:.2000}", b.what));
        }
    }
    eprintln!("\n{table}");
    assert!(failed.is_empty(), "{}", failed.join("\n"));
    let _ = std::fs::remove_dir_all(&d);
}
