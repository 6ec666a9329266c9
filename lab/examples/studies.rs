//! Temporary driver for the studies until they are wired into `lab`'s CLI.
use clap::{Parser, Subcommand};
use lab::studies::*;

#[derive(Parser)]
struct Cli {
    #[command(subcommand)]
    c: C,
}
#[derive(Subcommand)]
enum C {
    Compare(CompareArgs),
    Tune(TuneArgs),
    Sensitivity(SensitivityArgs),
    Complexity(ComplexityArgs),
    Report(ReportArgs),
}
fn main() -> anyhow::Result<()> {
    match Cli::parse().c {
        C::Compare(a) => run_compare(a),
        C::Tune(a) => run_tune(a),
        C::Sensitivity(a) => run_sensitivity(a),
        C::Complexity(a) => run_complexity(a),
        C::Report(a) => run_report(a),
    }
}
