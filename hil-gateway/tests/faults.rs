//! A fault proxy between the gateway and the emulated board: random-byte frames, bit
//! flips, truncated and oversized frames, and silence, on the board's replies and (the
//! `*_command*` tests) on the gateway's frames to the board. Every bad frame is
//! counted by its receiver (the board reports its count in every reply), nothing
//! panics, and the run continues, takes over or stops as configured within
//! `link_loss_periods` (3) periods. Skips loudly without avr-gcc/simavr.

mod support;
use asmc_cbf::config::{HilConfig, LinkLoss};
use asmc_cbf::{Command, Pose, Scenario};
use controller_proc::Asmc;
use hil_gateway::emulator::Emulator;
use hil_gateway::gateway::{Gateway, Source, Step};
use hil_gateway::link::{Link, Reply};
use hil_gateway::proxy::{Fault, FaultProxy};
use hil_gateway::wire::{flags, AsmcParams, StateFrame};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

fn scenario(on_link_loss: LinkLoss, link_loss_periods: u32) -> Scenario {
    scenario_with(on_link_loss, link_loss_periods, |_| {})
}

fn scenario_with(
    on_link_loss: LinkLoss,
    link_loss_periods: u32,
    hil: impl FnOnce(&mut HilConfig),
) -> Scenario {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/hil-sim.toml");
    let mut h = HilConfig {
        emulator: false,
        port: Some("proxy".into()),
        reply_timeout_ms: 19.0, // generous: this VM stalls; the counts are what we check
        link_loss_periods,
        on_link_loss,
        board_watchdog_ms: 2000,
        ..HilConfig::default()
    };
    hil(&mut h);
    Scenario::load(path)
        .unwrap()
        .with(|raw| raw.hil = Some(h))
        .unwrap()
}

/// A tiny closed loop driving the gateway: Euler unicycle, command held when lost.
struct Loop {
    s: Scenario,
    k: u64,
    pose: Pose,
    u: Command,
}

impl Loop {
    fn new(s: Scenario) -> Self {
        let pose = Pose::new(
            s.initial().x_m + 0.3,
            s.initial().y_m - 0.2,
            s.initial().theta_rad + 0.1,
        );
        Loop {
            s,
            k: 0,
            pose,
            u: Command::ZERO,
        }
    }
    fn step(&mut self, g: &mut Gateway) -> Step {
        let r = self.s.reference().sample(self.k as f64 * self.s.dt_s());
        let out = g.step(self.k, &r, &self.pose, self.s.dt_s());
        if let Step::Publish(o) = out {
            self.u = o.u.saturate(&self.s.limits());
        }
        let dt = self.s.dt_s();
        self.pose.x_m += dt * self.u.v_mps * self.pose.theta_rad.cos();
        self.pose.y_m += dt * self.u.v_mps * self.pose.theta_rad.sin();
        self.pose.theta_rad += dt * self.u.w_radps;
        self.k += 1;
        out
    }
}

/// Step until the board answers (a VM stall longer than the reply timeout can lose a
/// reply at any time; the checks below must not depend on that not happening).
fn until_board(lp: &mut Loop, g: &mut Gateway) -> hil_gateway::gateway::Output {
    for _ in 0..50 {
        if let Step::Publish(o) = lp.step(g) {
            if o.source == Source::Board {
                return o;
            }
        }
    }
    panic!(
        "the board did not answer in 50 periods: {:?} {:?}",
        g.stats,
        g.link_stats()
    );
}

/// Wait until the proxy has handled the board's answer to every frame the gateway
/// sent (frames to the board pass here), so that a fault set next applies to the next
/// reply and not to one a VM stall delayed past its deadline.
fn settle_replies(proxy: &FaultProxy, g: &Gateway) {
    let sent = g.link_stats().0.sent;
    for _ in 0..5000 {
        if proxy.counts.snapshot().sent() >= sent {
            return;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    panic!(
        "the board answered fewer than the {sent} frames sent: {:?}",
        proxy.counts.snapshot()
    );
}

fn setup(test: &str, mode: LinkLoss, n: u32) -> Option<(Emulator, FaultProxy, Gateway, Loop)> {
    setup_with(test, mode, n, |_| {})
}

/// As [`setup`], with the `[hil]` section adjusted by `hil` first.
fn setup_with(
    test: &str,
    mode: LinkLoss,
    n: u32,
    hil: impl FnOnce(&mut HilConfig),
) -> Option<(Emulator, FaultProxy, Gateway, Loop)> {
    let b = support::for_tests(test).unwrap()?;
    let em = Emulator::start(&b.hilsim, &b.firmware_elf).unwrap();
    let proxy = FaultProxy::start(em.pty().to_str().unwrap()).unwrap();
    let s = scenario_with(mode, n, hil);
    let link = Link::open(proxy.path(), hil_gateway::budget::DEFAULT_BAUD).unwrap();
    let g = Gateway::with_link(&s, link).unwrap();
    Some((em, proxy, g, Loop::new(s)))
}

#[test]
fn every_corrupted_reply_is_counted_and_the_run_continues() {
    let Some((_em, proxy, mut g, mut lp)) = setup(
        "every_corrupted_reply_is_counted_and_the_run_continues",
        LinkLoss::Stop,
        1000,
    ) else {
        return;
    };
    for fault in [
        Fault::RandomFrame,
        Fault::BitFlip,
        Fault::Truncate,
        Fault::Oversize,
    ] {
        for _ in 0..5 {
            lp.step(&mut g);
        }
        let _ = until_board(&mut lp, &mut g);
        settle_replies(&proxy, &g);
        proxy.set(fault);
        for _ in 0..6 {
            lp.step(&mut g);
        }
        settle_replies(&proxy, &g);
        proxy.set(Fault::Pass);
        // The run continues on the board (paced: a VM stall may still lose a reply).
        let before = g.stats.board_steps;
        paced_until(
            &mut lp,
            &mut g,
            &format!("{fault:?}: 4 board steps after the fault"),
            |_, g| g.stats.board_steps >= before + 4,
        );
    }
    let (l, d) = g.link_stats();
    let corrupted = proxy.counts.corrupted.load(Ordering::SeqCst);
    let injected = proxy.counts.injected.load(Ordering::SeqCst);
    assert_eq!(
        corrupted, 18,
        "6 replies each of bit flip, truncation, oversize"
    );
    assert_eq!(injected, 6);
    assert_eq!(
        d.bad_frames(),
        corrupted + injected,
        "every bad frame counted: {d:?}"
    );
    assert_eq!(d.oversized, 6);
    assert!(
        l.timeouts >= corrupted,
        "a corrupted reply is a lost reply: {l:?}"
    );
    assert_eq!(g.stats.link_losses, 0);
    let report = g.report();
    assert_eq!(
        report["hil.crc_errors"].as_u64().unwrap()
            + report["hil.malformed_frames"].as_u64().unwrap()
            + report["hil.oversized_frames"].as_u64().unwrap(),
        corrupted + injected
    );
}

#[test]
fn silent_board_is_taken_over_from_its_last_gains_without_a_jump_and_handed_back() {
    let Some((_em, proxy, mut g, mut lp)) = setup(
        "silent_board_is_taken_over_from_its_last_gains_without_a_jump_and_handed_back",
        LinkLoss::Takeover,
        3,
    ) else {
        return;
    };
    // Let the board's gains grow. Paced like the live loop: a VM stall of three
    // periods can cause a takeover of its own here, and hand-back is tried every
    // RECONNECT_EVERY of wall time; the counts below are taken relative to it.
    for _ in 0..60 {
        std::thread::sleep(Duration::from_millis(20));
        lp.step(&mut g);
    }
    paced_until(&mut lp, &mut g, "the board answers", |out, _| {
        from_board(out)
    });
    settle_replies(&proxy, &g);
    let (takeovers, reconnects) = (g.stats.takeovers, g.stats.reconnects);
    let board_gains = g.gains();
    assert!(
        board_gains[0] > 0.01 && board_gains[1] > 0.01,
        "gains grew: {board_gains:?}"
    );
    proxy.set(Fault::Silent);
    assert_eq!(lp.step(&mut g), Step::Lost);
    assert_eq!(lp.step(&mut g), Step::Lost);
    // The host ASMC from the board's last gains, on the same inputs.
    let r = lp.s.reference().sample(lp.k as f64 * lp.s.dt_s());
    let mut warm = Asmc::new(&lp.s.controllers().asmc, lp.s.limits().w_max_radps);
    warm.set_gains(board_gains);
    let expect = warm.step(&r, &lp.pose, lp.s.dt_s()).u;
    let cold = Asmc::new(&lp.s.controllers().asmc, lp.s.limits().w_max_radps)
        .step(&r, &lp.pose, lp.s.dt_s())
        .u;
    let Step::Publish(o) = lp.step(&mut g) else {
        panic!("takeover on the 3rd lost period")
    };
    assert_eq!(o.source, Source::Host);
    assert_eq!(
        o.rho, board_gains,
        "continues from the board's last reported gains"
    );
    assert_eq!(o.u, expect);
    // What a takeover with fresh gains would have changed in the command (the jump
    // this design avoids); ours equals the board's law with the board's gains.
    let cold_jump = (cold.v_mps - o.u.v_mps).abs() + (cold.w_radps - o.u.w_radps).abs();
    assert!(cold_jump > 0.01, "the gains matter here: {cold_jump}");
    assert_eq!(g.stats.takeovers, takeovers + 1);
    // The board comes back: handed back within RECONNECT_EVERY (+ a few periods).
    proxy.set(Fault::Pass);
    let mut back = false;
    for _ in 0..200 {
        // paced like the live loop (a host step takes microseconds)
        std::thread::sleep(std::time::Duration::from_millis(20));
        if let Step::Publish(o) = lp.step(&mut g) {
            if o.source == Source::Board {
                back = true;
                break;
            }
        }
    }
    assert!(back, "the board resumed");
    assert_eq!(g.stats.reconnects, reconnects + 1);
}

#[test]
fn silent_board_in_stop_mode_is_a_lost_link_on_the_third_period() {
    let Some((_em, proxy, mut g, mut lp)) = setup(
        "silent_board_in_stop_mode_is_a_lost_link_on_the_third_period",
        LinkLoss::Stop,
        3,
    ) else {
        return;
    };
    let _ = until_board(&mut lp, &mut g);
    proxy.set(Fault::Silent);
    assert_eq!(lp.step(&mut g), Step::Lost);
    assert_eq!(lp.step(&mut g), Step::Lost);
    assert_eq!(lp.step(&mut g), Step::LinkLost);
    assert_eq!(g.stats.link_losses, 1);
}

// ---- host -> board: corrupt commands ------------------------------------------------

/// Faults that leave the board nothing valid to answer.
const COMMAND_FAULTS: [Fault; 4] = [
    Fault::BitFlip,
    Fault::Truncate,
    Fault::Oversize,
    Fault::Silent,
];

/// Wait until the proxy has handled every frame that was `sent` (written to its pty),
/// so that its counts are complete and a fault set next applies to the next frame, not
/// to one still in the pty buffer (a VM stall can delay the proxy's thread past the
/// reply deadline).
fn settle(proxy: &FaultProxy, sent: u64) {
    for _ in 0..5000 {
        if proxy.to_board_counts.snapshot().sent() >= sent {
            return;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    panic!(
        "the proxy did not see {sent} frames: {:?}",
        proxy.to_board_counts.snapshot()
    );
}

/// Step paced like the live loop until `done` (a host step takes microseconds, and
/// hand-back is tried every RECONNECT_EVERY of wall time).
fn paced_until(
    lp: &mut Loop,
    g: &mut Gateway,
    what: &str,
    mut done: impl FnMut(&Step, &Gateway) -> bool,
) {
    for _ in 0..300 {
        std::thread::sleep(Duration::from_millis(20));
        let out = lp.step(g);
        if done(&out, g) {
            return;
        }
    }
    panic!("{what}: not within 300 periods: {:?}", g.stats);
}

fn from_board(out: &Step) -> bool {
    matches!(out, Step::Publish(o) if o.source == Source::Board)
}

#[test]
fn a_corrupted_state_gets_no_reply_and_the_next_reply_flags_rx_error_once() {
    let Some(b) = support::for_tests(
        "a_corrupted_state_gets_no_reply_and_the_next_reply_flags_rx_error_once",
    )
    .unwrap() else {
        return;
    };
    let em = Emulator::start(&b.hilsim, &b.firmware_elf).unwrap();
    let proxy = FaultProxy::start(em.pty().to_str().unwrap()).unwrap();
    let s = scenario(LinkLoss::Stop, 3);
    let mut link = Link::open(proxy.path(), hil_gateway::budget::DEFAULT_BAUD).unwrap();
    let params = AsmcParams::from_config(
        &s.controllers().asmc,
        s.limits().w_max_radps,
        [0.0; 2],
        2000,
        s.dt_s(),
    );
    link.handshake(
        &params,
        1,
        Duration::from_secs(5),
        Duration::from_millis(200),
    )
    .unwrap();
    let state = |seq: u16| StateFrame {
        seq,
        dx_m: 0.1,
        dy_m: -0.1,
        thd_rad: 1.5707964,
        vxd_mps: 0.0,
        vyd_mps: 1.5,
        wd_radps: 0.33333334,
        theta_rad: 1.5,
        flags: 0,
    };
    // Generous deadlines: a reply that is due arrives (the VM may stall); one that is
    // not due would arrive within 200 ms (the board answers in ~9 ms), and a later one
    // would show up as a stale reply at the end.
    let mut seq = 10;
    let mut exchange = |link: &mut Link, wait_ms: u64| {
        seq += 1;
        let r = link
            .exchange(&state(seq), Instant::now() + Duration::from_millis(wait_ms))
            .unwrap();
        (seq, r)
    };
    let good = |r: Reply, seq: u16| match r {
        Reply::Command(c) => {
            assert_eq!(c.seq, seq);
            c
        }
        Reply::Timeout => panic!("no reply to the intact state {seq}"),
    };
    let (n, r) = exchange(&mut link, 2000);
    let c = good(r, n);
    assert_eq!((c.rx_errors, c.flags & flags::RX_ERROR), (0, 0));
    let mut board_errors = 0;
    for fault in COMMAND_FAULTS.into_iter().chain([Fault::RandomFrame]) {
        proxy.set_to_board(fault);
        let (n, r) = exchange(&mut link, 200);
        let dropped_by_board = fault != Fault::Silent && fault != Fault::RandomFrame;
        if fault == Fault::RandomFrame {
            // The garbage before the state is dropped; the state itself is answered,
            // and that reply already reports the drop.
            let c = good(r, n);
            board_errors += 1;
            assert_eq!(c.rx_errors, board_errors, "{fault:?}");
            assert_ne!(c.flags & flags::RX_ERROR, 0, "{fault:?}: {c:?}");
        } else {
            assert_eq!(r, Reply::Timeout, "{fault:?}: the board must not answer");
        }
        settle(&proxy, link.stats.sent);
        proxy.set_to_board(Fault::Pass);
        board_errors += u16::from(dropped_by_board);
        let (n, r) = exchange(&mut link, 2000);
        let c = good(r, n);
        assert_eq!(c.rx_errors, board_errors, "{fault:?}: {c:?}");
        assert_eq!(
            c.flags & flags::RX_ERROR != 0,
            dropped_by_board,
            "{fault:?}: RX_ERROR in the first reply after a dropped frame: {c:?}"
        );
        let (n, r) = exchange(&mut link, 2000);
        let c = good(r, n);
        assert_eq!(c.rx_errors, board_errors, "{fault:?}");
        assert_eq!(c.flags & flags::RX_ERROR, 0, "{fault:?}: reported once");
    }
    let up = proxy.to_board_counts.snapshot();
    assert_eq!((up.corrupted, up.injected, up.dropped), (3, 1, 1), "{up:?}");
    assert_eq!(u64::from(board_errors), up.bad());
    assert_eq!(
        link.stats.sent,
        up.sent(),
        "every frame went through the proxy"
    );
    assert_eq!(link.stats.stale_replies, 0, "no late reply to a bad state");
    assert_eq!(link.stats.timeouts, 4);
    assert_eq!(
        link.decoder.stats.bad_frames(),
        0,
        "the replies were intact"
    );
}

#[test]
fn every_corrupted_command_is_dropped_and_counted_by_the_board_and_the_run_continues() {
    let Some((_em, proxy, mut g, mut lp)) = setup(
        "every_corrupted_command_is_dropped_and_counted_by_the_board_and_the_run_continues",
        LinkLoss::Stop,
        1000,
    ) else {
        return;
    };
    for fault in COMMAND_FAULTS.into_iter().chain([Fault::RandomFrame]) {
        for _ in 0..5 {
            lp.step(&mut g);
        }
        let _ = until_board(&mut lp, &mut g);
        let (l0, _) = g.link_stats();
        settle(&proxy, l0.sent);
        let (before, up0) = (g.stats, proxy.to_board_counts.snapshot());
        proxy.set_to_board(fault);
        for i in 0..6 {
            let out = lp.step(&mut g);
            if fault != Fault::RandomFrame {
                assert_eq!(out, Step::Lost, "{fault:?}, period {i}: no reply");
            }
        }
        let (l1, _) = g.link_stats();
        settle(&proxy, l1.sent);
        let up = proxy.to_board_counts.snapshot();
        match fault {
            Fault::Silent => assert_eq!(up.dropped - up0.dropped, 6),
            Fault::RandomFrame => assert_eq!(up.injected - up0.injected, 6),
            _ => assert_eq!(up.corrupted - up0.corrupted, 6, "{fault:?}"),
        }
        if fault != Fault::RandomFrame {
            // The gateway noticed each missing reply: lost, not published.
            assert_eq!(g.stats.lost_replies - before.lost_replies, 6, "{fault:?}");
            assert_eq!(l1.timeouts - l0.timeouts, 6, "{fault:?}");
            assert_eq!(g.stats.board_steps, before.board_steps, "{fault:?}");
        }
        proxy.set_to_board(Fault::Pass);
        let _ = until_board(&mut lp, &mut g);
        // The board's own count, from its first reply after the bad frames.
        assert_eq!(
            g.stats.board_rx_errors,
            up.bad(),
            "{fault:?}: the board dropped and counted each bad frame, and only those"
        );
        let before = g.stats.board_steps;
        for _ in 0..5 {
            lp.step(&mut g);
        }
        assert!(
            g.stats.board_steps >= before + 4,
            "{fault:?}: the run continues on the board"
        );
    }
    let _ = until_board(&mut lp, &mut g);
    let (l, d) = g.link_stats();
    settle(&proxy, l.sent);
    let up = proxy.to_board_counts.snapshot();
    assert_eq!(
        (up.corrupted, up.injected, up.dropped),
        (18, 6, 6),
        "{up:?}"
    );
    assert_eq!(l.sent, up.sent(), "every frame went through the proxy");
    assert_eq!(d.bad_frames(), 0, "the replies were intact: {d:?}");
    assert_eq!(g.stats.link_losses, 0);
    assert_eq!(g.report()["hil.board_rx_errors"].as_u64(), Some(24));
    eprintln!(
        "to board: {up:?}; board rx_errors {}; gateway lost {} of {} periods, {} board steps",
        g.stats.board_rx_errors, g.stats.lost_replies, lp.k, g.stats.board_steps
    );
}

#[test]
fn corrupted_commands_in_stop_mode_are_a_lost_link_on_the_third_period() {
    for fault in COMMAND_FAULTS {
        let Some((_em, proxy, mut g, mut lp)) = setup(
            "corrupted_commands_in_stop_mode_are_a_lost_link_on_the_third_period",
            LinkLoss::Stop,
            3,
        ) else {
            return;
        };
        let _ = until_board(&mut lp, &mut g);
        settle(&proxy, g.link_stats().0.sent);
        let before = g.stats;
        proxy.set_to_board(fault);
        assert_eq!(lp.step(&mut g), Step::Lost, "{fault:?}");
        assert_eq!(lp.step(&mut g), Step::Lost, "{fault:?}");
        assert_eq!(lp.step(&mut g), Step::LinkLost, "{fault:?}");
        assert_eq!(g.stats.link_losses - before.link_losses, 1);
        assert_eq!(g.stats.takeovers, 0);
        settle(&proxy, g.link_stats().0.sent);
        let up = proxy.to_board_counts.snapshot();
        let expect_bad = if fault == Fault::Silent { 0 } else { 3 };
        assert_eq!(up.bad(), expect_bad, "{fault:?}: {up:?}");
        assert_eq!(up.dropped, 3 - expect_bad, "{fault:?}: {up:?}");
        // The binary ends the run here; the test asks the board what it counted.
        proxy.set_to_board(Fault::Pass);
        let _ = until_board(&mut lp, &mut g);
        assert_eq!(g.stats.board_rx_errors, expect_bad, "{fault:?}");
    }
}

#[test]
fn corrupted_commands_in_takeover_mode_are_taken_over_and_handed_back_once_frames_pass() {
    let Some((_em, proxy, mut g, mut lp)) = setup(
        "corrupted_commands_in_takeover_mode_are_taken_over_and_handed_back_once_frames_pass",
        LinkLoss::Takeover,
        3,
    ) else {
        return;
    };
    for _ in 0..30 {
        lp.step(&mut g);
    }
    // Paced: a VM stall can cause a takeover of its own, and hand-back takes time.
    paced_until(&mut lp, &mut g, "the board drives", |out, _| {
        from_board(out)
    });
    settle(&proxy, g.link_stats().0.sent);
    let before = g.stats;
    let board_gains = g.gains();
    proxy.set_to_board(Fault::Truncate);
    assert_eq!(lp.step(&mut g), Step::Lost);
    assert_eq!(lp.step(&mut g), Step::Lost);
    let Step::Publish(o) = lp.step(&mut g) else {
        panic!("takeover on the 3rd lost period")
    };
    assert_eq!(o.source, Source::Host);
    assert_eq!(o.rho, board_gains, "from the board's last reported gains");
    assert_eq!(g.stats.takeovers - before.takeovers, 1);
    assert_eq!(g.stats.link_losses - before.link_losses, 1);
    settle(&proxy, g.link_stats().0.sent);
    assert_eq!(proxy.to_board_counts.snapshot().corrupted, 3);
    // The hand-back's parameters are truncated too: two attempts fail, and the host
    // keeps the run going meanwhile.
    paced_until(&mut lp, &mut g, "two hand-back attempts", |out, g| {
        assert!(
            matches!(out, Step::Publish(o) if o.source == Source::Host),
            "the host drives while taken over: {out:?}"
        );
        assert_eq!(g.stats.reconnects, before.reconnects, "no hand-back yet");
        proxy.to_board_counts.snapshot().corrupted >= 5
    });
    proxy.set_to_board(Fault::Pass);
    paced_until(&mut lp, &mut g, "the hand-back", |_, g| {
        g.stats.reconnects > before.reconnects
    });
    assert_eq!(g.stats.reconnects - before.reconnects, 1);
    assert_eq!(g.stats.takeovers - before.takeovers, 1);
    assert!(g.stats.host_steps > before.host_steps);
    paced_until(&mut lp, &mut g, "the board resumes", |out, _| {
        from_board(out)
    });
    settle(&proxy, g.link_stats().0.sent);
    let up = proxy.to_board_counts.snapshot();
    assert_eq!(
        g.stats.board_rx_errors, up.corrupted,
        "the board dropped every truncated state and parameter frame: {up:?}"
    );
    let (l, d) = g.link_stats();
    assert_eq!(l.sent, up.sent());
    assert_eq!(d.bad_frames(), 0);
    eprintln!(
        "to board: {up:?}; board rx_errors {}; {} host steps, {} reconnect",
        g.stats.board_rx_errors, g.stats.host_steps, g.stats.reconnects
    );
}

#[test]
fn a_board_watchdog_trip_during_a_takeover_is_counted_from_the_hand_back_ack() {
    // The board's watchdog trips while the host drives (the board gets no valid
    // frame); its first reply after that is the Ack of the hand-back, which carries the
    // WATCHDOG_TRIPPED flag (and clears it), not a command.
    let Some((_em, proxy, mut g, mut lp)) = setup_with(
        "a_board_watchdog_trip_during_a_takeover_is_counted_from_the_hand_back_ack",
        LinkLoss::Takeover,
        3,
        |h| h.board_watchdog_ms = 300,
    ) else {
        return;
    };
    paced_until(&mut lp, &mut g, "the board drives", |out, _| {
        from_board(out)
    });
    settle(&proxy, g.link_stats().0.sent);
    let before = g.stats;
    proxy.set_to_board(Fault::BitFlip);
    // Takeover, then two failed hand-backs: >= 2 x RECONNECT_EVERY = 1 s > 300 ms
    // without a valid frame on the board.
    paced_until(&mut lp, &mut g, "two hand-back attempts", |_, _| {
        proxy.to_board_counts.snapshot().corrupted >= 5
    });
    assert_eq!(g.stats.takeovers - before.takeovers, 1);
    proxy.set_to_board(Fault::Pass);
    paced_until(&mut lp, &mut g, "the hand-back", |_, g| {
        g.stats.reconnects > before.reconnects
    });
    // One trip, reported once: in the Ack that completed the hand-back, or in an
    // earlier one that came after its deadline and was read by that hand-back.
    assert_eq!(
        g.stats.board_watchdog_trips - before.board_watchdog_trips,
        1,
        "the trip the board reported in its Ack"
    );
    assert_eq!(
        g.report()["hil.board_watchdog_trips"].as_u64(),
        Some(g.stats.board_watchdog_trips)
    );
    paced_until(&mut lp, &mut g, "a board reply", |out, _| from_board(out));
    assert_eq!(
        g.stats.board_rx_errors,
        proxy.to_board_counts.snapshot().corrupted
    );
}
