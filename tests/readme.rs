//! The README's own commands, run as a newcomer would (with the built binaries instead
//! of `cargo run`, which would build inside a test): the main command (a live 50 Hz run
//! of the ellipse with its report) and the lab's, the test command being exactly
//! what CI runs, and that command's two builds (the tests', then the binaries') resolving
//! the same features. Each run goes to its own `--out` folder, the one change to the README's
//! command lines.

use std::path::Path;
use std::process::Command;

fn readme() -> String {
    std::fs::read_to_string(system_tests::repo().join("README.md")).expect("README.md")
}

/// Every line of the README's ```sh blocks, continuation lines joined.
fn sh_lines(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut in_sh = false;
    let mut cur = String::new();
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            in_sh = line.trim() == "```sh";
            continue;
        }
        if !in_sh {
            continue;
        }
        let l = line.split(" #").next().unwrap_or("").trim();
        if let Some(head) = l.strip_suffix('\\') {
            cur.push_str(head.trim());
            cur.push(' ');
            continue;
        }
        cur.push_str(l);
        if !cur.trim().is_empty() {
            out.push(cur.trim().to_string());
        }
        cur.clear();
    }
    out
}

/// `cargo run --release --bin BIN -- ARGS` as (BIN, ARGS).
fn cargo_run(line: &str) -> Option<(String, Vec<String>)> {
    let rest = line.strip_prefix("cargo run --release --bin ")?;
    let (bin, args) = rest.split_once(" -- ")?;
    Some((
        bin.trim().to_string(),
        args.split_whitespace().map(str::to_string).collect(),
    ))
}

fn run_readme_line(bin: &str, args: &[String], out: &Path) -> (String, String) {
    let o = Command::new(system_tests::bin(bin))
        .args(args)
        .arg("--out")
        .arg(out)
        .current_dir(system_tests::repo())
        .output()
        .expect("starting the README's command");
    let (stdout, stderr) = (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    );
    assert!(
        o.status.success(),
        "`{bin} {}` failed ({}):\n{stdout}\n{stderr}",
        args.join(" "),
        o.status
    );
    (stdout, stderr)
}

#[test]
fn the_readme_main_command_runs_the_ellipse_live_at_50_hz_with_its_report() {
    let lines = sh_lines(&readme());
    let first = lines.first().expect("the README has shell commands");
    let (bin, args) = cargo_run(first).expect("the first command is a `cargo run --bin`");
    assert_eq!(bin, "runtime", "{first}");
    assert_eq!(args, ["run", "configs/ellipse.toml"], "{first}");
    let out = system_tests::scratch("readme", "main");
    let (stdout, _) = run_readme_line(&bin, &args, &out);
    let report = runtime::report::read_report_json(&out.join("report.json")).unwrap();
    assert_eq!(report["live.clock"], "realtime", "{report:?}");
    assert_eq!(report["dt_s"].as_f64(), Some(0.02), "50 Hz: {report:?}");
    assert_eq!(report["steps"].as_u64(), Some(750), "{report:?}");
    assert_eq!(report["collision"], false);
    for needle in ["RMSE", "latency", "deadline"] {
        assert!(
            stdout.contains(needle),
            "summary lacks `{needle}`:\n{stdout}"
        );
    }
    for f in [
        "log.csv",
        "live.csv",
        "report.json",
        "summary.txt",
        "config.toml",
    ] {
        assert!(out.join(f).is_file(), "{f} missing in {}", out.display());
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_readme_lab_command_runs_and_prints_the_metrics() {
    let lines = sh_lines(&readme());
    let (bin, args) = lines
        .iter()
        .filter_map(|l| cargo_run(l))
        .find(|(b, _)| b == "lab")
        .expect("the README shows a `cargo run --release --bin lab` command");
    let out = system_tests::scratch("readme", "lab");
    let (stdout, _) = run_readme_line(&bin, &args, &out);
    assert!(stdout.contains("RMSE"), "{stdout}");
    assert!(out.join("report.json").is_file());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_readme_test_command_is_what_ci_runs() {
    let lines = sh_lines(&readme());
    let test_cmd = lines
        .iter()
        .find(|l| l.starts_with("tests/run"))
        .expect("the README shows the test command `tests/run`");
    let ci = std::fs::read_to_string(system_tests::repo().join(".ci/run")).unwrap();
    let last = ci
        .lines()
        .map(str::trim)
        .rfind(|l| !l.is_empty() && !l.starts_with('#'))
        .expect("a command in .ci/run");
    assert_eq!(
        last, test_cmd,
        "`.ci/run` ends with the README's test command"
    );
    let script = std::fs::read_to_string(system_tests::repo().join("tests/run")).unwrap();
    assert!(
        script.contains("cargo test --workspace --release --no-fail-fast"),
        "tests/run runs every test"
    );
}

#[test]
fn every_cargo_run_command_of_the_readme_names_a_real_binary_and_config() {
    let lines = sh_lines(&readme());
    let runs: Vec<_> = lines.iter().filter_map(|l| cargo_run(l)).collect();
    assert!(runs.len() >= 2, "{lines:?}");
    for (bin, args) in runs {
        assert!(
            system_tests::BINARIES.contains(&bin.as_str()),
            "README runs unknown binary {bin}"
        );
        for a in args.iter().filter(|a| a.ends_with(".toml")) {
            assert!(
                system_tests::repo().join(a).is_file(),
                "README names {a}, which does not exist"
            );
        }
    }
}

/// `(package, version) -> features` of `cargo tree --workspace -e <edges>`.
fn resolved_features(edges: &str) -> std::collections::BTreeMap<String, Vec<String>> {
    let out = runtime::live::supervisor::nested_cargo(env!("CARGO"))
        .args(["tree", "--workspace", "--offline", "--prefix", "none"])
        .args(["-e", edges, "-f", "{p} [{f}]"])
        .current_dir(system_tests::repo())
        .output()
        .expect("running cargo tree");
    assert!(
        out.status.success(),
        "cargo tree -e {edges}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut map = std::collections::BTreeMap::new();
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let mut words = line.split_whitespace();
        let (Some(name), Some(version)) = (words.next(), words.next()) else {
            continue;
        };
        let feats = line
            .rsplit_once('[')
            .and_then(|(_, f)| f.split_once(']'))
            .map_or("", |(f, _)| f);
        let mut f: Vec<String> = feats
            .split(',')
            .filter(|x| !x.is_empty())
            .map(String::from)
            .collect();
        f.sort();
        map.insert(format!("{name} {version}"), f);
    }
    map
}

/// The system tests build the binaries with `cargo build --workspace --bins`
/// (`tests/lib.rs`) after `cargo test --workspace` built everything else. That build
/// reuses the test build's artifacts only when both resolve every shared crate with the
/// same features; a dev-dependency that turns on a feature of a shared crate makes it
/// compile a second variant (it was 20 crates, 1 min 44 s of every CI run, until
/// `tests/Cargo.toml` named bitflags `std` and zerocopy `derive`).
#[test]
fn the_binaries_build_resolves_the_same_features_as_the_test_build() {
    let bins = resolved_features("normal");
    let tests = resolved_features("normal,dev");
    assert!(
        bins.len() > 100,
        "cargo tree listed {} packages",
        bins.len()
    );
    let differ: Vec<String> = bins
        .iter()
        .filter_map(|(p, f)| {
            let t = tests.get(p)?;
            (t != f).then(|| format!("{p}: binaries {f:?}, tests {t:?}"))
        })
        .collect();
    assert!(
        differ.is_empty(),
        "dev-dependencies change these crates' features, so the system tests' \
         `cargo build --workspace --bins` compiles them again; name the features in \
         tests/Cargo.toml's alignment block:\n{}",
        differ.join("\n")
    );
}
