//! `controller-proc`: the nominal controller as a live stage. Thin: parse arguments,
//! load the scenario, build the controller it names, run the loop of
//! `runtime::live::stage` (State k -> Nominal k).

use controller_proc::Controller;
use runtime::live::stage::{run_controller, NominalOut};

fn main() -> std::process::ExitCode {
    runtime::live::stage_main("controller-proc", |args| {
        let (s, run) = args.load()?;
        let mut c = Controller::from_scenario(&s);
        run_controller(&s, &run, |r, pose, dt_s| {
            let o = c.step(r, pose, dt_s);
            NominalOut {
                u: o.u,
                rho: o.gains,
                s: o.s,
            }
        })
    })
}
