//! The `runtime` command line on its own (no stage started): help and argument errors.
//! The system tests in the top-level `tests/` run it with its stages.

use std::process::Command;

fn runtime(args: &[&str]) -> (Option<i32>, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_runtime"))
        .args(args)
        .output()
        .expect("starting runtime");
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn help_names_the_subcommands() {
    let (code, out, _) = runtime(&["--help"]);
    assert_eq!(code, Some(0));
    for sub in ["run", "bench"] {
        assert!(out.contains(sub), "`runtime --help` lacks `{sub}`:\n{out}");
    }
}

#[test]
fn a_missing_config_file_is_named_and_nothing_starts() {
    let dir = std::env::temp_dir().join(format!("runtime-cli-{}", std::process::id()));
    let (code, _, err) = runtime(&["run", "no/such/config.toml", "--out", dir.to_str().unwrap()]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("no/such/config.toml"), "{err}");
    assert!(!dir.join("plant-proc.log").exists(), "no stage was started");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_unknown_clock_is_refused_by_name() {
    let (code, _, err) = runtime(&["run", "configs/ellipse.toml", "--clock", "fast"]);
    assert_eq!(code, Some(2), "clap's usage error: {err}");
    assert!(
        err.contains("realtime") && err.contains("lockstep"),
        "{err}"
    );
}
