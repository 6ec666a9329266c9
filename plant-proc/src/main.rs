//! `plant-proc`: the simulated robot as a live stage. Thin: parse arguments, load the
//! scenario, build the plant, run the clock-owning loop of `runtime::live::plant`
//! (started by `runtime run`, which passes `--config` and `--run-id`).

use plant_proc::Plant;
use runtime::live::plant::PlantModel;
use runtime::{Command, Pose};

/// The library plant seen through the live loop's interface.
struct Live(Plant);

impl PlantModel for Live {
    fn measure(&mut self) -> Pose {
        self.0.measure()
    }
    fn true_pose(&self) -> Pose {
        self.0.true_pose()
    }
    fn advance(&mut self, u: Command) -> Command {
        self.0.advance(u)
    }
    fn step_clearance_m(&self) -> &[f64] {
        self.0.step_clearance_m()
    }
}

fn main() -> std::process::ExitCode {
    runtime::live::stage_main("plant-proc", |args: runtime::live::StageArgs| {
        let (s, run) = args.load()?;
        let mut plant = Live(Plant::new(&s));
        runtime::live::plant::run(&s, &run, &mut plant, args.rows.as_deref())?;
        Ok(())
    })
}
