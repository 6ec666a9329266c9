//! `lab suite`: the generator covers every category and reference kind with valid
//! scenarios, blockedness separates walls from open paths, the same seed writes the
//! same bytes, and bad arguments are refused by the real binary.

use asmc_cbf::config::ControllerKind;
use lab::suite::gen::{self, Category, Origin, KINDS};
use lab::suite::{output, run_suite, score, SuiteOptions};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

fn configs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs")
}

fn scratch(case: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lab-suite-{}-{case}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn the_generator_covers_every_category_and_reference_kind_with_valid_scenarios() {
    let cases = gen::suite(66, 5, Some(&configs())).unwrap();
    let generated: Vec<_> = cases
        .iter()
        .filter(|c| matches!(c.origin, Origin::Generated { .. }))
        .collect();
    assert_eq!(generated.len(), 66);
    let pairs: BTreeSet<(Category, &str)> =
        generated.iter().map(|c| (c.category, c.kind)).collect();
    for cat in Category::GENERATED {
        for kind in KINDS {
            assert!(
                pairs.contains(&(cat, kind)),
                "no {cat} case on a {kind} reference"
            );
        }
    }
    // The shipped configs are part of the suite.
    let shipped: BTreeSet<&str> = cases
        .iter()
        .filter(|c| c.category == Category::Shipped)
        .map(|c| c.name.as_str())
        .collect();
    for n in ["ellipse", "line", "line-obstacle", "hil-sim", "hil"] {
        assert!(
            shipped.contains(n),
            "shipped config {n} missing: {shipped:?}"
        );
    }
    let mut names = BTreeSet::new();
    for c in &cases {
        assert!(
            names.insert(c.name.clone()),
            "duplicate case name {}",
            c.name
        );
        let s = &c.scenario;
        // Valid: the raw config validates again to the same scenario.
        assert_eq!(&c.scenario.raw().validate().unwrap(), s, "{}", c.name);
        assert!(
            !s.obstacles().is_empty() && s.obstacles().len() <= 16,
            "{}",
            c.name
        );
        if c.category == Category::Shipped {
            continue;
        }
        // The start is outside every inflated obstacle, with room for the look-ahead.
        for o in s.obstacles() {
            let cl = o.clearance_m(s.initial().x_m, s.initial().y_m);
            assert!(
                cl >= s.cbf().margin_m + 2.0 * s.cbf().lookahead_m,
                "{}: start clearance {cl}",
                c.name
            );
        }
        // The disturbances are on everywhere, blocked cases included.
        assert!(s.plant().disturbance.enabled, "{}", c.name);
    }
    let counts: Vec<usize> = generated
        .iter()
        .map(|c| c.scenario.obstacles().len())
        .collect();
    assert_eq!(counts.iter().min(), Some(&1));
    assert!(*counts.iter().max().unwrap() >= 12, "{counts:?}");
    // Deliberately blocked categories are blocked; narrow gaps come both ways.
    for c in &generated {
        if matches!(c.category, Category::Wall | Category::DeadEnd) {
            assert!(c.blocked, "{} is not blocked", c.name);
        }
    }
    let gaps: BTreeSet<bool> = generated
        .iter()
        .filter(|c| c.category == Category::NarrowGap)
        .map(|c| c.blocked)
        .collect();
    assert_eq!(gaps.len(), 2, "narrow gaps are all blocked or all open");
    // Start offsets are off the reference; aimed starts point at an obstacle.
    for c in &generated {
        let s = &c.scenario;
        let r0 = s.reference().sample(0.0);
        match c.category {
            Category::StartOffset => {
                let off = (s.initial().x_m - r0.x_m).hypot(s.initial().y_m - r0.y_m)
                    + (s.initial().theta_rad - r0.theta_rad).abs();
                assert!(off > 1e-3, "{}", c.name);
            }
            Category::AimedStart => {
                let (sn, cs) = s.initial().theta_rad.sin_cos();
                let hit = s.obstacles().iter().any(|o| {
                    let (dx, dy) = (
                        o.center_x_m - s.initial().x_m,
                        o.center_y_m - s.initial().y_m,
                    );
                    let along = dx * cs + dy * sn;
                    along > 0.0 && (dx * sn - dy * cs).abs() < o.radius_m
                });
                assert!(hit, "{}: the start is not aimed at an obstacle", c.name);
            }
            _ => {}
        }
    }
}

#[test]
fn a_wall_across_the_path_is_blocked_and_a_clear_path_is_not() {
    let fixed = gen::fixed();
    let get = |n: &str| fixed.iter().find(|c| c.name == n).unwrap();
    assert!(get("wall-7").blocked);
    assert!(get("dead-end").blocked);
    assert!(get("narrow-gap").blocked);
    assert!(!get("open-gap").blocked);
    assert!(!get("head-on").blocked);
    let shipped = gen::shipped(&configs()).unwrap();
    for c in &shipped {
        assert!(!c.blocked, "shipped {} is marked blocked", c.name);
    }
    // Issue 14's wall: seven r 0.4 circles 0.8 m apart across a straight 1 m/s path.
    let w = &get("wall-7").scenario;
    assert_eq!(w.obstacles().len(), 7);
    assert!(w
        .obstacles()
        .iter()
        .all(|o| o.radius_m == 0.4 && o.center_x_m == 4.0));
    assert_eq!(w.reference().sample(3.0).v_mps, 1.0);
}

#[test]
fn a_stop_at_a_wall_is_no_stall_but_the_same_stop_on_an_open_path_would_be() {
    let fixed = gen::fixed();
    let wall = fixed.iter().find(|c| c.name == "wall-7").unwrap();
    let r = lab::suite::run_case(wall, ControllerKind::Asmc, false).unwrap();
    let blocked = score::score(&wall.scenario, true, &r);
    assert!(blocked.stall_raw.is_stall(), "{blocked:?}");
    assert_eq!(blocked.stall, score::Stall::None);
    let open = score::score(&wall.scenario, false, &r);
    assert_eq!(open.stall, open.stall_raw);
    // The reference enters every circle of the wall's middle (it crosses at Y = 0).
    assert!(blocked.excess_clearance_m.iter().any(|e| e.0 == 3));
}

#[test]
fn the_summary_names_the_collisions_and_the_stalls() {
    let mut suite = run_suite(&small(false)).unwrap();
    let line = |s: &lab::suite::Suite| output::runs_to_look_at(s, ControllerKind::Asmc);
    // The fixed wall, scored as if it were open, stalls; a collision is named with its
    // clearance. Nothing else of this small suite stalls or collides.
    let w = suite.cases.iter().position(|c| c.name == "wall-7").unwrap();
    let before = line(&suite);
    assert!(!before.contains("wall-7"), "{before}");
    let r = lab::suite::run_case(&suite.cases[w], ControllerKind::Asmc, false).unwrap();
    suite.cases[w].blocked = false;
    let open = score::score(&suite.cases[w].scenario, false, &r);
    assert!(open.stall.is_stall());
    let (lag, kind) = (open.lag_end_m, open.stall.name());
    let k = suite
        .runs
        .iter()
        .position(|r| r.case == w && r.controller == ControllerKind::Asmc)
        .unwrap();
    suite.runs[k].score = open;
    let j = suite
        .runs
        .iter()
        .position(|r| r.case != w && r.controller == ControllerKind::Asmc)
        .unwrap();
    suite.runs[j].score.collision = true;
    suite.runs[j].score.min_clearance_m = Some(-0.0123);
    let collided = suite.cases[suite.runs[j].case].name.clone();
    let after = line(&suite);
    assert!(
        after.contains(&format!("collisions 1: {collided} (-0.012 m)")),
        "{after}"
    );
    assert!(
        after.contains(&format!("wall-7 ({kind}, lag {lag:.2} m")),
        "{after}"
    );
    let stalls: usize = suite
        .runs
        .iter()
        .filter(|r| {
            r.controller == ControllerKind::Asmc
                && !suite.cases[r.case].blocked
                && r.score.stall.is_stall()
        })
        .count();
    assert!(after.contains(&format!("stalls {stalls}: ")), "{after}");
    assert!(output::summary(&suite).contains("--dump-configs DIR"));
    // small(): seed 9, 11 generated cases (and the fixed ones)
    assert!(
        output::summary(&suite).starts_with("lab suite: seed 9 (11 generated) | "),
        "{}",
        output::summary(&suite)
    );
}

fn small(timing: bool) -> SuiteOptions {
    SuiteOptions {
        count: 11,
        seed: 9,
        controllers: vec![ControllerKind::Asmc, ControllerKind::Pd],
        configs: None,
        only: Vec::new(),
        timing,
        progress: false,
        layer: None,
        frame: None,
        noise: false,
        skip_invalid: false,
    }
}

#[test]
fn timing_goes_into_its_own_keys_and_columns_only() {
    let timed = run_suite(&small(true)).unwrap();
    let untimed = run_suite(&small(false)).unwrap();
    let mut a = output::to_json(&timed);
    assert!(a["timing"]["aggregate"][0]["filter_step_p99_us"]
        .as_f64()
        .is_some());
    a.as_object_mut().unwrap().remove("timing");
    assert_eq!(a, output::to_json(&untimed));
    let (ct, cu) = (output::to_csv(&timed), output::to_csv(&untimed));
    for (lt, lu) in ct.lines().zip(cu.lines()) {
        let cut: Vec<&str> = lt.split(',').collect();
        assert_eq!(cut[..cut.len() - 2].join(","), lu);
    }
    assert_eq!(ct.lines().count(), 1 + 16 * 2);
}

#[test]
fn noise_turns_every_scenarios_sensor_noise_on_and_says_so() {
    let quiet = run_suite(&small(false)).unwrap();
    let mut o = small(false);
    o.noise = true;
    let noisy = run_suite(&o).unwrap();
    assert_eq!(noisy.cases.len(), quiet.cases.len());
    assert!(quiet
        .cases
        .iter()
        .all(|c| !c.scenario.raw().plant.noise.enabled));
    assert!(noisy
        .cases
        .iter()
        .all(|c| c.scenario.raw().plant.noise.enabled));
    // The measured pose is noisy, so no run tracks exactly as without noise.
    for (a, b) in quiet.runs.iter().zip(&noisy.runs) {
        assert_ne!(
            a.score.rmse_y_m, b.score.rmse_y_m,
            "{}",
            quiet.cases[a.case].name
        );
    }
    let json = output::to_json(&noisy);
    assert_eq!(json["suite"]["noise"], true);
    assert_eq!(output::to_json(&quiet)["suite"]["noise"], false);
    assert!(output::summary(&noisy)
        .lines()
        .next()
        .unwrap()
        .ends_with("| sensor noise on"));
    // The filter sees the noisy pose, and a noisy sample can land inside the
    // noise-inflated radius: barrier violations are counted per run and add up in the
    // aggregate and the summary line.
    for (suite, j) in [(&noisy, &json), (&quiet, &output::to_json(&quiet))] {
        for agg in j["aggregate"].as_array().unwrap() {
            let c = agg["controller"].as_str().unwrap();
            let per_run: Vec<u64> = j["runs"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|r| r["controller"] == c)
                .map(|r| r["barrier_violations"].as_u64().unwrap())
                .collect();
            let total: u64 = per_run.iter().sum();
            assert_eq!(agg["barrier_violations"].as_u64(), Some(total), "{c}");
            let with = per_run.iter().filter(|v| **v > 0).count() as u64;
            assert_eq!(agg["barrier_violation_runs"].as_u64(), Some(with), "{c}");
            let line =
                format!("barrier below 0 at the sample ({c}): {total} periods in {with} runs");
            assert!(
                output::summary(suite).contains(&line),
                "{c}: no line {line:?}"
            );
        }
    }
    let noisy_total: u64 = json["aggregate"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["barrier_violations"].as_u64().unwrap())
        .sum();
    assert!(
        noisy_total > 0,
        "noise never put the measured pose inside a radius"
    );
}

#[test]
fn only_keeps_the_named_categories_with_the_cases_of_the_whole_suite() {
    let mut o = small(false);
    o.only = vec![Category::Wall, Category::HeadOn];
    let s = run_suite(&o).unwrap();
    let names: Vec<&str> = s.cases.iter().map(|c| c.name.as_str()).collect();
    // Fixed wall-7 and head-on, generated #0 (head_on) and #8 (wall).
    assert_eq!(
        names,
        [
            "wall-7",
            "head-on",
            "000-head_on-line",
            "008-wall-waypoints"
        ]
    );
    let whole = gen::generate(o.seed, 8).unwrap();
    assert_eq!(s.cases[3].scenario.raw(), whole.scenario.raw());
}

fn lab(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_lab"))
        .args(args)
        .output()
        .expect("running lab");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn the_same_seed_writes_the_same_bytes() {
    let dir = scratch("determinism");
    let mut files = Vec::new();
    for k in 0..2 {
        let out = dir.join(format!("run{k}"));
        let o = out.to_str().unwrap();
        let (code, err) = lab(&[
            "suite",
            "--count",
            "11",
            "--seed",
            "4",
            "--controller",
            "asmc,backstepping",
            "--no-timing",
            "--no-plots",
            "--quiet",
            "--configs",
            configs().to_str().unwrap(),
            "--out",
            o,
        ]);
        assert_eq!(code, Some(0), "{err}");
        files.push((
            std::fs::read(out.join("suite.json")).unwrap(),
            std::fs::read(out.join("suite.csv")).unwrap(),
        ));
    }
    assert!(files[0] == files[1], "two runs of seed 4 differ");
    let json: serde_json::Value = serde_json::from_slice(&files[0].0).unwrap();
    assert!(json.get("timing").is_none());
    assert_eq!(json["suite"]["seed"], 4);
    // 5 shipped + 5 fixed + 11 generated scenarios, two controllers each.
    assert_eq!(json["runs"].as_array().unwrap().len(), 42);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_arguments_are_refused_with_a_clear_message() {
    let dir = scratch("bad-args");
    let out = dir.join("out");
    let o = out.to_str().unwrap();
    for (args, needle, code) in [
        (
            vec!["--count=-1"],
            "invalid value '-1' for '--count <N>'",
            2,
        ),
        (vec!["--count", "many"], "invalid value 'many'", 2),
        (vec!["--count", "100001"], "100001", 2),
        (vec!["--seed", "x"], "--seed", 2),
        (
            vec!["--controller", "lqr"],
            "unknown controller `lqr` (expected asmc, pd, backstepping or mpc)",
            2,
        ),
        (
            vec!["--controller", "asmc,asmc"],
            "--controller lists asmc twice",
            1,
        ),
        (
            vec!["--configs", "/nonexistent-configs"],
            "--configs /nonexistent-configs: no such folder",
            1,
        ),
        (vec!["--fast"], "unexpected argument '--fast'", 2),
        (
            vec!["--only", "walls"],
            "unknown category `walls` (expected one of shipped, head_on",
            2,
        ),
        (
            vec!["--only", "mixed", "--count", "3", "--no-configs"],
            "no scenario of the categories given to --only",
            1,
        ),
    ] {
        let mut a = vec!["suite", "--quiet", "--out", o];
        a.extend(&args);
        let (c, err) = lab(&a);
        assert_eq!(c, Some(code), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: `{needle}` not in:\n{err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} wrote output");
    }
    let help = Command::new(env!("CARGO_BIN_EXE_lab"))
        .args(["suite", "--help"])
        .output()
        .unwrap();
    assert!(help.status.success());
    let text = String::from_utf8_lossy(&help.stdout);
    for n in [
        "--count",
        "--seed",
        "--controller",
        "--out",
        "--no-timing",
        "stalls",
        "blocked",
    ] {
        assert!(text.contains(n), "`{n}` not in lab suite --help:\n{text}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A folder with configs that do not load: without `--skip-invalid` the error names
/// every bad file and the flag, and nothing is written; with it the suite runs the good
/// one and names the bad ones on stderr, in the summary and in suite.json.
#[test]
fn a_config_that_does_not_load_stops_the_suite_or_with_skip_invalid_is_left_out_and_named() {
    let dir = scratch("skip-invalid");
    let cfg = dir.join("configs");
    std::fs::create_dir_all(&cfg).unwrap();
    let line = std::fs::read_to_string(configs().join("line.toml")).unwrap();
    std::fs::write(cfg.join("a-good.toml"), &line).unwrap();
    std::fs::write(cfg.join("b-broken.toml"), "[run\nname = ").unwrap();
    let invalid = line.replace("rate_hz = 50.0", "rate_hz = -50.0");
    assert_ne!(
        invalid, line,
        "configs/line.toml no longer sets rate_hz = 50.0"
    );
    std::fs::write(cfg.join("c-invalid.toml"), invalid).unwrap();
    let out = dir.join("out");
    let base = [
        "suite",
        "--quiet",
        "--no-timing",
        "--no-plots",
        "--count",
        "0",
        "--only",
        "shipped",
        "--controller",
        "pd",
        "--configs",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let (code, err) = lab(&base);
    assert_eq!(code, Some(1), "{err}");
    for needle in [
        "2 of the 3 configs in",
        "--skip-invalid",
        "b-broken.toml",
        "c-invalid.toml",
        "rate_hz",
    ] {
        assert!(err.contains(needle), "`{needle}` not in:\n{err}");
    }
    assert!(!err.contains("a-good.toml"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out.exists(), "a refused suite wrote output");

    let mut args = base.to_vec();
    args.push("--skip-invalid");
    let run = Command::new(env!("CARGO_BIN_EXE_lab"))
        .args(&args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&run.stderr);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{err}");
    assert_eq!(err.matches("left out (--skip-invalid)").count(), 2, "{err}");
    // --count 0: the seed drew nothing, so the first line names none
    assert!(
        stdout.starts_with("lab suite: no generated cases | 1 scenarios"),
        "{stdout}"
    );
    assert!(
        stdout.contains(
            "left out (suite.json suite.left_out): configs that do not load 2, \
             cases the settings refuse 0"
        ),
        "{stdout}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("suite.json")).unwrap()).unwrap();
    assert_eq!(json["suite"]["scenarios"], 1);
    let names: Vec<&str> = json["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["case"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["a-good"]);
    let left = json["suite"]["left_out"].as_array().unwrap();
    assert_eq!(left.len(), 2, "{left:?}");
    for (l, file) in left.iter().zip(["b-broken.toml", "c-invalid.toml"]) {
        assert_eq!(l["by"], "config");
        assert!(l["case"].as_str().unwrap().ends_with(file), "{l}");
        assert!(l["reason"].as_str().unwrap().contains(file), "{l}");
    }
    assert!(left[1]["reason"].as_str().unwrap().contains("rate_hz"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A case the `--layer` settings refuse is left out, counted in the summary and named
/// with its reason in suite.json (before, only stderr said so).
#[test]
fn a_case_the_settings_refuse_is_named_in_suite_json() {
    let dir = scratch("settings-refuse");
    // A 1 m margin inflates the circles over 021-narrow_gap-ellipse's start, and not
    // over the other narrow gaps' of seed 9.
    let layer = dir.join("margin.toml");
    std::fs::write(&layer, "[cbf]\nmargin_m = 1.0\n").unwrap();
    let out = dir.join("out");
    let run = Command::new(env!("CARGO_BIN_EXE_lab"))
        .args([
            "suite",
            "--quiet",
            "--no-timing",
            "--no-plots",
            "--no-configs",
        ])
        .args(["--count", "22", "--seed", "9", "--only", "narrow_gap"])
        .args(["--controller", "pd", "--layer"])
        .arg(&layer)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{err}");
    assert!(err.contains("refuse 1 of 4 cases (left out)"), "{err}");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        stdout.contains("configs that do not load 0, cases the settings refuse 1"),
        "{stdout}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("suite.json")).unwrap()).unwrap();
    let left = json["suite"]["left_out"].as_array().unwrap();
    assert_eq!(left.len(), 1, "{left:?}");
    assert_eq!(left[0]["case"], "021-narrow_gap-ellipse");
    assert_eq!(left[0]["by"], "settings");
    assert!(
        left[0]["reason"]
            .as_str()
            .unwrap()
            .contains("inside the filter's inflated obstacles"),
        "{}",
        left[0]
    );
    assert_eq!(json["suite"]["scenarios"], 3);
    assert!(json["runs"]
        .as_array()
        .unwrap()
        .iter()
        .all(|r| r["case"] != "021-narrow_gap-ellipse"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_passage_statistics_recount_from_the_runs() {
    // Recount `aggregate.excess_top5` (the widest passages are the ones at or above the
    // 95th percentile) and `aggregate.excess_clearance_groups` from the runs of the
    // same suite.json.
    let mut o = small(false);
    o.count = 33;
    let j = output::to_json(&run_suite(&o).unwrap());
    for agg in j["aggregate"].as_array().unwrap() {
        let c = agg["controller"].as_str().unwrap();
        let runs: Vec<&serde_json::Value> = j["runs"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["controller"] == c && r["blocked"] == false && r["stall"] == "none")
            .collect();
        let mut all: Vec<f64> = runs
            .iter()
            .flat_map(|r| r["excess_clearance_m"].as_array().unwrap().iter())
            .map(|e| e[1].as_f64().unwrap())
            .collect();
        all.sort_by(f64::total_cmp);
        assert!(
            all.len() >= 20,
            "{c}: too few passages ({}) to check",
            all.len()
        );
        let p95 = all[(0.95 * all.len() as f64).ceil() as usize - 1];
        assert_eq!(agg["excess_clearance"]["p95_m"].as_f64(), Some(p95));
        let (mut n, mut in_groups) = (0, 0);
        for r in &runs {
            let iso: Vec<u64> = r["excess_isolated_m"]
                .as_array()
                .unwrap()
                .iter()
                .map(|e| e[0].as_u64().unwrap())
                .collect();
            for e in r["excess_clearance_m"].as_array().unwrap() {
                if e[1].as_f64().unwrap() >= p95 {
                    n += 1;
                    in_groups += usize::from(!iso.contains(&e[0].as_u64().unwrap()));
                }
            }
        }
        let top = &agg["excess_top5"];
        assert!(
            n >= 1 && n <= all.len() / 10 + 1,
            "{c}: {n} of {}",
            all.len()
        );
        assert_eq!(top["n"].as_u64(), Some(n as u64), "{c}");
        assert_eq!(top["in_groups"].as_u64(), Some(in_groups as u64), "{c}");
        let by: u64 = top["by_category"]
            .as_array()
            .unwrap()
            .iter()
            .map(|kv| kv[1].as_u64().unwrap())
            .sum();
        assert_eq!(by, n as u64, "{c}: the categories add up");

        // One passage per group: no more groups than entered circles, an isolated
        // circle is its own group with its own excess, and a group is passed no
        // farther than any of its entered circles.
        let pairs = |r: &serde_json::Value, k: &str| -> Vec<(u64, f64)> {
            r[k].as_array()
                .unwrap()
                .iter()
                .map(|e| (e[0].as_u64().unwrap(), e[1].as_f64().unwrap()))
                .collect()
        };
        let mut groups = Vec::new();
        let mut multi = 0;
        for r in &runs {
            let (entered, iso, g) = (
                pairs(r, "excess_clearance_m"),
                pairs(r, "excess_isolated_m"),
                pairs(r, "excess_groups_m"),
            );
            assert!(g.len() <= entered.len(), "{c} {}", r["case"]);
            assert_eq!(g.is_empty(), entered.is_empty(), "{c} {}", r["case"]);
            for p in &iso {
                assert!(
                    g.contains(p),
                    "{c} {}: isolated {p:?} not a group",
                    r["case"]
                );
            }
            let gmin = g.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
            let emin = entered.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
            assert!(gmin <= emin, "{c} {}", r["case"]);
            multi += usize::from(g.len() < entered.len());
            groups.extend(g.iter().map(|p| p.1));
        }
        assert!(
            multi >= 1,
            "{c}: no run passes a group of several entered circles"
        );
        groups.sort_by(f64::total_cmp);
        let q = |p: f64| groups[((p * groups.len() as f64).ceil() as usize).max(1) - 1];
        let ag = &agg["excess_clearance_groups"];
        assert_eq!(ag["n"].as_u64(), Some(groups.len() as u64), "{c}");
        assert_eq!(ag["median_m"].as_f64(), Some(q(0.5)), "{c}");
        assert_eq!(ag["p95_m"].as_f64(), Some(q(0.95)), "{c}");
    }
}

/// A suite case of a hand-written scenario (the fixed cases' origin).
fn fixed_case(
    name: &str,
    category: Category,
    kind: &'static str,
    blocked: bool,
    s: &asmc_cbf::Scenario,
) -> gen::Case {
    gen::Case {
        name: name.into(),
        category,
        kind,
        origin: Origin::Fixed,
        blocked,
        scenario: s.clone(),
    }
}

/// One `[[obstacles]]` table of a scenario's TOML.
fn circle(c: [f64; 2], r: f64) -> String {
    format!(
        "[[obstacles]]\ncenter_m = [{}, {}]\nradius_m = {r}\n",
        c[0], c[1]
    )
}

/// The bend limit (`cbf.shaping.max_offset_m`) the feature tests below were made at,
/// the default until 2026-12-25. With 1.7, the default since, their cases no longer
/// stall without the feature (the lobe's detour, the cluster gap's narrow plan, the
/// backing escape; the corner's plan has no steep span), so they would test nothing.
const BEND_MADE_AT_M: f64 = 1.5;

/// Suite seed 17, case 359: a lobe of a figure-eight through a cluster of eight
/// circles, with the product defaults (disturbances on, no sensor noise, as the
/// suite runs it), without the replans from the robot (they would rescue it without
/// the detour too: this is the detour's test), at [`BEND_MADE_AT_M`]. `detour` is
/// `cbf.shaping.detour`.
fn lobe_through_a_cluster(detour: bool) -> asmc_cbf::Scenario {
    let mut text = format!(
        "[run]\nname = \"lobe\"\nduration_s = 12.0\n\
         [reference]\nkind = \"figure_eight\"\n\
         center_m = [1.3412561725771153, 0.03192366346979014]\n\
         amplitude_m = [4.547811745517479, 1.859589341948093]\n\
         omega_radps = 0.18613194298326843\n\
         [plant.disturbance]\nenabled = true\n[plant.noise]\nenabled = false\n\
         [cbf]\nescape_backing = false\n\
         [cbf.shaping]\ndetour = {detour}\nreplan = false\nmax_offset_m = {BEND_MADE_AT_M}\n"
    );
    for (c, r) in [
        ([5.576023466488451, -0.1548355374101166], 0.338368831456026),
        ([6.505001992798376, 2.315831377946891], 0.34078200351272303),
        ([4.473894317986111, 0.8080737612354814], 0.26865573857997355),
        ([5.735941423221993, 1.0395066515048383], 0.2953183838113046),
        ([4.270112300850859, 2.4398810906310846], 0.4326334535920434),
        ([5.198741181768536, 1.6473793182938306], 0.28558754211786214),
        ([5.858318805420606, 1.49475456279896], 0.5691711922739069),
        ([4.931884025497918, 1.1931034398789704], 0.54115232306718),
    ] {
        text += &circle(c, r);
    }
    asmc_cbf::Scenario::from_toml_str(&text, "lobe").unwrap()
}

#[test]
fn a_lobe_no_sideways_bend_passes_is_tracked_through_by_the_detour() {
    // Without the detour the cluster is left unshaped (a part of its window outside it
    // may be bent), and the filter alone steers the robot over the cluster into a
    // pocket: it ends more than 1.5 m behind (a stall).
    // With it, the reference is planned under the cluster, and the robot follows.
    // (Both run without the replans from the robot and the escape for a robot held
    // backing, each of which rescues the robot without the detour too.)
    let (off, on) = (lobe_through_a_cluster(false), lobe_through_a_cluster(true));
    assert!(!gen::is_blocked(&on), "the corridor is open");
    let run = |s: &asmc_cbf::Scenario| {
        let case = fixed_case("lobe", Category::Mixed, "figure_eight", false, s);
        let r = lab::suite::run_case(&case, ControllerKind::Asmc, false).unwrap();
        score::score(s, false, &r)
    };
    let (was, now) = (run(&off), run(&on));
    assert!(
        off.shaped().is_none_or(|s| s.detours.is_empty()),
        "without the detour nothing is planned in the plane"
    );
    assert!(was.stall.is_stall(), "without the detour: {was:?}");
    assert!(!on.shaped().unwrap().detours.is_empty());
    assert!(!now.collision && !now.stall.is_stall(), "with it: {now:?}");
    assert!(now.lag_end_m.abs() < 0.5, "{now:?}");
}

/// A straight 1 m/s path at y = 0 into a wall of eight r 0.4 circles turned 60
/// degrees from square, a 0.20 m gap between their edges at (5, 0.03); the product
/// defaults but `cbf.shaping.narrow`, and without the escape for a robot held backing
/// (which finds the gap without the narrow plan too).
fn slanted_gap(narrow: bool) -> asmc_cbf::Scenario {
    let mut text = format!(
        "[run]\nname = \"slant\"\nduration_s = 10.0\n\
         [reference]\nkind = \"waypoints\"\npoints_m = [[0.0, 0.0], [10.0, 0.0]]\n\
         speed_mps = 1.0\n\
         [plant.disturbance]\nenabled = true\n[plant.noise]\nenabled = false\n\
         [cbf]\nescape_backing = false\n\
         [cbf.shaping]\nnarrow = {narrow}\n"
    );
    let (r, a) = (0.4, 60f64.to_radians());
    for k in 0..4 {
        let y = 0.1 + r + k as f64 * 2.0 * r * 0.95;
        for y in [y, -y] {
            text += &circle([5.0 - y * a.sin(), 0.03 + y * a.cos()], r);
        }
    }
    asmc_cbf::Scenario::from_toml_str(&text, "slant").unwrap()
}

#[test]
fn a_narrow_gap_slanted_to_the_path_is_threaded_square_through_its_middle() {
    // The narrow plan turns the path before the gap, crosses it square and turns back:
    // the robot passes on time. Without it the filter alone meets the wall at 60
    // degrees, and the robot slides along it, away from the gap (a stall).
    let (off, on) = (slanted_gap(false), slanted_gap(true));
    passes_with_a_narrow_plan_only(&off, &on, ("slant", Category::NarrowGap, "line"));
}

/// `s` run as an open fixed case `(name, category, kind)` with the ASMC, scored.
fn run_fixed(
    s: &asmc_cbf::Scenario,
    (name, category, kind): (&str, Category, &'static str),
) -> score::Score {
    let case = fixed_case(name, category, kind, false, s);
    let r = lab::suite::run_case(&case, ControllerKind::Asmc, false).unwrap();
    score::score(s, false, &r)
}

/// The open fixed case `case` (name, category, kind) stalls as `off` and passes as
/// `on`: no collision, no stall, and at most `lag_m` behind (or ahead) at the end.
fn stalls_off_passes_on(
    off: &asmc_cbf::Scenario,
    on: &asmc_cbf::Scenario,
    case: (&str, Category, &'static str),
    lag_m: f64,
) {
    let name = case.0;
    assert!(!gen::is_blocked(on), "{name}: the corridor is open");
    let (was, now) = (run_fixed(off, case), run_fixed(on, case));
    assert!(was.stall.is_stall(), "{name} off: {was:?}");
    assert!(
        !now.collision && !now.stall.is_stall(),
        "{name} on: {now:?}"
    );
    assert!(now.lag_end_m.abs() < lag_m, "{name}: {now:?}");
}

/// `on` (`cbf.shaping.narrow` on) gets a narrow plan and the robot passes on time, with
/// no collision; `off` stalls. `case`: the fixed case's name, category and kind.
fn passes_with_a_narrow_plan_only(
    off: &asmc_cbf::Scenario,
    on: &asmc_cbf::Scenario,
    case: (&str, Category, &'static str),
) {
    assert!(!on.shaped().unwrap().detours.is_empty(), "no narrow plan");
    stalls_off_passes_on(off, on, case, 0.5);
}

/// Suite seed 63, case 227: a figure-eight lobe into a cluster of thirteen circles
/// whose only way through is a narrow gap between the cluster and a circle below it;
/// the product defaults but `cbf.shaping.narrow`, at [`BEND_MADE_AT_M`].
fn cluster_gap(narrow: bool) -> asmc_cbf::Scenario {
    let mut text = format!(
        "[run]\nname = \"neck\"\nduration_s = 12.0\n\
         [reference]\nkind = \"figure_eight\"\n\
         center_m = [-1.464506386198051, 1.4012076284414783]\n\
         amplitude_m = [3.9400242017376295, 2.470010016789185]\n\
         omega_radps = 0.13586322292947683\n\
         [plant.disturbance]\nenabled = true\n[plant.noise]\nenabled = false\n\
         [cbf.shaping]\nnarrow = {narrow}\nmax_offset_m = {BEND_MADE_AT_M}\n"
    );
    for (c, r) in [
        ([2.2426603171952206, 2.8228404475521844], 0.4885208328985746),
        (
            [-0.14136240169675635, 2.258321606826519],
            0.4404849953266896,
        ),
        ([1.9736271135592027, 2.131910654380095], 0.3498328876876227),
        ([0.385647341678661, 5.039721937152395], 0.5076722191621361),
        (
            [0.9715310543922279, 3.8463484004977313],
            0.24846609435274708,
        ),
        ([0.3961888208629903, 3.399572721394258], 0.3737919108812484),
        ([1.1635986069503605, 2.695527743888271], 0.34336119967744216),
        ([0.372655974419682, 3.4482619225807434], 0.3193591428989879),
        ([0.9649299872935275, 3.811536989004322], 0.24865579293475082),
        ([0.6652071660771258, 4.078148560226564], 0.4977761169426494),
        ([0.9296568496113128, 3.469239757726997], 0.27639829289999646),
        (
            [0.3970664803915348, 3.4563408636007438],
            0.34872328094812044,
        ),
        (
            [-0.3043695642520855, 3.6713887593028955],
            0.24165752269038454,
        ),
    ] {
        text += &circle(c, r);
    }
    asmc_cbf::Scenario::from_toml_str(&text, "neck").unwrap()
}

#[test]
fn a_cluster_gap_the_plan_crosses_24_to_30_degrees_off_square_is_threaded() {
    // The narrow plan through the gap crosses it between 24 and 30 degrees off square
    // (inside NECK_M of its middle): refused under the 24 degree limit (NECK_MAX_SIN
    // 0.4), the window was left unshaped and the robot stopped at the cluster.
    let (off, on) = (cluster_gap(false), cluster_gap(true));
    passes_with_a_narrow_plan_only(&off, &on, ("neck", Category::Mixed, "figure_eight"));
}

#[test]
fn a_sharp_corner_of_the_task_just_before_a_detour_is_slowed_with_it() {
    // Suite seed 26, case 284: waypoints turn 145 degrees at 1.27 m/s and, a second
    // later, run into a dead end of eight circles. The only sideways bend round it is
    // steep, so the window is planned in the plane; the detour starts within its
    // Gaussians' reach of the corner, and unless the corner is retimed with it the
    // robot comes out of the corner late, cuts inside the detour and stops in the
    // pocket between the circles (it stood still for 6.9 s). At BEND_MADE_AT_M.
    let mut text = format!(
        "[run]\nname = \"corner\"\nduration_s = 12.0\n\
         [reference]\nkind = \"waypoints\"\n\
         points_m = [[1.9872664299406604, 0.45987838023344185], \
         [-0.6432706261106302, -1.6316452944898172], \
         [3.013857194757621, -6.0894315731617015], \
         [4.431421741967334, -11.675249449065001]]\n\
         speed_mps = 1.2685283828816265\ncorner_blend_s = 0.5\n\
         [plant.disturbance]\nenabled = true\n[plant.noise]\nenabled = false\n\
         [cbf.shaping]\nmax_offset_m = {BEND_MADE_AT_M}\n",
    );
    for c in [
        [0.385609685877325, -4.2508174709296185],
        [0.8318488924561356, -3.884726834204936],
        [1.2780880990349464, -3.5186361974802534],
        [1.724327305613757, -3.152545560755571],
        [1.2829163339264817, -2.6144960669384263],
        [-0.05580128580995036, -3.712767977112474],
        [0.8415053622392065, -2.076446573121282],
        [-0.49721225749722564, -3.1747184832953295],
    ] {
        text += &circle(c, 0.43351347546969543);
    }
    let s = asmc_cbf::Scenario::from_toml_str(&text, "corner").unwrap();
    let shaped = s.shaped().expect("shaped");
    assert!(!shaped.detours.is_empty(), "no detour: {shaped:?}");
    // the task's corner (its yaw rate above w_max = 2 rad/s) lies in a steep span
    let corner: Vec<f64> = (0..400)
        .map(|k| k as f64 * 0.01)
        .filter(|t| s.reference().sample(*t).w_radps.abs() > 2.0)
        .collect();
    assert!(!corner.is_empty(), "no sharp corner: nothing to test");
    for t in corner {
        assert!(
            shaped.steep_s.iter().any(|(a, b)| t >= *a && t <= *b),
            "t {t}: the corner is outside the steep spans {:?}",
            shaped.steep_s
        );
    }
    let case = fixed_case("corner", Category::DeadEnd, "waypoints", true, &s);
    let r = lab::suite::run_case(&case, ControllerKind::Asmc, false).unwrap();
    let sc = score::score(&s, true, &r);
    assert!(!sc.collision, "{sc:?}");
    assert!(sc.longest_stop_s < 1.0, "it stood still: {sc:?}");
    assert!(sc.lag_end_m.abs() < 0.5, "{sc:?}");
}

#[test]
fn a_robot_wedged_in_a_pocket_backs_out_turning() {
    // Suite seed 17, case 062: waypoints into a cluster, the reference turning its
    // corner inside a circle. The robot, nosed into the V between two overlapping
    // circles, can turn neither way (both rows forbid the look-ahead point's swing),
    // and the escape's turn re-solve gave the stop again: it stood still 3.6 s. The
    // escape now backs off while it turns.
    let mut text = String::from(
        "[run]\nname = \"wedge\"\nduration_s = 12.0\n\
         [reference]\nkind = \"waypoints\"\n\
         points_m = [[-0.8865108648095239, 0.27677171111026855], \
         [-4.69808199484823, -2.2885922568385513], \
         [-2.4997397366447913, -6.518295612791629]]\n\
         speed_mps = 1.0289774143077535\ncorner_blend_s = 0.5\n\
         [plant.disturbance]\nenabled = true\n[plant.noise]\nenabled = false\n",
    );
    for [x, y, r] in [
        [-4.8002769785437716, -1.9450695777002809, 0.4760160534035895],
        [-3.034846172117482, -2.5758523046730843, 0.22111335399248602],
        [-3.2649787482402766, -4.390613195419258, 0.49942337427750744],
        [-4.430091866326771, -2.8392052337476796, 0.47795254707263046],
        [-3.9374427776226204, -2.420804194817334, 0.5654612225447238],
        [-2.6561025422820963, -6.277505531940437, 0.43213788828939226],
        [-2.980086536231057, 0.40193480167891193, 0.27200916929851227],
        [
            -4.0910534523874835,
            -3.3587881672395814,
            0.39892448163135763,
        ],
        [-2.4704075085418693, -6.668048680283917, 0.44869957521361636],
        [-5.741924692006785, -3.126732533507458, 0.5007858456346126],
        [-4.077743789824619, -5.160936203372374, 0.24436853282751514],
        [-4.563230106627711, -3.233106464234646, 0.473163341948109],
        [
            -3.8272749354145184,
            -2.6516210138607814,
            0.40812735218146934,
        ],
    ] {
        text += &circle([x, y], r);
    }
    let s = asmc_cbf::Scenario::from_toml_str(&text, "wedge").unwrap();
    runs_through(&s, "wedge", Category::Mixed);
}

/// The open waypoints scenario `s` runs with the ASMC as the suite runs it: no
/// collision, no stall, and never standing still for 1.5 s.
fn runs_through(s: &asmc_cbf::Scenario, name: &str, category: Category) {
    assert!(!gen::is_blocked(s), "the corridor is open");
    let case = fixed_case(name, category, "waypoints", false, s);
    let r = lab::suite::run_case(&case, ControllerKind::Asmc, false).unwrap();
    let sc = score::score(s, false, &r);
    assert!(!sc.collision, "{sc:?}");
    assert!(!sc.stall.is_stall(), "{sc:?}");
    assert!(sc.longest_stop_s < 1.5, "it stood still: {sc:?}");
}

#[test]
fn a_gap_the_pass_discs_close_is_planned_through_and_passed() {
    // Suite seed 41, case 626: waypoints through a 0.19 m gap in a wall of six
    // circles, the path turning its corner just before the wall. The pass discs close
    // the gap, so the window was left unshaped and the filter alone stopped the robot
    // at the gap (7 s stood, 15.6 m behind at the end). The narrow plan threads the
    // reference through the gap's middle (`asmc_cbf::detour::plan_narrow`).
    let mut text = String::from(
        "[run]\nname = \"gap\"\nduration_s = 12.0\n\
         [reference]\nkind = \"waypoints\"\n\
         points_m = [[1.799285949730384, -1.1858016671382896], \
         [3.978643314316545, -3.3867913427475536], \
         [7.133906930398355, -2.0826457917555476], \
         [8.52193023159602, -6.753165152547378]]\n\
         speed_mps = 1.9521698276504431\ncorner_blend_s = 0.5\n\
         [plant.disturbance]\nenabled = true\n[plant.noise]\nenabled = false\n",
    );
    for c in [
        [8.041778659457052, -3.5733260859763494],
        [7.024217791071658, -3.8757331817616025],
        [8.833775125868545, -3.337954071661652],
        [6.232221324660165, -4.111105196076299],
        [9.625771592280039, -3.1025820573469547],
        [5.440224858248673, -4.346477210390997],
    ] {
        text += &circle(c, 0.43485865119397216);
    }
    let s = asmc_cbf::Scenario::from_toml_str(&text, "gap").unwrap();
    runs_through(&s, "gap", Category::NarrowGap);
}

/// Suite seed 23, case 645: an ellipse whose left end runs through a cluster; its
/// only passage bends the path 1.5 m to the inside of the end's tight bend, and there
/// the shaped path folds over itself into a loop. `untie` is
/// `cbf.shaping.untie_loops`. Detours are off: with them (since the detour search
/// is tried again at a slower-changing pace when its first smoothing cuts through a
/// circle) the window is planned in the plane, without a loop; a bump is what loops.
/// So are the replans from the robot and the escape for a robot held backing, each of
/// which would rescue the kept loop too.
fn ellipse_end_in_a_cluster(untie: bool) -> asmc_cbf::Scenario {
    let mut text = format!(
        "[run]\nname = \"loop\"\nduration_s = 12.0\n\
         [reference]\nkind = \"ellipse\"\n\
         center_m = [-1.758080526999036, 1.067063433157557]\n\
         semi_axes_m = [3.6093689955690658, 2.184931548340935]\n\
         omega_radps = -0.24602066879452417\nphase_rad = 3.694081620062113\n\
         [plant.disturbance]\nenabled = true\n[plant.noise]\nenabled = false\n\
         [cbf]\nescape_backing = false\n\
         [cbf.shaping]\nuntie_loops = {untie}\ndetour = false\nreplan = false\n"
    );
    for (c, r) in [
        ([-3.593013007175866, 3.305677760095436], 0.30399558512755925),
        (
            [-3.2808472887517035, 3.0473764795772307],
            0.24326678015516748,
        ),
        (
            [-1.2282522441856718, 1.9250256610583203],
            0.5896472248127796,
        ),
        (
            [-1.4452437039951866, 2.974650455936853],
            0.26573966261305254,
        ),
        ([-0.3536284971456654, 2.867779631800438], 0.2699851050647347),
        (
            [-5.112701909348992, 1.8160626723058424],
            0.33358026530797263,
        ),
        ([-0.8194429196565103, 2.596619504950174], 0.4125430961837508),
        ([-5.01916657768567, 3.631719914384777], 0.4239686714996741),
        ([-5.242778062724749, 2.6204569637290778], 0.3453404256847408),
        ([-6.465676605697146, 1.7034676324969373], 0.2206281147541967),
        ([-4.719637606669707, 2.849613254603065], 0.5783253884944851),
        ([-4.377149588486615, 1.609474505831911], 0.5346236289344114),
    ] {
        text += &circle(c, r);
    }
    asmc_cbf::Scenario::from_toml_str(&text, "loop").unwrap()
}

#[test]
fn a_loop_the_shaping_ties_is_untied_into_a_turn_on_the_spot() {
    // With the loop, the shaped reference crawls round it, turning most of a
    // revolution clockwise; the robot behind it backs and turns along the circle
    // beside it and stands (a stall). Untied, the reference stands at the crossing
    // and turns less than pi the other way, and the robot follows it.
    let (kept, untied) = (
        ellipse_end_in_a_cluster(false),
        ellipse_end_in_a_cluster(true),
    );
    assert!(!gen::is_blocked(&untied), "the corridor is open");
    let run = |s: &asmc_cbf::Scenario| {
        let case = fixed_case("loop", Category::Mixed, "ellipse", false, s);
        let r = lab::suite::run_case(&case, ControllerKind::Asmc, false).unwrap();
        score::score(s, false, &r)
    };
    assert!(kept.shaped().unwrap().loops.is_empty());
    let loops = &untied.shaped().unwrap().loops;
    assert_eq!(loops.len(), 1, "{loops:?}");
    assert!(loops[0].turn_rad.abs() < std::f64::consts::PI, "{loops:?}");
    let (was, now) = (run(&kept), run(&untied));
    assert!(was.stall.is_stall(), "with the loop: {was:?}");
    assert!(!now.collision && !now.stall.is_stall(), "untied: {now:?}");
    assert!(now.longest_stop_s < 1.5, "it stood still: {now:?}");
}

/// Suite seed 27, case 619: the paper's line from the origin into a cluster of six
/// circles, the largest just beside the start; the only way round leaves the start
/// 1.3 rad off the line. `turn` is `cbf.shaping.turn_at_start`.
fn start_beside_a_cluster(turn: bool) -> asmc_cbf::Scenario {
    let mut text = format!(
        "[run]\nname = \"start\"\nduration_s = 12.0\n\
         [reference]\nkind = \"paper_line\"\ncorner_blend_s = 0.7213220870596193\n\
         [plant.disturbance]\nenabled = true\n[plant.noise]\nenabled = false\n\
         [cbf.shaping]\nturn_at_start = {turn}\n"
    );
    for (c, r) in [
        ([2.0529451377915833, 0.9941097244168332], 0.263566687907973),
        ([1.5336974108296364, 1.046126425927665], 0.2093552878274467),
        (
            [0.9598001509780975, 0.8459134779212211],
            0.37575987483287276,
        ),
        (
            [0.8164512820931629, -0.042077667593589774],
            0.47507885807964106,
        ),
        (
            [0.5580891970237367, 0.8111143397792667],
            0.33083897942898444,
        ),
        ([1.0352456481614742, 1.3744176326178321], 0.3661432852145241),
    ] {
        text += &circle(c, r);
    }
    asmc_cbf::Scenario::from_toml_str(&text, "start").unwrap()
}

#[test]
fn a_reference_that_leaves_the_start_steeply_waits_while_the_robot_turns() {
    // The window round the cluster opens the run, so its detour is pinned to the
    // start, but it leaves 1.3 rad off the line at 1.5 m/s. Setting off along the
    // line, the robot is carried past the turn into the gap above the circle beside
    // it and stands there (a stall). With the turn at the start, the reference
    // stands at the start first and turns to its own heading, and the robot follows.
    let (off, on) = (start_beside_a_cluster(false), start_beside_a_cluster(true));
    assert!(!gen::is_blocked(&on), "the corridor is open");
    let run = |s: &asmc_cbf::Scenario| {
        let case = fixed_case("start", Category::Cluster, "paper_line", false, s);
        let r = lab::suite::run_case(&case, ControllerKind::Asmc, false).unwrap();
        score::score(s, false, &r)
    };
    assert!(off.shaped().unwrap().lead.is_none());
    let lead = on
        .shaped()
        .unwrap()
        .lead
        .clone()
        .expect("a turn at the start");
    assert!(lead.t0_s < 0.0 && lead.turn_rad.abs() > 1.0, "{lead:?}");
    // the tracked reference starts where the robot does, facing the way it does
    let (start, robot) = (on.tracked_sample(0.0), on.initial());
    assert!((start.x_m - robot.x_m).hypot(start.y_m - robot.y_m) < 0.01);
    assert!(asmc_cbf::geometry::wrap_angle(start.theta_rad - robot.theta_rad).abs() < 0.01);
    let (was, now) = (run(&off), run(&on));
    assert!(was.stall.is_stall(), "setting off at once: {was:?}");
    assert!(
        !now.collision && !now.stall.is_stall(),
        "turning first: {now:?}"
    );
    assert!(now.longest_stop_s < 1.5, "it stood still: {now:?}");
}

#[test]
fn a_window_that_opens_the_run_starts_where_the_robot_does() {
    // Suite seed 25, case 546: a line that starts 0.3 m outside the pass circle of
    // the circle it grazes first, and runs on through a cluster. The sideways bump
    // round it passed that circle on the far side and leaked back to the start,
    // 0.61 m off the robot; the robot, turning to its reference, was turned by the
    // filter into the narrow gap above the circle and stood there (a stall). Now
    // such a window is planned as a detour, pinned to the start; its first search
    // went round the circle faster than the smoothing can follow (the smoothed
    // path cut through the circle), so it was searched again keeping closer to the
    // task's pace.
    let mut text = String::from(
        "[run]\nname = \"leak\"\nduration_s = 12.0\n\
         [reference]\nkind = \"line\"\n\
         start_m = [-1.1058112304002834, -1.1184446563718842]\n\
         velocity_mps = [-0.5429358320718211, 0.13682341597426415]\n\
         [plant.disturbance]\nenabled = true\n[plant.noise]\nenabled = false\n",
    );
    for (c, r) in [
        (
            [-2.4666345759456183, -0.10282795559015345],
            0.5954093248376604,
        ),
        (
            [-4.888210407863188, -0.1803032557142292],
            0.24865630216572837,
        ),
        ([-5.229081085517658, 0.6208685410154217], 0.4662104343299343),
        ([-6.082992886201352, 0.4860278507599674], 0.3628772428596815),
        (
            [-4.996838959905607, -1.0237869982540682],
            0.34257507894477573,
        ),
        (
            [-2.0740780091876956, -1.3862846579793178],
            0.5895000032976574,
        ),
        (
            [-4.426862993673915, 0.046500515713333246],
            0.42235500206077004,
        ),
        (
            [-3.6514801716708827, -0.4510519472975017],
            0.4860943746809935,
        ),
        (
            [-3.7834567286362115, 0.9040901395523723],
            0.41111398157581125,
        ),
        (
            [-3.637406696306261, -0.48685725521309753],
            0.25707522404285826,
        ),
    ] {
        text += &circle(c, r);
    }
    let s = asmc_cbf::Scenario::from_toml_str(&text, "leak").unwrap();
    let sh = s.shaped().unwrap();
    assert!(sh.bumps.is_empty() && sh.detours.len() == 1, "{sh:?}");
    let (start, robot) = (s.tracked_sample(0.0), s.initial());
    let off = (start.x_m - robot.x_m).hypot(start.y_m - robot.y_m);
    assert!(
        off < 0.01,
        "the tracked reference starts {off} m off the robot"
    );
    runs_through(&s, "leak", Category::Mixed);
}

/// `tests/data/late-<case>.toml`: suite seed 2, case 579 (`mixed`, an ellipse
/// clockwise among sixteen circles) or seed 21, case 040 (`mixed`, the paper's ellipse
/// at up to 3 m/s among fifteen), the product defaults but `cbf.shaping.govern` (an
/// experiment, off by default) and no replans from the robot (the files say
/// `replan = false`: the governor is their alternative).
fn late_robot(case: &str, govern: bool) -> asmc_cbf::Scenario {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../tests/data/late-{case}.toml"));
    let s = asmc_cbf::Scenario::load(&path).unwrap();
    s.with(|raw| raw.cbf.shaping.govern = govern).unwrap()
}

#[test]
fn a_robot_the_filter_made_late_follows_its_passage_when_the_clock_waits_for_it() {
    // 579: braked at a circle, the robot cut across to where its reference was, passed
    // a circle on the side the reference does not and stopped in a pocket. 040: at 3
    // m/s, late after a dip the filter widened, it ran along the chord to its
    // reference and came round the far side of a circle, 1.9 m behind at the end. With
    // the governor, both follow their passage and end on time.
    for case in ["579", "040"] {
        let kind = if case == "579" {
            "ellipse"
        } else {
            "paper_ellipse"
        };
        let (off, on) = (late_robot(case, false), late_robot(case, true));
        assert!(on.governed() && !off.governed());
        stalls_off_passes_on(&off, &on, (case, Category::Mixed, kind), 1.0);
    }
}

#[test]
fn a_robot_off_its_passage_is_replanned_from_where_it_is_and_passes() {
    // Suite seed 47, case 216 (`tests/data/late-216.toml`, a line through sixteen
    // circles): late and low after the first circles, the robot ran under a cluster the
    // shaped reference goes over and stopped in a pocket, 10 m behind at the end. With
    // replans from the robot (`cbf.shaping.replan`, on by default) it
    // gets a path from where it is each time it is 0.5 m off, goes over the cluster and
    // ends on time.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data/late-216.toml");
    let on = asmc_cbf::Scenario::load(&path).unwrap();
    let off = on.with(|raw| raw.cbf.shaping.replan = false).unwrap();
    assert!(on.replans() && !off.replans());
    stalls_off_passes_on(&off, &on, ("216", Category::Mixed, "line"), 1.0);
}

#[test]
fn a_robot_backing_into_a_circle_behind_it_turns_round_and_runs_through() {
    // Suite seed 55, case 656 (`tests/data/backing-656.toml`, waypoints through
    // sixteen circles): the robot stood at a cluster facing away from its reference;
    // eq. 43 then backed it towards the reference at up to 3.5 m/s, a circle behind it
    // held it, and its heading dithered at the heading error's wrap (e_theta = +-pi),
    // 5 m behind at the end (as without `cbf.escape_backing`). The escape now turns a
    // robot held backing too, and the ASMC, off the wrap, turns it round and drives it
    // on. At BEND_MADE_AT_M.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data/backing-656.toml");
    let on = asmc_cbf::Scenario::load(&path)
        .unwrap()
        .with(|raw| raw.cbf.shaping.max_offset_m = BEND_MADE_AT_M)
        .unwrap();
    let off = on.with(|raw| raw.cbf.escape_backing = false).unwrap();
    runs_through(&on, "656", Category::Mixed);
    stalls_off_passes_on(&off, &on, ("656", Category::Mixed, "waypoints"), 0.5);
}

/// `lab diff`: two builds' suites (here: the product layer and the paper's filter, on
/// the same small suite) compared run for run; every count it prints is recounted here
/// from the two suites' own scores.
#[test]
fn diff_counts_what_changed_between_two_suites_run_for_run() {
    use lab::suite::diff::{self, SuiteName, Suites};
    let before = run_suite(&small(false)).unwrap();
    let paper = lab::suite::LayerOverride::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/layer/A-paper.toml"),
    )
    .unwrap();
    let after = run_suite(&SuiteOptions {
        layer: Some(paper),
        ..small(false)
    })
    .unwrap();
    let side = |s: &lab::suite::Suite| -> Suites {
        [(SuiteName("s9".into()), output::to_json(s))]
            .into_iter()
            .collect()
    };
    let steps = diff::Steps {
        rmse_m: 0.02,
        clearance_m: 0.03,
    };
    let d = diff::diff(&side(&before), &side(&after), steps).unwrap();
    assert_eq!(d.suites, ["s9"]);
    assert_eq!(d.controllers.len(), 2);
    let mut anything = 0;
    for c in &d.controllers {
        // (case, score, blocked) of this controller's runs
        struct Run {
            case: String,
            score: score::Score,
            blocked: bool,
        }
        let runs = |s: &lab::suite::Suite| -> Vec<Run> {
            s.runs
                .iter()
                .filter(|r| r.controller.to_string() == c.controller)
                .map(|r| Run {
                    case: s.cases[r.case].name.clone(),
                    score: r.score.clone(),
                    blocked: s.cases[r.case].blocked,
                })
                .collect()
        };
        let (a, b) = (runs(&before), runs(&after));
        // a case the layer refuses is left out of its suite (and out of the diff)
        let pairs: Vec<(&Run, &Run)> = a
            .iter()
            .filter_map(|x| b.iter().find(|y| y.case == x.case).map(|y| (x, y)))
            .collect();
        assert_eq!(d.only_base, 2 * (a.len() - pairs.len()));
        let count = |f: &dyn Fn(&Run, &Run) -> bool| pairs.iter().filter(|(x, y)| f(x, y)).count();
        let stall = |r: &Run| !r.blocked && r.score.stall.is_stall();
        let dx = |x: &Run, y: &Run| y.score.rmse_x_m - x.score.rmse_x_m;
        assert_eq!(c.runs, pairs.len());
        assert_eq!(c.changed, count(&|x, y| x.score != y.score));
        assert_eq!(
            c.changed_open,
            count(&|x, y| x.score != y.score && !x.blocked)
        );
        assert_eq!(c.stalls, [count(&|x, _| stall(x)), count(&|_, y| stall(y))]);
        assert_eq!(c.stalls_new.len(), count(&|x, y| !stall(x) && stall(y)));
        assert_eq!(c.stalls_fixed.len(), count(&|x, y| stall(x) && !stall(y)));
        for (x, y) in &pairs {
            if !stall(x) && stall(y) {
                let named = c
                    .stalls_new
                    .iter()
                    .any(|n| n.starts_with(&format!("s9/{} (", y.case)));
                assert!(
                    named,
                    "{} not named among the new stalls {:?}",
                    y.case, c.stalls_new
                );
            }
        }
        assert_eq!(
            c.collisions_new.len(),
            count(&|x, y| !x.score.collision && y.score.collision)
        );
        assert_eq!(c.rmse_grew, count(&|x, y| !x.blocked && dx(x, y) > 0.02));
        assert_eq!(c.rmse_fell, count(&|x, y| !x.blocked && dx(x, y) < -0.02));
        let kind: ControllerKind = c.controller.parse().unwrap();
        let p95 = |s: &lab::suite::Suite| output::aggregate(s, kind).excess_clearance.p95_m;
        assert_eq!(c.excess[0][1], p95(&before));
        assert_eq!(c.excess[1][1], p95(&after));
        anything += c.changed + c.stalls_new.len();
    }
    // the paper's filter moves the robot differently from the product layer's
    assert!(anything > 0, "nothing changed: the test compares nothing");

    // A suite against itself: nothing changed.
    let same = diff::diff(&side(&before), &side(&before), steps).unwrap();
    for c in &same.controllers {
        assert_eq!((c.changed, c.rmse_grew, c.blocked_further), (0, 0, 0));
        assert!(c.stalls_new.is_empty() && c.stalls_fixed.is_empty());
    }

    // The binary, on folders of per-seed folders as `lab suite --out` writes them, and
    // its refusals.
    let dir = scratch("diff");
    for (name, s) in [("base", &before), ("new", &after)] {
        output::write(s, &dir.join(name).join("s9"), false).unwrap();
    }
    let arg = |p: &str| dir.join(p).to_str().unwrap().to_string();
    let out = Command::new(env!("CARGO_BIN_EXE_lab"))
        .args(["diff", &arg("base"), &arg("new")])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for c in &d.controllers {
        let line = format!("  stalls (open)     {} -> {};", c.stalls[0], c.stalls[1]);
        assert!(text.contains(&line), "{line:?} not in\n{text}");
        assert!(
            text.contains(&format!(
                "{}: {} runs, {} changed",
                c.controller, c.runs, c.changed
            )),
            "{text}"
        );
    }
    // a different seed is not the same cases
    let other = dir.join("other").join("s9");
    output::write(&before, &other, false).unwrap();
    let json = other.join("suite.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    v["suite"]["seed"] = 10.into();
    std::fs::write(&json, serde_json::to_vec(&v).unwrap()).unwrap();
    for (args, needle) in [
        (
            vec![arg("base"), arg("other")],
            "a different `seed` (9 against 10)",
        ),
        (vec![arg("base"), arg("base/s9")], "different suites"),
        (vec![arg("base"), arg("missing")], "no such file or folder"),
        (
            vec![
                arg("base"),
                dir.to_str().unwrap().to_string() + "/base/s9/suite.csv",
            ],
            "parsing",
        ),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_lab"))
            .arg("diff")
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {needle:?} not in {err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
