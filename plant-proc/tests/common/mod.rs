//! Scenario builders shared by the plant's integration tests.

#![allow(dead_code)]

use asmc_cbf::Scenario;

/// A scenario from a `[run]` rate, a `[reference]` body and extra TOML sections.
pub fn scenario(rate_hz: f64, reference: &str, extra: &str) -> Scenario {
    let text = format!(
        "[run]\nname = \"test\"\nduration_s = 15.0\nrate_hz = {rate_hz}\n\
         [reference]\n{reference}\n{extra}\n"
    );
    Scenario::from_toml_str(&text, "test").unwrap_or_else(|e| panic!("{e}\n{text}"))
}

pub const ELLIPSE: &str = "kind = \"paper_ellipse\"";
