//! Link budget: can the board make the configured baud, and does one state frame up
//! and one command frame down fit in a control period at it?
//!
//! **Baud error.** The ATmega328P derives its UART clock from 16 MHz: with U2X (as the
//! firmware sets it) the rate is `16 MHz / (8 (UBRR + 1))` for an integer UBRR, so only
//! some rates are exact. 1,000,000 (UBRR 1), 500,000 (3), 250,000 (7) are; 115,200
//! comes out at 117,647 (+2.1 %, which the UNO's own 16U2 shares, and which optiboot
//! uses); 230,400 at 222,222 (-3.5 %). [`baud_error`] computes it; a rate off by more
//! than [`MAX_BAUD_ERROR`] is refused, since the bit sampling of 8N1 frames tolerates
//! only a few percent between the two ends.
//!
//! Time on the wire per period is `(up + down) * 10 / baud` (8N1: a start bit, eight
//! data bits, a stop bit), with `up` and `down` the largest encodings of a
//! [`StateFrame`] and a [`CommandFrame`] (every varint at its widest). The gateway
//! refuses to start unless that time, plus the board's compute allowance, is at most
//! `max_fraction` of the period, and unless the reply timeout can cover it.
//!
//! Worked example (the paper's 9600 baud, 50 Hz): 38 + 32 = 70 bytes = 700 bits =
//! 72.9 ms on the wire per 20 ms period, so the link would have to carry 3.6 periods of
//! traffic in each one; the backlog grows without bound. At the default 1,000,000 baud
//! the same frames take 0.70 ms, 3.5 % of the period (115200: 6.1 ms).

use crate::wire::{encode_vec, CommandFrame, Message, StateFrame};

/// The board's clock (the UNO's crystal), Hz.
pub const BOARD_F_CPU: u32 = 16_000_000;

/// Largest baud-rate error (relative, either sign) the gateway accepts: a little above
/// 115200's 2.1 % at 16 MHz, below the 3.5 % of 230400.
pub const MAX_BAUD_ERROR: f64 = 0.025;

/// The default baud (`hil.baud`, firmware `make BAUD=`): exact at 16 MHz.
pub const DEFAULT_BAUD: u32 = 1_000_000;

/// What the board's UART makes of a requested baud at [`BOARD_F_CPU`] with U2X (the
/// firmware's setting, computed as in `firmware/src/main.c`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaudRate {
    pub requested: u32,
    pub ubrr: u32,
    pub actual: f64,
    /// `actual / requested - 1`.
    pub error: f64,
}

/// The rate the board makes for `baud` (UBRR rounded to nearest, as the firmware does).
pub fn baud_error(baud: u32) -> BaudRate {
    let baud = baud.max(1);
    let f8 = (BOARD_F_CPU / 8) as u64;
    let ubrr = ((f8 + baud as u64 / 2) / baud as u64).max(1) - 1;
    let actual = f8 as f64 / (ubrr + 1) as f64;
    BaudRate {
        requested: baud,
        ubrr: ubrr as u32,
        actual,
        error: actual / baud as f64 - 1.0,
    }
}

/// Bits per byte on an 8N1 UART.
pub const BITS_PER_BYTE: f64 = 10.0;

/// Allowance for the board's decode + controller step + encode, s. Measured: the step
/// is about 0.5 ms at 16 MHz (see `hil-gateway bench`); decode and encode add little.
pub const BOARD_COMPUTE_S: f64 = 1.0e-3;

/// Largest encoded state frame, bytes on the wire (delimiter included).
pub fn max_state_frame_bytes() -> usize {
    encode_vec(&Message::State(StateFrame {
        seq: u16::MAX,
        dx_m: 1.0,
        dy_m: 1.0,
        thd_rad: 1.0,
        vxd_mps: 1.0,
        vyd_mps: 1.0,
        wd_radps: 1.0,
        theta_rad: 1.0,
        flags: 0xFF,
    }))
    .len()
}

/// Largest encoded command frame, bytes on the wire (delimiter included).
pub fn max_command_frame_bytes() -> usize {
    encode_vec(&Message::Command(CommandFrame {
        seq: u16::MAX,
        v_mps: 1.0,
        w_radps: 1.0,
        rho1: 1.0,
        rho2: 1.0,
        step_cycles: u16::MAX,
        rx_errors: u16::MAX,
        flags: 0xFF,
    }))
    .len()
}

/// The computed budget of one configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkBudget {
    pub baud: u32,
    pub up_bytes: usize,
    pub down_bytes: usize,
    pub period_s: f64,
    /// `(up + down) * 10 / baud`, s.
    pub wire_s: f64,
    /// `wire_s + BOARD_COMPUTE_S`: the shortest possible round trip, s.
    pub round_trip_s: f64,
}

impl LinkBudget {
    pub fn new(baud: u32, period_s: f64) -> Self {
        let up = max_state_frame_bytes();
        let down = max_command_frame_bytes();
        let wire_s = (up + down) as f64 * BITS_PER_BYTE / baud.max(1) as f64;
        Self {
            baud,
            up_bytes: up,
            down_bytes: down,
            period_s,
            wire_s,
            round_trip_s: wire_s + BOARD_COMPUTE_S,
        }
    }

    /// Fraction of the period the round trip uses.
    pub fn load(&self) -> f64 {
        self.round_trip_s / self.period_s
    }

    /// Refuse a baud the board cannot make within [`MAX_BAUD_ERROR`], and a round trip
    /// over `max_fraction` of the period or over the reply timeout.
    pub fn check(&self, max_fraction: f64, reply_timeout_s: f64) -> Result<(), BudgetError> {
        let rate = baud_error(self.baud);
        if rate.error.abs() > MAX_BAUD_ERROR {
            return Err(BudgetError::InexactBaud {
                baud: self.baud,
                ubrr: rate.ubrr,
                actual: rate.actual,
                error_percent: rate.error * 100.0,
                max_percent: MAX_BAUD_ERROR * 100.0,
            });
        }
        let fits = self.round_trip_s <= max_fraction * self.period_s; // NaN: false
        if !fits {
            return Err(BudgetError::TooSlow {
                baud: self.baud,
                up_bytes: self.up_bytes,
                down_bytes: self.down_bytes,
                wire_ms: self.wire_s * 1e3,
                round_trip_ms: self.round_trip_s * 1e3,
                period_ms: self.period_s * 1e3,
                max_percent: max_fraction * 100.0,
                min_baud: self.min_baud(max_fraction),
            });
        }
        let covered = self.round_trip_s <= reply_timeout_s;
        if !covered {
            return Err(BudgetError::TimeoutTooShort {
                baud: self.baud,
                round_trip_ms: self.round_trip_s * 1e3,
                timeout_ms: reply_timeout_s * 1e3,
            });
        }
        Ok(())
    }

    /// Smallest baud at which the check passes, rounded up to a whole baud.
    pub fn min_baud(&self, max_fraction: f64) -> u32 {
        let avail = max_fraction * self.period_s - BOARD_COMPUTE_S;
        let possible = avail > 0.0;
        if !possible {
            return u32::MAX;
        }
        ((self.up_bytes + self.down_bytes) as f64 * BITS_PER_BYTE / avail).ceil() as u32
    }
}

/// The link cannot carry the loop.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BudgetError {
    #[error(
        "link budget: the board (16 MHz, U2X) cannot make {baud} baud: the nearest is \
         {actual:.0} baud (UBRR {ubrr}), {error_percent:+.1} % off, more than the \
         {max_percent:.1} % a UART tolerates; use 1000000, 500000, 250000 (exact) or 115200 \
         (+2.1 %), and build the firmware with the same `make -C firmware BAUD=`"
    )]
    InexactBaud {
        baud: u32,
        ubrr: u32,
        actual: f64,
        error_percent: f64,
        max_percent: f64,
    },
    #[error(
        "link budget: at {baud} baud one period moves {up_bytes} B up + {down_bytes} B down = \
         {wire_ms:.1} ms on the wire ({round_trip_ms:.1} ms with the board's compute), more \
         than {max_percent:.0} % of the {period_ms:.1} ms period; raise hil.baud to at least \
         {min_baud} (1000000, 500000 and 250000 are exact at 16 MHz) or lower run.rate_hz"
    )]
    TooSlow {
        baud: u32,
        up_bytes: usize,
        down_bytes: usize,
        wire_ms: f64,
        round_trip_ms: f64,
        period_ms: f64,
        max_percent: f64,
        min_baud: u32,
    },
    #[error(
        "link budget: at {baud} baud a round trip takes at least {round_trip_ms:.1} ms, longer \
         than hil.reply_timeout_ms = {timeout_ms:.1}; every reply would time out"
    )]
    TimeoutTooShort {
        baud: u32,
        round_trip_ms: f64,
        timeout_ms: f64,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_sizes_are_the_documented_ones() {
        assert_eq!(max_state_frame_bytes(), 38);
        assert_eq!(max_command_frame_bytes(), 32);
    }

    #[test]
    fn paper_9600_baud_at_50_hz_is_refused_naming_baud_bytes_and_period() {
        let b = LinkBudget::new(9600, 0.02);
        assert!((b.wire_s - 0.07292).abs() < 1e-4, "{b:?}");
        let e = b.check(0.5, 0.015).unwrap_err().to_string();
        assert!(
            e.contains("9600 baud") && e.contains("38 B up + 32 B down") && e.contains("20.0 ms"),
            "{e}"
        );
    }

    #[test]
    fn baud_errors_at_16_mhz_are_the_datasheet_ones() {
        for (baud, ubrr) in [(1_000_000, 1), (500_000, 3), (250_000, 7), (2_000_000, 0)] {
            let r = baud_error(baud);
            assert_eq!((r.ubrr, r.error), (ubrr, 0.0), "{baud}");
        }
        let r = baud_error(115_200);
        assert_eq!(r.ubrr, 16);
        assert!((r.error - 0.0212).abs() < 1e-3, "{r:?}");
        assert!((baud_error(230_400).error + 0.0355).abs() < 1e-3);
        assert!((baud_error(9600).error - 0.0016).abs() < 1e-3);
    }

    #[test]
    fn a_baud_the_board_cannot_make_is_refused_naming_what_it_would_make() {
        let e = LinkBudget::new(230_400, 0.02)
            .check(0.5, 0.015)
            .unwrap_err();
        assert!(matches!(e, BudgetError::InexactBaud { ubrr: 8, .. }), "{e}");
        let t = e.to_string();
        assert!(
            t.contains("230400 baud") && t.contains("222222") && t.contains("-3.5 %"),
            "{t}"
        );
        // 9600 is exact enough, but too slow: the other refusal.
        let e = LinkBudget::new(9600, 0.02).check(0.5, 0.015).unwrap_err();
        assert!(matches!(e, BudgetError::TooSlow { .. }), "{e}");
    }

    #[test]
    fn supported_rates_at_50_hz_pass_and_1_mbaud_leaves_the_most_room() {
        for baud in [1_000_000, 500_000, 250_000, 115_200] {
            LinkBudget::new(baud, 0.02).check(0.5, 0.015).unwrap();
        }
        let b = LinkBudget::new(DEFAULT_BAUD, 0.02);
        assert!((b.wire_s - 0.70e-3).abs() < 1e-6, "{b:?}");
    }

    #[test]
    fn rate_115200_at_50_hz_fits_with_margin() {
        let b = LinkBudget::new(115_200, 0.02);
        b.check(0.5, 0.015).unwrap();
        assert!(b.load() < 0.45, "{b:?}");
        assert!(b.min_baud(0.5) < 115_200);
    }

    #[test]
    fn a_timeout_shorter_than_the_wire_time_is_refused() {
        let e = LinkBudget::new(115_200, 0.02)
            .check(0.5, 0.002)
            .unwrap_err();
        assert!(matches!(e, BudgetError::TimeoutTooShort { .. }), "{e}");
    }

    #[test]
    fn nan_period_is_refused() {
        assert!(LinkBudget::new(115_200, f64::NAN)
            .check(0.5, 0.015)
            .is_err());
    }
}
