//! The plant stage's loop: it owns the clock of the whole ring.
//!
//! Per tick k (the lab executor's order, so the results are the same):
//! measure -> publish `State k` -> (controller, filter) -> take `Safe k` -> check it
//! ([`super::failsafe::check`]) -> advance one period with it (or with the failsafe's
//! command) -> publish the period's [`Record`] to the supervisor.
//!
//! Two clocks ([`ClockMode`]):
//! - **realtime**: tick k+1 is at `t0 + (k+1) * period` on CLOCK_MONOTONIC (absolute
//!   deadlines: a late wake-up never shifts later ticks). Command k must be published
//!   before that deadline; if it is not there (missing, late, stale) or is not usable
//!   (non-finite, out of limits), the period is a fault and the failsafe applies. A
//!   tick that wakes after its deadline (the host paused the VM) is processed at once;
//!   later deadlines stay where they were, so the loop catches up and every period
//!   still gets exactly one row.
//! - **lockstep**: the plant advances only when command k has arrived, so timing never
//!   changes the result. Paced at the rate (`live.paced = true`) or as fast as
//!   possible. If no answer comes for [`RESEND_NS`], `State k` is published again (a
//!   restarted stage then picks the ring up; stages answer a repeated seq from cache).
//!   A non-finite or out-of-limits command is still a fault (failsafe applies). No
//!   command for `live.lockstep_timeout_s` (a stage alive but hung) is an error: the
//!   robot is commanded to stop and the run ends.

use super::clock::{sleep_until, wait_readable_until};
use super::failsafe::{check, Failsafe};
use super::{stop_flag, STOP_POLL_NS};
use crate::services::{self, Channel, RunId};
use anyhow::{bail, Result};
use asmc_cbf::config::{ClockMode, MAX_OBSTACLES};
use asmc_cbf::geometry::{Command, Pose};
use asmc_cbf::msg::{now_ns, Fault, Nominal, Record, RecordKind, RefWire, Safe, State};
use asmc_cbf::Scenario;
use std::sync::atomic::Ordering;

/// Lockstep: re-publish `State k` when no `Safe k` came for this long, ns.
pub const RESEND_NS: u64 = 500_000_000;

pub use asmc_cbf::stage::PlantModel;

/// How the run ended, for the process's exit status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlantSummary {
    pub periods: u64,
    pub faults: u64,
    pub stopped_early: bool,
}

/// Wait until every port of the ring is there, at most `timeout_s`.
fn wait_connected(
    state: &Channel<State>,
    nominal: &Channel<Nominal>,
    safe: &Channel<Safe>,
    record: &Channel<Record>,
    timeout_s: f64,
) -> Result<()> {
    let stop = stop_flag();
    let give_up = now_ns() + (timeout_s * 1e9) as u64;
    loop {
        let mut missing = Vec::new();
        if state.counts().1 < 1 || state.event_counts().1 < 1 {
            missing.push("controller's State subscriber");
        }
        if nominal.counts().0 < 1 || nominal.event_counts().0 < 1 {
            missing.push("controller's Nominal publisher");
        }
        if nominal.counts().1 < 1 || nominal.event_counts().1 < 1 {
            missing.push("filter's Nominal subscriber");
        }
        if safe.counts().0 < 1 || safe.event_counts().0 < 1 {
            missing.push("filter's Safe publisher");
        }
        if record.counts().1 < 1 || record.event_counts().1 < 1 {
            missing.push("supervisor's Record subscriber");
        }
        if missing.is_empty() {
            return Ok(());
        }
        if stop.load(Ordering::SeqCst) {
            bail!("stopped while waiting for the ring to connect");
        }
        if now_ns() > give_up {
            bail!(
                "the ring did not connect within live.connect_timeout_s = {timeout_s} s; still \
                 missing: {}",
                missing.join(", ")
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
}

/// Run the plant stage until the scenario's steps are done or it is told to stop.
///
/// Any error (IPC setup, a port failing mid-run) ends in the defined safe state: the
/// robot is commanded to stop (`advance(Command::ZERO)`), which is logged, and the
/// error is returned.
pub fn run<P: PlantModel>(s: &Scenario, run: &RunId, plant: &mut P) -> Result<PlantSummary> {
    ring(s, run, plant).inspect_err(|e| {
        let applied = plant.advance(Command::ZERO);
        eprintln!(
            "plant-proc: {e:#}; robot commanded to stop (v = {} m/s, w = {} rad/s)",
            applied.v_mps, applied.w_radps
        );
    })
}

fn ring<P: PlantModel>(s: &Scenario, run: &RunId, plant: &mut P) -> Result<PlantSummary> {
    let node = services::node(run, "plant")?;
    let state_ch = services::state(&node, run)?;
    let nominal_ch = services::nominal(&node, run)?;
    let safe_ch = services::safe(&node, run)?;
    let record_ch = services::record(&node, run)?;
    let state_tx = state_ch.sender()?;
    let safe_rx = safe_ch.receiver()?;
    let record_tx = record_ch.sender()?;
    wait_connected(
        &state_ch,
        &nominal_ch,
        &safe_ch,
        &record_ch,
        s.live.connect_timeout_s,
    )?;
    record_tx.send(Record {
        kind: RecordKind::Started as u8,
        stamp_ns: now_ns(),
        ..Record::default()
    })?;

    let stop = stop_flag();
    let realtime = s.live.clock == ClockMode::Realtime;
    let paced = realtime || s.live.paced;
    let period_ns = (s.dt_s * 1e9).round() as u64;
    let steps = s.steps as u64;
    let n_obst = s.obstacles.len().min(MAX_OBSTACLES);
    let mut failsafe = Failsafe::new(s.live.failsafe_hold_periods);
    let mut last_good: Option<Safe> = None;
    let mut inbox: Vec<Safe> = Vec::with_capacity(services::RING_BUFFER);

    let t0 = now_ns() + period_ns.min(20_000_000);
    let mut tick_ns = t0; // when tick k is due (lockstep: when it happened)
    if paced {
        sleep_until(t0);
    }
    let mut k: u64 = 0;
    let mut stopped_early = false;
    let work_start = now_ns();
    let mut pose = plant.true_pose();
    let mut meas = plant.measure();
    let publish_state = |k: u64, meas: &Pose, applied: Command| {
        state_tx.send(State {
            seq: k,
            stamp_ns: now_ns(),
            t_s: s.t_of(k as usize),
            x_m: meas.x_m,
            y_m: meas.y_m,
            theta_rad: meas.theta_rad,
            applied_v_mps: applied.v_mps,
            applied_w_radps: applied.w_radps,
        })
    };
    let mut state_stamp = now_ns();
    // The command applied over the previous period, carried in State (0 at tick 0).
    let mut last_applied = Command::ZERO;
    publish_state(k, &meas, last_applied)?;
    let mut plant_compute = now_ns() - work_start;

    while k < steps {
        // Collect command k.
        let deadline = tick_ns + period_ns;
        let mut got: Option<(Safe, u64)> = None;
        let mut stale = false;
        let mut last_send = state_stamp;
        let wait_start = now_ns();
        let lockstep_timeout_ns = (s.live.lockstep_timeout_s * 1e9) as u64;
        loop {
            inbox.clear();
            safe_rx.drain(&mut inbox)?;
            for m in &inbox {
                if m.seq == k && got.is_none() {
                    got = Some((*m, now_ns()));
                } else if m.seq != k {
                    stale = true;
                }
            }
            if got.is_some() || stop.load(Ordering::SeqCst) {
                break;
            }
            let now = now_ns();
            if realtime {
                if now >= deadline {
                    break;
                }
                wait_readable_until(safe_rx.fd(), deadline.min(now + STOP_POLL_NS));
            } else {
                if now - wait_start >= lockstep_timeout_ns {
                    bail!(
                        "lockstep: no command for period {k} within live.lockstep_timeout_s = \
                         {} s (a stage is hung or stopped)",
                        s.live.lockstep_timeout_s
                    );
                }
                if now - last_send >= RESEND_NS {
                    last_send = now;
                    publish_state(k, &meas, last_applied)?;
                }
                wait_readable_until(safe_rx.fd(), now + STOP_POLL_NS);
            }
        }
        if stop.load(Ordering::SeqCst) {
            // Told to stop: period k is not run (rows 0..k-1 are all recorded).
            stopped_early = true;
            break;
        }
        // Tick k+1.
        let overshoot;
        if realtime {
            overshoot = sleep_until(deadline);
            tick_ns = deadline;
        } else if paced {
            let now = now_ns();
            overshoot = if now < deadline {
                sleep_until(deadline)
            } else {
                0
            };
            tick_ns = deadline.max(now);
        } else {
            tick_ns = now_ns();
            overshoot = 0;
        }
        let work_start = now_ns();
        let checked = match &got {
            Some((m, _)) => check(m, k, realtime.then_some(deadline), &s.limits),
            None if stale => Err(Fault::Stale),
            None => Err(Fault::Missing),
        };
        let (u, source, fault) = failsafe.apply(checked);
        let fresh = if fault == Fault::None {
            got.map(|g| g.0)
        } else {
            None
        };
        if fresh.is_some() {
            last_good = fresh;
        }
        let applied = plant.advance(u);
        last_applied = applied;

        let mut rec = Record {
            seq: k,
            kind: RecordKind::Period as u8,
            fault: fault as u8,
            source: source as u8,
            n_obstacles: n_obst as u32,
            t_s: s.t_of(k as usize),
            pose: [pose.x_m, pose.y_m, pose.theta_rad],
            measured: [meas.x_m, meas.y_m, meas.theta_rad],
            u_applied: [applied.v_mps, applied.w_radps],
            tick_overshoot_ns: overshoot,
            faults_total: failsafe.total(),
            plant_compute_ns: plant_compute,
            ..Record::default()
        };
        for (i, c) in plant.step_clearance_m().iter().take(n_obst).enumerate() {
            rec.clearance_m[i] = *c;
        }
        match fresh {
            Some(m) => {
                rec.reference = m.reference;
                rec.u_nom = [m.nominal_v_mps, m.nominal_w_radps];
                rec.u_safe = [m.v_mps, m.w_radps];
                rec.rho = m.rho;
                rec.s = m.s;
                rec.h = m.h;
                rec.path = m.path;
                rec.active = m.active;
                rec.infeasible = m.infeasible;
            }
            None => {
                // No usable command this period: the log shows the failsafe's command
                // as nominal and safe, and the last good period's gains and barriers.
                let r = s.reference.sample(rec.t_s);
                rec.reference = RefWire::from(&r);
                rec.u_nom = [u.v_mps, u.w_radps];
                rec.u_safe = [u.v_mps, u.w_radps];
                if let Some(m) = last_good {
                    rec.rho = m.rho;
                    rec.s = m.s;
                    rec.h = m.h;
                    rec.path = m.path;
                }
            }
        }
        if let Some((m, recv)) = got {
            rec.stamps = m.stamps;
            rec.plant_recv_ns = recv;
        }
        rec.stamps.state_pub_ns = state_stamp;

        k += 1;
        if k < steps {
            pose = plant.true_pose();
            meas = plant.measure();
            state_stamp = now_ns();
            publish_state(k, &meas, last_applied)?;
        }
        plant_compute = now_ns() - work_start;
        rec.stamp_ns = now_ns();
        // No wake-up: the supervisor drains the records every 10 ms, so it never
        // competes with the controller for a CPU right after State is published.
        record_tx.send_quiet(rec)?;
    }
    record_tx.send(Record {
        kind: RecordKind::Finished as u8,
        seq: k,
        stamp_ns: now_ns(),
        faults_total: failsafe.total(),
        ..Record::default()
    })?;
    Ok(PlantSummary {
        periods: k,
        faults: failsafe.total(),
        stopped_early,
    })
}
