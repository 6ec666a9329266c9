//! Closed loop without obstacles: a controller tracking the paper's ellipse (eq. 81-82)
//! on the real plant, at 50 Hz for 15 s (750 steps) with the eq. 83 disturbances on.
//! The loop is written inline (measure -> step -> advance); the lab executor adds the
//! safety filter, logging and metrics.

use asmc_cbf::geometry::wrap_angle;
use asmc_cbf::{Command, Scenario};
use controller_proc::Controller;
use plant_proc::Plant;

struct Run {
    rmse: [f64; 3],
    /// Largest position error over the run, m.
    max_pos_err_m: f64,
    /// Largest position error over the last 5 s, m.
    late_pos_err_m: f64,
    /// Total variation of w, rad/s (chattering).
    tv_w: f64,
    max_abs: Command,
    gains: [f64; 2],
}

fn run(extra: &str, controller: &str) -> Run {
    let text = format!(
        "[run]\nname = \"closed-loop\"\nduration_s = 15.0\ncontroller = \"{controller}\"\n\
         [reference]\nkind = \"paper_ellipse\"\n{extra}\n"
    );
    let s = Scenario::from_toml_str(&text, "closed-loop").unwrap();
    assert_eq!((s.dt_s(), s.steps()), (0.02, 750));
    assert!(s.plant().disturbance.enabled, "eq. 83 disturbances are on");
    let mut plant = Plant::new(&s);
    let mut ctrl = Controller::from_scenario(&s);
    let mut sq = [0.0; 3];
    let (mut max_err, mut late_err, mut tv_w) = (0.0f64, 0.0f64, 0.0);
    let mut max_abs = Command::ZERO;
    let mut prev_w: Option<f64> = None;
    for _ in 0..s.steps() {
        let r = s.reference().sample(plant.time_s());
        let y = plant.measure();
        let out = ctrl.step(&r, &y, s.dt_s());
        assert!(out.u.is_finite());
        let u = plant.advance(out.u);
        if let Some(p) = prev_w {
            tv_w += (u.w_radps - p).abs();
        }
        prev_w = Some(u.w_radps);
        max_abs.v_mps = max_abs.v_mps.max(u.v_mps.abs());
        max_abs.w_radps = max_abs.w_radps.max(u.w_radps.abs());
        // Score the true pose against the reference at the new tick (t = 0.02..15).
        let p = plant.true_pose();
        let rd = s.reference().sample(plant.time_s());
        let e = [
            rd.x_m - p.x_m,
            rd.y_m - p.y_m,
            wrap_angle(rd.theta_rad - p.theta_rad),
        ];
        for (acc, ei) in sq.iter_mut().zip(e) {
            *acc += ei * ei;
        }
        let pos = e[0].hypot(e[1]);
        max_err = max_err.max(pos);
        if plant.time_s() > 10.0 {
            late_err = late_err.max(pos);
        }
    }
    let n = s.steps() as f64;
    Run {
        rmse: sq.map(|v| (v / n).sqrt()),
        max_pos_err_m: max_err,
        late_pos_err_m: late_err,
        tv_w,
        max_abs,
        gains: ctrl.gains(),
    }
}

#[test]
fn asmc_tracks_the_paper_ellipse_under_the_eq_83_disturbances() {
    let r = run("", "asmc");
    eprintln!(
        "ASMC ellipse: RMSE X {:.5} Y {:.5} th {:.5}; max |e| {:.4} m, last 5 s {:.4} m; \
         TV(w) {:.2}; max |v| {:.3} |w| {:.3}; gains {:?}",
        r.rmse[0],
        r.rmse[1],
        r.rmse[2],
        r.max_pos_err_m,
        r.late_pos_err_m,
        r.tv_w,
        r.max_abs.v_mps,
        r.max_abs.w_radps,
        r.gains
    );
    // Bound: the paper's ASMC+CBF reaches RMSE X 0.118, Y 0.078 (Table 2) *with*
    // the detour around the obstacle; here, without an obstacle and starting on the
    // reference, the only excitation is the disturbance. By eq. 13, dx = 0.1 m/s
    // against lambda1 = 0.2862 1/s alone drives |ex| towards dx / lambda1 = 0.35 m
    // (about 0.2 m by t = 3 s); the adaptive gains must take over. With gamma = 0
    // (no adaptation) the position RMSE is ~0.12 m (next test); with it, measured
    // X 0.040, Y 0.031, th 0.019 (deterministic: no noise). 0.05 per axis leaves 25 %
    // headroom and still fails if the adaptation stops working.
    assert!(r.rmse[0] < 0.05 && r.rmse[1] < 0.05, "RMSE {:?}", r.rmse);
    assert!(r.rmse[2] < 0.05, "heading RMSE {:?}", r.rmse);
    assert!(
        r.max_pos_err_m < 0.15,
        "max position error {}",
        r.max_pos_err_m
    );
    // The gains adapted (the disturbance is rejected by rho, not by lambda alone).
    assert!(r.gains[0] > 0.0 && r.gains[1] > 0.0, "{:?}", r.gains);
}

#[test]
fn asmc_beats_its_non_adaptive_core_under_disturbance() {
    // gamma = 0 freezes rho at 0: the controller is the equivalent control plus
    // the linear lambda terms of eq. 36-37. The adaptation must help.
    let fixed = run("[controller.asmc]\ngamma1 = 0.0\ngamma2 = 0.0\n", "asmc");
    let adaptive = run("", "asmc");
    assert_eq!(fixed.gains, [0.0, 0.0]);
    let pos = |r: &Run| r.rmse[0].hypot(r.rmse[1]);
    eprintln!(
        "position RMSE: adaptive {:.5}, gamma = 0 {:.5}",
        pos(&adaptive),
        pos(&fixed)
    );
    assert!(
        pos(&adaptive) < pos(&fixed),
        "{} vs {}",
        pos(&adaptive),
        pos(&fixed)
    );
}

#[test]
fn boundary_layer_reduces_chattering_of_w() {
    let sign = run("[controller.asmc]\nboundary_layer = 0.0\n", "asmc");
    let layer = run("[controller.asmc]\nboundary_layer = 0.05\n", "asmc");
    eprintln!(
        "TV(w): sign {:.3}, boundary layer {:.3}",
        sign.tv_w, layer.tv_w
    );
    assert!(layer.tv_w < sign.tv_w, "{} vs {}", layer.tv_w, sign.tv_w);
    assert!(
        layer.rmse[0] < 0.05 && layer.rmse[1] < 0.05,
        "{:?}",
        layer.rmse
    );
}

#[test]
fn asmc_tracks_with_sensor_noise_and_delay() {
    let r = run(
        "[plant]\nmeasurement_delay_s = 0.001\n[plant.noise]\nenabled = true\n",
        "asmc",
    );
    eprintln!("ASMC with noise + 1 ms delay: RMSE {:?}", r.rmse);
    // Position noise sd is sqrt(0.002) = 0.045 m; the tracking error stays of
    // that order.
    assert!(r.rmse[0] < 0.1 && r.rmse[1] < 0.1, "{:?}", r.rmse);
}

#[test]
fn baselines_track_the_ellipse_too() {
    for c in ["pd", "backstepping"] {
        let r = run("", c);
        eprintln!("{c}: RMSE {:?}, TV(w) {:.3}", r.rmse, r.tv_w);
        assert!(r.rmse[0] < 0.2 && r.rmse[1] < 0.2, "{c}: {:?}", r.rmse);
        assert_eq!(r.gains, [0.0, 0.0]);
    }
}
