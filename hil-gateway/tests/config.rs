//! The `[hil]` config section and the checks the gateway makes before the run starts:
//! each bad input a clear error naming what is wrong.

use asmc_cbf::Scenario;
use hil_gateway::gateway::{Gateway, GatewayError};

fn load(name: &str) -> Scenario {
    let path = format!("{}/../configs/{name}", env!("CARGO_MANIFEST_DIR"));
    Scenario::load(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn with_hil(extra: &str) -> Result<Scenario, String> {
    let text = format!(
        "[run]\nname = \"t\"\nduration_s = 1.0\n[reference]\nkind = \"paper_ellipse\"\n[hil]\n{extra}\n"
    );
    Scenario::from_toml_str(&text, "t").map_err(|e| e.to_string())
}

#[test]
fn shipped_hil_configs_load_with_the_papers_hil_sensors() {
    for name in ["hil-sim.toml", "hil.toml"] {
        let s = load(name);
        let h = s.hil().expect("[hil] present");
        assert_eq!(h.baud, 1_000_000);
        assert!(
            s.plant().noise.enabled,
            "{name}: noise on (paper section 7)"
        );
        assert_eq!(s.plant().noise.position_variance_m2, 0.002);
        assert_eq!(s.plant().noise.heading_variance_rad2, 0.0025);
        assert_eq!(s.plant().measurement_delay_s, 0.001);
    }
    assert!(load("hil-sim.toml").hil().unwrap().emulator);
    assert_eq!(
        load("hil.toml").hil().unwrap().port.as_deref(),
        Some("/dev/ttyACM0")
    );
    assert!(load("ellipse.toml").hil().is_none());
}

#[test]
fn hil_section_refuses_bad_values_naming_the_field() {
    for (extra, field) in [
        ("", "hil.port"),
        ("emulator = true\nport = \"/dev/ttyACM0\"", "hil.port"),
        (
            "emulator = true\nreply_timeout_ms = 20.0",
            "hil.reply_timeout_ms",
        ),
        (
            "emulator = true\nreply_timeout_ms = nan",
            "hil.reply_timeout_ms",
        ),
        ("emulator = true\nbaud = 10", "hil.baud"),
        (
            "emulator = true\nlink_loss_periods = 0",
            "hil.link_loss_periods",
        ),
        (
            "emulator = true\nboard_watchdog_ms = 0",
            "hil.board_watchdog_ms",
        ),
        ("emulator = true\non_link_loss = \"retry\"", "on_link_loss"),
        ("emulator = true\nbaud_rate = 9600", "unknown field"),
    ] {
        let e = with_hil(extra).unwrap_err();
        assert!(e.contains(field), "`{extra}`: {e}");
    }
    with_hil("emulator = true").unwrap();
}

#[test]
fn the_papers_9600_baud_is_refused_before_any_port_is_opened() {
    let s = with_hil("port = \"/dev/does-not-exist\"\nbaud = 9600").unwrap();
    let e = Gateway::connect(&s).err().expect("refused");
    assert!(matches!(e, GatewayError::Budget(_)), "{e}");
    let m = e.to_string();
    assert!(
        m.contains("9600 baud")
            && m.contains("38 B up + 32 B down")
            && m.contains("20.0 ms period"),
        "{m}"
    );
}

#[test]
fn a_baud_the_board_cannot_make_is_refused_before_any_port_is_opened() {
    let s = with_hil("port = \"/dev/does-not-exist\"\nbaud = 230400").unwrap();
    let e = Gateway::connect(&s).err().expect("refused");
    assert!(matches!(e, GatewayError::Budget(_)), "{e}");
    let m = e.to_string();
    assert!(
        m.contains("230400 baud") && m.contains("222222") && m.contains("1000000"),
        "{m}"
    );
}

#[test]
fn a_missing_port_is_a_clear_error() {
    let s = with_hil("port = \"/dev/does-not-exist-hil\"").unwrap();
    let e = Gateway::connect(&s).err().expect("refused").to_string();
    assert!(
        e.contains("/dev/does-not-exist-hil") && e.contains("does not exist"),
        "{e}"
    );
}
