//! The whole loop with the board in it: `runtime run configs/hil-sim.toml` with
//! hil-gateway as the controller stage (the real firmware on the emulated board, the
//! real serial path) against the same config with the host controller. Collision-free,
//! RMSE within 25 % of the host run. Skips loudly without avr-gcc/simavr.
//!
//! The supervisor is given a bin folder in which `controller-proc` is hil-gateway (the
//! two take the same arguments and open the same node and services).

use hil_gateway::emulator;
use std::path::{Path, PathBuf};
use std::process::Command;

fn bin_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_hil-gateway"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn ensure_stage_binaries(dir: &Path) {
    let missing = ["runtime", "plant-proc", "cbf-proc", "controller-proc"]
        .iter()
        .any(|b| !dir.join(b).exists());
    if missing {
        let st = Command::new(env!("CARGO"))
            .args([
                "build",
                "--release",
                "-p",
                "runtime",
                "-p",
                "plant-proc",
                "-p",
                "cbf-proc",
                "-p",
                "controller-proc",
            ])
            .status()
            .unwrap();
        assert!(st.success(), "building the stage binaries");
    }
}

fn run(bins: &Path, out: &Path) -> serde_json::Value {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/hil-sim.toml");
    let o = Command::new(bins.join("runtime"))
        .args([
            "run",
            config,
            "--clock",
            "lockstep",
            "--rate-hz",
            "0",
            "--bin-dir",
        ])
        .arg(bins)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "runtime run failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

#[test]
fn hil_sim_ellipse_is_collision_free_and_tracks_within_25_percent_of_the_host_controller() {
    let Some(_) = emulator::for_tests(
        "hil_sim_ellipse_is_collision_free_and_tracks_within_25_percent_of_the_host_controller",
    ) else {
        return;
    };
    let real = bin_dir();
    ensure_stage_binaries(&real);
    let tmp = std::env::temp_dir().join(format!("hil-live-{}", std::process::id()));
    let hil_bins = tmp.join("bin");
    std::fs::create_dir_all(&hil_bins).unwrap();
    for b in ["runtime", "plant-proc", "cbf-proc"] {
        std::os::unix::fs::symlink(real.join(b), hil_bins.join(b)).unwrap();
    }
    std::os::unix::fs::symlink(
        env!("CARGO_BIN_EXE_hil-gateway"),
        hil_bins.join("controller-proc"),
    )
    .unwrap();

    let host = run(&real, &tmp.join("host"));
    let hil = run(&hil_bins, &tmp.join("hil"));
    let hil_stats: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(tmp.join("hil/hil.json")).expect("hil.json written"),
    )
    .unwrap();

    assert_eq!(hil["collision"], serde_json::Value::Bool(false), "{hil}");
    assert!(hil["min_clearance_m"].as_f64().unwrap() > 0.0);
    for axis in ["rmse.x", "rmse.y", "rmse.theta"] {
        let (h, b) = (host[axis].as_f64().unwrap(), hil[axis].as_f64().unwrap());
        assert!((b - h).abs() <= 0.25 * h, "{axis}: board {b} vs host {h}");
    }
    let steps = hil_stats["hil.board_steps"].as_u64().unwrap();
    assert!(steps >= 700, "the board computed the commands: {hil_stats}");
    assert_eq!(hil_stats["hil.takeovers"].as_u64(), Some(0));
    let _ = std::fs::remove_dir_all(&tmp);
}
