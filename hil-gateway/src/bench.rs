//! `hil-gateway bench`: the serial round trip to the emulated board and the board's
//! own controller step time, measured in one run.
//!
//! Two measurements, one after another:
//! 1. **floor**: the same frame sizes bounced off a plain pty echo thread (no board,
//!    no baud pacing): what this host's pty path costs by itself.
//! 2. **board**: the real firmware on simavr at wall-clock speed, driven in closed loop
//!    on the paper's ellipse at the configured rate (absolute-deadline ticker): the
//!    round trip from writing the state frame to decoding the command frame, and the
//!    step cycles the board measured on Timer1 (clk/1), in microseconds at 16 MHz.
//!
//! Percentiles come from HdrHistograms; the VM this was written on stalls now and then,
//! so max is reported, never asserted.

use crate::budget::LinkBudget;
use crate::emulator::{self, Emulator};
use crate::gateway::{Gateway, Step};
use crate::link::Link;
use anyhow::{Context, Result};
use asmc_cbf::config::HilConfig;
use asmc_cbf::{Command, Pose, Scenario};
use hdrhistogram::Histogram;
use std::time::{Duration, Instant};

#[derive(clap::Parser, Debug)]
#[command(
    name = "hil-gateway bench",
    about = "Serial round trip and board step time on the emulated board"
)]
struct Args {
    /// Length of the board measurement, s.
    #[arg(long, default_value_t = 20.0)]
    duration: f64,
    /// UART baud (the firmware is built for it).
    #[arg(long, default_value_t = crate::budget::DEFAULT_BAUD)]
    baud: u32,
    /// Loop rate, Hz.
    #[arg(long, default_value_t = 50.0)]
    rate_hz: f64,
    /// Write the numbers as JSON here.
    #[arg(long)]
    out: Option<std::path::PathBuf>,
}

fn pct(h: &Histogram<u64>, scale: f64) -> serde_json::Value {
    serde_json::json!({
        "p50": h.value_at_quantile(0.5) as f64 / scale,
        "p90": h.value_at_quantile(0.9) as f64 / scale,
        "p99": h.value_at_quantile(0.99) as f64 / scale,
        "p999": h.value_at_quantile(0.999) as f64 / scale,
        "max": h.max() as f64 / scale,
        "count": h.len(),
    })
}

pub(crate) fn line(name: &str, h: &Histogram<u64>, scale: f64, unit: &str) {
    println!(
        "{name:<28} p50 {:>8.3} {unit}  p90 {:>8.3}  p99 {:>8.3}  p99.9 {:>8.3}  max {:>8.3}  (n = {})",
        h.value_at_quantile(0.5) as f64 / scale,
        h.value_at_quantile(0.9) as f64 / scale,
        h.value_at_quantile(0.99) as f64 / scale,
        h.value_at_quantile(0.999) as f64 / scale,
        h.max() as f64 / scale,
        h.len()
    );
}

/// Round trip of `up`/`down`-byte bursts over a bare pty with an echo thread on the
/// master side, the host side opened exactly as the gateway opens a board.
fn pty_floor(up: usize, down: usize, n: usize) -> Result<Histogram<u64>> {
    use std::io::{Read, Write};
    let (m, s, path) = crate::proxy::openpty().context("openpty")?;
    // SAFETY: `m` is an fd we own from here on.
    let mut master = unsafe { <std::fs::File as std::os::fd::FromRawFd>::from_raw_fd(m) };
    let mut port = serialport::new(&path, crate::budget::DEFAULT_BAUD)
        .timeout(Duration::from_secs(5))
        .open_native()
        .with_context(|| format!("opening {path}"))?;
    // Our own slave fd stays open until the end (as the emulator harness does), so the
    // master never sees a hangup.
    let _slave = unsafe { <std::fs::File as std::os::fd::FromRawFd>::from_raw_fd(s) };
    let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
    let echo = std::thread::spawn(move || {
        let mut buf = vec![0u8; up];
        let reply = vec![0x55u8; down];
        for _ in 0..n {
            if let Err(e) = master
                .read_exact(&mut buf)
                .and_then(|_| master.write_all(&reply))
            {
                eprintln!("hil-gateway bench: pty echo stopped: {e}");
                return;
            }
        }
        // Keep the master open until the last reply is read: a hangup seen together
        // with the data makes serialport report a broken pipe.
        let _ = done_rx.recv();
    });
    let mut h = Histogram::<u64>::new_with_bounds(100, 60_000_000_000, 3)?;
    let frame = vec![0xAAu8; up];
    let mut back = vec![0u8; down];
    for _ in 0..n {
        let t0 = Instant::now();
        port.write_all(&frame).context("floor: writing the pty")?;
        port.read_exact(&mut back)
            .context("floor: reading the pty")?;
        h.record(t0.elapsed().as_nanos().max(100) as u64)?;
    }
    let _ = done_tx.send(());
    let _ = echo.join();
    Ok(h)
}

/// Drive the gateway for `steps` periods of `s.dt_s` in closed loop on the scenario's
/// reference (a unicycle integrated on the host, Euler, the saturated command held),
/// paced by an absolute-deadline ticker. Returns (lost replies, ticks more than a
/// period late).
pub fn closed_loop(g: &mut Gateway, s: &Scenario, steps: u64) -> (u64, u64) {
    let period = s.dt_s();
    let mut pose = s.initial();
    let mut u = Command::ZERO;
    let (mut lost, mut misses) = (0u64, 0u64);
    let start = Instant::now();
    for k in 0..steps {
        let deadline = start + Duration::from_secs_f64(k as f64 * period);
        let now = Instant::now();
        if deadline > now {
            std::thread::sleep(deadline - now);
        } else if now - deadline > Duration::from_secs_f64(period) {
            misses += 1;
        }
        let r = s.reference().sample(k as f64 * period);
        match g.step(k, &r, &pose, period) {
            Step::Publish(o) => u = o.u.saturate(&s.limits()),
            _ => lost += 1,
        }
        pose = Pose::new(
            pose.x_m + period * u.v_mps * pose.theta_rad.cos(),
            pose.y_m + period * u.v_mps * pose.theta_rad.sin(),
            pose.theta_rad + period * u.w_radps,
        );
    }
    (lost, misses)
}

/// Run the benchmark; prints a table and returns the JSON.
pub fn run(duration_s: f64, baud: u32, rate_hz: f64) -> Result<serde_json::Value> {
    let period = 1.0 / rate_hz;
    let budget = LinkBudget::new(baud, period);
    println!(
        "link budget: {baud} baud, {} B up + {} B down per period = {:.2} ms on the wire (8N1), \
         {:.0} % of the {:.1} ms period",
        budget.up_bytes,
        budget.down_bytes,
        budget.wire_s * 1e3,
        budget.wire_s / period * 100.0,
        period * 1e3
    );
    if let Err(e) = budget.check(0.5, period * 0.95) {
        println!("NOTE: the gateway would refuse this configuration: {e}");
    }
    let floor = pty_floor(budget.up_bytes, budget.down_bytes, 2000).context("pty floor")?;
    line("floor: bare pty round trip", &floor, 1e3, "us");

    let built = emulator::build(baud)?;
    let em = Emulator::start(&built.hilsim, &built.firmware_elf)?;
    let port = em.pty().display().to_string();
    let s = Scenario::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/hil-sim.toml"
    ))
    .context("loading configs/hil-sim.toml")?
    .with(|raw| {
        raw.run.rate_hz = rate_hz;
        // The bench integrates the robot on the host (closed_loop), with no sensor delay.
        raw.plant.measurement_delay_s = 0.0;
        raw.hil = Some(HilConfig {
            emulator: false,
            port: Some(port.clone()),
            baud,
            reply_timeout_ms: period * 1e3 * 0.95,
            ..HilConfig::default()
        });
    })
    .context("the bench's link settings")?;
    let link = Link::open(&port, baud)?;
    let mut g = Gateway::with_link(&s, link)?;
    g.count_losses_only();
    let steps = (duration_s * rate_hz).round() as u64;
    let start = Instant::now();
    let (lost, misses) = closed_loop(&mut g, &s, steps);
    let wall_s = start.elapsed().as_secs_f64();
    let (l, d) = g.link_stats();
    line("board: serial round trip", &g.rtt_ns, 1e6, "ms");
    line("board: step (cycles)", &g.step_cycles, 1.0, "cy");
    line("board: step at 16 MHz", &g.step_cycles, 16.0, "us");
    println!(
        "{steps} periods in {wall_s:.1} s at {rate_hz} Hz: {} replies, {lost} lost ({} timeouts, {} bad \
         frames, {} stale), {misses} ticks more than a period late",
        l.replies,
        l.timeouts,
        d.bad_frames(),
        l.stale_replies
    );
    let v = serde_json::json!({
        "baud": baud,
        "rate_hz": rate_hz,
        "periods": steps,
        "budget": {
            "up_bytes": budget.up_bytes,
            "down_bytes": budget.down_bytes,
            "wire_ms": budget.wire_s * 1e3,
        },
        "floor.pty_rtt_us": pct(&floor, 1e3),
        "board.rtt_ms": pct(&g.rtt_ns, 1e6),
        "board.step_cycles": pct(&g.step_cycles, 1.0),
        "board.step_us": pct(&g.step_cycles, 16.0),
        "lost": lost,
        "timeouts": l.timeouts,
        "bad_frames": d.bad_frames(),
        "late_ticks": misses,
    });
    drop(g);
    drop(em);
    Ok(v)
}

/// Entry point of `hil-gateway bench`.
pub fn main(argv: &[String]) -> std::process::ExitCode {
    use clap::Parser;
    let args = match Args::try_parse_from(
        std::iter::once("hil-gateway bench".to_string()).chain(argv.iter().cloned()),
    ) {
        Ok(a) => a,
        Err(e) => {
            let _ = e.print();
            return std::process::ExitCode::from(2);
        }
    };
    match run(args.duration, args.baud, args.rate_hz) {
        Ok(v) => {
            if let Some(out) = &args.out {
                if let Err(e) =
                    std::fs::write(out, serde_json::to_string_pretty(&v).unwrap_or_default())
                {
                    eprintln!("error: writing {}: {e}", out.display());
                    return std::process::ExitCode::FAILURE;
                }
            }
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: hil-gateway bench: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
