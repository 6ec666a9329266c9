//! Does the emulated board's UART take the time a real one would? The round trip must
//! grow with the frame size as the wire time predicts, at 1 Mbaud and at 250 kbaud.
//!
//! The host sends each state frame after N padding zeros (empty frames, which the
//! board skips), N = 0..200, and the harness (`hilsim --trace`) logs the simulated
//! cycle of every byte entering the board's receiver and leaving its transmitter.
//! Simulated cycles are deterministic, so the test asserts on them (wall-clock times
//! on this VM stall by tens of ms; they are printed, not asserted):
//! - the simulated round trip (first byte in -> last reply byte out) grows by the time
//!   of one byte per padding byte, within 10 %;
//! - the reply's bytes leave one byte time apart.
//!
//! simavr 1.6 counts 11 bits per 8N1 byte (a parity bit it adds whether or not parity
//! is on): 11 us a byte at 1 Mbaud, where a real UART takes 10. Measured here: 11.9 us
//! a received byte and 11.5 us between sent ones (the firmware's poll of UDRE adds a
//! few cycles, which a real UART's double buffer hides), so the emulated wire is
//! ~15-20 % slower than a real board's; the test pins 11 bits within 10 %, so a simavr
//! that changes it shows up here.

mod support;
use hil_gateway::budget::{baud_error, BOARD_F_CPU};
use hil_gateway::emulator::Emulator;
use hil_gateway::vectors::asmc_vector_params;
use hil_gateway::wire::{encode_vec, Decoder, Message, Params, StateFrame};
use std::time::{Duration, Instant};

/// Bits simavr 1.6 times per 8N1 byte.
const SIMAVR_BITS_PER_BYTE: f64 = 11.0;

fn state(seq: u16) -> StateFrame {
    StateFrame {
        seq,
        dx_m: 0.1,
        dy_m: -0.05,
        thd_rad: 1.5707964,
        vxd_mps: 0.0,
        vyd_mps: 1.5,
        wd_radps: 0.33333334,
        theta_rad: 1.5,
        flags: 0,
    }
}

/// Write `bytes`, then read until a message satisfying `want` decodes (or 5 s pass).
fn request(
    port: &mut dyn serialport::SerialPort,
    dec: &mut Decoder,
    bytes: &[u8],
    want: impl Fn(&Message) -> bool,
) -> Duration {
    let t0 = Instant::now();
    port.write_all(bytes).unwrap();
    let mut buf = [0u8; 256];
    while t0.elapsed() < Duration::from_secs(5) {
        let n = match port.read(&mut buf) {
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => 0,
            Err(e) => panic!("reading the board: {e}"),
        };
        let mut done = false;
        dec.feed(&buf[..n], |r| done |= r.as_ref().is_ok_and(&want));
        if done {
            return t0.elapsed();
        }
    }
    panic!("no reply within 5 s");
}

/// One exchange as the trace shows it: simulated cycles.
#[derive(Debug)]
struct Seen {
    up_bytes: usize,
    first_up: u64,
    down: Vec<u64>,
}

fn parse_trace(text: &str) -> Vec<Seen> {
    let mut out: Vec<Seen> = Vec::new();
    let mut in_reply = true;
    for line in text.lines() {
        let mut it = line.split_whitespace();
        let (Some(dir), Some(cycle)) = (it.next(), it.next().and_then(|c| c.parse().ok())) else {
            continue;
        };
        match dir {
            "u" => {
                if in_reply {
                    out.push(Seen {
                        up_bytes: 0,
                        first_up: cycle,
                        down: Vec::new(),
                    });
                    in_reply = false;
                }
                if let Some(s) = out.last_mut() {
                    s.up_bytes += 1;
                }
            }
            "d" => {
                in_reply = true;
                if let Some(s) = out.last_mut() {
                    s.down.push(cycle);
                }
            }
            _ => {}
        }
    }
    out
}

fn measure(baud: u32) -> Option<(f64, f64)> {
    let b = support::for_tests_at("emulated_uart_times_bytes_at_the_baud", baud).unwrap()?;
    let trace = std::env::temp_dir().join(format!(
        "hil-byte-timing-{}-{baud}.trace",
        std::process::id()
    ));
    let mut em = Emulator::start_traced(&b.hilsim, &b.firmware_elf, &trace).unwrap();
    let mut port = serialport::new(em.pty().to_str().unwrap(), baud)
        .timeout(Duration::from_millis(20))
        .open_native()
        .unwrap();
    let mut dec = Decoder::new();
    let params = Message::Params(Params {
        seq: 1,
        asmc: asmc_vector_params(0),
    });
    request(&mut port, &mut dec, &encode_vec(&params), |m| {
        matches!(m, Message::Ack(_))
    });
    let pads = [0usize, 50, 100, 200];
    let mut sent = Vec::new();
    let mut wall = Vec::new();
    for rep in 0..4u16 {
        for (i, &pad) in pads.iter().enumerate() {
            let seq = 10 * rep + i as u16;
            let mut bytes = vec![0u8; pad];
            bytes.extend_from_slice(&encode_vec(&Message::State(state(seq))));
            let n = bytes.len();
            let dt = request(
                &mut port,
                &mut dec,
                &bytes,
                |m| matches!(m, Message::Command(c) if c.seq == seq),
            );
            sent.push(n);
            wall.push((n, dt));
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    drop(port);
    assert!(em.stop(), "the harness exits 0 on SIGTERM");
    let text = std::fs::read_to_string(&trace).unwrap();
    let _ = std::fs::remove_file(&trace);
    let seen = parse_trace(&text);
    // The first exchange is the handshake.
    assert_eq!(seen.len(), 1 + sent.len(), "exchanges in the trace");
    let seen = &seen[1..];
    let byte_cycles = SIMAVR_BITS_PER_BYTE * BOARD_F_CPU as f64 / baud_error(baud).actual;
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    let mut gaps = Vec::new();
    for (s, &n) in seen.iter().zip(&sent) {
        assert_eq!(s.up_bytes, n, "every byte sent reached the UART: {s:?}");
        let last = *s.down.last().expect("a reply");
        xs.push(n as f64);
        ys.push((last - s.first_up) as f64);
        gaps.extend(s.down.windows(2).map(|w| (w[1] - w[0]) as f64));
    }
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let sxy: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = xs.iter().map(|x| (x - mx) * (x - mx)).sum();
    let slope = sxy / sxx;
    gaps.sort_by(f64::total_cmp);
    let gap = gaps[gaps.len() / 2];
    let frame = sent[0];
    let rtt0 = my - slope * (mx - frame as f64);
    eprintln!(
        "{baud} baud: simulated round trip grows {slope:.1} cycles a byte ({:.2} us; \
         predicted {byte_cycles:.1} at simavr's 11 bits, {:.1} at a real UART's 10), reply \
         bytes {gap:.0} cycles apart; a {frame} B state frame's round trip {:.3} ms simulated",
        slope / 16.0,
        byte_cycles * 10.0 / 11.0,
        rtt0 / 16e3
    );
    for (n, dt) in &wall {
        eprintln!(
            "  wall clock: {n} B up, round trip {:.3} ms",
            dt.as_secs_f64() * 1e3
        );
    }
    assert!(
        (slope / byte_cycles - 1.0).abs() < 0.1,
        "{baud} baud: the round trip grows {slope:.1} cycles a padding byte, the wire time \
         predicts {byte_cycles:.1}"
    );
    assert!(
        (gap / byte_cycles - 1.0).abs() < 0.1,
        "{baud} baud: reply bytes {gap} cycles apart, predicted {byte_cycles:.1}"
    );
    Some((slope, gap))
}

#[test]
fn emulated_uart_times_bytes_at_the_baud() {
    let Some((fast, _)) = measure(1_000_000) else {
        return;
    };
    let Some((slow, _)) = measure(250_000) else {
        return;
    };
    // A quarter of the baud: four times the time per byte.
    assert!((slow / fast / 4.0 - 1.0).abs() < 0.1, "{slow} / {fast}");
}
