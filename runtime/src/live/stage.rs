//! The loops of the two middle stages of the ring. Each wakes on its input's iceoryx2
//! event (no spinning: between messages it sleeps in `ppoll` on the listener's
//! descriptor, looking at the stop flag every 50 ms), processes every new message in
//! `seq` order, and publishes the result with the input's stamps copied forward.
//!
//! A message whose `seq` was already processed (the lockstep plant re-sends `State k`
//! when no answer came, e.g. after a stage restart) is answered with the cached result,
//! so the stage's internal state (the adaptive gains) advances exactly once per tick.
//!
//! **Fault injection** (tests only; documented in the README): when the environment
//! variable [`INJECT_NAN_ENV`] is `A..B`, the controller stage publishes a NaN forward
//! speed for every tick `A <= seq < B`, as a broken controller would. The filter stage
//! refuses a non-finite nominal command (it does not run the filter on it) and marks
//! its `Safe` as [`SafeStatus::NominalRejected`]; the plant counts the fault and
//! applies the failsafe.

use super::clock::{wait_readable_until, Wake};
use super::{stop_flag, STOP_POLL_NS};
use crate::services::{self, RunId};
use anyhow::{anyhow, Result};
use asmc_cbf::config::MAX_OBSTACLES;
use asmc_cbf::geometry::{Command, Pose};
use asmc_cbf::log::FilterPath;
use asmc_cbf::msg::{now_ns, path_to_u8, Nominal, RefWire, Safe, SafeStatus, State};
use asmc_cbf::reference::RefSample;
use asmc_cbf::Scenario;
use std::sync::atomic::Ordering;

/// Environment switch that makes the controller stage emit NaN (fault injection).
pub const INJECT_NAN_ENV: &str = "ASMC_CBF_INJECT_NAN_SEQ";

/// Parse `A..B` into a range of ticks.
pub fn parse_seq_range(s: &str) -> Result<std::ops::Range<u64>> {
    let (a, b) = s
        .split_once("..")
        .ok_or_else(|| anyhow!("{INJECT_NAN_ENV} must look like `A..B`, got `{s}`"))?;
    let a: u64 = a
        .trim()
        .parse()
        .map_err(|e| anyhow!("{INJECT_NAN_ENV} start `{a}`: {e}"))?;
    let b: u64 = b
        .trim()
        .parse()
        .map_err(|e| anyhow!("{INJECT_NAN_ENV} end `{b}`: {e}"))?;
    Ok(a..b)
}

fn inject_nan_range() -> Result<Option<std::ops::Range<u64>>> {
    match std::env::var(INJECT_NAN_ENV) {
        Ok(s) => parse_seq_range(&s).map(Some),
        Err(_) => Ok(None),
    }
}

/// What a controller step returns to the loop.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NominalOut {
    pub u: Command,
    pub rho: [f64; 2],
    pub s: [f64; 2],
}

/// What a filter step returns to the loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafeOut {
    pub u: Command,
    pub h: [f64; MAX_OBSTACLES],
    pub n_obstacles: usize,
    pub active: bool,
    pub infeasible: bool,
    pub path: FilterPath,
}

/// Wait for messages on `rx`, hand each to `on_msg` in arrival order, until stopped.
fn serve<I, O>(
    rx: &services::Receiver<I>,
    tx: &services::Sender<O>,
    mut on_msg: impl FnMut(&I, u64) -> Option<O>,
) -> Result<()>
where
    I: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy + 'static,
    O: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy + 'static,
{
    let stop = stop_flag();
    let mut inbox = Vec::with_capacity(services::RING_BUFFER);
    while !stop.load(Ordering::SeqCst) {
        if wait_readable_until(rx.fd(), now_ns() + STOP_POLL_NS) == Wake::Timeout {
            continue;
        }
        inbox.clear();
        rx.drain(&mut inbox)?;
        for m in &inbox {
            let recv_ns = now_ns();
            if let Some(out) = on_msg(m, recv_ns) {
                tx.send(out)?;
            }
        }
    }
    Ok(())
}

/// The controller stage: `State k` -> reference sample at `t_k` + control law ->
/// `Nominal k`. `step` is the controller's `step(&r, &measured, dt)` after it has seen
/// the command applied over the previous period (`State::applied`, `None` at tick 0).
/// `r` is the reference the controller tracks ([`Scenario::tracked_sample`]: shaped
/// around the obstacles when configured); `Nominal::reference` carries the scenario's
/// reference, which the log and the metrics score against and the filter's robust
/// tightening couples to.
pub fn run_controller(
    s: &Scenario,
    run: &RunId,
    mut step: impl FnMut(&RefSample, &Pose, f64, Option<Command>) -> NominalOut,
) -> Result<()> {
    let inject = inject_nan_range()?;
    let node = services::node(run, "controller")?;
    let rx = services::state(&node, run)?.receiver()?;
    let tx = services::nominal(&node, run)?.sender()?;
    let mut last: Option<Nominal> = None;
    serve(&rx, &tx, |m: &State, recv_ns| {
        if let Some(l) = &last {
            if m.seq == l.seq {
                return Some(*l); // re-sent State: answer again, do not step twice
            }
            if m.seq < l.seq {
                return None; // older than what we already answered
            }
        }
        let t0 = now_ns();
        let r = s.reference.sample(m.t_s);
        let tracked = s.tracked_sample(m.t_s);
        let applied = (m.seq > 0).then(|| m.applied());
        let mut out = step(&tracked, &m.pose(), s.dt_s, applied);
        if inject.as_ref().is_some_and(|range| range.contains(&m.seq)) {
            out.u.v_mps = f64::NAN;
        }
        let t1 = now_ns();
        let mut n = Nominal {
            seq: m.seq,
            stamp_ns: 0,
            x_m: m.x_m,
            y_m: m.y_m,
            theta_rad: m.theta_rad,
            reference: RefWire::from(&r),
            v_mps: out.u.v_mps,
            w_radps: out.u.w_radps,
            rho: out.rho,
            s: out.s,
            ..Nominal::default()
        };
        n.stamps.state_pub_ns = m.stamp_ns;
        n.stamps.ctrl_recv_ns = recv_ns;
        n.stamps.ctrl_compute_ns = t1 - t0;
        n.stamp_ns = now_ns();
        n.stamps.ctrl_pub_ns = n.stamp_ns;
        last = Some(n);
        Some(n)
    })
}

/// The filter stage: `Nominal k` -> safety filter -> `Safe k`. `filter` is the safety
/// filter's `filter_tracking(&measured, reference_xy, u_nom)`, with the scenario's
/// reference position of tick k (`Nominal::reference`).
pub fn run_filter(
    _s: &Scenario,
    run: &RunId,
    mut filter: impl FnMut(&Pose, Option<[f64; 2]>, Command) -> SafeOut,
) -> Result<()> {
    let node = services::node(run, "cbf")?;
    let rx = services::nominal(&node, run)?.receiver()?;
    let tx = services::safe(&node, run)?.sender()?;
    let mut last: Option<Safe> = None;
    serve(&rx, &tx, |m: &Nominal, recv_ns| {
        if let Some(l) = &last {
            if m.seq == l.seq {
                return Some(*l);
            }
            if m.seq < l.seq {
                return None;
            }
        }
        let t0 = now_ns();
        let u_nom = m.command();
        let mut out = Safe {
            seq: m.seq,
            stamps: m.stamps,
            nominal_v_mps: m.v_mps,
            nominal_w_radps: m.w_radps,
            rho: m.rho,
            s: m.s,
            reference: m.reference,
            x_m: m.x_m,
            y_m: m.y_m,
            theta_rad: m.theta_rad,
            ..Safe::default()
        };
        if u_nom.is_finite() && m.pose().is_finite() {
            let f = filter(&m.pose(), Some([m.reference.x_m, m.reference.y_m]), u_nom);
            out.v_mps = f.u.v_mps;
            out.w_radps = f.u.w_radps;
            out.h = f.h;
            out.n_obstacles = f.n_obstacles as u32;
            out.active = f.active as u8;
            out.infeasible = f.infeasible as u8;
            out.path = path_to_u8(f.path);
        } else {
            out.status = SafeStatus::NominalRejected as u8;
            out.path = path_to_u8(FilterPath::Fallback);
        }
        let t1 = now_ns();
        out.stamps.cbf_recv_ns = recv_ns;
        out.stamps.cbf_compute_ns = t1 - t0;
        out.stamp_ns = now_ns();
        out.stamps.cbf_pub_ns = out.stamp_ns;
        last = Some(out);
        Some(out)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seq_ranges_parse_or_say_the_format() {
        assert_eq!(parse_seq_range("10..20").unwrap(), 10..20);
        let e = parse_seq_range("10-20").unwrap_err().to_string();
        assert!(e.contains("A..B"), "{e}");
        assert!(parse_seq_range("a..3").is_err());
    }
}
