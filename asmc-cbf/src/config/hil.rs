//! `[hil]`: hardware in the loop (paper section 7).

use super::check::{Checker, Range};
use super::show;
use serde::{Deserialize, Serialize};

/// `hil.baud`.
pub const BAUD: Range = Range::closed(300.0, 2e6);
/// `hil.link_loss_periods`, consecutive lost replies.
pub const LINK_LOSS_PERIODS: Range = Range::closed(1.0, 1000.0);
/// `hil.board_watchdog_ms`, ms.
pub const BOARD_WATCHDOG_MS: Range = Range::closed(1.0, 65_535.0);
/// `hil.max_link_load`, fraction of the period.
pub const MAX_LINK_LOAD: Range = Range::open_lo(0.0, 1.0);
/// `hil.connect_timeout_s`, s.
pub const CONNECT_TIMEOUT_S: Range = Range::open_lo(0.0, 600.0);

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkLoss {
    /// Stop publishing and exit non-zero: the plant's failsafe holds then brakes, and
    /// the supervisor ends the run naming the gateway.
    #[default]
    Stop,
    /// The host ASMC continues from the board's last reported adaptive gains (no jump);
    /// the gateway keeps trying to reconnect and hands back to the board when it can.
    Takeover,
}

/// `[hil]`: hardware in the loop (paper section 7). The `hil-gateway` process stands in
/// for `controller-proc` and forwards each state to the board over a serial link.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HilConfig {
    /// Serial port of the board, e.g. `/dev/ttyACM0`. Required unless `emulator`.
    #[serde(default)]
    pub port: Option<String>,
    /// UART baud; must equal the firmware's `make BAUD=` (default 1000000, exact at
    /// 16 MHz). The paper used 9600, which the link budget refuses at 50 Hz; the gateway
    /// also refuses a rate the board cannot make within 2.5 %. Range [`BAUD`].
    #[serde(default = "d_baud")]
    pub baud: u32,
    /// Run the firmware on an emulated ATmega328P (simavr) started by the gateway,
    /// instead of a real board on `port`. Default false.
    #[serde(default)]
    pub emulator: bool,
    /// Deadline for the board's reply after the state is sent, ms. Default 15, range
    /// (0, period).
    #[serde(default = "d_reply_timeout")]
    pub reply_timeout_ms: f64,
    /// Consecutive lost replies (timeout, bad frame) that count as a lost link.
    /// Default 3, range [`LINK_LOSS_PERIODS`].
    #[serde(default = "d_link_loss")]
    pub link_loss_periods: u32,
    #[serde(default)]
    pub on_link_loss: LinkLoss,
    /// The board zeroes its output when no valid frame arrives for this long, ms.
    /// Default 100, range [`BOARD_WATCHDOG_MS`].
    #[serde(default = "d_board_watchdog")]
    pub board_watchdog_ms: u32,
    /// Largest fraction of the period the serial round trip may use (link budget).
    /// Default 0.5, range [`MAX_LINK_LOAD`].
    #[serde(default = "d_budget")]
    pub max_link_load: f64,
    /// Wait for the board's Ack at connect, s (a real UNO resets when the port opens
    /// and its bootloader takes 1-2 s). Default 5, range [`CONNECT_TIMEOUT_S`].
    #[serde(default = "d_hil_connect")]
    pub connect_timeout_s: f64,
}

fn d_link_loss() -> u32 {
    3
}
fn d_baud() -> u32 {
    1_000_000
}
fn d_reply_timeout() -> f64 {
    15.0
}
fn d_board_watchdog() -> u32 {
    100
}
fn d_budget() -> f64 {
    0.5
}
fn d_hil_connect() -> f64 {
    5.0
}

impl Default for HilConfig {
    fn default() -> Self {
        Self {
            port: None,
            baud: d_baud(),
            emulator: false,
            reply_timeout_ms: d_reply_timeout(),
            link_loss_periods: d_link_loss(),
            on_link_loss: LinkLoss::Stop,
            board_watchdog_ms: d_board_watchdog(),
            max_link_load: d_budget(),
            connect_timeout_s: d_hil_connect(),
        }
    }
}

impl HilConfig {
    /// Range checks of `[hil]`; the reply deadline must stay below one control period.
    pub fn check(&self, c: &mut Checker, period_s: f64) {
        c.within_int("hil.baud", self.baud.into(), BAUD);
        let period_ms = period_s * 1e3;
        if !(self.reply_timeout_ms > 0.0 && self.reply_timeout_ms < period_ms) {
            c.fail(
                "hil.reply_timeout_ms",
                format!(
                    "must be in (0, {period_ms}) (one control period), got {}",
                    show(self.reply_timeout_ms)
                ),
            );
        }
        c.within_int(
            "hil.link_loss_periods",
            self.link_loss_periods.into(),
            LINK_LOSS_PERIODS,
        );
        c.within_int(
            "hil.board_watchdog_ms",
            self.board_watchdog_ms.into(),
            BOARD_WATCHDOG_MS,
        );
        c.within("hil.max_link_load", self.max_link_load, MAX_LINK_LOAD);
        c.within(
            "hil.connect_timeout_s",
            self.connect_timeout_s,
            CONNECT_TIMEOUT_S,
        );
        match (&self.port, self.emulator) {
            (None, false) => c.fail(
                "hil.port",
                "must name the board's serial port (e.g. \"/dev/ttyACM0\") unless hil.emulator = true",
            ),
            (Some(_), true) => c.fail(
                "hil.port",
                "must not be set when hil.emulator = true (the emulator makes its own pty)",
            ),
            (Some(p), false) if p.trim().is_empty() => c.fail("hil.port", "must not be empty"),
            _ => {}
        }
    }
}
