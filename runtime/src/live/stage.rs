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
use asmc_cbf::msg::{now_ns, Nominal, Safe, State};
use iceoryx2::prelude::ZeroCopySend;
use std::sync::atomic::{AtomicBool, Ordering};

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

/// A stage step's answer to one input message: `Ok(Some(out))` is published,
/// `Ok(None)` publishes nothing for this input (the plant sees a missing command and
/// applies its failsafe), and `Err` ends the stage's loop (the process exits with the
/// error; see [`super::StageExit`] for a chosen exit status).
pub type Step<O> = Result<Option<O>>;

/// Wake on `rx`'s event (sleeping in `ppoll`, looking at `stop` every
/// [`STOP_POLL_NS`]), take every message that arrived and hand each to `on_msg` in
/// arrival order, until `stop` is set or `on_msg` fails. The one wait-and-take loop of
/// the middle stages and of the Zenoh bridge's iceoryx2 -> Zenoh direction.
pub fn for_each_message<I>(
    rx: &services::Receiver<I>,
    stop: &AtomicBool,
    mut on_msg: impl FnMut(&I) -> Result<()>,
) -> Result<()>
where
    I: std::fmt::Debug + ZeroCopySend + Copy + 'static,
{
    let mut inbox = Vec::with_capacity(services::RING_BUFFER);
    while !stop.load(Ordering::SeqCst) {
        if wait_readable_until(rx.fd(), now_ns() + STOP_POLL_NS) == Wake::Timeout {
            continue;
        }
        inbox.clear();
        rx.drain(&mut inbox)?;
        for m in &inbox {
            on_msg(m)?;
        }
    }
    Ok(())
}

/// Wait for messages on `rx`, hand each to `on_msg` in arrival order and publish its
/// answer, until stopped or `on_msg` fails.
fn serve<I, O>(
    rx: &services::Receiver<I>,
    tx: &services::Sender<O>,
    mut on_msg: impl FnMut(&I, u64) -> Step<O>,
) -> Result<()>
where
    I: std::fmt::Debug + ZeroCopySend + Copy + 'static,
    O: std::fmt::Debug + ZeroCopySend + Copy + 'static,
{
    for_each_message(rx, stop_flag(), |m| {
        let recv_ns = now_ns();
        if let Some(out) = on_msg(m, recv_ns)? {
            tx.send(out)?;
        }
        Ok(())
    })
}

/// The answer already given to a message of this `seq`, or `None` when the message is
/// new. A re-sent message (the lockstep plant re-sends `State k` when no answer came)
/// gets the cached answer again, an older one none, so the stage steps once per tick.
enum Seen<O> {
    New,
    Again(Option<O>),
}

fn seen<O: Copy>(last: &Option<(u64, O)>, seq: u64) -> Seen<O> {
    match last {
        Some((l, out)) if seq == *l => Seen::Again(Some(*out)),
        Some((l, _)) if seq < *l => Seen::Again(None),
        _ => Seen::New,
    }
}

/// The controller stage: `State k` -> `step` -> `Nominal k`. `step` computes the
/// command (its `Nominal` comes from [`Nominal::reply`]); the loop answers each tick
/// once, stamps the message and injects faults when asked to.
pub fn run_controller(run: &RunId, mut step: impl FnMut(&State) -> Step<Nominal>) -> Result<()> {
    let inject = inject_nan_range()?;
    let node = services::node(run, "controller")?;
    let rx = services::state(&node, run)?.receiver()?;
    let tx = services::nominal(&node, run)?.sender()?;
    let mut last: Option<(u64, Nominal)> = None;
    serve(&rx, &tx, |m: &State, recv_ns| {
        if let Seen::Again(out) = seen(&last, m.seq) {
            return Ok(out);
        }
        let t0 = now_ns();
        let Some(mut n) = step(m)? else {
            return Ok(None);
        };
        if inject.as_ref().is_some_and(|range| range.contains(&m.seq)) {
            n.v_mps = f64::NAN;
        }
        let t1 = now_ns();
        n.seq = m.seq;
        n.stamps.state_pub_ns = m.stamp_ns;
        n.stamps.ctrl_recv_ns = recv_ns;
        n.stamps.ctrl_compute_ns = t1 - t0;
        n.stamp_ns = now_ns();
        n.stamps.ctrl_pub_ns = n.stamp_ns;
        last = Some((m.seq, n));
        Ok(Some(n))
    })
}

/// The filter stage: `Nominal k` -> `step` -> `Safe k`. A nominal command or pose that
/// is not finite never reaches `step`: it is answered with [`Safe::rejected`] (the plant
/// counts the fault and applies its failsafe).
pub fn run_filter(run: &RunId, mut step: impl FnMut(&Nominal) -> Step<Safe>) -> Result<()> {
    let node = services::node(run, "cbf")?;
    let rx = services::nominal(&node, run)?.receiver()?;
    let tx = services::safe(&node, run)?.sender()?;
    let mut last: Option<(u64, Safe)> = None;
    serve(&rx, &tx, |m: &Nominal, recv_ns| {
        if let Seen::Again(out) = seen(&last, m.seq) {
            return Ok(out);
        }
        let t0 = now_ns();
        let out = if m.command().is_finite() && m.pose().is_finite() {
            step(m)?
        } else {
            Some(Safe::rejected(m))
        };
        let Some(mut out) = out else {
            return Ok(None);
        };
        let t1 = now_ns();
        out.seq = m.seq;
        out.stamps = m.stamps;
        out.stamps.cbf_recv_ns = recv_ns;
        out.stamps.cbf_compute_ns = t1 - t0;
        out.stamp_ns = now_ns();
        out.stamps.cbf_pub_ns = out.stamp_ns;
        last = Some((m.seq, out));
        Ok(Some(out))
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
