//! Issue 5, baselines: every controller tracks an obstacle-free reference, and under
//! the CBF filter none collides with the paper's obstacle; the studies' executor
//! reproduces `lab sim`'s rows exactly.

use asmc_cbf::Scenario;
use lab::studies::exec::{run, RunOptions, Which};

fn scenario(extra: &str, duration_s: f64) -> Scenario {
    let text = format!(
        r#"
[run]
name = "t"
duration_s = {duration_s}
[reference]
kind = "paper_ellipse"
{extra}
"#
    );
    Scenario::from_toml_str(&text, "test").unwrap()
}

const OBSTACLE: &str = "[[obstacles]]\ncenter_m = [-4.0, 2.0]\nradius_m = 0.4\n";

#[test]
fn studies_executor_gives_the_rows_of_lab_sim() {
    let s = scenario(OBSTACLE, 4.0);
    let a = lab::simulate(&s).unwrap();
    let b = run(&s, Which::Asmc, RunOptions::default()).unwrap();
    assert_eq!(a.rows, b.rows);
    assert_eq!(a.metrics, b.metrics);
}

#[test]
fn every_controller_tracks_an_obstacle_free_ellipse_from_an_offset_start() {
    // Start 0.3 m off and 0.2 rad off the reference, no obstacle, disturbances on.
    // After 15 s every controller must be back on the reference: the last 5 s stay
    // within 0.1 m (the disturbance of eq. 83 is at most 0.1 m/s).
    let s = scenario("[initial]\noffset = [0.3, -0.2, 0.2]\n", 15.0);
    for which in Which::ALL {
        let r = run(&s, which, RunOptions::default()).unwrap();
        let tail = &r.rows[r.rows.len() - 250..];
        let worst = tail
            .iter()
            .map(|row| row.err_x_m.hypot(row.err_y_m))
            .fold(0.0, f64::max);
        assert!(
            worst < 0.1,
            "{which}: position error {worst:.4} m in the last 5 s"
        );
        assert_eq!(r.mpc_fallbacks, 0, "{which}");
    }
}

#[test]
fn every_controller_passes_the_paper_obstacle_without_collision_under_the_filter() {
    let s = scenario(OBSTACLE, 15.0);
    for which in Which::ALL {
        let r = run(&s, which, RunOptions::default()).unwrap();
        let c = r.metrics.min_clearance_m.unwrap();
        assert!(!r.metrics.collision && c > 0.0, "{which}: clearance {c}");
    }
}
