//! The plant's command check and failsafe, as plain logic (no I/O, no clock), so they
//! are tested without processes.
//!
//! At tick k+1 the plant looks for command k ([`check`]): a command of another tick is
//! *stale*, one published after the deadline is *late*, one with a NaN/infinite value
//! (or one the filter marked as a rejected nominal) is *non-finite*, one outside
//! `|v| <= v_max, |w| <= w_max` is *out of limits*, and none at all is *missing*. Every
//! such period is a fault: [`Failsafe`] then holds the last good command for
//! `hold_periods` periods and afterwards commands zero (stop) until a good command
//! arrives again.

use asmc_cbf::geometry::{Command, InputLimits};
use asmc_cbf::msg::{CommandSource, Fault, Safe, SafeStatus};

/// Check command `m` for tick `k` with deadline `deadline_ns` (None: lockstep, no
/// deadline). Ok is the command to apply.
pub fn check(
    m: &Safe,
    k: u64,
    deadline_ns: Option<u64>,
    limits: &InputLimits,
) -> Result<Command, Fault> {
    if m.seq != k {
        return Err(Fault::Stale);
    }
    if let Some(d) = deadline_ns {
        if m.stamp_ns > d {
            return Err(Fault::Late);
        }
    }
    let u = m.command();
    if SafeStatus::from_u8(m.status) != Some(SafeStatus::Ok) || !u.is_finite() {
        return Err(Fault::NonFinite);
    }
    if !u.within(limits) {
        return Err(Fault::OutOfLimits);
    }
    Ok(u)
}

/// Hold-then-brake failsafe (ARCHITECTURE: "hold last command for N periods, then
/// brake to zero").
#[derive(Debug, Clone)]
pub struct Failsafe {
    hold_periods: u32,
    last_good: Command,
    /// Consecutive faulty periods so far.
    bad_run: u32,
    /// Faults per [`Fault`] code.
    pub counts: [u64; 6],
}

impl Failsafe {
    pub fn new(hold_periods: u32) -> Self {
        Self {
            hold_periods,
            last_good: Command::ZERO,
            bad_run: 0,
            counts: [0; 6],
        }
    }

    /// The command for this period given the check's outcome, and where it came from.
    pub fn apply(&mut self, checked: Result<Command, Fault>) -> (Command, CommandSource, Fault) {
        match checked {
            Ok(u) => {
                self.last_good = u;
                self.bad_run = 0;
                (u, CommandSource::Fresh, Fault::None)
            }
            Err(f) => {
                self.counts[f as usize] += 1;
                self.bad_run = self.bad_run.saturating_add(1);
                if self.bad_run <= self.hold_periods {
                    (self.last_good, CommandSource::Hold, f)
                } else {
                    (Command::ZERO, CommandSource::Brake, f)
                }
            }
        }
    }

    /// All faults so far.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// True while the failsafe is engaged.
    pub fn engaged(&self) -> bool {
        self.bad_run > 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn safe(seq: u64, v: f64, w: f64) -> Safe {
        Safe {
            seq,
            stamp_ns: 100,
            v_mps: v,
            w_radps: w,
            ..Safe::default()
        }
    }

    #[test]
    fn each_bad_command_is_named() {
        let lim = InputLimits::default();
        assert_eq!(
            check(&safe(3, 1.0, 0.5), 3, Some(200), &lim),
            Ok(Command::new(1.0, 0.5))
        );
        assert_eq!(
            check(&safe(2, 1.0, 0.5), 3, Some(200), &lim),
            Err(Fault::Stale)
        );
        assert_eq!(
            check(&safe(3, 1.0, 0.5), 3, Some(99), &lim),
            Err(Fault::Late)
        );
        assert_eq!(
            check(&safe(3, 1.0, 0.5), 3, None, &lim),
            Ok(Command::new(1.0, 0.5))
        );
        assert_eq!(
            check(&safe(3, f64::NAN, 0.5), 3, None, &lim),
            Err(Fault::NonFinite)
        );
        assert_eq!(
            check(&safe(3, 1.0, f64::INFINITY), 3, None, &lim),
            Err(Fault::NonFinite)
        );
        assert_eq!(
            check(&safe(3, 3.6, 0.0), 3, None, &lim),
            Err(Fault::OutOfLimits)
        );
        let mut rejected = safe(3, 0.0, 0.0);
        rejected.status = SafeStatus::NominalRejected as u8;
        assert_eq!(check(&rejected, 3, None, &lim), Err(Fault::NonFinite));
    }

    #[test]
    fn failsafe_holds_for_n_periods_then_brakes_then_recovers() {
        let mut f = Failsafe::new(2);
        let good = Command::new(1.0, 0.2);
        assert_eq!(f.apply(Ok(good)), (good, CommandSource::Fresh, Fault::None));
        assert_eq!(
            f.apply(Err(Fault::Missing)),
            (good, CommandSource::Hold, Fault::Missing)
        );
        assert_eq!(
            f.apply(Err(Fault::Late)),
            (good, CommandSource::Hold, Fault::Late)
        );
        assert_eq!(
            f.apply(Err(Fault::Missing)),
            (Command::ZERO, CommandSource::Brake, Fault::Missing)
        );
        assert!(f.engaged());
        let next = Command::new(0.5, 0.0);
        assert_eq!(f.apply(Ok(next)), (next, CommandSource::Fresh, Fault::None));
        assert!(!f.engaged());
        assert_eq!(f.total(), 3);
        assert_eq!(f.counts[Fault::Missing as usize], 2);
    }

    #[test]
    fn zero_hold_brakes_at_once_and_nothing_good_yet_means_stop() {
        let mut f = Failsafe::new(0);
        assert_eq!(
            f.apply(Err(Fault::NonFinite)),
            (Command::ZERO, CommandSource::Brake, Fault::NonFinite)
        );
        let mut g = Failsafe::new(3);
        assert_eq!(
            g.apply(Err(Fault::Missing)),
            (Command::ZERO, CommandSource::Hold, Fault::Missing)
        );
    }
}
