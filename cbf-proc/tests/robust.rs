//! Issue 14: the robust rows keep the robot out under any disturbance inside the bound.
//!
//! A test-local disturbed unicycle moves exactly as plant-proc's does
//! (`disturbed_rates`: body rates `p = v - dx - dth ey`, `q = dth ex - dy`,
//! `r = w - dth`, with `(ex, ey)` the error against a reference point), integrated with
//! RK4 substeps, the command held over each 50 Hz period. The disturbance is drawn
//! inside the box of eq. 83 (`|dx| <= 0.1`, `|dy| <= 0.05`, `|dth| <= 0.07`), including
//! the adversarial choice that pushes the robot towards the nearest obstacle. Two
//! plants: the default body frame (`e = 0`: nothing couples to the reference) with the
//! default lever, and the paper's error frame, where the reference point stays within
//! `robust.error_bound_m` of the robot (the range the guarantee covers there) and the
//! look-ahead lever is [`ERROR_FRAME_LEVER_M`]. The robot centre never enters an
//! obstacle, checked at every substep. The heading rows' guarantee is per obstacle
//! (`asmc_cbf::layer::heading`): with several obstacles they may enter, but never
//! before the filter has reported a step infeasible.

mod common;

use asmc_cbf::config::CbfConfig;
use asmc_cbf::layer::Robustness;
use asmc_cbf::{BodyError, Command, Obstacle, Pose};
use cbf_proc::SafetyFilter;
use common::{arb_obstacles, DT_S, LIM, SUBSTEPS};
use proptest::prelude::*;

const BOUND: [f64; 3] = [0.1, 0.05, 0.07];

/// The look-ahead lever of the error-frame runs, m: rejecting eq. 83 for `|e| <= 0.5`
/// there needs `l >= 0.044` (`asmc_cbf::layer`); the default 0.03 is for the body frame.
const ERROR_FRAME_LEVER_M: f64 = 0.05;

/// The product barrier (`heading` or look-ahead) for the body or the error frame.
fn product(heading: bool, body: bool) -> CbfConfig {
    let mut cfg = common::product_cfg(heading);
    if !heading && !body {
        cfg.lookahead_m = ERROR_FRAME_LEVER_M;
    }
    cfg
}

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

/// What one closed loop did.
#[derive(Clone, Copy, Debug)]
struct Outcome {
    /// The smallest robot-centre clearance seen, m.
    min_m: f64,
    /// The robot entered an obstacle with no period before it reporting `infeasible`.
    entered_unreported: bool,
}

/// The loop for `steps` periods.
fn closed_loop(
    cfg: &CbfConfig,
    obstacles: &[Obstacle],
    start: Pose,
    nominal: impl Fn(usize, &Pose) -> Command,
    push: Push,
    ref_offset: [f64; 2],
    steps: usize,
) -> Outcome {
    let mut f = SafetyFilter::new(cfg, obstacles, LIM).unwrap();
    // a zero offset is the body frame: e = 0, nothing couples
    let body = ref_offset == [0.0; 2];
    f.set_robustness(Robustness {
        bound: BOUND,
        sensor_margin_m: 0.0,
        error_coupling: !body,
        observer: None,
    });
    let mut x = [start.x_m, start.y_m, start.theta_rad];
    let mut min = f64::INFINITY;
    let mut reported = false;
    let mut entered_unreported = false;
    for k in 0..steps {
        let pose = Pose::new(x[0], x[1], x[2]);
        // the reference point rides at a fixed offset from the robot (|offset| <= E)
        let r = [x[0] + ref_offset[0], x[1] + ref_offset[1]];
        let out = f.filter_tracking(&pose, Some(r), nominal(k, &pose));
        assert!(out.u.is_finite() && out.u.within(&LIM));
        reported |= out.infeasible;
        let d = disturbance(push, obstacles, &x, r);
        let h = DT_S / SUBSTEPS as f64;
        for _ in 0..SUBSTEPS {
            x = rk4(&x, out.u, d, r, h);
            for o in obstacles {
                let c = o.clearance_m(x[0], x[1]);
                entered_unreported |= c < 0.0 && !reported;
                min = min.min(c);
            }
        }
    }
    Outcome {
        min_m: min,
        entered_unreported,
    }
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
        body in any::<bool>(),
    ) {
        let cfg = product(heading, body);
        let start = Pose::new(start.0, start.1, start.2);
        prop_assume!(common::safe_start(&cfg, &obstacles, &start));
        let r_off = if body {
            [0.0; 2]
        } else {
            [offset.0 * offset.1.cos(), offset.0 * offset.1.sin()]
        };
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
        let run = closed_loop(&cfg, &obstacles, start, nominal, push, r_off, 200);
        if heading && obstacles.len() > 1 {
            // The heading rows' guarantee is per obstacle (asmc_cbf::layer::heading,
            // "Per obstacle"): two of them can be unmeetable together, and then the
            // filter must have said so (`infeasible`) before the robot enters.
            prop_assert!(
                !run.entered_unreported,
                "entered an obstacle unreported: min clearance {} m",
                run.min_m
            );
        } else {
            prop_assert!(run.min_m > 0.0, "entered an obstacle: min clearance {} m", run.min_m);
        }
    }
}

/// The wedge the random property found (a fresh-clone CI run, 2026-12-24; its seed is
/// in `robust.proptest-regressions`): two circles whose margin discs overlap, a goal
/// beyond them, the adversarial push. The robot ends between them, one circle ahead,
/// the other beside and behind it.
fn wedge(heading: bool, offset: [f64; 2]) -> Outcome {
    let o = [
        Obstacle {
            center_x_m: 1.609,
            center_y_m: 0.800,
            radius_m: 0.774,
        },
        Obstacle {
            center_x_m: 0.251,
            center_y_m: 1.586,
            radius_m: 0.738,
        },
    ];
    let goal = [0.0, 1.027];
    let nominal = |_k: usize, p: &Pose| {
        let e =
            asmc_cbf::geometry::wrap_angle((goal[1] - p.y_m).atan2(goal[0] - p.x_m) - p.theta_rad);
        Command::new(1.356 * e.cos().max(0.0), 3.0 * e)
    };
    let start = Pose::new(2.626, 2.331, 0.0);
    let cfg = product(heading, offset == [0.0; 2]);
    closed_loop(&cfg, &o, start, nominal, Push::Adversarial, offset, 600)
}

#[test]
fn a_wedge_the_heading_rows_cannot_hold_is_held_by_the_look_ahead_rows() {
    // The look-ahead rows (the default) act on one fully actuated point and keep the
    // margin in both frames. The heading rows, per obstacle only, lose it here and
    // enter the circle, but only after the filter has reported a step infeasible.
    for offset in [[0.454, 0.0], [0.0; 2]] {
        let look = wedge(false, offset);
        assert!(
            look.min_m > CbfConfig::default().margin_m - 1e-3,
            "look-ahead, offset {offset:?}: min clearance {} m",
            look.min_m
        );
        let head = wedge(true, offset);
        assert!(
            !head.entered_unreported,
            "heading, offset {offset:?}: entered unreported (min {} m)",
            head.min_m
        );
        assert!(
            head.min_m < 0.0,
            "heading, offset {offset:?}: held the wedge (min {} m); if the heading rows \
             now hold wedges, say so in asmc_cbf::layer::heading",
            head.min_m
        );
    }
}

#[test]
fn ten_seconds_commanded_into_an_obstacle_with_adversarial_push_stays_outside() {
    // Long boundary contact: 3.5 m/s straight at the obstacle (1 cm off axis and dead
    // on) for 10 s, the disturbance at its bound towards the obstacle all the time.
    let cases = [
        (0.0, [0.5, 0.0]),
        (0.01, [0.0, 0.5]),
        (-0.2, [-0.35, 0.35]),
        (0.0, [0.0; 2]),
        (0.01, [0.0; 2]),
    ];
    for ((y0, off), heading) in cases.iter().flat_map(|c| [(*c, false), (*c, true)]) {
        let o = [Obstacle {
            center_x_m: 2.0,
            center_y_m: 0.0,
            radius_m: 0.5,
        }];
        let min = closed_loop(
            &product(heading, off == [0.0; 2]),
            &o,
            Pose::new(0.0, y0, 0.0),
            |_, _| Command::new(3.5, 0.0),
            Push::Adversarial,
            off,
            500,
        )
        .min_m;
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
        let mut f = SafetyFilter::new(&product(false, false), &o, LIM).unwrap();
        f.set_robustness(Robustness {
            bound,
            sensor_margin_m: 0.0,
            error_coupling: true,
            observer: None,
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

/// Two circles of radius 0.4 facing each other across the x axis at `x = 2`, their
/// edges `gap` apart.
fn gap_pair(gap: f64) -> [Obstacle; 2] {
    let y = 0.4 + gap / 2.0;
    [y, -y].map(|cy| Obstacle {
        center_x_m: 2.0,
        center_y_m: cy,
        radius_m: 0.4,
    })
}

/// Drive along the x axis at 1 m/s through [`gap_pair`] (nominal: steer back onto the
/// axis), every push of the box; `(smallest clearance, smallest final x)` over them.
fn through_gap(cfg: &CbfConfig, gap: f64) -> (f64, f64) {
    let o = gap_pair(gap);
    let mut worst = (f64::INFINITY, f64::INFINITY);
    let pushes = [
        Push::Adversarial,
        Push::Constant([0.0; 3]),
        Push::Constant(BOUND),
        Push::Constant([BOUND[0], -BOUND[1], -BOUND[2]]),
    ];
    for push in pushes {
        let mut f = SafetyFilter::new(cfg, &o, LIM).unwrap();
        f.set_robustness(Robustness {
            bound: BOUND,
            sensor_margin_m: 0.0,
            error_coupling: false,
            observer: None,
        });
        let mut x = [0.0, 0.0, 0.0];
        for _ in 0..400 {
            let pose = Pose::new(x[0], x[1], x[2]);
            let nominal = Command::new(1.0, -2.0 * x[1] - 2.0 * x[2]);
            let out = f.filter_tracking(&pose, Some([x[0], x[1]]), nominal);
            let d = disturbance(push, &o, &x, [x[0], x[1]]);
            for _ in 0..SUBSTEPS {
                x = rk4(&x, out.u, d, [x[0], x[1]], DT_S / SUBSTEPS as f64);
                for ob in &o {
                    worst.0 = worst.0.min(ob.clearance_m(x[0], x[1]));
                }
            }
        }
        worst.1 = worst.1.min(x[0]);
    }
    worst
}

#[test]
fn a_gap_the_untightened_rows_fit_through_is_passed_a_few_millimetres_into_the_margin() {
    // 0.165 m: wider than 2 (margin + l) = 0.16, narrower than the robust rows' 0.17.
    // With the squeeze relaxation the robot passes under every push, and input-to-state
    // safety keeps it within kappa / alpha (about 5 mm) of the margin; without it the
    // robust rows hold it in front of the gap.
    let cfg = product(false, true);
    assert!(cfg.relax_squeezes);
    let (clear, x_end) = through_gap(&cfg, 0.165);
    assert!(x_end > 4.0, "did not pass the gap: x at the end {x_end} m");
    let issf = cfg.margin_m - 0.01;
    assert!(
        clear > issf,
        "clearance {clear} m, below the input-to-state bound {issf} m"
    );
    let held = CbfConfig {
        relax_squeezes: false,
        ..cfg
    };
    let (clear, x_end) = through_gap(&held, 0.165);
    assert!(
        x_end < 2.0,
        "passed without the relaxation: x at the end {x_end} m"
    );
    assert!(clear > 0.0);
}

#[test]
fn a_gap_the_untightened_rows_do_not_fit_through_still_stops_the_robot_outside() {
    // 0.13 m: open for a point with the 0.05 m margin (> 0.1), closed for the look-ahead
    // rows (< 2 (margin + l) = 0.16). No squeeze is relaxed: the robot stops in front,
    // robustly outside the margin.
    let cfg = product(false, true);
    let (clear, x_end) = through_gap(&cfg, 0.13);
    assert!(
        x_end < 2.0,
        "went through a gap the rows do not fit: x {x_end} m"
    );
    assert!(
        clear > cfg.margin_m - 1e-3,
        "clearance {clear} m: the robust rows should have kept the margin"
    );
}
