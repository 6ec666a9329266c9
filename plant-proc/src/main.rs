//! `plant-proc`: the simulated robot as a live stage. Thin: parse arguments, load the
//! scenario, build the plant, run the clock-owning loop of `runtime::live::plant`
//! (started by `runtime run`, which passes `--config` and `--run-id`).

use plant_proc::Plant;

fn main() -> std::process::ExitCode {
    runtime::live::stage_main("plant-proc", |args: runtime::live::StageArgs| {
        let (s, run) = args.load()?;
        let mut plant = Plant::new(&s);
        runtime::live::plant::run(&s, &run, &mut plant)?;
        Ok(())
    })
}
