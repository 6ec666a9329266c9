//! `cbf-proc`: the safety filter as a live stage. Thin: parse arguments, load the
//! scenario, build the filter, run the loop of `runtime::live::stage`
//! (Nominal k -> Safe k).

use cbf_proc::SafetyFilter;
use runtime::live::stage::run_filter;

fn main() -> std::process::ExitCode {
    runtime::live::stage_main("cbf-proc", |args: runtime::live::StageArgs| {
        let (s, run) = args.load()?;
        let mut f = SafetyFilter::from_scenario(&s)?;
        run_filter(&run, |n| Ok(Some(f.answer(n))))
    })
}
