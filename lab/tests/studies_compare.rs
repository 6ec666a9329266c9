//! Issue 5, compare and sensitivity: one row per controller, the paper's values only
//! where the paper has that scenario, and every sensitivity case run and reported.

use asmc_cbf::Scenario;
use lab::studies::{compare, sensitivity};

fn config(name: &str, duration_s: f64) -> Scenario {
    let path = format!("{}/../configs/{name}", env!("CARGO_MANIFEST_DIR"));
    let s = Scenario::load(&path).unwrap();
    let mut raw = s.raw().clone();
    raw.run.duration_s = duration_s;
    raw.validate().unwrap()
}

#[test]
fn compare_lists_every_controller_and_the_paper_only_for_its_own_scenarios() {
    let c = compare::compare(&config("ellipse.toml", 5.0), true).unwrap();
    assert_eq!(c.runs.len(), 8);
    let t = compare::table(&c);
    for label in [
        "ASMC+CBF (ours)",
        "PD+CBF (ours)",
        "BS+CBF (ours)",
        "MPC+CBF (ours)",
        "MPC (ours)",
    ] {
        assert!(t.contains(label), "missing {label}:\n{t}");
    }
    assert!(
        t.contains("0.078428") && t.contains("0.13997"),
        "Table 2 values:\n{t}"
    );
    let p = compare::paper_table(&c).unwrap();
    assert!(p.starts_with("Table 2"), "{p}");

    let line = compare::compare(&config("line.toml", 5.0), false).unwrap();
    assert!(compare::paper_table(&line).unwrap().starts_with("Table 3"));
    // The obstacle on the path is ours, not the paper's: no paper values beside it.
    let obs = compare::compare(&config("line-obstacle.toml", 5.0), false).unwrap();
    assert!(compare::paper_table(&obs).is_none());
    assert!(!compare::table(&obs).contains("paper"));
}

#[test]
fn sensitivity_runs_every_case_and_reports_the_spread() {
    let st = sensitivity::sensitivity(&config("ellipse.toml", 5.0)).unwrap();
    // nominal + 3 parameters x 4 perturbations + 27 start poses
    assert_eq!(st.cases.len(), 1 + 12 + 27);
    assert!(st.cases.iter().all(|c| c.run.is_ok()));
    let t = sensitivity::table(&st);
    assert_eq!(t.lines().count(), 2 + 5, "{t}");
    // The filter keeps every case out of the obstacle; problems() would name any.
    assert!(
        sensitivity::problems(&st).is_empty(),
        "{:?}",
        sensitivity::problems(&st)
    );
}
