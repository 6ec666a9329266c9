//! An outside iceoryx2 client watches a live run: `examples/python/watch.py` with
//! iceoryx2's own Python binding (PyPI `iceoryx2` 0.10), the run id found with
//! `runtime ls`. The watcher must receive one record per period from its first to the
//! run's last, with no gap, and the run's `finished` record.
//!
//! The binding lives in `target/py-iceoryx2` (a venv that `tests/run` creates). When
//! it is missing this test fails and names what is missing: it is never skipped.

use std::io::BufRead;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use system_tests::{bin, repo, scratch};

const WATCHDOG: Duration = Duration::from_secs(120);

/// The venv's interpreter with the binding importable, or a panic naming what is
/// missing and how to install it.
fn python() -> PathBuf {
    let py = repo().join("target/py-iceoryx2/bin/python");
    let install = "python3 -m venv target/py-iceoryx2 && \
                   target/py-iceoryx2/bin/pip install \"iceoryx2==0.10.*\" (tests/run does this)";
    assert!(
        py.exists(),
        "{} is missing: the iceoryx2 Python binding is not installed; run: {install}",
        py.display()
    );
    let out = Command::new(&py)
        .args(["-c", "import iceoryx2"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{} cannot import iceoryx2 ({}); run: {install}",
        py.display(),
        String::from_utf8_lossy(&out.stderr).trim()
    );
    py
}

#[test]
fn the_python_example_receives_one_record_per_period_of_a_live_run() {
    let py = python();
    let d = scratch("watch", "run");
    let out = d.join("run");
    let mut run = Command::new(bin("runtime"))
        .arg("run")
        .arg(system_tests::config("ellipse.toml"))
        .args(["--clock", "realtime", "--duration", "4", "--out"])
        .arg(&out)
        .args(["--quiet", "--no-plots", "--bin-dir"])
        .arg(system_tests::bin_dir())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (tx, rx) = mpsc::channel();
    let stderr = run.stderr.take().unwrap();
    std::thread::spawn(move || {
        for l in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(l);
        }
    });
    // The run id from the run's first line (`live run ..., run id <id>, folder ...`),
    // then `runtime ls` must list it.
    let id = loop {
        let l = rx
            .recv_timeout(WATCHDOG)
            .expect("the run never said its run id");
        if let Some(rest) = l.split("run id ").nth(1) {
            break rest.split(',').next().unwrap().to_string();
        }
    };
    let start = Instant::now();
    loop {
        let ls = Command::new(bin("runtime")).arg("ls").output().unwrap();
        let text = String::from_utf8_lossy(&ls.stdout).into_owned();
        assert!(ls.status.success(), "runtime ls: {text}");
        if let Some(line) = text.lines().find(|l| l.starts_with(&id)) {
            assert!(line.contains("ellipse.toml"), "the config: {line}");
            assert!(line.contains(" s "), "the age: {line}");
            break;
        }
        assert!(
            start.elapsed() < WATCHDOG,
            "runtime ls never listed {id}:\n{text}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let watch = Command::new(&py)
        .arg(repo().join("examples/python/watch.py"))
        .arg(&id)
        .output()
        .unwrap();
    let st = run.wait().unwrap();
    assert!(
        st.code() == Some(0) || st.code() == Some(3),
        "the run: {st:?}"
    );
    let text = String::from_utf8_lossy(&watch.stdout).into_owned();
    assert!(
        watch.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&watch.stderr)
    );
    let seqs: Vec<u64> = text
        .lines()
        .filter_map(|l| l.strip_prefix("seq "))
        .map(|l| l.split_whitespace().next().unwrap().parse().unwrap())
        .collect();
    // The last period row of the run (the stop row) is the last one received.
    let log = std::fs::read_to_string(out.join("log.csv")).unwrap();
    let last = log.lines().count() as u64 - 2;
    assert!(seqs.len() >= 50, "at least a second of periods: {text}");
    assert_eq!(seqs.last(), Some(&last), "{text}");
    let from = seqs[0];
    assert_eq!(
        seqs,
        (from..=last).collect::<Vec<_>>(),
        "one per period: {text}"
    );
    assert!(text.contains("finished record seen"), "{text}");
    // The pose it printed is the run's: compare one row's X with log.csv's.
    let row: Vec<&str> = log
        .lines()
        .nth(from as usize + 1)
        .unwrap()
        .split(',')
        .collect();
    let x: f64 = row[2].parse().unwrap();
    let printed = text.lines().find(|l| l.starts_with("seq ")).unwrap();
    assert!(
        printed.contains(&format!("x {x:8.4} m")),
        "{printed} vs x = {x}"
    );
    let _ = std::fs::remove_dir_all(&d);
}
