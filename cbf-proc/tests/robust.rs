//! Issue 14: the robust rows keep the robot out under any disturbance inside the bound.
//!
//! A test-local disturbed unicycle moves exactly as plant-proc's does
//! (`disturbed_rates`: body rates `p = v - dx - dth ey`, `q = dth ex - dy`,
//! `r = w - dth`, with `(ex, ey)` the error against a reference point), integrated with
//! RK4 substeps, the command held over each 50 Hz period. The disturbance is drawn
//! inside the box of eq. 83 (`|dx| <= 0.1`, `|dy| <= 0.05`, `|dth| <= 0.07`), including
//! the adversarial choice that pushes the robot towards the nearest obstacle; the
//! reference point stays within `robust.error_bound_m` of the robot (the range the
//! guarantee covers). The robot centre never enters an obstacle, checked at every
//! substep.

mod common;

use asmc_cbf::config::CbfConfig;
use asmc_cbf::layer::Robustness;
use asmc_cbf::{BodyError, Command, Obstacle, Pose};
use cbf_proc::SafetyFilter;
use common::{arb_obstacles, DT_S, LIM, SUBSTEPS};
use proptest::prelude::*;

const BOUND: [f64; 3] = [0.1, 0.05, 0.07];

/// How the disturbance is chosen each period.
#[derive(Clone, Copy, Debug)]
enum Push {
    /// Constant inside the box.
    Constant([f64; 3]),
    /// Each component at its bound, signed to push the robot centre towards the
    /// nearest obstacle (and the yaw term to swing the look-ahead point towards it).
    Adversarial,
}

/// World-frame rates of the disturbed unicycle (plant-proc `disturbed_rates`).
fn rates(x: &[f64; 3], u: Command, d: [f64; 3], r: [f64; 2]) -> [f64; 3] {
    let (s, c) = x[2].sin_cos();
    let e = BodyError::between(r[0], r[1], 0.0, &Pose::new(x[0], x[1], x[2]));
    let p = u.v_mps - d[0] - d[2] * e.ey_m;
    let q = d[2] * e.ex_m - d[1];
    [p * c - q * s, p * s + q * c, u.w_radps - d[2]]
}

fn rk4(x: &[f64; 3], u: Command, d: [f64; 3], r: [f64; 2], h: f64) -> [f64; 3] {
    let add =
        |a: &[f64; 3], k: &[f64; 3], t: f64| [a[0] + t * k[0], a[1] + t * k[1], a[2] + t * k[2]];
    let k1 = rates(x, u, d, r);
    let k2 = rates(&add(x, &k1, h / 2.0), u, d, r);
    let k3 = rates(&add(x, &k2, h / 2.0), u, d, r);
    let k4 = rates(&add(x, &k3, h), u, d, r);
    [0, 1, 2].map(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
}

fn nearest<'a>(obstacles: &'a [Obstacle], x: &[f64; 3]) -> &'a Obstacle {
    obstacles
        .iter()
        .min_by(|a, b| {
            a.clearance_m(x[0], x[1])
                .total_cmp(&b.clearance_m(x[0], x[1]))
        })
        .unwrap()
}

fn disturbance(push: Push, obstacles: &[Obstacle], x: &[f64; 3], r: [f64; 2]) -> [f64; 3] {
    match push {
        Push::Constant(d) => d,
        Push::Adversarial => {
            let o = nearest(obstacles, x);
            let (s, c) = x[2].sin_cos();
            // direction from the robot to the obstacle centre, in the body frame
            let (gx, gy) = (o.center_x_m - x[0], o.center_y_m - x[1]);
            let along = gx * c + gy * s;
            let across = -gx * s + gy * c;
            let e = BodyError::between(r[0], r[1], 0.0, &Pose::new(x[0], x[1], x[2]));
            // body slip (-dx - dth ey, dth ex - dy): point it at the obstacle
            let dx = -BOUND[0] * along.signum();
            let dy = -BOUND[1] * across.signum();
            let dth = BOUND[2] * (-e.ey_m * along + e.ex_m * across).signum();
            [dx, dy, dth]
        }
    }
}

/// The loop for `steps` periods; the smallest robot-centre clearance seen, m.
fn min_clearance(
    cfg: &CbfConfig,
    obstacles: &[Obstacle],
    start: Pose,
    nominal: impl Fn(usize, &Pose) -> Command,
    push: Push,
    ref_offset: [f64; 2],
    steps: usize,
) -> f64 {
    let mut f = SafetyFilter::new(cfg, obstacles, LIM).unwrap();
    f.set_robustness(Robustness {
        bound: BOUND,
        sensor_margin_m: 0.0,
        // the paper's error frame: the harder plant (the body frame is its e = 0 case)
        error_coupling: true,
    });
    let mut x = [start.x_m, start.y_m, start.theta_rad];
    let mut min = f64::INFINITY;
    for k in 0..steps {
        let pose = Pose::new(x[0], x[1], x[2]);
        // the reference point rides at a fixed offset from the robot (|offset| <= E)
        let r = [x[0] + ref_offset[0], x[1] + ref_offset[1]];
        let out = f.filter_tracking(&pose, Some(r), nominal(k, &pose));
        assert!(out.u.is_finite() && out.u.within(&LIM));
        let d = disturbance(push, obstacles, &x, r);
        let h = DT_S / SUBSTEPS as f64;
        for _ in 0..SUBSTEPS {
            x = rk4(&x, out.u, d, r, h);
            for o in obstacles {
                min = min.min(o.clearance_m(x[0], x[1]));
            }
        }
    }
    min
}

fn arb_push() -> impl Strategy<Value = Push> {
    prop_oneof![
        Just(Push::Adversarial),
        (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64).prop_map(|(a, b, c)| Push::Constant([
            a * BOUND[0],
            b * BOUND[1],
            c * BOUND[2]
        ])),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn disturbed_closed_loop_never_enters_an_obstacle(
        obstacles in arb_obstacles(),
        start in (-3.0..3.0f64, -3.0..3.0f64, -3.2..3.2f64),
        u in (-5.0..5.0f64, -3.0..3.0f64),
        goal in (-3.0..3.0f64, -3.0..3.0f64, 0.5..3.5f64),
        use_goal in any::<bool>(),
        push in arb_push(),
        offset in (0.0..0.5f64, -3.2..3.2f64),
        heading in any::<bool>(),
    ) {
        let cfg = common::product_cfg(heading);
        let start = Pose::new(start.0, start.1, start.2);
        prop_assume!(common::safe_start(&cfg, &obstacles, &start));
        let r_off = [offset.0 * offset.1.cos(), offset.0 * offset.1.sin()];
        let nominal = |_k: usize, p: &Pose| {
            if use_goal {
                // pursue a goal point: drives through whatever is in the way
                let dx = goal.0 - p.x_m;
                let dy = goal.1 - p.y_m;
                let e = asmc_cbf::geometry::wrap_angle(dy.atan2(dx) - p.theta_rad);
                Command::new(goal.2 * e.cos().max(0.0), 3.0 * e)
            } else {
                Command::new(u.0, u.1)
            }
        };
        let min = min_clearance(&cfg, &obstacles, start, nominal, push, r_off, 200);
        prop_assert!(min > 0.0, "entered an obstacle: min clearance {min} m");
    }
}

#[test]
fn ten_seconds_commanded_into_an_obstacle_with_adversarial_push_stays_outside() {
    // Long boundary contact: 3.5 m/s straight at the obstacle (1 cm off axis and dead
    // on) for 10 s, the disturbance at its bound towards the obstacle all the time.
    let cases = [(0.0, [0.5, 0.0]), (0.01, [0.0, 0.5]), (-0.2, [-0.35, 0.35])];
    for ((y0, off), heading) in cases.iter().flat_map(|c| [(*c, false), (*c, true)]) {
        let o = [Obstacle {
            center_x_m: 2.0,
            center_y_m: 0.0,
            radius_m: 0.5,
        }];
        let min = min_clearance(
            &common::product_cfg(heading),
            &o,
            Pose::new(0.0, y0, 0.0),
            |_, _| Command::new(3.5, 0.0),
            Push::Adversarial,
            off,
            500,
        );
        assert!(
            min > 0.0,
            "heading {heading}, start y {y0}, offset {off:?}: min clearance {min} m"
        );
    }
}

#[test]
fn without_tightening_the_same_push_gets_closer() {
    // The tightening is what keeps the margin: with the bound set to 0 the filter
    // lets the adversarial push eat into it.
    let o = [Obstacle {
        center_x_m: 2.0,
        center_y_m: 0.0,
        radius_m: 0.5,
    }];
    let run = |bound: [f64; 3]| {
        let mut f = SafetyFilter::new(&CbfConfig::default(), &o, LIM).unwrap();
        f.set_robustness(Robustness {
            bound,
            sensor_margin_m: 0.0,
            error_coupling: true,
        });
        let mut x = [0.0, 0.01, 0.0];
        let mut min = f64::INFINITY;
        for _ in 0..500 {
            let pose = Pose::new(x[0], x[1], x[2]);
            let r = [x[0] + 0.5, x[1]];
            let out = f.filter_tracking(&pose, Some(r), Command::new(3.5, 0.0));
            let d = disturbance(Push::Adversarial, &o, &x, r);
            for _ in 0..SUBSTEPS {
                x = rk4(&x, out.u, d, r, DT_S / SUBSTEPS as f64);
                min = min.min(o[0].clearance_m(x[0], x[1]));
            }
        }
        min
    };
    let robust = run(BOUND);
    let nominal = run([0.0; 3]);
    assert!(
        robust > nominal,
        "robust {robust} m vs untightened {nominal} m"
    );
}
