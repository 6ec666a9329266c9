//! The real firmware on the emulated board, over a real pty with the real codec.
//! Without avr-gcc/simavr these tests print a loud SKIP (and fail under CI=true).

mod support;
use hil_gateway::emulator::{self, Emulator};
use hil_gateway::link::{Link, LinkError, Reply};
use hil_gateway::vectors::{asmc_vector_params, parse_asmc_csv};
use hil_gateway::wire::{flags, StateFrame};
use std::io::Read;
use std::time::{Duration, Instant};

fn shared_asmc_vectors() -> Vec<hil_gateway::vectors::AsmcVector> {
    let path = emulator::firmware_dir().join("test/asmc_vectors.csv");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    parse_asmc_csv(&text).unwrap()
}

fn connect(em: &Emulator, params: &hil_gateway::wire::AsmcParams) -> Link {
    // The tests of this binary run in parallel and start emulators: a child forked
    // while a link of another test is open holds that link's fd (and its exclusive
    // flock) until it execs, so reopening a pty just closed can find it busy for a
    // moment (seen once in CI). Busy is retried for up to 2 s; any other error fails.
    let mut tries = 0;
    let mut link = loop {
        match Link::open(
            em.pty().to_str().unwrap(),
            hil_gateway::budget::DEFAULT_BAUD,
        ) {
            Err(LinkError::Busy { .. }) if tries < 40 => {
                tries += 1;
                std::thread::sleep(Duration::from_millis(50));
            }
            other => break other.unwrap(),
        }
    };
    link.handshake(
        params,
        1,
        Duration::from_secs(5),
        Duration::from_millis(200),
    )
    .unwrap();
    link
}

fn exchange(link: &mut Link, s: &StateFrame) -> hil_gateway::wire::CommandFrame {
    // Generous deadline: this is a correctness test, the VM may stall.
    match link
        .exchange(s, Instant::now() + Duration::from_secs(2))
        .unwrap()
    {
        Reply::Command(c) => c,
        Reply::Timeout => panic!("no reply to seq {}", s.seq),
    }
}

#[test]
fn firmware_codec_matches_the_rust_byte_vectors_on_the_avr() {
    let Some(b) =
        support::for_tests("firmware_codec_matches_the_rust_byte_vectors_on_the_avr").unwrap()
    else {
        return;
    };
    let em = Emulator::start(&b.hilsim, &b.codec_test_elf).unwrap();
    let mut port = serialport::new(
        em.pty().to_str().unwrap(),
        hil_gateway::budget::DEFAULT_BAUD,
    )
    .timeout(Duration::from_millis(100))
    .open_native()
    .unwrap();
    let mut text = String::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut buf = [0u8; 256];
    while Instant::now() < deadline {
        if let Ok(n) = port.read(&mut buf) {
            text.push_str(&String::from_utf8_lossy(&buf[..n]));
        }
        if let Some(line) = text
            .lines()
            .find(|l| l.starts_with("CODEC ") && text.contains(&format!("{l}\n")))
        {
            assert!(line.starts_with("CODEC PASS"), "firmware codec: {line}");
            return;
        }
    }
    panic!("no verdict from codec_test.elf within 20 s; got {text:?}");
}

#[test]
fn firmware_reproduces_the_rust_asmc_on_the_shared_vectors() {
    let Some(b) =
        support::for_tests("firmware_reproduces_the_rust_asmc_on_the_shared_vectors").unwrap()
    else {
        return;
    };
    let vectors = shared_asmc_vectors();
    let em = Emulator::start(&b.hilsim, &b.firmware_elf).unwrap();
    for set in 0..2 {
        let mut link = connect(&em, &asmc_vector_params(set));
        let (mut max_u, mut max_rho, mut guards, mut n) = (0.0f64, 0.0f64, 0, 0);
        let mut cycles = Vec::new();
        for v in vectors.iter().filter(|v| v.set == set) {
            let c = exchange(&mut link, &v.state);
            let du = (c.v_mps as f64 - v.v_mps)
                .abs()
                .max((c.w_radps as f64 - v.w_radps).abs());
            let scale_u = 1.0 + v.v_mps.abs().max(v.w_radps.abs());
            let dr = (c.rho1 as f64 - v.rho[0])
                .abs()
                .max((c.rho2 as f64 - v.rho[1]).abs());
            let scale_r = 1.0 + v.rho[0].abs().max(v.rho[1].abs());
            max_u = max_u.max(du / scale_u);
            max_rho = max_rho.max(dr / scale_r);
            assert!(
                du <= 2e-5 * scale_u && dr <= 2e-5 * scale_r,
                "set {set} seq {}: board v={} w={} rho=[{}, {}], Rust v={} w={} rho={:?}",
                v.state.seq,
                c.v_mps,
                c.w_radps,
                c.rho1,
                c.rho2,
                v.v_mps,
                v.w_radps,
                v.rho
            );
            assert_eq!(
                c.flags & flags::GUARD_ACTIVE != 0,
                v.guard,
                "guard flag at seq {}",
                v.state.seq
            );
            assert_eq!(
                c.flags & (flags::NO_PARAMS | flags::NON_FINITE | flags::RX_ERROR),
                0
            );
            guards += v.guard as usize;
            n += 1;
            cycles.push(c.step_cycles);
        }
        cycles.sort_unstable();
        assert!(
            cycles[0] > 1000,
            "the board measured its step: {:?}",
            &cycles[..3]
        );
        eprintln!(
            "set {set}: {n} steps, {guards} guard cases, max rel. error u {max_u:.2e}, rho {max_rho:.2e}, \
             step cycles min {} median {} max {}",
            cycles[0],
            cycles[cycles.len() / 2],
            cycles[cycles.len() - 1]
        );
    }
}

#[test]
fn board_watchdog_zeroes_output_and_says_so_in_the_next_reply() {
    let Some(b) =
        support::for_tests("board_watchdog_zeroes_output_and_says_so_in_the_next_reply").unwrap()
    else {
        return;
    };
    let vectors = shared_asmc_vectors();
    let em = Emulator::start(&b.hilsim, &b.firmware_elf).unwrap();
    let mut params = asmc_vector_params(0);
    params.watchdog_ms = 150;
    let mut link = connect(&em, &params);
    let first = exchange(&mut link, &vectors[0].state);
    assert_eq!(first.flags & flags::WATCHDOG_TRIPPED, 0);
    std::thread::sleep(Duration::from_millis(600));
    let after = exchange(&mut link, &vectors[1].state);
    assert_ne!(after.flags & flags::WATCHDOG_TRIPPED, 0, "{after:?}");
    let next = exchange(&mut link, &vectors[2].state);
    assert_eq!(
        next.flags & flags::WATCHDOG_TRIPPED,
        0,
        "reported once: {next:?}"
    );
}

#[test]
fn state_before_params_gets_a_zero_command_flagged_no_params() {
    let Some(b) =
        support::for_tests("state_before_params_gets_a_zero_command_flagged_no_params").unwrap()
    else {
        return;
    };
    let em = Emulator::start(&b.hilsim, &b.firmware_elf).unwrap();
    let mut link = Link::open(
        em.pty().to_str().unwrap(),
        hil_gateway::budget::DEFAULT_BAUD,
    )
    .unwrap();
    let c = exchange(&mut link, &shared_asmc_vectors()[0].state);
    assert_ne!(c.flags & flags::NO_PARAMS, 0);
    assert_eq!((c.v_mps, c.w_radps), (0.0, 0.0));
}

#[test]
fn a_busy_or_missing_port_is_a_clear_error() {
    let Some(b) = support::for_tests("a_busy_or_missing_port_is_a_clear_error").unwrap() else {
        return;
    };
    let em = Emulator::start(&b.hilsim, &b.firmware_elf).unwrap();
    let path = em.pty().to_str().unwrap();
    let _first = Link::open(path, hil_gateway::budget::DEFAULT_BAUD).unwrap();
    let e = Link::open(path, hil_gateway::budget::DEFAULT_BAUD)
        .err()
        .expect("second open must fail");
    assert!(matches!(e, LinkError::Busy { .. }), "{e}");
    assert!(e.to_string().contains("busy"), "{e}");
    let e = Link::open("/dev/does-not-exist-hil", hil_gateway::budget::DEFAULT_BAUD)
        .err()
        .unwrap();
    assert!(e.to_string().contains("does not exist"), "{e}");
}

#[test]
fn several_emulated_boards_run_at_once_each_on_its_own_pty() {
    let Some(b) =
        support::for_tests("several_emulated_boards_run_at_once_each_on_its_own_pty").unwrap()
    else {
        return;
    };
    let boards: Vec<Emulator> = (0..3)
        .map(|_| Emulator::start(&b.hilsim, &b.firmware_elf).unwrap())
        .collect();
    let mut ptys: Vec<_> = boards.iter().map(|e| e.pty().to_path_buf()).collect();
    ptys.dedup();
    assert_eq!(ptys.len(), 3);
    let v = shared_asmc_vectors();
    for em in &boards {
        let mut link = connect(em, &asmc_vector_params(0));
        let c = exchange(&mut link, &v[0].state);
        assert_eq!(c.seq, v[0].state.seq);
    }
    for mut em in boards {
        assert!(em.stop(), "the harness exits 0 on SIGTERM");
    }
}
