//! `hil-gateway probe --port PORT [--baud B]`: the first thing to run with a real
//! board. It checks, in this order, and stops at the first failure with a message that
//! names what was expected and what came back:
//!
//! 1. the baud: the board (16 MHz, U2X) must make it within 2.5 %, and one period's
//!    frames must fit the link budget at it;
//! 2. the port: it exists, is a tty, is not held by another program; on Linux, an FTDI
//!    adapter whose `latency_timer` is over 1 ms gets a warning with the command that
//!    lowers it (the default 16 ms alone breaks a 50 Hz loop);
//! 3. the handshake, retried until `hil.connect_timeout_s` (an UNO resets when the port
//!    opens and its bootloader listens for ~1 s first): firmware protocol version,
//!    the checksum of the parameters the board stored against the config's, the baud;
//! 4. `--periods` (500) closed-loop periods at the config's rate: the round-trip
//!    histogram, the board's step time, and the link-budget verdict on the measured p99.
//!
//! `--emulator` runs the same against the emulated board (the firmware built for the
//! baud, on simavr). Exit status: 0 all good, 1 a check failed, 2 bad arguments.

use crate::bench::{closed_loop, line};
use crate::budget::{baud_error, LinkBudget};
use crate::emulator::{self, Emulator};
use crate::gateway::Gateway;
use crate::link::Link;
use crate::wire::{AsmcParams, FIRMWARE_VERSION};
use anyhow::{bail, Context, Result};
use asmc_cbf::config::HilConfig;
use asmc_cbf::Scenario;
use hdrhistogram::Histogram;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(clap::Parser, Debug)]
#[command(
    name = "hil-gateway probe",
    about = "Check a board before a HIL run: baud, port, firmware, parameters, round trip"
)]
struct Args {
    /// Serial port of the board (default: the config's hil.port).
    #[arg(long)]
    port: Option<String>,
    /// UART baud (default: the config's hil.baud); the firmware must be built with the
    /// same `make -C firmware BAUD=`.
    #[arg(long)]
    baud: Option<u32>,
    /// Scenario whose [controller.asmc] and [hil] the board is checked against.
    #[arg(long, default_value = "configs/hil.toml")]
    config: PathBuf,
    /// Closed-loop periods to run after the handshake.
    #[arg(long, default_value_t = 500)]
    periods: u64,
    /// Probe the emulated board (firmware on simavr) instead of a port.
    #[arg(long)]
    emulator: bool,
}

/// On Linux, the warning for an FTDI USB-serial adapter whose latency timer (the time
/// it holds received bytes before sending a USB packet) is over 1 ms, or `None`. `sys`
/// is `/sys` (a parameter so the check can be tried on a copy of the layout).
pub fn ftdi_latency_warning(port: &str, sys: &Path) -> Option<String> {
    let dev = std::fs::canonicalize(port).unwrap_or_else(|_| PathBuf::from(port));
    let name = dev.file_name()?.to_str()?.to_string();
    let timer = sys
        .join("bus/usb-serial/devices")
        .join(&name)
        .join("latency_timer");
    let ms: u32 = std::fs::read_to_string(&timer).ok()?.trim().parse().ok()?;
    (ms > 1).then(|| {
        format!(
            "warning: {port} is an FTDI adapter with latency_timer = {ms} ms: it holds every reply \
             up to {ms} ms{}; lower it to 1 ms with\n    echo 1 | sudo tee {}\n\
             (lasts until it is unplugged; a udev rule makes it permanent)",
            if ms >= 10 {
                ", which alone breaks a 50 Hz loop"
            } else {
                ""
            },
            timer.display()
        )
    })
}

fn load(path: &Path) -> Result<Scenario> {
    let found = if path.exists() || path.is_absolute() {
        path.to_path_buf()
    } else {
        // Run from elsewhere than the repository root: the checkout's configs/.
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join(path)
    };
    Scenario::load(&found).with_context(|| format!("loading {}", path.display()))
}

fn histogram(h: &Histogram<u64>) {
    let edges_ms = [
        0.0,
        0.5,
        1.0,
        1.5,
        2.0,
        2.5,
        3.0,
        4.0,
        5.0,
        10.0,
        20.0,
        f64::INFINITY,
    ];
    let total = h.len().max(1);
    println!("round trip histogram ({} replies):", h.len());
    for w in edges_ms.windows(2) {
        let lo = (w[0] * 1e6) as u64;
        let hi = if w[1].is_finite() {
            (w[1] * 1e6) as u64
        } else {
            u64::MAX
        };
        let n: u64 = h
            .iter_recorded()
            .filter(|v| (lo..hi).contains(&v.value_iterated_to()))
            .map(|v| v.count_at_value())
            .sum();
        let bar = "#".repeat((n * 50).div_ceil(total) as usize);
        let label = if w[1].is_finite() {
            format!("{:>5.1} - {:<4.1} ms", w[0], w[1])
        } else {
            format!("{:>5.1} ms and over", w[0])
        };
        println!("  {label:<18} {n:>6}  {bar}");
    }
}

/// The baud rate the board makes and the link budget of one period; an error when the
/// gateway would refuse the configuration.
fn print_budget(baud: u32, period: f64, cfg: &HilConfig) -> Result<()> {
    let rate = baud_error(baud);
    println!(
        "baud: {baud} requested; the board (16 MHz, U2X, UBRR {}) makes {:.0} ({:+.2} %)",
        rate.ubrr,
        rate.actual,
        rate.error * 100.0
    );
    let budget = LinkBudget::new(baud, period);
    budget.check(cfg.max_link_load, cfg.reply_timeout_ms * 1e-3)?;
    println!(
        "link budget: {} B up + {} B down = {:.2} ms on the wire per {:.1} ms period ({:.1} %)",
        budget.up_bytes,
        budget.down_bytes,
        budget.wire_s * 1e3,
        period * 1e3,
        budget.wire_s / period * 100.0
    );
    Ok(())
}

/// The probe; prints as it goes. `Ok(false)`: the link-budget verdict failed.
fn run(args: &Args) -> Result<bool> {
    let s = load(&args.config)?;
    let cfg = s.hil().cloned().unwrap_or_default();
    let baud = args.baud.unwrap_or(cfg.baud);
    let period = s.dt_s();
    print_budget(baud, period, &cfg)?;

    let em = if args.emulator {
        let built = emulator::build(baud)?;
        Some(Emulator::start(&built.hilsim, &built.firmware_elf)?)
    } else {
        None
    };
    let port = match (&em, &args.port, &cfg.port) {
        (Some(e), _, _) => e.pty().display().to_string(),
        (None, Some(p), _) | (None, None, Some(p)) => p.clone(),
        (None, None, None) => bail!(
            "no port: give --port (e.g. /dev/ttyACM0 for an UNO, /dev/ttyUSB0 for a CH340 or \
             FTDI clone) or set hil.port in {}",
            args.config.display()
        ),
    };
    println!(
        "port: {port}{}",
        if em.is_some() {
            " (emulated board)"
        } else {
            ""
        }
    );
    if let Some(w) = ftdi_latency_warning(&port, Path::new("/sys")) {
        println!("{w}");
    }
    let params = AsmcParams::from_config(
        &s.controllers().asmc,
        s.limits().w_max_radps,
        [0.0; 2],
        cfg.board_watchdog_ms.min(65_535) as u16,
        period,
    );
    let t0 = Instant::now();
    let mut link = Link::open(&port, baud)?;
    let ack = link.handshake(
        &params,
        1,
        Duration::from_secs_f64(cfg.connect_timeout_s),
        Duration::from_millis(250),
    )?;
    println!(
        "board: answered after {} ms ({} bad frames before, e.g. from a resetting board's \
         bootloader); firmware protocol version {} (this gateway: {FIRMWARE_VERSION}); \
         parameter checksum {:#06x} (config {}: {:#06x}, equal); {baud} baud",
        t0.elapsed().as_millis(),
        link.decoder.stats.bad_frames(),
        ack.firmware_version,
        ack.params_crc,
        args.config.display(),
        params.checksum()
    );

    let run = s
        .with(|raw| {
            raw.hil = Some(HilConfig {
                port: Some(port.clone()),
                baud,
                emulator: false,
                ..cfg.clone()
            })
        })
        .context("the probe's link settings")?;
    let mut g = Gateway::with_link(&run, link)?;
    g.count_losses_only();
    let (lost, late) = closed_loop(&mut g, &run, args.periods);
    let (l, d) = g.link_stats();
    histogram(&g.rtt_ns);
    line("serial round trip", &g.rtt_ns, 1e6, "ms");
    line("board step (cycles)", &g.step_cycles, 1.0, "cy");
    line("board step at 16 MHz", &g.step_cycles, 16.0, "us");
    println!(
        "{} periods: {} replies, {lost} lost ({} timeouts, {} bad frames, {} stale), {late} ticks \
         more than a period late",
        args.periods,
        l.replies,
        l.timeouts,
        d.bad_frames(),
        l.stale_replies
    );
    let p99_ms = g.rtt_ns.value_at_quantile(0.99) as f64 / 1e6;
    let allowed_ms = cfg.max_link_load * period * 1e3;
    let ok = lost == 0 && l.replies > 0 && p99_ms <= allowed_ms;
    println!(
        "verdict: {}: p99 round trip {p99_ms:.2} ms = {:.1} % of the {:.1} ms period (hil.max_link_load \
         allows {:.0} %), {lost} lost replies{}",
        if ok { "OK" } else { "FAIL" },
        p99_ms / (period * 1e3) * 100.0,
        period * 1e3,
        cfg.max_link_load * 100.0,
        if ok {
            "; next: cargo run --release -p runtime -- run configs/hil.toml"
        } else {
            "; see the README's hardware section"
        }
    );
    drop(g);
    drop(em);
    Ok(ok)
}

/// Entry point of `hil-gateway probe`.
pub fn main(argv: &[String]) -> std::process::ExitCode {
    use clap::Parser;
    let args = match Args::try_parse_from(
        std::iter::once("hil-gateway probe".to_string()).chain(argv.iter().cloned()),
    ) {
        Ok(a) => a,
        Err(e) => {
            let _ = e.print();
            return std::process::ExitCode::from(2);
        }
    };
    match run(&args) {
        Ok(true) => std::process::ExitCode::SUCCESS,
        Ok(false) => std::process::ExitCode::FAILURE,
        Err(e) => {
            eprintln!("error: hil-gateway probe: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fake_sys(name: &str, ms: &str) -> PathBuf {
        let root =
            std::env::temp_dir().join(format!("hil-probe-sys-{}-{name}", std::process::id()));
        let dir = root.join("bus/usb-serial/devices").join(name);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("latency_timer"), ms).unwrap();
        root
    }

    #[test]
    fn an_ftdi_latency_timer_over_1_ms_is_warned_with_the_command_that_lowers_it() {
        let sys = fake_sys("ttyUSB7", "16\n");
        let w = ftdi_latency_warning("/dev/ttyUSB7", &sys).expect("a warning");
        assert!(
            w.contains("latency_timer = 16 ms") && w.contains("breaks a 50 Hz loop"),
            "{w}"
        );
        assert!(
            w.contains("echo 1 | sudo tee") && w.contains("ttyUSB7/latency_timer"),
            "{w}"
        );
        let sys = fake_sys("ttyUSB8", "1\n");
        assert_eq!(ftdi_latency_warning("/dev/ttyUSB8", &sys), None);
        // Not an FTDI adapter (no latency_timer): nothing to say.
        assert_eq!(ftdi_latency_warning("/dev/ttyACM0", &sys), None);
    }
}
