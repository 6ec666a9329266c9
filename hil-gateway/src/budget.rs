//! Link budget: does one state frame up and one command frame down fit in a control
//! period at the configured baud?
//!
//! Time on the wire per period is `(up + down) * 10 / baud` (8N1: a start bit, eight
//! data bits, a stop bit), with `up` and `down` the largest encodings of a
//! [`StateFrame`] and a [`CommandFrame`] (every varint at its widest). The gateway
//! refuses to start unless that time, plus the board's compute allowance, is at most
//! `max_fraction` of the period, and unless the reply timeout can cover it.
//!
//! Worked example (the paper's 9600 baud, 50 Hz): 47 + 36 = 83 bytes = 830 bits =
//! 86.5 ms on the wire per 20 ms period, so the link would have to carry 4.3 periods of
//! traffic in each one; the backlog grows without bound. At 115200 baud the same
//! frames take 7.2 ms, 36 % of the period.

use crate::wire::{encode_vec, CommandFrame, Message, StateFrame};

/// Bits per byte on an 8N1 UART.
pub const BITS_PER_BYTE: f64 = 10.0;

/// Allowance for the board's decode + controller step + encode, s. Measured: the step
/// is about 0.5 ms at 16 MHz (see `hil-gateway bench`); decode and encode add little.
pub const BOARD_COMPUTE_S: f64 = 1.0e-3;

/// Largest encoded state frame, bytes on the wire (delimiter included).
pub fn max_state_frame_bytes() -> usize {
    encode_vec(&Message::State(StateFrame {
        seq: u32::MAX,
        xd_m: 1.0,
        yd_m: 1.0,
        thd_rad: 1.0,
        vd_mps: 1.0,
        wd_radps: 1.0,
        x_m: 1.0,
        y_m: 1.0,
        theta_rad: 1.0,
        dt_s: 1.0,
    }))
    .len()
}

/// Largest encoded command frame, bytes on the wire (delimiter included).
pub fn max_command_frame_bytes() -> usize {
    encode_vec(&Message::Command(CommandFrame {
        seq: u32::MAX,
        v_mps: 1.0,
        w_radps: 1.0,
        rho1: 1.0,
        rho2: 1.0,
        step_cycles: u32::MAX,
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

    /// Refuse when the round trip exceeds `max_fraction` of the period or the reply
    /// timeout.
    pub fn check(&self, max_fraction: f64, reply_timeout_s: f64) -> Result<(), BudgetError> {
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
        "link budget: at {baud} baud one period moves {up_bytes} B up + {down_bytes} B down = \
         {wire_ms:.1} ms on the wire ({round_trip_ms:.1} ms with the board's compute), more \
         than {max_percent:.0} % of the {period_ms:.1} ms period; raise hil.baud to at least \
         {min_baud} or lower run.rate_hz"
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
        assert_eq!(max_state_frame_bytes(), 47);
        assert_eq!(max_command_frame_bytes(), 36);
    }

    #[test]
    fn paper_9600_baud_at_50_hz_is_refused_naming_baud_bytes_and_period() {
        let b = LinkBudget::new(9600, 0.02);
        assert!((b.wire_s - 0.08646).abs() < 1e-4, "{b:?}");
        let e = b.check(0.5, 0.015).unwrap_err().to_string();
        assert!(
            e.contains("9600 baud") && e.contains("47 B up + 36 B down") && e.contains("20.0 ms"),
            "{e}"
        );
    }

    #[test]
    fn default_115200_at_50_hz_fits_with_margin() {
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
