//! The shipped scenarios, simulated end to end through `lab::simulate` and the real
//! `lab` binary: safety, tracking quality, determinism, and the run folder.

use asmc_cbf::config::ControllerKind;
use asmc_cbf::log::{self, FilterPath};
use asmc_cbf::metrics::REPORT_KEYS;
use asmc_cbf::Scenario;
use runtime::report;
use std::path::{Path, PathBuf};
use std::process::Command;

fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(name)
}

fn load(name: &str) -> Scenario {
    Scenario::load(config(name)).unwrap()
}

fn scratch(case: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lab-scn-{}-{case}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn ellipse_is_collision_free_and_tracks_within_justified_bounds() {
    let s = load("ellipse.toml");
    assert_eq!(s.steps(), 750);
    let r = lab::simulate(&s).unwrap();
    let m = &r.metrics;
    assert_eq!(r.rows.len(), 750);
    assert!(!m.collision, "{m:?}");
    // The plant checks clearance at every RK4 substep; the look-ahead barrier keeps
    // the look-ahead point `margin_m` outside the circle, so the centre keeps clear.
    let c = m.min_clearance_m.unwrap();
    assert!(c > 0.0, "min clearance {c}");
    assert_eq!(m.min_clearance_per_obstacle_m, r.min_clearance_m);

    // RMSE bound. The paper's reference comes within 0.215 m of the obstacle centre
    // (0.236 m straight above it at X = -4), inside the 0.4 m circle, so every
    // safe run must leave the reference there. A detour of amplitude A lasting T_d of
    // a T = 15 s run, shaped like a half sine, contributes A sqrt(T_d / (2 T)) to the
    // RMSE; with the barrier's look-ahead and margin the detour is up to A ~ 0.9 m for
    // T_d ~ 2 s, i.e. ~0.23 m. Outside the detour the ASMC tracks to a few cm (checked
    // below). So 0.3 m in X and Y, and 0.25 rad in heading, pass a correct run and fail
    // one that loses the reference (errors of metres). The paper's Table 2 (0.118 m,
    // 0.078 m, 0.048 rad) is of the same order; its barrier differs (PAPER-NOTES 5).
    assert!(m.rmse.x < 0.3, "rmse.x {}", m.rmse.x);
    assert!(m.rmse.y < 0.3, "rmse.y {}", m.rmse.y);
    assert!(m.rmse.theta < 0.25, "rmse.theta {}", m.rmse.theta);

    // After the detour (t >= 8 s) the robot is back on the reference: under 0.1 m and
    // 0.1 rad, against a reference moving at 1.5-3 m/s.
    for row in r.rows.iter().filter(|r| r.t_s >= 8.0) {
        assert!(row.err_x_m.abs() < 0.1, "t={} ex={}", row.t_s, row.err_x_m);
        assert!(row.err_y_m.abs() < 0.1, "t={} ey={}", row.t_s, row.err_y_m);
        assert!(row.err_theta_rad.abs() < 0.1, "t={}", row.t_s);
    }
    // The filter did act, and never had to give up.
    assert!(m.filter_active_fraction > 0.0);
    assert_eq!(m.infeasible_steps, 0);
    assert!(r.rows.iter().all(|r| r.filter_path != FilterPath::Fallback));
    // The applied command respects the paper's limits.
    assert!(m.max_abs_v_mps <= 3.5 && m.max_abs_w_radps <= 2.0);
}

#[test]
fn without_the_filter_the_ellipse_reference_leads_into_the_obstacle() {
    // Regression guard for the filter's purpose: the same scenario with the CBF off
    // tracks the reference into the circle.
    let mut raw = load("ellipse.toml").raw().clone();
    raw.cbf.enabled = false;
    let s = raw.validate().unwrap();
    let m = lab::simulate(&s).unwrap().metrics;
    assert!(m.collision, "min clearance {:?}", m.min_clearance_m);
    assert_eq!(m.filter_active_fraction, 0.0);
}

#[test]
fn line_never_meets_the_far_obstacle_and_line_obstacle_steers_around() {
    let far = lab::simulate(&load("line.toml")).unwrap().metrics;
    assert!(!far.collision);
    assert!(far.min_clearance_m.unwrap() > 3.0);
    assert!(far.rmse.x < 0.1 && far.rmse.y < 0.1, "{far:?}");

    let s = load("line-obstacle.toml");
    let r = lab::simulate(&s).unwrap();
    assert!(!r.metrics.collision, "{:?}", r.metrics.min_clearance_m);
    // The shaping bends the reference round the circle (the filter need not act).
    assert!(s.shaped().is_some(), "the reference is not shaped");
    // It went around, not stopped in front: by the end it is past the obstacle.
    let last = r.rows.last().unwrap();
    assert!(last.pose.x_m > 10.0, "stuck at x = {}", last.pose.x_m);
}

#[test]
fn every_controller_keeps_the_ellipse_safe() {
    for kind in [
        ControllerKind::Asmc,
        ControllerKind::Pd,
        ControllerKind::Backstepping,
    ] {
        let s = lab::with_overrides(&load("ellipse.toml"), Some(kind), None).unwrap();
        let m = lab::simulate(&s).unwrap().metrics;
        assert!(!m.collision, "{kind}: {:?}", m.min_clearance_m);
    }
}

/// The paper's `sign(s)` chatters at 50 Hz once rho2 has grown during the obstacle
/// detour; a thin boundary layer (phi = 0.02, the README's figure) removes nearly all
/// of it at the same tracking error.
#[test]
fn a_thin_boundary_layer_removes_the_chattering_at_equal_tracking() {
    // The paper's settings (sign(), configs/paper/), then only the boundary layer on.
    let paper = lab::simulate(&load("paper/ellipse.toml")).unwrap().metrics;
    let mut raw = load("paper/ellipse.toml").raw().clone();
    raw.controller.asmc.boundary_layer = 0.02;
    let smooth = lab::simulate(&raw.validate().unwrap()).unwrap().metrics;
    assert!(!smooth.collision);
    assert!(
        smooth.tv_w < 0.05 * paper.tv_w,
        "TV(w) {} with the layer against {} with sign()",
        smooth.tv_w,
        paper.tv_w
    );
    for (a, b) in [
        (smooth.rmse.x, paper.rmse.x),
        (smooth.rmse.y, paper.rmse.y),
        (smooth.rmse.theta, paper.rmse.theta),
    ] {
        assert!((a - b).abs() < 0.02 * b, "RMSE {a} against {b}");
    }
}

/// Under the paper's HIL sensor noise the PD's backward difference amplifies the
/// noise by 1/dt; the README's `derivative_filter_s = 0.05` cuts error and effort.
#[test]
fn a_filtered_pd_derivative_tracks_better_under_sensor_noise() {
    let mut raw = load("ellipse.toml").raw().clone();
    raw.run.controller = ControllerKind::Pd;
    raw.plant.noise.enabled = true;
    let plain = lab::simulate(&raw.clone().validate().unwrap())
        .unwrap()
        .metrics;
    raw.controller.pd.derivative_filter_s = 0.05;
    let filtered = lab::simulate(&raw.validate().unwrap()).unwrap().metrics;
    assert!(!filtered.collision);
    assert!(
        filtered.rmse.x < 0.5 * plain.rmse.x,
        "RMSE X {} filtered against {}",
        filtered.rmse.x,
        plain.rmse.x
    );
    assert!(
        filtered.tv_v < 0.5 * plain.tv_v,
        "TV(v) {} filtered against {}",
        filtered.tv_v,
        plain.tv_v
    );
}

#[test]
fn same_config_and_seed_give_identical_logs_even_with_noise() {
    let mut raw = load("ellipse.toml").raw().clone();
    raw.plant.noise.enabled = true;
    raw.plant.measurement_delay_s = 0.001;
    let s = raw.validate().unwrap();
    let a = lab::simulate(&s).unwrap();
    let b = lab::simulate(&s).unwrap();
    assert_eq!(
        log::to_csv_string(&a.rows).unwrap(),
        log::to_csv_string(&b.rows).unwrap()
    );
    let other = lab::with_overrides(&s, None, Some(2)).unwrap();
    let c = lab::simulate(&other).unwrap();
    assert_ne!(a.rows, c.rows, "a different seed must change the noise");
}

#[test]
fn closed_form_and_clarabel_paths_give_the_same_run() {
    let s = load("ellipse.toml");
    let fast = lab::simulate(&s).unwrap();
    let qp = lab::simulate_with(
        &s,
        lab::SimOptions {
            fast_path: false,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(qp.rows.iter().any(|r| r.filter_path == FilterPath::Qp));
    // The QP is solved to the solver's tolerance, so trajectories agree closely, not
    // bitwise.
    for (a, b) in fast.rows.iter().zip(&qp.rows) {
        assert!((a.pose.x_m - b.pose.x_m).abs() < 1e-3, "t={}", a.t_s);
        assert!((a.pose.y_m - b.pose.y_m).abs() < 1e-3, "t={}", a.t_s);
    }
}

#[test]
fn rows_follow_the_documented_tick_order() {
    let s = load("ellipse.toml");
    let r = lab::simulate(&s).unwrap();
    for (k, row) in r.rows.iter().enumerate() {
        assert_eq!(row.seq, k as u64);
        assert_eq!(row.t_s, k as f64 * s.dt_s());
        // Noise and delay are off: the controller saw the true pose of the same tick.
        assert_eq!(row.measured, row.pose);
        // The applied command is the safe one (within limits, so not re-saturated).
        assert_eq!(row.u_applied, row.u_safe);
        // The gains logged are those used: they start at 0 (eq. 40-41 from 0).
        if k == 0 {
            assert_eq!(row.rho, [0.0, 0.0]);
        }
    }
    // Row 0 is the configured start pose.
    let first = &r.rows[0];
    assert_eq!(first.pose, s.initial());
}

#[test]
fn lab_sim_writes_a_complete_run_folder() {
    let out = scratch("folder");
    let run = Command::new(env!("CARGO_BIN_EXE_lab"))
        .arg("sim")
        .arg(config("ellipse.toml"))
        .arg("--out")
        .arg(&out)
        .args(["--controller", "pd", "--seed", "7"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    for w in [
        "RMSE",
        "min clearance",
        "controller pd",
        "seed 7",
        "paper RMSE",
    ] {
        assert!(stdout.contains(w), "`{w}` not in\n{stdout}");
    }

    // The config as run: overrides included, and it loads back.
    let s = Scenario::load(out.join(report::CONFIG_FILE)).unwrap();
    assert_eq!(s.controller(), ControllerKind::Pd);
    assert_eq!(s.seed(), 7);

    // report.json: every documented key, the overrides, consistent with the log.
    let j = report::read_report_json(&out.join(report::REPORT_FILE)).unwrap();
    for k in REPORT_KEYS {
        assert!(j.contains_key(k), "report.json lacks {k}");
    }
    assert_eq!(j["controller"], "pd");
    assert_eq!(j["seed"], 7);
    assert_eq!(j["steps"], 750);
    assert_eq!(j["collision"], false);

    // log.csv: the same rows as a fresh simulation, bit for bit.
    let rows = log::read_csv(out.join(report::LOG_FILE)).unwrap();
    let again = lab::simulate(&s).unwrap();
    assert_eq!(rows, again.rows);
    assert_eq!(j["rmse.x"], serde_json::json!(again.metrics.rmse.x));

    // Plots: every file, each a real image.
    for f in runtime::plots::PLOT_FILES {
        let p = out.join(f);
        let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(bytes.starts_with(b"\x89PNG"), "{f} is not a PNG");
        assert!(bytes.len() > 20_000, "{f} has only {} bytes", bytes.len());
    }
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn readme_documents_every_report_key() {
    let readme =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../README.md"))
            .unwrap();
    for k in REPORT_KEYS {
        assert!(
            readme.contains(&format!("`{k}`")),
            "README does not document `{k}`"
        );
    }
}
