//! `runtime bench`: the live loop's latency against the machine's own floor, measured
//! one after another in one invocation:
//!
//! - **(a) floor**: this process sleeping to absolute deadlines at the rate
//!   (`clock_nanosleep(TIMER_ABSTIME)`); the wake-up overshoot is what the OS and the
//!   host give any periodic task here. A miss: woke after the *next* deadline.
//! - **(b) bare ring**: three processes (this one and two `runtime bench-node`
//!   children) passing a stamp round an iceoryx2 publish/subscribe + event ring, with no
//!   work, at the rate; this process ticks on absolute deadlines like the plant does.
//!   e2e: publish -> reply received. A miss: no reply before the next tick.
//! - **(c) live**: the real `runtime run` (realtime clock, the three stage binaries),
//!   its `latency.e2e` and `deadline_misses`.
//!
//! Prints p50/p90/p99/p99.9/max and misses of each and the ratios (c)/(b), and writes
//! `bench.json` with `floor.overshoot.*`, `bare.e2e.*`, `live.e2e.*` (ns), `*.misses`,
//! `ratio.p50`, `ratio.p99` and the live stages' CPU use.

use super::clock::{sleep_until, wait_readable_until, Wake};
use super::latency::{histogram, Summary};
use super::supervisor::{self, Outcome, RunArgs};
use super::{stop_flag, STOP_POLL_NS};
use crate::services::{self, RunId};
use anyhow::{anyhow, bail, Context, Result};
use asmc_cbf::msg::{now_ns, Ping};
use serde_json::{json, Map, Value};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::atomic::Ordering;

/// `runtime bench` arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct BenchArgs {
    /// Length of each of the three measurements, s.
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Loop rate, Hz.
    #[arg(long, default_value_t = 50.0)]
    pub rate_hz: f64,
    /// Output folder (bench.json, the live run's folder).
    #[arg(long, default_value = "runs/bench")]
    pub out: PathBuf,
    /// Scenario of the live part (default: the paper's ellipse with its obstacle).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Folder of the stage binaries (default: beside this executable).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
    /// Also (e): the live loop again, serving `--foxglove` on 127.0.0.1 with a client
    /// subscribed to every channel, right after (c); prints the ratio (e)/(c).
    #[arg(long)]
    pub foxglove: bool,
    /// Also (d): the live loop again with this stage (controller or cbf) behind the
    /// Zenoh bridge over loopback (`runtime run --split`), against (c)'s local
    /// iceoryx2 hops.
    #[arg(long, value_name = "controller|cbf")]
    pub split: Option<String>,
}

/// `runtime bench-node` (internal): one forwarding hop of the bare ring.
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    #[arg(long)]
    pub run_id: String,
    /// Receives on hop `from`, sends on hop `from + 1`.
    #[arg(long)]
    pub from: usize,
}

/// The live part's scenario when none is given: the paper's ellipse and obstacle.
const DEFAULT_SCENARIO: &str = r#"
[run]
name = "bench-ellipse"
duration_s = 15.0
[reference]
kind = "paper_ellipse"
[[obstacles]]
center_m = [-4.0, 2.0]
radius_m = 0.4
"#;

/// Forward hop `from` to hop `from + 1` until SIGTERM.
pub fn run_node(a: &NodeArgs) -> Result<()> {
    let run = RunId::parse(&a.run_id)?;
    let node = services::node(&run, &format!("bench-{}", a.from))?;
    let rx = services::bench(&node, &run, a.from)?.receiver()?;
    let tx = services::bench(&node, &run, a.from + 1)?.sender()?;
    let stop = stop_flag();
    let mut inbox = Vec::new();
    while !stop.load(Ordering::SeqCst) {
        if wait_readable_until(rx.fd(), now_ns() + STOP_POLL_NS) == Wake::Timeout {
            continue;
        }
        inbox.clear();
        rx.drain(&mut inbox)?;
        for m in &inbox {
            tx.send(Ping {
                hops: m.hops + 1,
                ..*m
            })?;
        }
    }
    Ok(())
}

fn period_ns(rate_hz: f64) -> u64 {
    (1e9 / rate_hz).round() as u64
}

/// (a) The floor: wake-up overshoot of absolute-deadline sleeps.
pub fn floor(rate_hz: f64, duration_s: f64) -> (Summary, u64) {
    let p = period_ns(rate_hz);
    let n = (duration_s * rate_hz).round() as u64;
    let mut h = histogram();
    let mut misses = 0;
    let t0 = now_ns() + p;
    for k in 0..n {
        let over = sleep_until(t0 + k * p);
        h.saturating_record(over.max(1));
        if over >= p {
            misses += 1;
        }
    }
    (Summary::of(&h), misses)
}

/// (b) The bare three-process ring.
pub fn bare_ring(rate_hz: f64, duration_s: f64) -> Result<(Summary, u64)> {
    let run = RunId::generate();
    let exe = std::env::current_exe().context("locating the runtime executable")?;
    let node = services::node(&run, "bench-a")?;
    let out = services::bench(&node, &run, 0)?.sender()?;
    let back_ch = services::bench(&node, &run, 2)?;
    let back = back_ch.receiver()?;
    let hop1 = services::bench(&node, &run, 1)?;
    let mut children = Vec::new();
    for from in [0usize, 1] {
        let mut cmd = Command::new(&exe);
        cmd.args([
            "bench-node",
            "--run-id",
            run.as_str(),
            "--from",
            &from.to_string(),
        ])
        .stdin(Stdio::null())
        .process_group(0);
        // SAFETY: prctl is async-signal-safe; nothing else runs between fork and exec.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        children.push(cmd.spawn().context("starting a bench-node")?);
    }
    let result = (|| {
        let give_up = now_ns() + 10_000_000_000;
        let ch0 = services::bench(&node, &run, 0)?;
        while ch0.counts().1 < 1 || hop1.counts().1 < 1 || back_ch.counts().0 < 1 {
            if now_ns() > give_up {
                bail!("the bench ring did not connect within 10 s");
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        let p = period_ns(rate_hz);
        let n = (duration_s * rate_hz).round() as u64;
        let mut h = histogram();
        let mut misses = 0;
        let mut inbox = Vec::new();
        let t0 = now_ns() + p;
        sleep_until(t0);
        for k in 0..n {
            let deadline = t0 + (k + 1) * p;
            let stamp = now_ns();
            out.send(Ping {
                seq: k,
                stamp_ns: stamp,
                hops: 0,
                _pad: 0,
            })?;
            let mut got = false;
            loop {
                inbox.clear();
                back.drain(&mut inbox)?;
                for m in &inbox {
                    if m.seq == k {
                        let recv = now_ns();
                        h.saturating_record((recv - m.stamp_ns).max(1));
                        got = recv <= deadline;
                    }
                }
                if got || now_ns() >= deadline {
                    break;
                }
                wait_readable_until(back.fd(), deadline);
            }
            if !got {
                misses += 1;
            }
            sleep_until(deadline);
        }
        Ok((Summary::of(&h), misses))
    })();
    for c in &mut children {
        // SAFETY: signalling our own child.
        unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
    }
    for c in &mut children {
        let _ = c.wait();
    }
    result
}

fn insert(m: &mut Map<String, Value>, prefix: &str, s: &Summary, misses: u64) {
    s.insert(m, prefix);
    let head = prefix.split('.').next().unwrap_or(prefix);
    m.insert(format!("{head}.misses"), json!(misses));
}

fn line(name: &str, s: &Summary, misses: u64) -> String {
    let f = |v: u64| v as f64 / 1e6;
    format!(
        "{name:<22} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>7}",
        f(s.p50),
        f(s.p90),
        f(s.p99),
        f(s.p99_9),
        f(s.max),
        misses
    )
}

fn summary_from_report(m: &Map<String, Value>, prefix: &str) -> Result<Summary> {
    let g = |k: &str| -> Result<u64> {
        m.get(&format!("{prefix}.{k}"))
            .and_then(|v| v.as_u64())
            .ok_or_else(|| anyhow!("live report lacks {prefix}.{k}"))
    };
    Ok(Summary {
        count: g("count")?,
        mean: m
            .get(&format!("{prefix}.mean"))
            .and_then(|v| v.as_f64())
            .unwrap_or(0.0),
        p50: g("p50")?,
        p90: g("p90")?,
        p99: g("p99")?,
        p99_9: g("p99_9")?,
        max: g("max")?,
    })
}

/// Run the three measurements and write `bench.json`.
pub fn run(a: &BenchArgs) -> Result<()> {
    let run_args = prepare(a)?;
    let r = measure(a, &run_args)?;
    let (m, split_rows) = results(a, &r)?;
    let path = a.out.join("bench.json");
    crate::report::write_report_json(&path, &m)?;
    print_table(a, &r, &split_rows);
    println!("machine: {}", machine());
    println!("live run folder: {}", a.out.join("live-run").display());
    println!("wrote {}", path.display());
    Ok(())
}

/// What one bench measured: (a)-(c), and (d) / (e) when asked.
struct Measured {
    floor: (Summary, u64),
    bare: (Summary, u64),
    live: (Summary, u64),
    live_report: Map<String, Value>,
    /// (e): `--foxglove`.
    viewer: Option<(Summary, u64, crate::view::client::Seen)>,
    /// (d): `--split`, the split run's report.
    split: Option<Map<String, Value>>,
}

/// Check the arguments and that the live part can start, before spending time on the
/// others; the live run's arguments.
fn prepare(a: &BenchArgs) -> Result<RunArgs> {
    use asmc_cbf::config::run::{DURATION_S, RATE_HZ};
    if !RATE_HZ.contains(a.rate_hz) {
        bail!("--rate-hz must be in {RATE_HZ}, got {}", a.rate_hz);
    }
    if !DURATION_S.contains(a.duration) {
        bail!("--duration must be in {DURATION_S} s, got {}", a.duration);
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let config = match &a.config {
        Some(c) => c.clone(),
        None => {
            let p = a.out.join("bench-scenario.toml");
            std::fs::write(&p, DEFAULT_SCENARIO)
                .with_context(|| format!("writing {}", p.display()))?;
            p
        }
    };
    let run_args = RunArgs {
        config,
        clock: Some(asmc_cbf::config::ClockMode::Realtime),
        duration: Some(a.duration),
        rate_hz: Some(a.rate_hz),
        out: Some(a.out.join("live-run")),
        on_stage_failure: None,
        bin_dir: a.bin_dir.clone(),
        split: None,
        external_remote: false,
        quiet: true,
        no_plots: true,
        foxglove: None,
        print_summary: false,
    };
    supervisor::load_scenario(&run_args)?;
    if let Some(sp) = &a.split {
        supervisor::Split::parse(sp)?;
    }
    Ok(run_args)
}

/// A realtime run of `args` that must complete (misses are what the bench measures:
/// a run they made "degraded" still counts); its `report.json`.
fn completed_run(args: &RunArgs, what: &str) -> Result<Map<String, Value>> {
    let outcome = supervisor::run(args)?;
    if !matches!(outcome, Outcome::Completed | Outcome::Degraded { .. }) {
        bail!("the {what} run did not complete: {outcome:?}");
    }
    let out = args
        .out
        .as_ref()
        .ok_or_else(|| anyhow!("the {what} run has no folder"))?;
    Ok(crate::report::read_report_json(&out.join("report.json"))?)
}

fn misses_of(report: &Map<String, Value>) -> u64 {
    report
        .get("deadline_misses")
        .and_then(|v| v.as_u64())
        .unwrap_or(0)
}

/// (a) the floor, (b) the bare ring, (c) the live loop, then (e) and (d) if asked.
fn measure(a: &BenchArgs, run_args: &RunArgs) -> Result<Measured> {
    eprintln!(
        "(a) floor: sleeping to absolute deadlines at {} Hz for {} s",
        a.rate_hz, a.duration
    );
    let floor = floor(a.rate_hz, a.duration);
    eprintln!(
        "(b) bare three-process iceoryx2 ring at {} Hz for {} s",
        a.rate_hz, a.duration
    );
    let bare = bare_ring(a.rate_hz, a.duration)?;
    eprintln!(
        "(c) live loop (runtime run, realtime) at {} Hz for {} s",
        a.rate_hz, a.duration
    );
    let live_report = completed_run(run_args, "live")?;
    let live = (
        summary_from_report(&live_report, "latency.e2e")?,
        misses_of(&live_report),
    );
    let viewer = if a.foxglove {
        Some(with_viewer(a, run_args)?)
    } else {
        None
    };
    let split = match &a.split {
        None => None,
        Some(sp) => {
            eprintln!(
                "(d) live loop with the {sp} behind the Zenoh bridge (runtime run --split {sp}, \
                 realtime) at {} Hz for {} s",
                a.rate_hz, a.duration
            );
            let args = RunArgs {
                out: Some(a.out.join("split-run")),
                split: Some(sp.clone()),
                ..run_args.clone()
            };
            Some(completed_run(&args, "split")?)
        }
    };
    Ok(Measured {
        floor,
        bare,
        live,
        live_report,
        viewer,
        split,
    })
}

fn ratio(x: u64, y: u64) -> f64 {
    if y > 0 {
        x as f64 / y as f64
    } else {
        f64::NAN
    }
}

/// `bench.json`'s keys, and (d)'s table rows.
fn results(a: &BenchArgs, r: &Measured) -> Result<(Map<String, Value>, Vec<String>)> {
    let (live_s, live_m) = &r.live;
    let mut m = Map::new();
    m.insert("rate_hz".into(), json!(a.rate_hz));
    m.insert("duration_s".into(), json!(a.duration));
    m.insert("period_ns".into(), json!(period_ns(a.rate_hz)));
    m.insert("machine".into(), json!(machine()));
    insert(&mut m, "floor.overshoot", &r.floor.0, r.floor.1);
    insert(&mut m, "bare.e2e", &r.bare.0, r.bare.1);
    insert(&mut m, "live.e2e", live_s, *live_m);
    m.insert("ratio.p50".into(), json!(ratio(live_s.p50, r.bare.0.p50)));
    m.insert("ratio.p99".into(), json!(ratio(live_s.p99, r.bare.0.p99)));
    if let Some((s, misses, seen)) = &r.viewer {
        insert(&mut m, "foxglove.e2e", s, *misses);
        m.insert(
            "foxglove.messages".into(),
            json!(seen.log_ns.values().map(Vec::len).sum::<usize>()),
        );
        m.insert("foxglove.channels".into(), json!(seen.channels.len()));
        m.insert("ratio.foxglove_p50".into(), json!(ratio(s.p50, live_s.p50)));
        m.insert("ratio.foxglove_p99".into(), json!(ratio(s.p99, live_s.p99)));
    }
    for k in ["cpu.plant_pct", "cpu.controller_pct", "cpu.cbf_pct"] {
        m.insert(
            format!("live.{k}"),
            r.live_report.get(k).cloned().unwrap_or(Value::Null),
        );
    }
    let split_rows = match &r.split {
        Some(split) => split_results(a, r, split, &mut m)?,
        None => Vec::new(),
    };
    Ok((m, split_rows))
}

/// (d): the hops the split replaces, local (c) against Zenoh (d), and the bridges' CPU.
fn split_results(
    a: &BenchArgs,
    r: &Measured,
    split: &Map<String, Value>,
    m: &mut Map<String, Value>,
) -> Result<Vec<String>> {
    let (hop_a, hop_b) = match a.split.as_deref() {
        Some("cbf") => ("latency.controller_to_cbf", "latency.cbf_to_plant"),
        _ => ("latency.plant_to_controller", "latency.controller_to_cbf"),
    };
    let live_m = r.live.1;
    let misses = misses_of(split);
    let mut rows = Vec::new();
    for (key, label, rep, mi) in [
        (hop_a, "(c) local hop in", &r.live_report, live_m),
        (hop_b, "(c) local hop out", &r.live_report, live_m),
        ("latency.bridge", "(d) Zenoh hop, 2 ways", split, misses),
        ("latency.e2e", "(d) split loop e2e", split, misses),
    ] {
        let s = summary_from_report(rep, key)?;
        let name = if label.starts_with("(c)") {
            "local"
        } else {
            "split"
        };
        insert(m, &format!("{name}.{key}"), &s, mi);
        rows.push(line(label, &s, mi));
    }
    for k in ["zenoh-bridge", "remote-controller", "remote-cbf"] {
        let key = format!("cpu.{k}_pct");
        if let Some(v) = split.get(&key) {
            m.insert(format!("split.{key}"), v.clone());
        }
        let kids = format!("cpu.{k}_children_pct");
        if let Some(v) = split.get(&kids) {
            m.insert(format!("split.{kids}"), v.clone());
        }
    }
    Ok(rows)
}

/// The table on stdout.
fn print_table(a: &BenchArgs, r: &Measured, split_rows: &[String]) {
    let (live_s, live_m) = &r.live;
    println!(
        "{:<22} {:>9} {:>9} {:>9} {:>9} {:>9} {:>7}",
        format!("{} Hz, {} s (ms)", a.rate_hz, a.duration),
        "p50",
        "p90",
        "p99",
        "p99.9",
        "max",
        "misses"
    );
    println!("{}", line("(a) floor overshoot", &r.floor.0, r.floor.1));
    println!("{}", line("(b) bare ring e2e", &r.bare.0, r.bare.1));
    println!("{}", line("(c) live loop e2e", live_s, *live_m));
    if let Some((s, misses, _)) = &r.viewer {
        println!("{}", line("(e) live + Foxglove", s, *misses));
    }
    println!(
        "ratio (c)/(b): p50 {:.2}, p99 {:.2}",
        ratio(live_s.p50, r.bare.0.p50),
        ratio(live_s.p99, r.bare.0.p99)
    );
    if let Some((s, _, seen)) = &r.viewer {
        println!(
            "ratio (e)/(c): p50 {:.2}, p99 {:.2}; the client got {} messages on {} channels",
            ratio(s.p50, live_s.p50),
            ratio(s.p99, live_s.p99),
            seen.log_ns.values().map(Vec::len).sum::<usize>(),
            seen.channels.len()
        );
    }
    for l in split_rows {
        println!("{l}");
    }
    if let Some(split) = &r.split {
        for (k, what) in [
            ("cpu.zenoh-bridge_pct", "host bridge"),
            (
                "cpu.remote-controller_children_pct",
                "remote side (bridge + controller)",
            ),
            (
                "cpu.remote-cbf_children_pct",
                "remote side (bridge + filter)",
            ),
        ] {
            if let Some(v) = split.get(k).and_then(|v| v.as_f64()) {
                println!("cpu (d) {what:<34} {v:>6.2} % of one core");
            }
        }
    }
    for k in ["plant", "controller", "cbf"] {
        if let Some(v) = r
            .live_report
            .get(&format!("cpu.{k}_pct"))
            .and_then(|v| v.as_f64())
        {
            println!("cpu {k:<12} {v:>6.2} % of one core");
        }
    }
}

/// (e): the live run of `run_args` again, serving Foxglove on a free local port with a
/// client ([`crate::view::client`]) subscribed to every channel. Its e2e summary,
/// misses, and what the client received.
fn with_viewer(
    a: &BenchArgs,
    run_args: &RunArgs,
) -> Result<(Summary, u64, crate::view::client::Seen)> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let addr = std::net::SocketAddr::from(([127, 0, 0, 1], port));
    let out = a.out.join("live-run-foxglove");
    let args = RunArgs {
        out: Some(out.clone()),
        foxglove: Some(addr),
        ..run_args.clone()
    };
    eprintln!(
        "(e) live loop again, serving Foxglove on {addr} with a client subscribed to every channel"
    );
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let client = {
        let stop = stop.clone();
        std::thread::spawn(move || crate::view::client::Client::watch(addr, &stop))
    };
    let outcome = supervisor::run(&args);
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let seen = client
        .join()
        .map_err(|_| anyhow::anyhow!("the Foxglove client thread panicked"))?;
    let outcome = outcome?;
    if !matches!(outcome, Outcome::Completed | Outcome::Degraded { .. }) {
        bail!("the live run with a Foxglove client did not complete: {outcome:?}");
    }
    if seen.count(crate::view::topic::TF) == 0 {
        bail!("the Foxglove client received nothing: (e) did not measure a connected client");
    }
    let report = crate::report::read_report_json(&out.join("report.json"))?;
    let s = summary_from_report(&report, "latency.e2e")?;
    let misses = report
        .get("deadline_misses")
        .and_then(|v| v.as_u64())
        .unwrap_or(0);
    Ok((s, misses, seen))
}

/// A one-line description of the machine (CPU model, cores, kernel).
pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .map(|s| s.trim().to_string())
        .unwrap_or_default();
    format!("{cpu}, {cores} cores, Linux {kernel}")
}
