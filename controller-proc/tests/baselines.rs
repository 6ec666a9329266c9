//! PD and Kanayama backstepping baselines against hand-computed values, and the
//! `Controller` dispatch from a scenario.

use controller_proc::{Backstepping, Controller, Pd};
use runtime::config::{BacksteppingConfig, ControllerKind, PdConfig};
use runtime::{Command, Pose, RefSample, Scenario};

const DT: f64 = 0.02;

fn reference() -> RefSample {
    // Seen from the robot at the origin facing +X: ex = 1, ey = 0.5, eth = 0.3.
    RefSample {
        x_m: 1.0,
        y_m: 0.5,
        theta_rad: 0.3,
        v_mps: 1.2,
        w_radps: 0.4,
        ..RefSample::default()
    }
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

#[test]
fn pd_first_step_has_no_derivative_and_the_second_a_backward_difference() {
    let mut pd = Pd::new(&PdConfig::default());
    // Step 1, derivatives 0:
    //   v = 1.2 cos 0.3 + 3.7233 * 1 = 1.146403787 + 3.7233 = 4.869703787
    //   w = 0.4 + 1.6151 * 0.5 + 4 * 0.3 = 0.4 + 0.80755 + 1.2 = 2.40755
    let out = pd.step(&reference(), &Pose::new(0.0, 0.0, 0.0), DT);
    assert!(close(out.u.v_mps, 4.869_703_787), "{out:?}");
    assert!(close(out.u.w_radps, 2.407_55), "{out:?}");
    assert_eq!((out.gains, out.s), ([0.0; 2], [0.0; 2]));
    // Step 2 from (0.1, -0.05): ex = 0.9, ey = 0.55, so d(ex)/dt = -0.1 / 0.02 = -5
    // and d(ey)/dt = 0.05 / 0.02 = 2.5:
    //   v = 1.146403787 + 3.7233 * 0.9 + 0.8001 * (-5) = 0.496873787
    //   w = 0.4 + 1.6151 * 0.55 + 0.0773 * 2.5 + 1.2 = 2.681555
    let out = pd.step(&reference(), &Pose::new(0.1, -0.05, 0.0), DT);
    assert!(close(out.u.v_mps, 0.496_873_787), "{out:?}");
    assert!(close(out.u.w_radps, 2.681_555), "{out:?}");
    // reset() forgets the previous error: the derivative is 0 again.
    pd.reset();
    let out = pd.step(&reference(), &Pose::new(0.1, -0.05, 0.0), DT);
    assert!(close(out.u.v_mps, 1.146_403_787 + 3.7233 * 0.9));
}

#[test]
fn pd_with_zero_dt_skips_the_derivative() {
    let mut pd = Pd::new(&PdConfig::default());
    pd.step(&reference(), &Pose::new(0.0, 0.0, 0.0), DT);
    let out = pd.step(&reference(), &Pose::new(0.1, -0.05, 0.0), 0.0);
    assert!(close(out.u.v_mps, 1.146_403_787 + 3.7233 * 0.9), "{out:?}");
}

#[test]
fn backstepping_matches_the_kanayama_law_by_hand() {
    // v = 1.2 cos 0.3 + 2 * 1 = 3.146403787
    // w = 0.4 + 1.2 (4 * 0.5 + 1 * sin 0.3) = 0.4 + 1.2 * 2.295520207 = 3.154624248
    let mut bs = Backstepping::new(&BacksteppingConfig::default());
    let out = bs.step(&reference(), &Pose::new(0.0, 0.0, 0.0), DT);
    assert!(close(out.u.v_mps, 3.146_403_787), "{out:?}");
    assert!(close(out.u.w_radps, 3.154_624_248), "{out:?}");
}

#[test]
fn baselines_stop_on_non_finite_input() {
    let bad = Pose::new(f64::NAN, 0.0, 0.0);
    let mut pd = Pd::new(&PdConfig::default());
    let mut bs = Backstepping::new(&BacksteppingConfig::default());
    assert_eq!(pd.step(&reference(), &bad, DT).u, Command::ZERO);
    assert_eq!(bs.step(&reference(), &bad, DT).u, Command::ZERO);
    let mut r = reference();
    r.v_mps = f64::INFINITY;
    assert_eq!(pd.step(&r, &Pose::default(), DT).u, Command::ZERO);
    assert_eq!(bs.step(&r, &Pose::default(), DT).u, Command::ZERO);
    // The NaN step left no stored error behind: the next PD derivative is 0.
    let out = pd.step(&reference(), &Pose::default(), DT);
    assert!(close(out.u.v_mps, 4.869_703_787));
}

#[test]
fn from_scenario_picks_the_configured_controller_and_its_parameters() {
    for (name, kind) in [
        ("asmc", ControllerKind::Asmc),
        ("pd", ControllerKind::Pd),
        ("backstepping", ControllerKind::Backstepping),
    ] {
        let text = format!(
            "[run]\nname = \"t\"\nduration_s = 1.0\ncontroller = \"{name}\"\n\
             [reference]\nkind = \"paper_ellipse\"\n\
             [controller.backstepping]\nkx = 3.0\n"
        );
        let s = Scenario::from_toml_str(&text, "t").unwrap();
        let mut c = Controller::from_scenario(&s);
        assert_eq!(c.kind(), kind);
        let out = c.step(&reference(), &Pose::default(), DT);
        let want = match kind {
            ControllerKind::Asmc => 1.821_259_849,
            ControllerKind::Pd => 4.869_703_787,
            // kx from the config: 1.146403787 + 3 * 1.
            ControllerKind::Backstepping => 4.146_403_787,
            ControllerKind::Mpc => unreachable!("the MPC is tested in src/mpc.rs"),
        };
        assert!(close(out.u.v_mps, want), "{name}: {out:?}");
        if kind != ControllerKind::Asmc {
            c.set_gains([1.0, 1.0]);
            assert_eq!(c.gains(), [0.0, 0.0], "{name} has no adaptive gains");
        }
    }
}
