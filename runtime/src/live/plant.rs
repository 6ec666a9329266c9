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
//!   command for `live.lockstep_timeout_s` (a stage alive but hung) ends the run: the
//!   period is a `missing` fault braked at once, the plant tells the supervisor which
//!   stage did not answer (it watches `Nominal`: seen means the filter hung, not seen
//!   the controller) and exits with an error.
//!
//! **Every way out brakes, logged.** However the loop ends (the last period, SIGTERM
//! from the supervisor's stop, the supervisor's death, a hang, a failing port) the
//! plant commands zero for one more period and logs it as a `stop` row (`brake` for a
//! hang, which is a fault), then flushes its rows. The supervisor's death reaches the
//! plant as [`super::PARENT_DEATH_SIGNAL`] (`PR_SET_PDEATHSIG`, set when it was
//! spawned) and, as a second net, the plant sees its parent change (`getppid`) every
//! wait.
//!
//! **Rows.** The plant streams `log.csv` and `live.csv` itself ([`super::rows`]), so a
//! killed supervisor loses no row that was measured; the supervisor's records are for
//! the latency histograms, progress and the restart policy.
//!
//! Phases: [`Ring::open`] (ports and row files), [`Ring::connect`], then per period
//! [`Ring::collect`] (wait for command k), [`Ring::tick`] (wait for the deadline),
//! [`Ring::apply`] (check, failsafe, advance, the row) and [`Ring::log`]; and
//! [`Ring::finish`] (the stop row, the last records, the flush).

use super::clock::{sleep_until, wait_readable_until};
use super::failsafe::{check, Failsafe};
use super::rows::RowWriter;
use super::{stop_flag, STOP_POLL_NS};
use crate::services::{self, Channel, Ipc, Receiver, RunId, Sender};
use anyhow::{anyhow, bail, Result};
use asmc_cbf::config::{ClockMode, MAX_OBSTACLES};
use asmc_cbf::geometry::{Command, Pose};
use asmc_cbf::msg::{
    now_ns, stale_bit, CommandSource, Fault, HungStage, Nominal, Record, RecordKind, RefWire, Safe,
    State,
};
use asmc_cbf::Scenario;
use iceoryx2::port::subscriber::Subscriber;
use std::path::Path;
use std::sync::atomic::Ordering;

/// Longest wait after the last record for the supervisor to stop the plant, ns.
pub const LINGER_NS: u64 = 2_000_000_000;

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
    let give_up = now_ns() + (timeout_s * 1e9) as u64;
    loop {
        let mut missing = Vec::new();
        if state.counts().1 < 1 || state.event_counts().1 < 1 {
            missing.push("controller's State subscriber");
        }
        if nominal.counts().0 < 1 || nominal.event_counts().0 < 1 {
            missing.push("controller's Nominal publisher");
        }
        // Two subscribers: the filter's and the plant's own watch of the controller.
        if nominal.counts().1 < 2 || nominal.event_counts().1 < 1 {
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
        if stop_flag().load(Ordering::SeqCst) {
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
/// `rows_dir`: where to stream `log.csv` and `live.csv` (the run folder; none when
/// the plant runs outside a supervised run).
///
/// Every way out after the ring connected ends with a logged stop row (see the module
/// documentation); an error before that still commands the robot to stop.
pub fn run<P: PlantModel>(
    s: &Scenario,
    run: &RunId,
    plant: &mut P,
    rows_dir: Option<&Path>,
) -> Result<PlantSummary> {
    let mut ring = match Ring::open(s, run, rows_dir).and_then(|mut r| r.connect().map(|()| r)) {
        Ok(r) => r,
        Err(e) => {
            let applied = plant.advance(Command::ZERO);
            eprintln!(
                "plant-proc: {e:#}; robot commanded to stop (v = {} m/s, w = {} rad/s)",
                applied.v_mps, applied.w_radps
            );
            return Err(e);
        }
    };
    let mut tick = ring.first_tick(plant)?;
    let ending = ring.periods(plant, &mut tick);
    ring.finish(plant, &tick, ending)
}

/// Why the periods loop ended.
enum Ending {
    /// Every period ran.
    Done,
    /// SIGTERM/SIGINT, or the supervisor is gone.
    Stopped { supervisor_gone: bool },
    /// Lockstep: no command within the timeout.
    Hung(HungStage),
    /// A port failed.
    Failed(anyhow::Error),
}

/// What waiting for command k gave. (`Got` is large; it lives one period on the
/// stack, where boxing it would allocate in the loop.)
#[allow(clippy::large_enum_variant)]
enum Collected {
    Got(Safe, u64),
    Stale,
    Missing,
    End(Ending),
}

/// The loop's position: tick k and what was measured for it.
#[derive(Debug, Clone, Copy)]
pub struct Tick {
    pub k: u64,
    /// When tick k was due (lockstep: when it happened; 0 outside the live loop).
    pub due_ns: u64,
    pub pose: Pose,
    pub meas: Pose,
    pub state_stamp: u64,
    pub plant_compute: u64,
    /// The command applied over the period before tick k (0 at tick 0), carried in
    /// `State k` (the controller freezes its adaptation when it was overridden).
    pub applied: Command,
}

impl Tick {
    /// Tick 0 of `plant`: its true pose, then its measurement (every tick reads them
    /// in this order; the measurement draws the noise).
    pub fn first<P: PlantModel>(plant: &mut P) -> Tick {
        let pose = plant.true_pose();
        let meas = plant.measure();
        Tick {
            k: 0,
            due_ns: 0,
            pose,
            meas,
            state_stamp: 0,
            plant_compute: 0,
            applied: Command::ZERO,
        }
    }

    /// On to tick k+1, after the period's advance.
    pub fn next<P: PlantModel>(&mut self, plant: &mut P) {
        self.k += 1;
        self.pose = plant.true_pose();
        self.meas = plant.measure();
    }

    /// `State k` of this tick (the stamp is the sender's to set).
    pub fn state(&self, s: &Scenario) -> State {
        State {
            seq: self.k,
            stamp_ns: 0,
            t_s: s.t_of(self.k as usize),
            x_m: self.meas.x_m,
            y_m: self.meas.y_m,
            theta_rad: self.meas.theta_rad,
            applied_v_mps: self.applied.v_mps,
            applied_w_radps: self.applied.w_radps,
        }
    }
}

/// The plant's decisions of each period, without ports or clocks: the failsafe, the
/// advance and the period's [`Record`]. The live loop and `lab replay` share it, so a
/// replay applies commands exactly as the live plant did.
#[derive(Debug, Clone)]
pub struct Periods {
    failsafe: Failsafe,
    last_good: Option<Safe>,
    n_obst: usize,
}

impl Periods {
    pub fn new(s: &Scenario) -> Self {
        Periods {
            failsafe: Failsafe::new(s.live().failsafe_hold_periods),
            last_good: None,
            n_obst: s.obstacles().len().min(MAX_OBSTACLES),
        }
    }

    /// Faults counted so far.
    pub fn faults_total(&self) -> u64 {
        self.failsafe.total()
    }

    /// Period `tick.k`: `checked` is the check of command k ([`check`]) or the fault
    /// that stands for it, `got` the message when one arrived. The failsafe picks the
    /// command, the plant advances one period with it, and the record is the row.
    pub fn apply<P: PlantModel>(
        &mut self,
        s: &Scenario,
        plant: &mut P,
        tick: &mut Tick,
        checked: Result<Command, Fault>,
        got: Option<Safe>,
    ) -> Record {
        let (u, source, fault) = self.failsafe.apply(checked);
        let fresh = got.filter(|_| fault == Fault::None);
        if fresh.is_some() {
            self.last_good = fresh;
        }
        let applied = plant.advance(u);
        tick.applied = applied;
        self.row(s, plant, tick, u, applied, source, fault, fresh)
    }

    /// The last period of every way out: zero for one more period, logged as `stop`
    /// (`brake` with a `missing` fault when a stage hung).
    pub fn stop<P: PlantModel>(
        &mut self,
        s: &Scenario,
        plant: &mut P,
        tick: &Tick,
        hung: bool,
    ) -> Record {
        let (u, source, fault) = if hung {
            self.failsafe.brake_now(Fault::Missing)
        } else {
            (Command::ZERO, CommandSource::Stop, Fault::None)
        };
        let applied = plant.advance(u);
        self.row(s, plant, tick, u, applied, source, fault, None)
    }

    /// The record of period `tick.k` (true and measured pose at the tick, the command
    /// `u` that was chosen and what the plant applied of it).
    #[allow(clippy::too_many_arguments)]
    fn row<P: PlantModel>(
        &self,
        s: &Scenario,
        plant: &P,
        tick: &Tick,
        u: Command,
        applied: Command,
        source: CommandSource,
        fault: Fault,
        fresh: Option<Safe>,
    ) -> Record {
        let mut rec = Record {
            seq: tick.k,
            kind: RecordKind::Period as u8,
            fault: fault as u8,
            source: source as u8,
            n_obstacles: self.n_obst as u32,
            t_s: s.t_of(tick.k as usize),
            pose: [tick.pose.x_m, tick.pose.y_m, tick.pose.theta_rad],
            measured: [tick.meas.x_m, tick.meas.y_m, tick.meas.theta_rad],
            u_applied: [applied.v_mps, applied.w_radps],
            faults_total: self.failsafe.total(),
            plant_compute_ns: tick.plant_compute,
            ..Record::default()
        };
        for (i, c) in plant
            .step_clearance_m()
            .iter()
            .take(self.n_obst)
            .enumerate()
        {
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
                rec.filter_pose = m.filter_pose;
                rec.sensor_margin_m = m.sensor_margin_m;
            }
            None => {
                // No usable command this period: the log shows the failsafe's (or the
                // stop's) command as nominal and safe, and the last good period's gains
                // and barriers.
                let r = s.reference().sample(rec.t_s);
                rec.reference = RefWire::from(&r);
                rec.u_nom = [u.v_mps, u.w_radps];
                rec.u_safe = [u.v_mps, u.w_radps];
                if let Some(m) = self.last_good {
                    rec.rho = m.rho;
                    rec.s = m.s;
                    rec.h = m.h;
                    rec.path = m.path;
                    rec.filter_pose = m.filter_pose;
                    rec.sensor_margin_m = m.sensor_margin_m;
                }
            }
        }
        rec
    }
}

/// The plant's side of the ring: its ports, its row files, its failsafe.
struct Ring<'a> {
    s: &'a Scenario,
    state_ch: Channel<State>,
    nominal_ch: Channel<Nominal>,
    safe_ch: Channel<Safe>,
    record_ch: Channel<Record>,
    state_tx: Sender<State>,
    safe_rx: Receiver<Safe>,
    record_tx: Sender<Record>,
    /// The plant's watch of the controller's output (lockstep hang diagnosis).
    nominal_seen: Subscriber<Ipc, Nominal, ()>,
    rows: Option<RowWriter>,
    periods: Periods,
    /// Commands of earlier ticks seen while waiting for this one ([`Record::stale_mask`]).
    stale_mask: u64,
    inbox: Vec<Safe>,
    realtime: bool,
    paced: bool,
    period_ns: u64,
    steps: u64,
    parent: i32,
    // Last: the node outlives its ports.
    _node: iceoryx2::node::Node<Ipc>,
}

/// True when this process's parent changed (the supervisor died and the plant was
/// re-parented), or when there was none to begin with.
fn parent_gone(parent: i32) -> bool {
    // SAFETY: getppid has no preconditions.
    unsafe { libc::getppid() != parent }
}

impl<'a> Ring<'a> {
    /// Open every port and the row files.
    fn open(s: &'a Scenario, run: &RunId, rows_dir: Option<&Path>) -> Result<Self> {
        let node = services::node(run, "plant")?;
        let state_ch = services::state(&node, run)?;
        let nominal_ch = services::nominal(&node, run)?;
        let safe_ch = services::safe(&node, run)?;
        let record_ch = services::record(&node, run)?;
        let nominal_seen = nominal_ch
            .data
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("creating the plant's watch of {}: {e:?}", nominal_ch.name))?;
        let n_obst = s.obstacles().len().min(MAX_OBSTACLES);
        let rows = rows_dir.map(|d| RowWriter::create(d, n_obst)).transpose()?;
        Ok(Ring {
            state_tx: state_ch.sender()?,
            safe_rx: safe_ch.receiver()?,
            record_tx: record_ch.sender()?,
            state_ch,
            nominal_ch,
            safe_ch,
            record_ch,
            nominal_seen,
            rows,
            periods: Periods::new(s),
            stale_mask: 0,
            inbox: Vec::with_capacity(services::RING_BUFFER),
            realtime: s.live().clock == ClockMode::Realtime,
            paced: s.live().clock == ClockMode::Realtime || s.live().paced,
            period_ns: (s.dt_s() * 1e9).round() as u64,
            steps: s.steps() as u64,
            // SAFETY: getppid has no preconditions.
            parent: unsafe { libc::getppid() },
            s,
            _node: node,
        })
    }

    /// Wait for every port, then tell the supervisor.
    fn connect(&mut self) -> Result<()> {
        wait_connected(
            &self.state_ch,
            &self.nominal_ch,
            &self.safe_ch,
            &self.record_ch,
            self.s.live().connect_timeout_s,
        )?;
        self.record_tx.send(Record {
            kind: RecordKind::Started as u8,
            stamp_ns: now_ns(),
            ..Record::default()
        })?;
        Ok(())
    }

    fn publish_state(&self, tick: &Tick) -> Result<u64> {
        let stamp = now_ns();
        self.state_tx.send(State {
            stamp_ns: stamp,
            ..tick.state(self.s)
        })?;
        Ok(stamp)
    }

    /// Tick 0: measure and publish `State 0`.
    fn first_tick<P: PlantModel>(&mut self, plant: &mut P) -> Result<Tick> {
        let t0 = now_ns() + self.period_ns.min(20_000_000);
        if self.paced {
            sleep_until(t0);
        }
        let work_start = now_ns();
        let mut tick = Tick::first(plant);
        tick.due_ns = t0;
        tick.state_stamp = self.publish_state(&tick)?;
        tick.plant_compute = now_ns() - work_start;
        Ok(tick)
    }

    fn stopping(&self) -> Option<Ending> {
        let gone = super::parent_died() || parent_gone(self.parent);
        (gone || stop_flag().load(Ordering::SeqCst)).then_some(Ending::Stopped {
            supervisor_gone: gone,
        })
    }

    /// Every period until the steps are done or something ends the run.
    fn periods<P: PlantModel>(&mut self, plant: &mut P, tick: &mut Tick) -> Ending {
        while tick.k < self.steps {
            let got = match self.collect(tick) {
                Ok(Collected::End(e)) => return e,
                Ok(c) => c,
                Err(e) => return Ending::Failed(e),
            };
            let deadline = tick.due_ns + self.period_ns;
            let overshoot = self.tick(tick, deadline);
            let rec = self.apply(plant, tick, got, deadline, overshoot);
            if let Err(e) = self.next_state(plant, tick).and_then(|()| self.log(rec)) {
                return Ending::Failed(e);
            }
        }
        Ending::Done
    }

    /// Wait for command k (realtime: until its deadline).
    fn collect(&mut self, tick: &Tick) -> Result<Collected> {
        let k = tick.k;
        let deadline = tick.due_ns + self.period_ns;
        let mut stale = false;
        let mut last_send = tick.state_stamp;
        let wait_start = now_ns();
        let lockstep_timeout_ns = (self.s.live().lockstep_timeout_s * 1e9) as u64;
        self.stale_mask = 0;
        loop {
            self.inbox.clear();
            self.safe_rx.drain(&mut self.inbox)?;
            let mut got = None;
            for m in &self.inbox {
                if m.seq == k && got.is_none() {
                    got = Some((*m, now_ns()));
                } else if m.seq != k {
                    stale = true;
                    self.stale_mask |= stale_bit(k, m.seq);
                }
            }
            if let Some(e) = self.stopping() {
                // Told to stop: period k is not run (its stop row follows).
                return Ok(Collected::End(e));
            }
            if let Some((m, recv)) = got {
                return Ok(Collected::Got(m, recv));
            }
            let now = now_ns();
            if self.realtime {
                if now >= deadline {
                    return Ok(if stale {
                        Collected::Stale
                    } else {
                        Collected::Missing
                    });
                }
                wait_readable_until(self.safe_rx.fd(), deadline.min(now + STOP_POLL_NS));
            } else {
                if now - wait_start >= lockstep_timeout_ns {
                    return Ok(Collected::End(Ending::Hung(self.who_hung(k)?)));
                }
                if now - last_send >= RESEND_NS {
                    last_send = now;
                    self.publish_state(tick)?;
                }
                wait_readable_until(self.safe_rx.fd(), now + STOP_POLL_NS);
            }
        }
    }

    /// Command k never came: the controller hung if `Nominal k` was never published,
    /// else the filter.
    fn who_hung(&self, k: u64) -> Result<HungStage> {
        let mut seen = false;
        while let Some(n) = self.nominal_seen.receive()? {
            seen |= n.seq == k;
        }
        Ok(if seen {
            HungStage::Filter
        } else {
            HungStage::Controller
        })
    }

    /// Wait for tick k+1; returns how late the wake-up was.
    fn tick(&self, tick: &mut Tick, deadline: u64) -> u64 {
        if self.realtime {
            let overshoot = sleep_until(deadline);
            tick.due_ns = deadline;
            overshoot
        } else if self.paced {
            let now = now_ns();
            let overshoot = if now < deadline {
                sleep_until(deadline)
            } else {
                0
            };
            tick.due_ns = deadline.max(now);
            overshoot
        } else {
            tick.due_ns = now_ns();
            0
        }
    }

    /// Check command k, apply it (or the failsafe's), advance one period; the row.
    fn apply<P: PlantModel>(
        &mut self,
        plant: &mut P,
        tick: &mut Tick,
        got: Collected,
        deadline: u64,
        overshoot: u64,
    ) -> Record {
        let work_start = now_ns();
        let limits = &self.s.limits();
        let (checked, got) = match got {
            Collected::Got(m, recv) => (
                check(&m, tick.k, self.realtime.then_some(deadline), limits),
                Some((m, recv)),
            ),
            Collected::Stale => (Err(Fault::Stale), None),
            _ => (Err(Fault::Missing), None),
        };
        let mut rec = self
            .periods
            .apply(self.s, plant, tick, checked, got.map(|g| g.0));
        rec.tick_overshoot_ns = overshoot;
        rec.stale_mask = self.stale_mask;
        if let Some((m, recv)) = got {
            rec.stamps = m.stamps;
            rec.plant_recv_ns = recv;
        }
        rec.stamps.state_pub_ns = tick.state_stamp;
        tick.plant_compute = now_ns() - work_start;
        rec
    }

    /// Tick k+1: measure and (unless it was the last) publish `State k+1`.
    fn next_state<P: PlantModel>(&self, plant: &mut P, tick: &mut Tick) -> Result<()> {
        let work_start = now_ns();
        tick.next(plant);
        if tick.k < self.steps {
            tick.state_stamp = self.publish_state(tick)?;
        }
        tick.plant_compute += now_ns() - work_start;
        Ok(())
    }

    /// Send the row to the supervisor and to the row files.
    fn log(&mut self, mut rec: Record) -> Result<()> {
        rec.stamp_ns = now_ns();
        // No wake-up: the supervisor drains the records every 10 ms, so it never
        // competes with the controller for a CPU right after State is published.
        self.record_tx.send_quiet(rec)?;
        if let Some(rows) = &mut self.rows {
            rows.push(&rec)?;
        }
        Ok(())
    }

    /// Stay (at most [`LINGER_NS`]) until the supervisor stops the plant: a subscriber
    /// that has not yet read from this publisher loses its samples when the publisher
    /// goes, so a short run could otherwise end before the supervisor saw any record.
    fn linger(&self) {
        let until = now_ns() + LINGER_NS;
        while self.record_ch.counts().1 > 0 && self.stopping().is_none() && now_ns() < until {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
    }

    /// The way out: command zero for one logged period (`stop`; `brake` with a
    /// `missing` fault for a hang), tell the supervisor, flush the rows.
    fn finish<P: PlantModel>(
        mut self,
        plant: &mut P,
        tick: &Tick,
        ending: Ending,
    ) -> Result<PlantSummary> {
        let hung = matches!(ending, Ending::Hung(_));
        let mut rec = self.periods.stop(self.s, plant, tick, hung);
        let applied = Command::new(rec.u_applied[0], rec.u_applied[1]);
        let source = rec.source();
        rec.stale_mask = 0;
        rec.stamps.state_pub_ns = tick.state_stamp;
        rec.stamp_ns = now_ns();
        // The ports may be what failed: the row files do not depend on them, so a send
        // that fails is logged and the way out goes on (the robot is stopped above).
        let mut sent = self.record_tx.send(rec);
        let logged = match &mut self.rows {
            Some(rows) => rows.push(&rec).and_then(|()| rows.flush()),
            None => Ok(()),
        };
        if let Ending::Hung(stage) = &ending {
            sent = sent.and(self.record_tx.send(Record {
                kind: RecordKind::Hung as u8,
                seq: *stage as u64,
                stamp_ns: now_ns(),
                ..Record::default()
            }));
        }
        sent = sent.and(self.record_tx.send(Record {
            kind: RecordKind::Finished as u8,
            seq: tick.k + 1,
            stamp_ns: now_ns(),
            faults_total: self.periods.faults_total(),
            ..Record::default()
        }));
        if let Err(e) = sent {
            eprintln!("plant-proc: the last records did not reach the supervisor: {e:#}");
        }
        let why = match &ending {
            Ending::Done => "run complete".to_string(),
            Ending::Stopped {
                supervisor_gone: true,
            } => "the supervisor is gone".to_string(),
            Ending::Stopped { .. } => "told to stop".to_string(),
            Ending::Hung(stage) => format!(
                "lockstep: no command for period {} within live.lockstep_timeout_s = {} s (the {} \
                 is hung or stopped)",
                tick.k,
                self.s.live().lockstep_timeout_s,
                match stage {
                    HungStage::Controller => "controller",
                    HungStage::Filter => "filter",
                }
            ),
            Ending::Failed(e) => format!("{e:#}"),
        };
        eprintln!(
            "plant-proc: {why}; robot commanded to stop (v = {} m/s, w = {} rad/s), logged as \
             row {} ({})",
            applied.v_mps,
            applied.w_radps,
            tick.k,
            source.as_str()
        );
        logged?;
        self.linger();
        let summary = PlantSummary {
            periods: tick.k,
            faults: self.periods.faults_total(),
            stopped_early: !matches!(ending, Ending::Done),
        };
        match ending {
            Ending::Done | Ending::Stopped { .. } => Ok(summary),
            Ending::Hung(_) => Err(anyhow!("{why}")),
            Ending::Failed(e) => Err(e),
        }
    }
}
