//! Issue 5, PSO tuning: the swarm finds known minima, seeded runs repeat exactly, the
//! cost is eq. 63 plus the penalty, the tuned TOML runs, and bad settings are refused
//! with clear messages.

use asmc_cbf::log::LogRow;
use asmc_cbf::{BodyError, Command, Scenario};
use lab::studies::pso::{minimize, PsoError, PsoSettings};
use lab::studies::tune;

fn settings(particles: usize, iterations: u64, seed: u64) -> PsoSettings {
    PsoSettings {
        particles,
        iterations,
        seed,
    }
}

#[test]
fn pso_finds_the_minimum_of_a_shifted_sphere() {
    let target = [1.0, -2.0, 0.5];
    let r = minimize(
        |x| x.iter().zip(target).map(|(a, b)| (a - b) * (a - b)).sum(),
        &[-5.0; 3],
        &[5.0; 3],
        &[],
        settings(30, 80, 3),
        None,
    )
    .unwrap();
    for (a, b) in r.best.iter().zip(target) {
        assert!((a - b).abs() < 1e-3, "{:?}", r.best);
    }
    assert!(r.best_cost < 1e-6, "{}", r.best_cost);
}

#[test]
fn pso_finds_the_rosenbrock_valley_minimum() {
    // f(x, y) = (1 - x)^2 + 100 (y - x^2)^2, minimum 0 at (1, 1).
    let r = minimize(
        |p| (1.0 - p[0]).powi(2) + 100.0 * (p[1] - p[0] * p[0]).powi(2),
        &[-2.0, -1.0],
        &[2.0, 3.0],
        &[],
        settings(40, 200, 11),
        None,
    )
    .unwrap();
    assert!(
        (r.best[0] - 1.0).abs() < 0.02 && (r.best[1] - 1.0).abs() < 0.04,
        "{:?}",
        r.best
    );
}

#[test]
fn seeded_pso_runs_are_equal_and_other_seeds_differ() {
    let f = |x: &[f64]| (x[0] - 0.3).powi(2) + (x[1] + 0.7).abs() + (3.0 * x[0]).sin();
    let run = |seed| {
        minimize(
            f,
            &[-1.0, -1.0],
            &[1.0, 1.0],
            &[],
            settings(12, 15, seed),
            None,
        )
        .unwrap()
    };
    let (a, b, c) = (run(5), run(5), run(6));
    assert_eq!(a, b);
    assert_ne!(a.history, c.history);
}

fn short_scenario() -> Scenario {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/ellipse.toml"
    ))
    .unwrap()
    .replace("duration_s = 15.0", "duration_s = 2.0");
    Scenario::from_toml_str(&text, "ellipse-2s").unwrap()
}

#[test]
fn seeded_tuning_of_the_simulation_repeats_exactly() {
    let s = short_scenario();
    let a = tune::tune(&s, settings(4, 2, 9), false).unwrap();
    let b = tune::tune(&s, settings(4, 2, 9), false).unwrap();
    assert_eq!(a.pso, b.pso);
    assert_eq!(a.pso.evaluations, 4 * 3);
    assert!(a.best.total <= a.pso.history[0]);
}

#[test]
fn the_tuned_toml_loads_and_carries_the_best_parameters() {
    let s = short_scenario();
    let o = tune::tune(&s, settings(4, 2, 1), false).unwrap();
    let text = tune::tuned_toml(&o, "test");
    let t = Scenario::from_toml_str(&text, "tuned").unwrap();
    let a = &t.controllers().asmc;
    assert_eq!(
        [
            a.lambda1,
            a.lambda2,
            a.c,
            a.gamma1,
            a.gamma2,
            t.cbf().alpha,
            t.cbf().weights[0]
        ],
        o.pso.best[..7]
    );
    assert_eq!(t.cbf().weights[1], 1.0);
    // Re-running the tuned config scores the cost the swarm found.
    let again = tune::evaluate(&t, &tune::position_of(&t));
    assert_eq!(again.total, o.pso.best_cost);
}

#[test]
fn cost_is_eq_63_plus_the_margin_penalty() {
    // q = 5, 5, 5; b = 2, 10 (the paper's)
    let cfg = asmc_cbf::config::TuneConfig {
        safety_margin_m: 0.05,
        penalty_weight: 1e4,
        ..Default::default()
    };
    let mut row = LogRow {
        body: BodyError {
            ex_m: 1.0,
            ey_m: 0.0,
            eth_rad: 0.5,
        },
        u_applied: Command::new(1.0, 0.2),
        n_obstacles: 1,
        ..LogRow::default()
    };
    row.clearance_m[0] = 0.01;
    let rows = vec![row; 10];
    let c = tune::cost_of_rows(&rows, 0.1, &cfg, false);
    // 10 rows x 0.1 s: tracking 5 (1 + 0.25) = 6.25; effort 2 + 10 * 0.04 = 2.4;
    // penalty 1e4 * 0.04 = 400.
    assert!((c.tracking - 6.25).abs() < 1e-12, "{c:?}");
    assert!((c.effort - 2.4).abs() < 1e-12, "{c:?}");
    assert!((c.penalty - 400.0).abs() < 1e-9, "{c:?}");
    let with_collision = tune::cost_of_rows(&rows, 0.1, &cfg, true);
    assert_eq!(with_collision.penalty, c.penalty + cfg.collision_penalty);
}

#[test]
fn bad_pso_input_gets_clear_errors() {
    let f = |x: &[f64]| x[0];
    let e = minimize(f, &[0.0], &[1.0], &[], settings(0, 5, 1), None).unwrap_err();
    assert_eq!(e, PsoError::NoParticles);
    assert!(e.to_string().contains("at least one particle"));
    let e = minimize(f, &[2.0], &[1.0], &["lambda1"], settings(5, 5, 1), None).unwrap_err();
    assert!(
        e.to_string().contains("lambda1") && e.to_string().contains("lower <= upper"),
        "{e}"
    );
    let e = minimize(f, &[0.0, 0.0], &[1.0], &[], settings(5, 5, 1), None).unwrap_err();
    assert!(matches!(e, PsoError::Length { .. }), "{e}");
    let e = minimize(f, &[f64::NAN], &[1.0], &[], settings(5, 5, 1), None).unwrap_err();
    assert!(matches!(e, PsoError::Bound { .. }), "{e}");
}

fn config_error(extra: &str) -> String {
    let text = format!(
        "[run]\nname = \"t\"\nduration_s = 1.0\n[reference]\nkind = \"paper_ellipse\"\n{extra}"
    );
    Scenario::from_toml_str(&text, "bad.toml")
        .unwrap_err()
        .to_string()
}

#[test]
fn bad_study_configs_are_refused_naming_the_field() {
    let e = config_error("[tune]\nparticles = 0\n");
    assert!(e.contains("tune.particles") && e.contains("got 0"), "{e}");
    let e = config_error("[tune.bounds]\nlambda1 = [2.0, 1.0]\n");
    assert!(
        e.contains("tune.bounds.lambda1") && e.contains("greater than upper"),
        "{e}"
    );
    let e = config_error("[tune.bounds]\nalpha = [0.0, 1.0]\n");
    assert!(
        e.contains("tune.bounds.alpha") && e.contains("(0, 1000]"),
        "{e}"
    );
    let e = config_error("[tune.bounds]\nc = [0.01, 1.0]\n");
    assert!(e.contains("tune.bounds.c") && e.contains("c_ex_min"), "{e}");
    let e = config_error("[controller.mpc]\nhorizon = 0\n");
    assert!(
        e.contains("controller.mpc.horizon") && e.contains("got 0"),
        "{e}"
    );
    let e = config_error("[controller.mpc]\nr = [0.0, 1.0]\n");
    assert!(e.contains("controller.mpc.r[0]"), "{e}");
    let e = config_error("[tune]\nswarm = 3\n");
    assert!(e.contains("unknown field"), "{e}");
}
