//! The gateway's per-period logic, without IPC (the binary wraps it in the live
//! controller stage): forward the state to the board, wait for its reply within the
//! deadline, and decide what to publish.
//!
//! - A good reply: its command is published; the host keeps a shadow ASMC whose gains
//!   follow the board's reported gains.
//! - A lost reply (timeout, only bad frames, port error): nothing valid to publish for
//!   this seq ([`Step::Lost`]; the binary publishes a NaN command, which the filter
//!   rejects and the plant counts, holding its last good command, its failsafe).
//! - `link_loss_periods` consecutive lost replies: `on_link_loss = "stop"` ->
//!   [`Step::LinkLost`] (the binary exits non-zero, the supervisor ends the run);
//!   `"takeover"` -> the shadow ASMC computes the command from the board's last
//!   reported gains, so the command does not jump, and the gateway tries every
//!   [`RECONNECT_EVERY`] to reopen the port and hand back to the board (sending the
//!   host's current gains as the board's start gains).

use crate::budget::LinkBudget;
use crate::emulator::{self, Emulator};
use crate::link::{Link, LinkError, Reply};
use crate::wire::{flags, AsmcParams, StateFrame};
use asmc_cbf::config::{HilConfig, LinkLoss};
use asmc_cbf::{Command, Pose, RefSample, Scenario};
use controller_proc::Asmc;
use hdrhistogram::Histogram;
use std::time::{Duration, Instant};

/// How often a taken-over gateway tries to bring the board back.
pub const RECONNECT_EVERY: Duration = Duration::from_millis(500);

/// Who computed a published command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    Board,
    Host,
}

/// A command to publish.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    pub u: Command,
    /// Gains used for `u` (the board's previous report, or the shadow's).
    pub rho: [f64; 2],
    /// Sliding variables `s1 = ex`, `s2 = ey + c eth` (eq. 27-28) of this state, computed
    /// on the host for the log.
    pub s: [f64; 2],
    pub source: Source,
}

/// What one period produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Step {
    Publish(Output),
    /// No valid reply this period (not yet a lost link).
    Lost,
    /// The link is lost and `on_link_loss = "stop"`.
    LinkLost,
}

/// Counters for the report (`hil.*`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HilStats {
    pub board_steps: u64,
    pub host_steps: u64,
    pub lost_replies: u64,
    pub seq_gaps: u64,
    pub link_losses: u64,
    pub takeovers: u64,
    pub reconnects: u64,
    pub port_errors: u64,
    /// Trips the board reported in any intact reply (Ack or command, on time or late;
    /// the link's count, including replaced links).
    pub board_watchdog_trips: u64,
    pub board_no_params: u64,
    pub board_rx_errors: u64,
}

/// Setting up the gateway failed: each a clear error before the run starts.
#[derive(Debug, thiserror::Error)]
pub enum GatewayError {
    #[error("the scenario has no [hil] section")]
    NoHil,
    #[error(transparent)]
    Budget(#[from] crate::budget::BudgetError),
    #[error(transparent)]
    Emulator(#[from] emulator::EmulatorError),
    #[error(transparent)]
    Link(#[from] LinkError),
}

pub struct Gateway {
    cfg: HilConfig,
    port: String,
    link: Option<Link>,
    // Kept alive for the gateway's lifetime; dropping it stops the harness.
    _emulator: Option<Emulator>,
    asmc_cfg: asmc_cbf::config::AsmcConfig,
    /// `plant.w_max_radps`: the board's and the shadow's eq. 43 clip (`clip_w_in_v`).
    w_max_radps: f64,
    /// The run's period, sent to the board in the parameters.
    dt_s: f64,
    /// [`crate::wire::state_flags`] of the frames sent (0 unless set).
    state_flags: u8,
    shadow: Asmc,
    board_gains: [f64; 2],
    consecutive_lost: u32,
    /// [`Gateway::count_losses_only`].
    count_only: bool,
    taken_over: bool,
    last_try: Instant,
    /// The last hand-back failure logged ([`Gateway::note_reconnect_failure`]).
    last_reconnect_error: Option<String>,
    last_seq: Option<u64>,
    params_seq: u32,
    pub stats: HilStats,
    /// Serial round trip (state written -> command decoded), ns.
    pub rtt_ns: Histogram<u64>,
    /// Board's controller step, cycles at 16 MHz.
    pub step_cycles: Histogram<u64>,
    /// Counters of links that were replaced (reconnects) so totals stay right.
    retired: crate::link::LinkStats,
    retired_decode: crate::wire::DecodeStats,
}

impl Gateway {
    /// Check the link budget, start the emulator if configured, open the port and
    /// hand the board the controller parameters.
    pub fn connect(s: &Scenario) -> Result<Gateway, GatewayError> {
        let cfg = s.hil().cloned().ok_or(GatewayError::NoHil)?;
        LinkBudget::new(cfg.baud, s.dt_s())
            .check(cfg.max_link_load, cfg.reply_timeout_ms * 1e-3)?;
        let (port, em) = if cfg.emulator {
            let built = emulator::build(cfg.baud)?;
            let em = Emulator::start(&built.hilsim, &built.firmware_elf)?;
            (em.pty().display().to_string(), Some(em))
        } else {
            (cfg.port.clone().unwrap_or_default(), None)
        };
        let link = Link::open(&port, cfg.baud)?;
        Gateway::fresh(s, cfg, port, em).handshake(link)
    }

    /// Use an already open link (tests: a fault proxy in between).
    pub fn with_link(s: &Scenario, link: Link) -> Result<Gateway, GatewayError> {
        let cfg = s.hil().cloned().ok_or(GatewayError::NoHil)?;
        let port = link.port_name().to_string();
        Gateway::fresh(s, cfg, port, None).handshake(link)
    }

    /// For the measurement tools (`hil-gateway bench`, `hil-gateway probe`), never in a
    /// run: count every lost reply, but never declare the link lost (no stop, no
    /// takeover), so a measurement runs its full length whatever
    /// `hil.link_loss_periods` says.
    pub fn count_losses_only(&mut self) {
        self.count_only = true;
    }

    /// A gateway with no link yet: zero gains, empty counters and histograms.
    fn fresh(s: &Scenario, cfg: HilConfig, port: String, em: Option<Emulator>) -> Gateway {
        Gateway {
            port,
            link: None,
            _emulator: em,
            asmc_cfg: s.controllers().asmc.clone(),
            w_max_radps: s.limits().w_max_radps,
            dt_s: s.dt_s(),
            state_flags: 0,
            shadow: Asmc::new(&s.controllers().asmc, s.limits().w_max_radps),
            board_gains: [0.0; 2],
            consecutive_lost: 0,
            count_only: false,
            taken_over: false,
            last_try: Instant::now(),
            last_reconnect_error: None,
            last_seq: None,
            params_seq: 1,
            stats: HilStats::default(),
            rtt_ns: Histogram::new_with_bounds(1_000, 60_000_000_000, 3).expect("valid bounds"),
            step_cycles: Histogram::new_with_bounds(1, 100_000_000, 3).expect("valid bounds"),
            retired: Default::default(),
            retired_decode: Default::default(),
            cfg,
        }
    }

    /// Hand the board the controller parameters over `link` and keep the link.
    fn handshake(mut self, mut link: Link) -> Result<Gateway, GatewayError> {
        let params = self.params([0.0; 2]);
        link.handshake(
            &params,
            self.next_params_seq(),
            Duration::from_secs_f64(self.cfg.connect_timeout_s),
            Duration::from_millis(250),
        )?;
        self.link = Some(link);
        Ok(self)
    }

    fn params(&self, rho: [f64; 2]) -> AsmcParams {
        AsmcParams::from_config(
            &self.asmc_cfg,
            self.w_max_radps,
            rho,
            self.cfg.board_watchdog_ms.min(65_535) as u16,
            self.dt_s,
        )
    }

    /// [`crate::wire::state_flags`] for the state frames from now on (e.g.
    /// `FREEZE_ADAPTATION` while a safety layer binds); 0 by default. The host's own
    /// takeover ASMC does not read them.
    pub fn set_state_flags(&mut self, flags: u8) {
        self.state_flags = flags;
    }

    /// The command the plant applied over the previous period (`State::applied`): the
    /// host's takeover ASMC freezes its adaptation on it as `controller-proc` does.
    pub fn observe_applied(&mut self, applied: Command) {
        self.shadow.observe_applied(applied);
    }

    fn next_params_seq(&mut self) -> u32 {
        self.params_seq = self.params_seq.wrapping_add(16);
        self.params_seq
    }

    pub fn port(&self) -> &str {
        &self.port
    }

    pub fn taken_over(&self) -> bool {
        self.taken_over
    }

    /// The gains the host would use now (the board's last report, or the shadow's).
    pub fn gains(&self) -> [f64; 2] {
        self.shadow.gains()
    }

    /// Link counters, including those of replaced links.
    pub fn link_stats(&self) -> (crate::link::LinkStats, crate::wire::DecodeStats) {
        let (mut l, mut d) = (self.retired, self.retired_decode);
        if let Some(k) = &self.link {
            add_link(&mut l, &k.stats);
            add_decode(&mut d, &k.decoder.stats);
        }
        (l, d)
    }

    fn retire_link(&mut self) {
        if let Some(k) = self.link.take() {
            add_link(&mut self.retired, &k.stats);
            add_decode(&mut self.retired_decode, &k.decoder.stats);
        }
    }

    /// One period: state `seq` at the reference sample `r`, measured `pose`.
    pub fn step(&mut self, seq: u64, r: &RefSample, pose: &Pose, dt_s: f64) -> Step {
        let step = self.period(seq, r, pose, dt_s);
        self.stats.board_watchdog_trips = self.link_stats().0.watchdog_trips;
        step
    }

    fn period(&mut self, seq: u64, r: &RefSample, pose: &Pose, dt_s: f64) -> Step {
        if let Some(p) = self.last_seq {
            if seq > p + 1 {
                self.stats.seq_gaps += seq - p - 1;
            }
        }
        self.last_seq = Some(seq);
        let mut frame = StateFrame::new(seq, r, pose);
        frame.flags = self.state_flags;
        if self.taken_over {
            self.try_hand_back();
            if self.taken_over {
                return self.host_step(r, pose, dt_s);
            }
        }
        let deadline = Instant::now() + Duration::from_secs_f64(self.cfg.reply_timeout_ms * 1e-3);
        let t0 = Instant::now();
        let reply = match self.link.as_mut() {
            Some(l) => l.exchange(&frame, deadline),
            None => Err(LinkError::NoSuchPort {
                port: self.port.clone(),
            }),
        };
        let e = asmc_cbf::BodyError::between(r.x_m, r.y_m, r.theta_rad, pose);
        let sliding = [e.ex_m, e.ey_m + self.asmc_cfg.c * e.eth_rad];
        let mut step = self.on_reply(reply, t0);
        if let Step::Publish(o) = &mut step {
            o.s = sliding;
        }
        if step == Step::Lost && self.taken_over {
            // The link was just declared lost: the host answers this very period.
            return self.host_step(r, pose, dt_s);
        }
        step
    }

    fn host_step(&mut self, r: &RefSample, pose: &Pose, dt_s: f64) -> Step {
        let rho = self.shadow.gains();
        let out = self.shadow.step(r, pose, dt_s);
        self.stats.host_steps += 1;
        Step::Publish(Output {
            u: out.u,
            rho,
            s: out.s,
            source: Source::Host,
        })
    }

    fn on_reply(&mut self, reply: Result<Reply, LinkError>, t0: Instant) -> Step {
        match reply {
            Ok(Reply::Command(c)) if c.flags & (flags::NO_PARAMS | flags::NON_FINITE) == 0 => {
                let _ = self.rtt_ns.record(t0.elapsed().as_nanos().max(1) as u64);
                let _ = self.step_cycles.record(u64::from(c.step_cycles).max(1));
                self.stats.board_rx_errors = u64::from(c.rx_errors);
                self.consecutive_lost = 0;
                self.stats.board_steps += 1;
                let used = self.board_gains;
                self.board_gains = [c.rho1 as f64, c.rho2 as f64];
                self.shadow.set_gains(self.board_gains);
                Step::Publish(Output {
                    u: Command::new(c.v_mps as f64, c.w_radps as f64),
                    rho: used,
                    s: [0.0; 2],
                    source: Source::Board,
                })
            }
            Ok(Reply::Command(c)) => {
                // The board lost its parameters (it reset) or refused the input.
                if c.flags & flags::NO_PARAMS != 0 {
                    self.stats.board_no_params += 1;
                    self.rehandshake();
                }
                self.lost()
            }
            Ok(Reply::Timeout) => self.lost(),
            Err(e) => {
                // The link is closed; this period counts as lost, and enough of them
                // apply hil.on_link_loss (the plant's failsafe covers the gap).
                eprintln!("hil-gateway: {e}; closing the link");
                self.stats.port_errors += 1;
                self.retire_link();
                self.lost()
            }
        }
    }

    fn lost(&mut self) -> Step {
        self.stats.lost_replies += 1;
        self.consecutive_lost += 1;
        if self.count_only || self.consecutive_lost < self.cfg.link_loss_periods {
            return Step::Lost;
        }
        self.stats.link_losses += 1;
        match self.cfg.on_link_loss {
            LinkLoss::Stop => Step::LinkLost,
            LinkLoss::Takeover => {
                // From the board's last reported gains: no jump in the command.
                self.taken_over = true;
                self.stats.takeovers += 1;
                self.last_try = Instant::now();
                Step::Lost
            }
        }
    }

    fn rehandshake(&mut self) {
        let params = self.params(self.shadow.gains());
        let seq = self.next_params_seq();
        let timeout = Duration::from_secs_f64(self.cfg.reply_timeout_ms * 1e-3);
        let Some(l) = self.link.as_mut() else { return };
        if let Err(e) = l.handshake(&params, seq, timeout, timeout) {
            // The caller counts this period lost; the next periods retry through the
            // board's NO_PARAMS flag, and enough lost ones apply hil.on_link_loss.
            eprintln!("hil-gateway: re-sending the parameters after a board reset: {e}");
            if matches!(e, LinkError::Io { .. }) {
                self.retire_link();
            }
        }
    }

    /// Taken over: every RECONNECT_EVERY, reopen the port if needed and offer the board
    /// the host's gains; on an Ack the board resumes next period.
    fn try_hand_back(&mut self) {
        if self.last_try.elapsed() < RECONNECT_EVERY {
            return;
        }
        self.last_try = Instant::now();
        if self.link.is_none() {
            match Link::open(&self.port, self.cfg.baud) {
                Ok(l) => self.link = Some(l),
                Err(e) => {
                    // The host keeps the robot under control meanwhile.
                    self.note_reconnect_failure(&e);
                    return;
                }
            }
        }
        let params = self.params(self.shadow.gains());
        let seq = self.next_params_seq();
        let timeout = Duration::from_secs_f64(self.cfg.reply_timeout_ms * 1e-3);
        let Some(l) = self.link.as_mut() else { return };
        match l.handshake(&params, seq, timeout, timeout) {
            Ok(_) => {
                self.taken_over = false;
                self.consecutive_lost = 0;
                self.board_gains = self.shadow.gains();
                self.stats.reconnects += 1;
            }
            Err(e) => {
                self.note_reconnect_failure(&e);
                if matches!(e, LinkError::Io { .. }) {
                    self.retire_link();
                }
            }
        }
    }

    /// Log a failed hand-back attempt when it fails differently from the last one (it
    /// is retried every RECONNECT_EVERY while the host has taken over).
    fn note_reconnect_failure(&mut self, e: &LinkError) {
        let text = e.to_string();
        if self.last_reconnect_error.as_deref() != Some(text.as_str()) {
            eprintln!("hil-gateway: host in control; reconnecting to the board: {text}");
            self.last_reconnect_error = Some(text);
        }
    }

    /// The `hil.*` keys of the run report.
    pub fn report(&self) -> serde_json::Map<String, serde_json::Value> {
        let (l, d) = self.link_stats();
        let mut m = serde_json::Map::new();
        let mut put = |k: &str, v: serde_json::Value| {
            m.insert(format!("hil.{k}"), v);
        };
        put("port", self.port.clone().into());
        put("baud", self.cfg.baud.into());
        put("emulator", self.cfg.emulator.into());
        put("frames_sent", l.sent.into());
        put("replies", l.replies.into());
        put("timeouts", l.timeouts.into());
        put("stale_replies", l.stale_replies.into());
        put("crc_errors", d.crc_errors.into());
        put("malformed_frames", d.malformed.into());
        put("oversized_frames", d.oversized.into());
        put("seq_gaps", self.stats.seq_gaps.into());
        put("lost_replies", self.stats.lost_replies.into());
        put("link_losses", self.stats.link_losses.into());
        put("takeovers", self.stats.takeovers.into());
        put("reconnects", self.stats.reconnects.into());
        put("port_errors", self.stats.port_errors.into());
        put("board_steps", self.stats.board_steps.into());
        put("host_steps", self.stats.host_steps.into());
        put("board_watchdog_trips", l.watchdog_trips.into());
        put("board_rx_errors", self.stats.board_rx_errors.into());
        put("board_no_params", self.stats.board_no_params.into());
        for (name, h) in [("rtt", &self.rtt_ns)] {
            for (q, key) in [(0.5, "p50"), (0.9, "p90"), (0.99, "p99"), (0.999, "p999")] {
                put(&format!("{name}.{key}"), h.value_at_quantile(q).into());
            }
            put(&format!("{name}.max"), h.max().into());
            put(&format!("{name}.count"), h.len().into());
        }
        put(
            "step_cycles.p50",
            self.step_cycles.value_at_quantile(0.5).into(),
        );
        put("step_cycles.max", self.step_cycles.max().into());
        put(
            "step_us.p50",
            (self.step_cycles.value_at_quantile(0.5) as f64 / 16.0).into(),
        );
        put("step_us.max", (self.step_cycles.max() as f64 / 16.0).into());
        m
    }
}

fn add_link(a: &mut crate::link::LinkStats, b: &crate::link::LinkStats) {
    a.sent += b.sent;
    a.replies += b.replies;
    a.timeouts += b.timeouts;
    a.stale_replies += b.stale_replies;
    a.unexpected += b.unexpected;
    a.watchdog_trips += b.watchdog_trips;
}

fn add_decode(a: &mut crate::wire::DecodeStats, b: &crate::wire::DecodeStats) {
    a.frames_ok += b.frames_ok;
    a.crc_errors += b.crc_errors;
    a.malformed += b.malformed;
    a.oversized += b.oversized;
}
