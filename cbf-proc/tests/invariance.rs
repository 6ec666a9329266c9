//! CBF invariance in closed loop: from random safe starts, under random nominal
//! commands, the filtered unicycle (RK4 substeps, command held over each 50 Hz period,
//! limits 3.5 m/s and 2 rad/s) never puts its centre inside an obstacle. Checked at
//! every substep, not only at the control samples.

mod common;

use asmc_cbf::config::CbfConfig;
use asmc_cbf::{Command, Obstacle, Pose};
use cbf_proc::SafetyFilter;
use common::{arb_obstacles, DT_S, LIM, SUBSTEPS};
use proptest::prelude::*;

/// How the nominal command is generated each period.
#[derive(Clone, Debug)]
enum Nominal {
    /// A constant command (often beyond the limits).
    Constant(Command),
    /// Pursue a goal point at a fixed speed (drives through obstacles in the way).
    Goal([f64; 2], f64),
    /// A command that sweeps with time.
    Sweep(f64, f64),
}

impl Nominal {
    fn at(&self, k: usize, p: &Pose) -> Command {
        match self {
            Nominal::Constant(u) => *u,
            Nominal::Goal(g, v) => common::goal_pursuit(*g, p, *v),
            Nominal::Sweep(a, b) => {
                let t = k as f64 * DT_S;
                Command::new(4.0 * (a * t).sin(), 3.0 * (b * t).cos())
            }
        }
    }
}

fn arb_nominal() -> impl Strategy<Value = Nominal> {
    prop_oneof![
        (-5.0..5.0f64, -3.0..3.0f64).prop_map(|(v, w)| Nominal::Constant(Command::new(v, w))),
        ((-4.0..4.0f64, -4.0..4.0f64), 0.5..3.5f64)
            .prop_map(|((x, y), v)| Nominal::Goal([x, y], v)),
        (0.1..3.0f64, 0.1..3.0f64).prop_map(|(a, b)| Nominal::Sweep(a, b)),
    ]
}

/// Run the loop for `steps` periods; the smallest robot-centre clearance seen, m.
fn min_clearance(
    cfg: &CbfConfig,
    obstacles: &[Obstacle],
    start: Pose,
    nominal: &Nominal,
    steps: usize,
) -> f64 {
    let mut f = SafetyFilter::new(cfg, obstacles, LIM).unwrap();
    let mut p = start;
    let mut min = f64::INFINITY;
    let clear = |q: &Pose| {
        obstacles
            .iter()
            .map(|o| o.clearance_m(q.x_m, q.y_m))
            .fold(f64::INFINITY, f64::min)
    };
    for k in 0..steps {
        let out = f.filter(&p, nominal.at(k, &p));
        assert!(out.u.is_finite() && out.u.within(&LIM));
        p = common::advance(&p, out.u, DT_S, SUBSTEPS, |q| min = min.min(clear(q)));
    }
    min
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn filtered_closed_loop_never_enters_an_obstacle(
        obstacles in arb_obstacles(),
        start in (-3.0..3.0f64, -3.0..3.0f64, -3.2..3.2f64),
        nominal in arb_nominal(),
        wv in prop_oneof![Just(10.0), Just(1.0), 0.5..100.0f64],
        heading in any::<bool>(),
    ) {
        let cfg = CbfConfig { weights: [wv, 1.0], ..common::product_cfg(heading) };
        let start = Pose::new(start.0, start.1, start.2);
        // a safe start: inside the filter's safe set of every obstacle
        prop_assume!(common::safe_start(&cfg, &obstacles, &start));
        let min = min_clearance(&cfg, &obstacles, start, &nominal, 200);
        prop_assert!(min > 0.0, "entered an obstacle: min clearance {min} m");
    }
}

#[test]
fn driving_at_a_goal_behind_the_obstacle_never_touches_it() {
    // Deterministic companion of the property: drive at 3.5 m/s at a goal straight
    // behind an obstacle (slightly off axis, so there is a side to pass on).
    let o = [Obstacle {
        center_x_m: 0.0,
        center_y_m: 0.05,
        radius_m: 0.5,
    }];
    for heading in [false, true] {
        let min = min_clearance(
            &common::product_cfg(heading),
            &o,
            Pose::new(-3.0, 0.0, 0.0),
            &Nominal::Goal([3.0, 0.0], 3.5),
            300,
        );
        assert!(
            min > 0.0 && min < 1.0,
            "heading {heading}: min clearance {min}"
        );
    }
}
