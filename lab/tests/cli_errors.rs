//! Bad input is refused by the real `lab` binary with a clear message naming the
//! problem, a non-zero exit code, and before any simulation starts (no run folder).

use std::path::PathBuf;
use std::process::Command;

/// A scratch directory unique to this test process and case.
fn scratch(case: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lab-cli-{}-{case}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const GOOD: &str = r#"
[run]
name = "t"
duration_s = 1.0
[reference]
kind = "paper_ellipse"
[[obstacles]]
center_m = [-4.0, 2.0]
radius_m = 0.4
"#;

/// Run `lab sim` on `config_text`; returns (exit code, stderr, whether the run folder
/// was created).
fn sim(case: &str, config_text: &str, extra: &[&str]) -> (Option<i32>, String, bool) {
    let dir = scratch(case);
    let cfg = dir.join("config.toml");
    std::fs::write(&cfg, config_text).unwrap();
    let out_dir = dir.join("run");
    let out = Command::new(env!("CARGO_BIN_EXE_lab"))
        .arg("sim")
        .arg(&cfg)
        .arg("--out")
        .arg(&out_dir)
        .args(extra)
        .output()
        .expect("running lab");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let made = out_dir.exists();
    let _ = std::fs::remove_dir_all(&dir);
    (out.status.code(), stderr, made)
}

/// Assert the run was refused with every `needle` in stderr and no run folder.
fn refused(case: &str, text: &str, needles: &[&str]) {
    let (code, stderr, made) = sim(case, text, &[]);
    assert_eq!(code, Some(1), "{case}: exit code, stderr:\n{stderr}");
    assert!(stderr.starts_with("error: "), "{case}: {stderr}");
    for n in needles {
        assert!(stderr.contains(n), "{case}: `{n}` not in stderr:\n{stderr}");
    }
    assert!(!stderr.contains("panicked"), "{case}: {stderr}");
    assert!(
        !made,
        "{case}: a run folder was written for a refused config"
    );
}

#[test]
fn good_config_runs_and_writes_its_folder() {
    let (code, stderr, made) = sim("good", GOOD, &["--no-plots"]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(made);
}

#[test]
fn unknown_key_is_refused_by_name() {
    let text = GOOD.replace("duration_s = 1.0", "duration_s = 1.0\ndurations = 2.0");
    refused(
        "unknown-key",
        &text,
        &["parsing config", "unknown field `durations`"],
    );
}

#[test]
fn negative_radius_is_refused_with_field_range_and_value() {
    let text = GOOD.replace("radius_m = 0.4", "radius_m = -0.4");
    refused(
        "negative-radius",
        &text,
        &[
            "invalid config",
            "obstacles[0].radius_m",
            "(0, 1000]",
            "-0.4",
        ],
    );
}

#[test]
fn nan_is_refused_with_field_and_value() {
    let text = format!("{GOOD}\n[cbf]\nalpha = nan\n");
    refused("nan", &text, &["cbf.alpha", "(0, 1000]", "got NaN"]);
}

#[test]
fn missing_field_is_refused_by_name() {
    let text = GOOD.replace("duration_s = 1.0\n", "");
    refused("missing-field", &text, &["missing field `duration_s`"]);
}

#[test]
fn start_inside_an_obstacle_is_refused() {
    // The paper's ellipse starts at (6, 0): put an obstacle there.
    let text = GOOD.replace("center_m = [-4.0, 2.0]", "center_m = [6.0, 0.1]");
    refused(
        "start-inside",
        &text,
        &[
            "initial",
            "start pose (6.000, 0.000) is inside obstacles[0]",
        ],
    );
}

#[test]
fn zero_speed_reference_is_refused() {
    let text = GOOD.replace(
        "kind = \"paper_ellipse\"",
        "kind = \"line\"\nstart_m = [0.0, 0.0]\nvelocity_mps = [0.0, 0.0]",
    );
    refused(
        "zero-speed",
        &text,
        &["reference", "desired speed vd must stay above 0.001 m/s"],
    );
}

#[test]
fn several_bad_fields_are_listed_one_per_line() {
    let text = format!("{GOOD}\n[plant]\nv_max_mps = -1.0\nw_max_radps = 0.0\n");
    let (code, stderr, _) = sim("several", &text, &[]);
    assert_eq!(code, Some(1));
    assert!(stderr.contains("\n  - plant.v_max_mps: "), "{stderr}");
    assert!(stderr.contains("\n  - plant.w_max_radps: "), "{stderr}");
}

#[test]
fn a_start_inside_an_obstacle_is_listed_with_the_field_errors() {
    // One run of the user's edit-and-retry loop shows every problem at once.
    let text = GOOD.replace("center_m = [-4.0, 2.0]", "center_m = [6.0, 0.1]");
    let text = format!("{text}\n[plant]\nv_max_mps = -1.0\n");
    let (code, stderr, _) = sim("inside-and-field", &text, &[]);
    assert_eq!(code, Some(1));
    assert!(stderr.contains("\n  - plant.v_max_mps: "), "{stderr}");
    assert!(
        stderr.contains("\n  - initial: start pose (6.000, 0.000) is inside obstacles[0]"),
        "{stderr}"
    );
}

#[test]
fn a_bad_obstacle_is_not_also_reported_as_containing_the_start() {
    let text = GOOD.replace("center_m = [-4.0, 2.0]", "center_m = [6.0, nan]");
    let (code, stderr, _) = sim("bad-obstacle", &text, &[]);
    assert_eq!(code, Some(1));
    assert!(stderr.contains("obstacles[0].center_m[1]"), "{stderr}");
    assert!(!stderr.contains("inside obstacles"), "{stderr}");
}

#[test]
fn malformed_toml_is_refused_with_its_location() {
    refused(
        "malformed",
        "[run\nname = 1\n",
        &["parsing config", "line 1"],
    );
}

#[test]
fn missing_config_file_is_reported() {
    let out = Command::new(env!("CARGO_BIN_EXE_lab"))
        .args(["sim", "/nonexistent/lab-test.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("reading config /nonexistent/lab-test.toml"),
        "{stderr}"
    );
}

#[test]
fn unknown_controller_flag_is_refused_by_the_argument_parser() {
    let (code, stderr, made) = sim("bad-controller", GOOD, &["--controller", "lqr"]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("unknown controller `lqr`"), "{stderr}");
    assert!(!made);
}

#[test]
fn a_suite_whose_settings_refuse_every_case_says_why() {
    // The paper's error frame couples the yaw disturbance to the tracking error, and the
    // default look-ahead (0.03 m) cannot reject that bound: every case is refused, and
    // the error names the first refusal and what would fix it, not a missing category.
    let dir = scratch("suite-refused");
    let out_dir = dir.join("suite");
    let out = Command::new(env!("CARGO_BIN_EXE_lab"))
        .args(["suite", "--count", "6", "--controller", "asmc", "--quiet"])
        .args(["--no-timing", "--no-plots", "--no-configs"])
        .args(["--disturbance-frame", "error"])
        .arg("--out")
        .arg(&out_dir)
        .output()
        .expect("running lab");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let made = out_dir.exists();
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.starts_with("error: "), "{stderr}");
    for n in [
        "refuse every case",
        "cbf.robust.disturbance_bound",
        "lookahead_m >= 0.0440",
    ] {
        assert!(stderr.contains(n), "`{n}` not in stderr:\n{stderr}");
    }
    assert!(!stderr.contains("--only"), "{stderr}");
    assert!(!made, "a suite folder was written for a refused suite");
}
