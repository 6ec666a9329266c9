//! Issue 5, the report: `lab report --quick` writes one Markdown file with every
//! table and figure, each figure a PNG that exists; and the compare table puts the
//! paper's values beside ours.

use lab::studies::report::{generate, ReportOptions, SECTIONS};
use std::path::PathBuf;

#[test]
fn quick_report_contains_every_table_and_its_figures() {
    let out = std::env::temp_dir().join(format!("lab-report-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let r = generate(&ReportOptions {
        configs: PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/paper")),
        product: PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../configs")),
        out: out.clone(),
        quick: true,
        progress: false,
    })
    .unwrap();
    let md = std::fs::read_to_string(&r.markdown).unwrap();
    for s in SECTIONS {
        assert!(md.contains(s), "missing section {s}");
    }
    // The paper's numbers beside ours: Table 2 (ASMC Y RMSE), Table 3 (MPC X ISE),
    // the FLOP counts (SMC 33), and the explanations the issue asks for.
    for needle in [
        "0.078428",
        "0.7982",
        "| 33 |",
        "eq. 80 is wrong",
        "never approaches",
    ] {
        assert!(md.contains(needle), "missing {needle}");
    }
    // Every image the report links exists and is a PNG.
    let mut linked = 0;
    for line in md.lines().filter(|l| l.starts_with("![")) {
        let file = line.rsplit_once('(').unwrap().1.trim_end_matches(')');
        let bytes = std::fs::read(out.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{file}");
        linked += 1;
    }
    // Figs. 3-11 for three scenarios (27), 17, 18, 19, 12, 13, and the chattering one.
    assert_eq!(linked, 33, "{linked} figures linked");
    assert_eq!(r.figures.len(), 33);
    assert!(out.join("tuned.toml").exists());
    let _ = std::fs::remove_dir_all(&out);
}
