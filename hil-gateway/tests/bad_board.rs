//! Boards that answer wrongly, and a port that goes away and comes back.

mod support;
use asmc_cbf::config::{HilConfig, LinkLoss};
use hil_gateway::emulator::Emulator;
use hil_gateway::gateway::{Gateway, Source, Step};
use hil_gateway::link::{Link, LinkError};
use hil_gateway::wire::{encode_vec, Ack, AsmcParams, Decoder, Message, FIRMWARE_VERSION};
use std::io::{Read, Write};
use std::time::Duration;

/// A fake board on a pty that answers every Params with `ack(params)`.
fn fake_board(
    ack: impl Fn(&hil_gateway::wire::Params) -> Ack + Send + 'static,
) -> (String, std::thread::JoinHandle<()>) {
    let (mut m, mut s) = (0, 0);
    let mut name = [0 as libc::c_char; 128];
    // SAFETY: openpty fills two fds and a NUL-terminated name.
    assert_eq!(
        unsafe {
            libc::openpty(
                &mut m,
                &mut s,
                name.as_mut_ptr(),
                std::ptr::null(),
                std::ptr::null(),
            )
        },
        0
    );
    // SAFETY: NUL-terminated by openpty; the fds become owned files.
    let (path, mut master, slave) = unsafe {
        (
            std::ffi::CStr::from_ptr(name.as_ptr())
                .to_string_lossy()
                .into_owned(),
            <std::fs::File as std::os::fd::FromRawFd>::from_raw_fd(m),
            <std::fs::File as std::os::fd::FromRawFd>::from_raw_fd(s),
        )
    };
    let t = std::thread::spawn(move || {
        let _slave = slave;
        let mut d = Decoder::new();
        let mut buf = [0u8; 256];
        let mut answered = 0;
        while answered < 1 {
            let Ok(n) = master.read(&mut buf) else { return };
            let mut out = Vec::new();
            d.feed(&buf[..n], |r| {
                if let Ok(Message::Params(p)) = r {
                    out.push(encode_vec(&Message::Ack(ack(&p))));
                }
            });
            for f in out {
                let _ = master.write_all(&f);
                answered += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(200));
    });
    (path, t)
}

fn params() -> AsmcParams {
    AsmcParams::from_config(&Default::default(), 2.0, [0.0; 2], 100, 0.02)
}

#[test]
fn a_board_with_another_firmware_version_is_refused_naming_both_versions() {
    let (path, t) = fake_board(|p| Ack {
        seq: p.seq,
        firmware_version: 99,
        params_crc: p.asmc.checksum(),
        flags: 0,
    });
    let mut link = Link::open(&path, hil_gateway::budget::DEFAULT_BAUD).unwrap();
    let e = link
        .handshake(
            &params(),
            1,
            Duration::from_secs(2),
            Duration::from_millis(200),
        )
        .unwrap_err();
    assert!(
        matches!(
            e,
            LinkError::Version {
                got: 99,
                want: FIRMWARE_VERSION,
                ..
            }
        ),
        "{e}"
    );
    assert!(
        e.to_string().contains("version 99") && e.to_string().contains("make -C firmware upload"),
        "{e}"
    );
    t.join().unwrap();
}

#[test]
fn a_board_holding_other_parameters_is_refused_naming_both_checksums() {
    let (path, t) = fake_board(|p| Ack {
        seq: p.seq,
        firmware_version: FIRMWARE_VERSION,
        params_crc: p.asmc.checksum() ^ 0x0101,
        flags: 0,
    });
    let mut link = Link::open(&path, hil_gateway::budget::DEFAULT_BAUD).unwrap();
    let e = link
        .handshake(
            &params(),
            1,
            Duration::from_secs(2),
            Duration::from_millis(200),
        )
        .unwrap_err();
    assert!(matches!(e, LinkError::Checksum { .. }), "{e}");
    assert!(e.to_string().contains("checksum"), "{e}");
    t.join().unwrap();
}

#[test]
fn a_silent_port_is_a_clear_no_ack_error_naming_the_baud() {
    let (mut m, mut s) = (0, 0);
    let mut name = [0 as libc::c_char; 128];
    // SAFETY: openpty fills two fds and a NUL-terminated name; nobody answers on them.
    assert_eq!(
        unsafe {
            libc::openpty(
                &mut m,
                &mut s,
                name.as_mut_ptr(),
                std::ptr::null(),
                std::ptr::null(),
            )
        },
        0
    );
    // SAFETY: NUL-terminated by openpty.
    let path = unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) }
        .to_string_lossy()
        .into_owned();
    let mut link = Link::open(&path, hil_gateway::budget::DEFAULT_BAUD).unwrap();
    let e = link
        .handshake(
            &params(),
            1,
            Duration::from_millis(600),
            Duration::from_millis(200),
        )
        .unwrap_err();
    assert!(matches!(e, LinkError::NoAck { .. }), "{e}");
    assert!(e.to_string().contains("BAUD=1000000"), "{e}");
    // SAFETY: closing our fds.
    unsafe {
        libc::close(m);
        libc::close(s);
    }
}

#[test]
fn the_gateway_takes_over_when_the_port_vanishes_and_reconnects_when_it_comes_back() {
    let Some(b) = support::for_tests(
        "the_gateway_takes_over_when_the_port_vanishes_and_reconnects_when_it_comes_back",
    )
    .unwrap() else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("hil-port-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let port = dir.join("board");
    let mut em = Emulator::start_linked(&b.hilsim, &b.firmware_elf, Some(&port)).unwrap();
    let s = asmc_cbf::Scenario::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/hil-sim.toml"
    ))
    .unwrap()
    .with(|raw| {
        raw.hil = Some(HilConfig {
            emulator: false,
            port: Some(port.display().to_string()),
            reply_timeout_ms: 19.0,
            link_loss_periods: 3,
            on_link_loss: LinkLoss::Takeover,
            ..HilConfig::default()
        })
    })
    .unwrap();
    let mut g = Gateway::connect(&s).unwrap();
    let pose = s.initial();
    let mut k = 0u64;
    let mut step = |g: &mut Gateway| {
        let r = s.reference().sample(k as f64 * s.dt_s());
        k += 1;
        std::thread::sleep(Duration::from_millis(20));
        g.step(k, &r, &pose, s.dt_s())
    };
    let mut board = 0;
    for _ in 0..50 {
        if matches!(step(&mut g), Step::Publish(o) if o.source == Source::Board) {
            board += 1;
            if board == 5 {
                break;
            }
        }
    }
    assert_eq!(board, 5, "the board answers");
    assert!(em.stop(), "harness stops cleanly");
    assert!(!port.exists(), "the harness removed its link");
    let mut host = 0;
    for _ in 0..10 {
        if let Step::Publish(o) = step(&mut g) {
            assert_eq!(o.source, Source::Host);
            host += 1;
        }
    }
    assert!(
        host >= 7,
        "taken over within 3 periods: {host} host periods of 10"
    );
    let _em2 = Emulator::start_linked(&b.hilsim, &b.firmware_elf, Some(&port)).unwrap();
    let mut back = false;
    for _ in 0..100 {
        if matches!(step(&mut g), Step::Publish(o) if o.source == Source::Board) {
            back = true;
            break;
        }
    }
    assert!(back, "the board came back: {:?}", g.stats);
    assert_eq!(g.stats.reconnects, 1);
    assert!(g.stats.port_errors >= 1);
    let _ = std::fs::remove_dir_all(&dir);
}
