//! `hil-gateway probe`, the binary, as a user runs it: against the emulated board, and
//! against what a user may point it at by mistake (a file, a missing port, a baud the
//! board cannot make, a port that answers with garbage). Each wrong input must end in
//! a clear error naming what was expected and what came back, never a hang.
//!
//! The verdict line depends on this VM's scheduling (it judges the measured p99), so
//! the test checks that it is printed and agrees with the exit status, not which it is.

mod support;
use std::io::{Read, Write};
use std::process::{Command, Output};

fn probe(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hil-gateway"))
        .arg("probe")
        .args(args)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .output()
        .unwrap()
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn probe_on_the_emulated_board_reports_firmware_checksum_baud_histogram_and_verdict() {
    if support::for_tests("probe_on_the_emulated_board")
        .unwrap()
        .is_none()
    {
        return;
    }
    let o = probe(&["--emulator", "--periods", "100"]);
    let (out, err) = text(&o);
    assert!(
        out.contains("firmware protocol version 3 (this gateway: 3)"),
        "{out}\n{err}"
    );
    let crc = out
        .split("parameter checksum ")
        .nth(1)
        .and_then(|t| t.get(..6))
        .expect("a checksum");
    assert!(
        out.contains(&format!("configs/hil.toml: {crc}, equal")),
        "{out}"
    );
    assert!(out.contains("UBRR 1) makes 1000000 (+0.00 %)"), "{out}");
    let replies: u64 = out
        .split("100 periods: ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|n| n.parse().ok())
        .expect("the periods line");
    assert!(
        out.contains(&format!("round trip histogram ({replies} replies)")),
        "{out}"
    );
    // The histogram's rows hold every reply.
    let rows: u64 = out
        .lines()
        .skip_while(|l| !l.starts_with("round trip histogram"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .map(|l| {
            l.split_whitespace()
                .find_map(|w| w.parse::<u64>().ok().filter(|_| !w.contains('.')))
                .unwrap_or(0)
        })
        .sum();
    assert_eq!(rows, replies, "{out}");
    assert!(out.contains("board step (cycles)"), "{out}");
    let ok = out.contains("verdict: OK");
    assert!(ok || out.contains("verdict: FAIL"), "{out}");
    assert_eq!(
        o.status.success(),
        ok,
        "exit status follows the verdict: {out}\n{err}"
    );
}

#[test]
fn a_port_that_is_a_file_or_missing_is_a_clear_error() {
    let file = std::env::temp_dir().join(format!("hil-probe-not-a-tty-{}", std::process::id()));
    std::fs::write(&file, b"x").unwrap();
    let o = probe(&["--port", file.to_str().unwrap()]);
    let (_, err) = text(&o);
    let _ = std::fs::remove_file(&file);
    assert!(!o.status.success());
    assert!(
        err.contains("is not a serial port (a tty) but a regular file"),
        "{err}"
    );
    let o = probe(&["--port", "/dev/does-not-exist-hil-probe"]);
    let (_, err) = text(&o);
    assert!(!o.status.success());
    assert!(
        err.contains("/dev/does-not-exist-hil-probe does not exist"),
        "{err}"
    );
}

#[test]
fn a_baud_the_board_cannot_make_is_refused_before_the_port_is_touched() {
    let o = probe(&[
        "--port",
        "/dev/does-not-exist-hil-probe",
        "--baud",
        "230400",
    ]);
    let (out, err) = text(&o);
    assert!(!o.status.success());
    assert!(
        out.contains("makes 222222 (-3.55 %)") && err.contains("cannot make 230400 baud"),
        "{out}\n{err}"
    );
}

#[test]
fn a_port_answering_garbage_is_refused_within_the_connect_timeout_showing_what_came_back() {
    let (m, s, path) = hil_gateway::proxy::openpty().unwrap();
    // SAFETY: both fds are ours from here on.
    let (mut master, slave) = unsafe {
        (
            <std::fs::File as std::os::fd::FromRawFd>::from_raw_fd(m),
            <std::fs::File as std::os::fd::FromRawFd>::from_raw_fd(s),
        )
    };
    // What a board at another baud sends: bytes, never a valid frame.
    let board = std::thread::spawn(move || {
        let _slave = slave;
        let mut buf = [0u8; 256];
        for _ in 0..200 {
            match master.read(&mut buf) {
                Ok(0) | Err(_) => return,
                Ok(_) => {
                    if master.write_all(&[0xf0, 0x8c, 0x3e, 0xff, 0x00]).is_err() {
                        return;
                    }
                }
            }
        }
    });
    let o = probe(&["--port", &path]);
    let (_, err) = text(&o);
    assert!(!o.status.success());
    assert!(
        err.contains("did not acknowledge the parameters")
            && err.contains("expected an Ack frame of firmware protocol 3")
            && err.contains("bytes came back")
            && err.contains("first: f0 8c 3e ff 00"),
        "{err}"
    );
    drop(board); // detached: it blocks on the pty until the test process ends
}
