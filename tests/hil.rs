//! The whole loop with the board in it: `runtime run configs/hil-sim.toml` (the
//! supervisor starts hil-gateway in place of controller-proc; the real firmware on the
//! emulated board, the real serial path) against the same scenario without `[hil]`
//! (the host controller). Collision-free, RMSE within 25 % of the host run, and the
//! `hil.*` counters in the run's report; `lab replay` reproduces both runs bit for bit.
//! Skips loudly without avr-gcc/simavr.

use std::path::Path;
use std::process::Command;
use system_tests::support;

fn run(config: &Path, out: &Path) -> serde_json::Value {
    let bins = system_tests::bin_dir();
    let o = Command::new(bins.join("runtime"))
        .arg("run")
        .arg(config)
        .args(["--clock", "lockstep", "--rate-hz", "0", "--bin-dir"])
        .arg(bins)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "runtime run {} failed:\n{}\n{}",
        config.display(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

#[test]
fn hil_sim_ellipse_is_collision_free_and_tracks_within_25_percent_of_the_host_controller() {
    let Some(_) = support::for_tests(
        "hil_sim_ellipse_is_collision_free_and_tracks_within_25_percent_of_the_host_controller",
    )
    .unwrap() else {
        return;
    };
    let tmp = std::env::temp_dir().join(format!("hil-live-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let hil_config = system_tests::config("hil-sim.toml");
    let text = std::fs::read_to_string(&hil_config).unwrap();
    let host_config = tmp.join("host.toml");
    let cut = text
        .find("\n[hil]")
        .expect("hil-sim.toml has a [hil] section");
    std::fs::write(&host_config, &text[..cut]).unwrap();

    let host = run(&host_config, &tmp.join("host"));
    let hil = run(&hil_config, &tmp.join("hil"));

    assert_eq!(hil["collision"], serde_json::Value::Bool(false), "{hil}");
    assert!(hil["min_clearance_m"].as_f64().unwrap() > 0.0);
    for axis in ["rmse.x", "rmse.y", "rmse.theta"] {
        let (h, b) = (host[axis].as_f64().unwrap(), hil[axis].as_f64().unwrap());
        assert!((b - h).abs() <= 0.25 * h, "{axis}: board {b} vs host {h}");
    }
    let hil_stats: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(tmp.join("hil/hil.json")).expect("hil.json written"),
    )
    .unwrap();
    let steps = hil_stats["hil.board_steps"].as_u64().unwrap();
    assert!(steps >= 700, "the board computed the commands: {hil_stats}");
    assert_eq!(hil_stats["hil.takeovers"].as_u64(), Some(0));
    assert!(
        host.get("hil.board_steps").is_none(),
        "the host run had no board"
    );
    // The emulator the gateway started is in the supervisor's CPU accounting.
    assert!(
        hil["cpu.hil-gateway_children_pct"].as_f64().unwrap() > 0.0,
        "{hil}"
    );
    assert!(host.get("cpu.controller_children_pct").is_none(), "{host}");
    // `lab replay` reproduces both runs bit for bit: the host run with the controller
    // recomputed, the HIL run with the board's recorded commands.
    for (dir, how) in [
        ("host", "commands recomputed"),
        ("hil", "the board's recorded commands"),
    ] {
        let o = Command::new(system_tests::bin("lab"))
            .arg("replay")
            .arg(tmp.join(dir))
            .output()
            .unwrap();
        let text =
            String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "lab replay {dir}: {text}");
        assert!(text.contains(how) && text.contains("bit for bit"), "{text}");
    }
    let _ = std::fs::remove_dir_all(&tmp);
}
