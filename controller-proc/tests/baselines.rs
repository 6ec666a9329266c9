//! PD and Kanayama backstepping baselines against hand-computed values, and the
//! `Controller` dispatch from a scenario.

use asmc_cbf::config::{BacksteppingConfig, ControllerKind, PdConfig};
use asmc_cbf::{Command, Pose, RefSample, Scenario};
use controller_proc::{Backstepping, Controller, Pd};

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
fn pd_filtered_derivative_follows_backward_euler_and_converges_to_the_slope() {
    let cfg = PdConfig {
        derivative_filter_s: 0.06,
        ..PdConfig::default()
    };
    let mut pd = Pd::new(&cfg);
    pd.step(&reference(), &Pose::new(0.0, 0.0, 0.0), DT);
    // Step 2 as above (ex 1 -> 0.9, ey 0.5 -> 0.55), filtered from d = 0:
    //   d(ex) = (0.06 * 0 - 0.1) / 0.08 = -1.25, d(ey) = 0.05 / 0.08 = 0.625
    //   v = 1.146403787 + 3.7233 * 0.9 + 0.8001 * (-1.25) = 3.497248787
    //   w = 0.4 + 0.888305 + 0.0483125 + 1.2 = 2.5366175
    let out = pd.step(&reference(), &Pose::new(0.1, -0.05, 0.0), DT);
    assert!(close(out.u.v_mps, 3.497_248_787), "{out:?}");
    assert!(close(out.u.w_radps, 2.536_617_5), "{out:?}");
    // ex falling at 5 m/s for many steps: the estimate approaches d(ex)/dt = -5.
    let mut x = 0.1;
    let mut v = 0.0;
    for _ in 0..60 {
        x += 5.0 * DT;
        v = pd.step(&reference(), &Pose::new(x, -0.05, 0.0), DT).u.v_mps;
    }
    let plain = 1.146_403_787 + 3.7233 * (1.0 - x) + 0.8001 * (-5.0);
    assert!((v - plain).abs() < 1e-6, "{v} against {plain}");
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
