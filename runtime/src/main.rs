//! `runtime`: the live supervisor and its benchmark.
//!
//! - `runtime run CONFIG [--clock realtime|lockstep] [--duration S] [--rate-hz R] [--out DIR]`
//!   starts plant-proc, controller-proc and cbf-proc (found beside this executable)
//!   and writes a run folder like `lab sim`, plus the latency report.
//! - `runtime ls`: the runs alive on this host (id, pid, age, config), for outside
//!   iceoryx2 clients.
//! - `runtime recover DIR`: rebuild `report.json` of a run whose supervisor was killed,
//!   from the rows the plant streamed to disk.
//! - `runtime bench [--duration S] [--rate-hz R] [--out DIR]`: floor, bare ring and
//!   live loop latency, one after another; writes bench.json.
//!
//! Everything is in `runtime::live`; this file only parses arguments.

use clap::{Parser, Subcommand};
use runtime::live::{bench, ls, recover, remote, supervisor};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "runtime",
    about = "Live multi-process runtime of the ASMC + CBF loop"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a scenario live: three stage processes over iceoryx2, under supervision.
    Run(supervisor::RunArgs),
    /// List the runs alive on this host: run id, supervisor pid, age, config.
    Ls,
    /// Rebuild report.json of a run whose supervisor was killed, from the rows on disk.
    Recover(recover::RecoverArgs),
    /// The remote side of a split run: `runtime stage controller --connect
    /// tcp/HOST:PORT --run-id ID` (see `runtime run --split`).
    Stage(remote::RemoteArgs),
    /// Measure the machine's floor, a bare iceoryx2 ring and the live loop.
    Bench(bench::BenchArgs),
    /// Internal: one hop of the bench's bare ring.
    #[command(hide = true)]
    BenchNode(bench::NodeArgs),
}

fn main() -> ExitCode {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let cli = Cli::parse();
    if let Err(e) = runtime::services::use_iceoryx2_config_from_env() {
        eprintln!("error: {e:#}");
        return ExitCode::FAILURE;
    }
    let result = match &cli.cmd {
        Cmd::Run(a) => supervisor::run(a).map(|o| o.exit_code()),
        Cmd::Ls => ls::run().map(|()| 0),
        Cmd::Recover(a) => recover::run(a).map(|_| 0),
        Cmd::Stage(a) => remote::run(a),
        Cmd::Bench(a) => bench::run(a).map(|()| 0),
        Cmd::BenchNode(a) => bench::run_node(a).map(|()| 0),
    };
    match result {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
