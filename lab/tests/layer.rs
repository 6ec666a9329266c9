//! The safety layer in the lab's lock-step loop (issues 8 and 14), with the product
//! defaults (every key a config leaves out): blocked means stopped, bounded adaptation
//! keeps a long run's tracking, sensor noise gives a measured violation rate, and bad
//! input is refused before the run.

use asmc_cbf::Scenario;

fn scenario(body: &str) -> Scenario {
    Scenario::from_toml_str(body, "layer-test").unwrap()
}

/// A straight 1 m/s reference into a wall of seven touching r 0.4 circles across the
/// path at X = 4 (issue 14), eq. 83 disturbances on.
fn wall(extra: &str) -> String {
    let mut s = String::from(
        "[run]\nname = \"wall\"\nduration_s = 15.0\n[reference]\nkind = \"line\"\nvelocity_mps = [1.0, 0.0]\n",
    );
    s.push_str(extra);
    for i in 0..7 {
        s.push_str(&format!(
            "[[obstacles]]\ncenter_m = [4.0, {}]\nradius_m = 0.4\n",
            0.8 * (i as f64 - 3.0)
        ));
    }
    s
}

#[test]
fn held_at_a_wall_under_disturbance_the_robot_stays_outside_and_the_gains_stay_put() {
    let r = lab::simulate(&scenario(&wall(""))).unwrap();
    let m = &r.metrics;
    assert!(!m.collision, "min clearance {:?}", m.min_clearance_m);
    assert_eq!(m.barrier_violations, 0);
    assert!(m.blocked_s > 5.0, "blocked {} s", m.blocked_s);
    // The adaptation is frozen while the filter overrides the command, and capped.
    assert!(
        r.final_gains.iter().all(|g| *g < 0.5),
        "gains wound up: {:?}",
        r.final_gains
    );
    // The paper's law on the same wall (for contrast): the gains grow while blocked.
    let paper = wall(
        "[controller.asmc]\nboundary_layer = 0.0\nleakage = 0.0\nrho_max = inf\nfreeze_when_overridden = false\nclip_w_in_v = false\n",
    );
    let p = lab::simulate(&scenario(&paper)).unwrap();
    assert!(
        p.final_gains[0] > 3.0 * r.final_gains[0].max(0.01),
        "paper {:?} vs product {:?}",
        p.final_gains,
        r.final_gains
    );
}

#[test]
fn a_300_s_run_keeps_its_last_lap_as_good_as_its_first() {
    // Product defaults on the paper's ellipse (one lap = 4 pi s), disturbances on.
    let s = scenario(
        &std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../configs/ellipse.toml"
        ))
        .unwrap()
        .replace("duration_s = 15.0", "duration_s = 300.0"),
    );
    assert_eq!(s.duration_s(), 300.0);
    let r = lab::simulate(&s).unwrap();
    let lap = (4.0 * std::f64::consts::PI / s.dt_s()).round() as usize;
    let rmse = |rows: &[asmc_cbf::log::LogRow]| {
        let n = rows.len() as f64;
        let sq: f64 = rows
            .iter()
            .map(|r| r.err_x_m * r.err_x_m + r.err_y_m * r.err_y_m)
            .sum();
        (sq / n).sqrt()
    };
    let first = rmse(&r.rows[..lap]);
    let n = r.rows.len();
    let last = rmse(&r.rows[n - lap..]);
    println!(
        "300 s run: first lap position RMSE {first:.4} m, last lap {last:.4} m, gains {:?}",
        r.final_gains
    );
    assert!(
        last <= 1.2 * first,
        "first lap {first} m, last lap {last} m"
    );
    assert!(!r.metrics.collision);
    // |v| does not sit at its limit (the paper's law did in 966 of the last 1000 periods).
    let sat = r.rows[n - 1000..]
        .iter()
        .filter(|r| r.u_applied.v_mps.abs() >= s.limits().v_max_mps - 1e-9)
        .count();
    assert!(
        sat < 100,
        "|v| at its limit in {sat} of the last 1000 periods"
    );
}

#[test]
fn with_sensor_noise_the_violation_rate_at_the_configured_margin_is_small() {
    // The paper's HIL noise (position variance 0.002 m^2, heading 0.0025 rad^2) and
    // 1 ms delay on the product ellipse, 20 seeds. Gaussian noise is unbounded, so this
    // is a statistical statement: the share of periods in which the *true* pose is
    // inside the filter's inflated circle (its barrier negative at the true pose).
    //
    // The filter's rows run on its pose observer's estimate (asmc_cbf::estimate). A
    // copy of the observer, fed what the filter was fed (the measurement and the
    // command applied over the period before), gives the estimate and margin of every
    // period, which log.csv's filter columns must equal: the estimate's look-ahead point must be within that margin of the true
    // one as often as the raw measurement's is within the raw margin, at about half
    // the margin.
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/ellipse.toml"
    ))
    .unwrap()
    .replace("measurement_delay_s = 0.0", "measurement_delay_s = 0.001");
    let base = base.replacen(
        "[plant.noise]\nenabled = false",
        "[plant.noise]\nenabled = true",
        1,
    );
    let (mut bad, mut total, mut collisions) = (0usize, 0usize, 0usize);
    let (mut outside_est, mut outside_raw, mut margin_sum) = (0usize, 0usize, 0.0);
    // Position error of the estimate and of the measurement against the true pose.
    let (mut err_est, mut err_meas) = (0.0, 0.0);
    let design = scenario(&base)
        .robust()
        .observer
        .expect("noise on: an observer");
    let raw = scenario(&base).robust().sensor_margin_m;
    for seed in 1..=20u64 {
        let s = scenario(&base.replace("seed = 1 ", &format!("seed = {seed} ")));
        assert!(s.plant().noise.enabled && s.robust().sensor_margin_m > 0.0);
        assert_eq!(s.seed(), seed);
        let r = lab::simulate(&s).unwrap();
        collisions += usize::from(r.metrics.collision);
        let o = &s.obstacles()[0];
        let l = s.cbf().lookahead_m;
        let point =
            |p: &asmc_cbf::Pose| [p.x_m + l * p.theta_rad.cos(), p.y_m + l * p.theta_rad.sin()];
        let rad = o.radius_m + l + s.cbf().margin_m;
        let mut observer = asmc_cbf::estimate::PoseObserver::new(design);
        let mut applied = asmc_cbf::Command::ZERO;
        for (k, row) in r.rows.iter().enumerate() {
            let [x, y] = point(&row.pose);
            bad += usize::from((x - o.center_x_m).hypot(y - o.center_y_m) < rad);
            total += 1;
            let e = observer.update(k as u64, &row.measured, applied, None);
            // The log carries the filter's estimate and margin: the copy's, bit for bit.
            assert_eq!((row.filter_pose, row.sensor_margin_m), (e.pose, e.margin_m));
            applied = row.u_applied;
            let off = |q: [f64; 2]| (q[0] - x).hypot(q[1] - y);
            outside_est += usize::from(off(point(&e.pose)) > e.margin_m);
            outside_raw += usize::from(off(point(&row.measured)) > raw);
            margin_sum += e.margin_m;
            let off_xy = |q: &asmc_cbf::Pose| (q.x_m - row.pose.x_m).hypot(q.y_m - row.pose.y_m);
            err_est += off_xy(&e.pose);
            err_meas += off_xy(&row.measured);
        }
    }
    let rate = bad as f64 / total as f64;
    let mean_margin = margin_sum / total as f64;
    let (err_est, err_meas) = (err_est / total as f64, err_meas / total as f64);
    println!(
        "mean position error against the true pose: estimate {err_est:.4} m, measurement \
         {err_meas:.4} m"
    );
    println!(
        "sensor noise (20 seeds x 750 periods, noise_sigmas 2): raw margin {raw:.3} m, \
         observer's settled {:.3} m (mean {mean_margin:.3}); barrier point off by more than \
         the margin: observer {outside_est}, raw measurement {outside_raw} of {total}; \
         true-pose barrier violated in {bad} periods = {:.4} %, {collisions} collisions",
        design.stationary_margin_m(),
        100.0 * rate
    );
    assert_eq!(collisions, 0);
    assert!(rate < 0.01, "violation rate {rate}");
    assert!(
        err_est < 0.6 * err_meas,
        "estimate {err_est} measurement {err_meas}"
    );
    assert!(
        mean_margin < 0.6 * raw,
        "mean margin {mean_margin} raw {raw}"
    );
    assert!(
        outside_est <= outside_raw.max(total / 100),
        "observer off beyond its margin in {outside_est} periods, raw in {outside_raw}"
    );
}

#[test]
fn a_bound_the_input_box_cannot_reject_is_refused_naming_bound_and_limits() {
    let text =
        wall("[cbf]\nlookahead_m = 0.03\n[cbf.robust]\ndisturbance_bound = [0.1, 0.5, 0.07]\n");
    let e = Scenario::from_toml_str(&text, "x").unwrap_err().to_string();
    assert!(
        e.contains("cbf.robust.disturbance_bound")
            && e.contains("[0.1, 0.5, 0.07]")
            && e.contains("|w| <= 2")
            && e.contains("|v| <= 3.5"),
        "{e}"
    );
    // A larger disturbance scale with the look-ahead stated at 0.03 is refused the same
    // way ...
    let stated = "[plant.disturbance]\nscale = 5.0\n[cbf]\nlookahead_m = 0.03\n";
    let e = Scenario::from_toml_str(&wall(stated), "x")
        .unwrap_err()
        .to_string();
    assert!(e.contains("cannot be rejected"), "{e}");
    // ... naming the lever that would: dy / (w_max - dth) = 0.25 / 1.65 in the body frame,
    assert!(e.contains("lookahead_m >= 0.1515"), "{e}");
    let lever = "[plant.disturbance]\nscale = 5.0\n[cbf]\nlookahead_m = 0.16\n";
    assert!(Scenario::from_toml_str(&wall(lever), "x").is_ok());
    // ... which a config leaving the key out gets (raised 1 %, to the mm above).
    let s = Scenario::from_toml_str(&wall("[plant.disturbance]\nscale = 5.0\n"), "x").unwrap();
    assert_eq!(s.cbf().lookahead_m, 0.154);
    // ... unless the user accepts running without the guarantee.
    let ok =
        wall("[cbf.robust]\ndisturbance_bound = [0.1, 0.5, 0.07]\naccept_unguaranteed = true\n");
    assert!(Scenario::from_toml_str(&ok, "x").is_ok());
    // Left out, the look-ahead is the lever that rejects the stated bound.
    let s = Scenario::from_toml_str(
        &wall("[cbf.robust]\ndisturbance_bound = [0.1, 0.5, 0.07]\n"),
        "x",
    )
    .unwrap();
    assert_eq!(s.cbf().lookahead_m, 0.262);
}

#[test]
fn a_config_leaving_the_lookahead_out_gets_the_least_lever_its_robot_can_reject_with() {
    let l = |extra: &str| {
        Scenario::from_toml_str(&wall(extra), "x")
            .map(|s| s.cbf().lookahead_m)
            .map_err(|e| e.to_string())
    };
    // The default robot (w_max 2) keeps 0.03: 0.05 / 1.93 = 0.026 is below it.
    assert_eq!(l(""), Ok(0.03));
    // A slow-turning robot: 0.05 / (1.6 - 0.07) = 0.0327, raised 1 % to the mm above.
    let slow = "[plant]\nw_max_radps = 1.6\n";
    assert_eq!(l(slow), Ok(0.034));
    // Stated, the value is the user's, and too short a lever is refused naming the least.
    let e = l(&format!("{slow}[cbf]\nlookahead_m = 0.03\n")).unwrap_err();
    assert!(e.contains("lookahead_m >= 0.0327"), "{e}");
    // The error frame couples dth to E = 0.5: (0.05 + 0.035) / 1.93 = 0.0440.
    let frame = "[plant.disturbance]\nframe = \"error\"\n";
    assert_eq!(l(frame), Ok(0.045));
    // Without the guarantee, or for the heading barrier (its own check), the default is kept.
    assert_eq!(
        l(&format!("{slow}[cbf.robust]\naccept_unguaranteed = true\n")),
        Ok(0.03)
    );
    assert_eq!(
        l("[plant.disturbance]\nenabled = false\n[plant]\nw_max_radps = 1.0\n"),
        Ok(0.03)
    );
    // No lever rejects a bound at or above w_max: the check's error stays.
    let e = l("[plant]\nw_max_radps = 0.06\n").unwrap_err();
    assert!(e.contains("no lookahead_m can"), "{e}");
    // The run's config.toml states the lever that ran.
    let s = Scenario::from_toml_str(&wall(slow), "x").unwrap();
    assert!(
        s.to_toml().contains("lookahead_m = 0.034"),
        "{}",
        s.to_toml()
    );
}

#[test]
fn a_layer_file_leaving_the_lookahead_out_derives_it_per_scenario_as_a_config_does() {
    let slow = Scenario::from_toml_str(&wall("[plant]\nw_max_radps = 1.6\n"), "x").unwrap();
    let lever = |layer: &str| {
        let layer = lab::suite::LayerOverride::from_toml_str(layer).unwrap();
        let mut raw = slow.raw().clone();
        layer.change(&mut raw);
        raw.cbf.lookahead_m
    };
    // Left out: the slow robot's own lever, not CbfConfig's 0.03 (which it would refuse).
    assert_eq!(lever("[cbf]\nalpha = 2.0\n"), 0.034);
    // Stated: the file's value, checked as given when the case is validated.
    assert_eq!(lever("[cbf]\nlookahead_m = 0.05\n"), 0.05);
}

#[test]
fn a_start_inside_the_inflated_obstacle_is_refused_before_the_run() {
    let text = "[run]\nname = \"t\"\nduration_s = 5.0\n[reference]\nkind = \"line\"\nvelocity_mps = [1.0, 0.0]\n\
                [[obstacles]]\ncenter_m = [0.5, 0.0]\nradius_m = 0.4\n";
    let e = Scenario::from_toml_str(text, "x").unwrap_err().to_string();
    assert!(e.contains("initial") && e.contains("inflated"), "{e}");
}

#[test]
fn a_closed_corridor_is_a_safe_stop_not_a_nan() {
    // Obstacles closing the whole corridor (a ring around the path's end): the shaping
    // cannot bend round, the filter stops the robot, reported as blocked.
    let mut text = String::from(
        "[run]\nname = \"closed\"\nduration_s = 12.0\n[reference]\nkind = \"line\"\nvelocity_mps = [1.0, 0.0]\n",
    );
    for i in 0..16 {
        let a = i as f64 * std::f64::consts::TAU / 16.0;
        text.push_str(&format!(
            "[[obstacles]]\ncenter_m = [{}, {}]\nradius_m = 0.45\n",
            6.0 + 2.5 * a.cos(),
            2.5 * a.sin()
        ));
    }
    let r = lab::simulate(&scenario(&text)).unwrap();
    assert!(r
        .rows
        .iter()
        .all(|r| r.u_applied.is_finite() && r.pose.is_finite()));
    assert!(!r.metrics.collision, "{:?}", r.metrics.min_clearance_m);
    assert!(
        r.metrics.blocked_s > 2.0,
        "blocked {} s",
        r.metrics.blocked_s
    );
}
