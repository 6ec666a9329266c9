//! Test support shared by hil-gateway's integration tests and the system tests
//! (`tests/lib.rs` includes this file): the emulated board, built once per test, or
//! a loud skip when the AVR toolchain is missing. Not part of the production library.

// Each test binary that includes this uses a part of it.
#![allow(dead_code)]

use hil_gateway::emulator::{self, Built, EmulatorError};

/// The built emulator, `Ok(None)` after a loud SKIP message when the toolchain is
/// missing, or an error: under CI (`CI=true`) or with `HIL_REQUIRE_EMULATOR=1` a
/// missing toolchain is one, and so is any other build failure.
pub fn for_tests(test: &str) -> Result<Option<Built>, String> {
    for_tests_at(test, hil_gateway::budget::DEFAULT_BAUD)
}

/// [`for_tests`] with the firmware built for `baud`.
pub fn for_tests_at(test: &str, baud: u32) -> Result<Option<Built>, String> {
    match emulator::build(baud) {
        Ok(b) => Ok(Some(b)),
        Err(e @ EmulatorError::Missing(_)) => {
            let required = std::env::var("CI").is_ok_and(|v| v == "true" || v == "1")
                || std::env::var("HIL_REQUIRE_EMULATOR").is_ok_and(|v| v == "1");
            if required {
                return Err(format!(
                    "{test}: the emulator is required here (CI or HIL_REQUIRE_EMULATOR=1): {e}"
                ));
            }
            // Straight to fd 2, not eprintln!: the test harness captures that for
            // passing tests, and a skip must be seen.
            use std::io::Write as _;
            let _ = writeln!(
                std::io::stderr(),
                "\n######## SKIP {test}: {e}\n######## (emulator tests did NOT run; under CI=true this fails)\n"
            );
            Ok(None)
        }
        Err(e) => Err(format!("{test}: {e}")),
    }
}
