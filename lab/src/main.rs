//! `lab`: the lock-step executor's command line (thin: all logic is in the library).

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = lab::Cli::parse();
    match lab::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", lab::render_error(&e));
            std::process::ExitCode::FAILURE
        }
    }
}
