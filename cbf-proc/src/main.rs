//! `cbf-proc`: the safety filter as a live stage. Thin: parse arguments, load the
//! scenario, build the filter, run the loop of `runtime::live::stage`
//! (Nominal k -> Safe k).

use cbf_proc::SafetyFilter;
use runtime::live::stage::{run_filter, SafeOut};

fn main() -> std::process::ExitCode {
    runtime::live::stage_main("cbf-proc", |args: runtime::live::StageArgs| {
        let (s, run) = args.load()?;
        let mut f = SafetyFilter::from_scenario(&s)?;
        run_filter(&s, &run, |pose, reference_xy, u_nom| {
            let o = f.filter_tracking(pose, reference_xy, u_nom);
            SafeOut {
                u: o.u,
                h: o.h,
                n_obstacles: o.n_obstacles,
                active: o.active,
                infeasible: o.infeasible,
                path: o.path,
            }
        })
    })
}
