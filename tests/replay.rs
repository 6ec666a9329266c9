//! `lab replay` on a real realtime run: the three stage processes at 50 Hz over shared
//! memory, the controller stalled with SIGSTOP for about 0.4 s and resumed with
//! SIGCONT, then replayed in the lab. The replay must equal the record bit for bit
//! (deadline misses, hold, brake and the stalled controller's late answers included),
//! and a tampered `live.csv` or `log.csv` must be reported at the tampered period.

use std::io::BufRead;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::sync::mpsc;
use std::time::Duration;
use system_tests::{bin, child_pid, scratch, signal};

/// A realtime run of `duration` s whose controller is stopped for 0.4 s after 1.5 s.
fn stalled_run(out: &Path, duration: &str) {
    let mut child = Command::new(bin("runtime"))
        .arg("run")
        .arg(system_tests::config("ellipse.toml"))
        .args(["--clock", "realtime", "--duration", duration, "--out"])
        .arg(out)
        .args(["--quiet", "--no-plots", "--bin-dir"])
        .arg(system_tests::bin_dir())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting runtime run");
    let (tx, rx) = mpsc::channel();
    for pipe in [
        Box::new(child.stdout.take().unwrap()) as Box<dyn std::io::Read + Send>,
        Box::new(child.stderr.take().unwrap()),
    ] {
        let tx = tx.clone();
        std::thread::spawn(move || {
            for l in std::io::BufReader::new(pipe).lines().map_while(Result::ok) {
                let _ = tx.send(l);
            }
        });
    }
    drop(tx);
    let mut said = String::new();
    while !said.contains("all ports connected") {
        match rx.recv_timeout(Duration::from_secs(120)) {
            Ok(l) => said += &(l + "\n"),
            Err(_) => panic!("the run never connected; it said:\n{said}"),
        }
    }
    std::thread::sleep(Duration::from_millis(1500));
    let ctrl = child_pid(child.id(), "controller-proc");
    signal(ctrl, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(400));
    signal(ctrl, libc::SIGCONT);
    let st = child.wait().unwrap();
    said.extend(rx.iter().map(|l| l + "\n"));
    // Exit 3: degraded (the failsafe covered more than 1 % of the periods).
    assert!(
        st.code() == Some(0) || st.code() == Some(3),
        "{st:?}\n{said}"
    );
}

fn replay(dir: &Path) -> Output {
    Command::new(bin("lab"))
        .arg("replay")
        .arg(dir)
        .output()
        .expect("running lab replay")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn copy_run(from: &Path, to: &Path) {
    let _ = std::fs::remove_dir_all(to);
    std::fs::create_dir_all(to).unwrap();
    for f in ["config.toml", "log.csv", "live.csv"] {
        std::fs::copy(from.join(f), to.join(f)).unwrap();
    }
}

/// Rewrite line `seq + 2` (1-based; the header is line 1) of `file` with `edit`.
fn edit_row(dir: &Path, file: &str, seq: usize, edit: impl Fn(&str) -> String) {
    let p = dir.join(file);
    let t = std::fs::read_to_string(&p).unwrap();
    let mut lines: Vec<String> = t.lines().map(str::to_string).collect();
    let new = edit(&lines[seq + 1]);
    assert_ne!(new, lines[seq + 1], "the edit changed nothing");
    lines[seq + 1] = new;
    std::fs::write(&p, lines.join("\n") + "\n").unwrap();
}

fn first_difference(o: &Output) -> Option<u64> {
    let t = text(o);
    let rest = t.split("differ first at period ").nth(1)?;
    rest.split_whitespace().next()?.parse().ok()
}

#[test]
fn a_stalled_realtime_run_replays_bit_for_bit_and_tampering_is_found_at_its_period() {
    let d = scratch("replay", "stall");
    let run = d.join("run");
    stalled_run(&run, "4");

    // The run had what the replay must reproduce: misses, the failsafe, and the
    // stalled controller's late answers to its queued states.
    let live = std::fs::read_to_string(run.join("live.csv")).unwrap();
    let rows: Vec<Vec<&str>> = live
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let count = |col: usize, v: &str| rows.iter().filter(|r| r[col] == v).count();
    assert!(count(2, "missing") >= 5, "missing periods:\n{live}");
    assert!(count(3, "hold") >= 1 && count(3, "brake") >= 1, "{live}");
    let stale_col = rows[0].len() - 1;
    let late_answers = rows.iter().filter(|r| !r[stale_col].is_empty()).count();
    assert!(late_answers >= 1, "no late answers after SIGCONT:\n{live}");

    let o = replay(&run);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("replayed bit for bit"), "{}", text(&o));

    // The first fresh period after the stall, turned into a miss that was held.
    let after = rows
        .iter()
        .position(|r| !r[stale_col].is_empty())
        .expect("a row with late answers");
    let fresh = (after + 5..rows.len())
        .find(|&k| rows[k][2] == "none" && rows[k][3] == "fresh")
        .expect("fresh periods after the stall");
    let t = d.join("tampered-live");
    copy_run(&run, &t);
    edit_row(&t, "live.csv", fresh, |l| {
        l.replacen(",none,fresh,", ",missing,hold,", 1)
    });
    let o = replay(&t);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert_eq!(first_difference(&o), Some(fresh as u64), "{}", text(&o));

    // One bit of one pose in log.csv, in the middle of the stall's aftermath.
    let k = after + 2;
    let t = d.join("tampered-log");
    copy_run(&run, &t);
    edit_row(&t, "log.csv", k, |l| {
        let mut f: Vec<String> = l.split(',').map(str::to_string).collect();
        let x: f64 = f[2].parse().unwrap();
        f[2] = format!("{:?}", f64::from_bits(x.to_bits() ^ 1));
        f.join(",")
    });
    let o = replay(&t);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert_eq!(first_difference(&o), Some(k as u64), "{}", text(&o));
    assert!(text(&o).contains("x_m: recorded"), "{}", text(&o));

    // Bad input: a live.csv of another config (the rate changed), and a folder from
    // a version before `stale_seqs`.
    let t = d.join("other-config");
    copy_run(&run, &t);
    let cfg = std::fs::read_to_string(t.join("config.toml")).unwrap();
    let other = cfg.replace("rate_hz = 50.0", "rate_hz = 40.0");
    assert_ne!(cfg, other, "config.toml has no `rate_hz = 50.0`");
    std::fs::write(t.join("config.toml"), other).unwrap();
    let o = replay(&t);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("from another config"), "{}", text(&o));

    let t = d.join("older");
    copy_run(&run, &t);
    let old: String = std::fs::read_to_string(t.join("live.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string() + "\n")
        .collect();
    std::fs::write(t.join("live.csv"), old).unwrap();
    let o = replay(&t);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("older version"), "{}", text(&o));
    let _ = std::fs::remove_dir_all(&d);
}
