//! `controller-proc`: the nominal controller as a live stage. Thin: parse arguments,
//! load the scenario, build the controller it names, run the loop of
//! `runtime::live::stage` (State k -> Nominal k).

use anyhow::bail;
use controller_proc::Controller;
use runtime::live::stage::run_controller;
use runtime::live::StageArgs;

/// The nominal controller stage of the live runtime (`runtime run` starts it).
#[derive(Debug, clap::Parser)]
struct Args {
    #[command(flatten)]
    stage: StageArgs,
    /// Start the ASMC's adaptive gains here instead of at 0. The supervisor passes the
    /// last logged gains when it restarts a controller that died, so the gains learnt
    /// so far are not lost. Ignored by PD, backstepping and MPC.
    #[arg(long, num_args = 2, value_names = ["RHO1", "RHO2"])]
    initial_gains: Option<Vec<f64>>,
}

fn main() -> std::process::ExitCode {
    runtime::live::stage_main("controller-proc", |args: Args| {
        let (s, run) = args.stage.load()?;
        let mut c = Controller::from_scenario(&s);
        if let Some(g) = &args.initial_gains {
            if !g.iter().all(|x| x.is_finite() && *x >= 0.0) {
                bail!("--initial-gains must be two finite numbers >= 0, got {g:?}");
            }
            c.set_gains([g[0], g[1]]);
            eprintln!("controller-proc: starting with gains {g:?}");
        }
        let mut governor = s.governor();
        run_controller(&run, |state| Ok(Some(c.answer(&s, &mut governor, state))))
    })
}
