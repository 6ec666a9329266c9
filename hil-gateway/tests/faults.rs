//! A fault proxy between the gateway and the emulated board: random-byte frames, bit
//! flips, truncated and oversized replies, and a silent board. Every bad frame is
//! counted, nothing panics, and the run continues, takes over or stops as configured
//! within `link_loss_periods` (3) periods. Skips loudly without avr-gcc/simavr.

use controller_proc::Asmc;
use hil_gateway::emulator::{self, Emulator};
use hil_gateway::gateway::{Gateway, Source, Step};
use hil_gateway::link::Link;
use hil_gateway::proxy::{Fault, FaultProxy};
use runtime::config::{HilConfig, LinkLoss};
use runtime::{Command, Pose, Scenario};
use std::sync::atomic::Ordering;

fn scenario(on_link_loss: LinkLoss, link_loss_periods: u32) -> Scenario {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/hil-sim.toml");
    let mut s = Scenario::load(path).unwrap();
    s.hil = Some(HilConfig {
        emulator: false,
        port: Some("proxy".into()),
        reply_timeout_ms: 19.0, // generous: this VM stalls; the counts are what we check
        link_loss_periods,
        on_link_loss,
        board_watchdog_ms: 2000,
        ..HilConfig::default()
    });
    s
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
            s.initial.x_m + 0.3,
            s.initial.y_m - 0.2,
            s.initial.theta_rad + 0.1,
        );
        Loop {
            s,
            k: 0,
            pose,
            u: Command::ZERO,
        }
    }
    fn step(&mut self, g: &mut Gateway) -> Step {
        let r = self.s.reference.sample(self.k as f64 * self.s.dt_s);
        let out = g.step(self.k, &r, &self.pose, self.s.dt_s);
        if let Step::Publish(o) = out {
            self.u = o.u.saturate(&self.s.limits);
        }
        let dt = self.s.dt_s;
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
    panic!("the board did not answer in 50 periods: {:?}", g.stats);
}

fn setup(test: &str, mode: LinkLoss, n: u32) -> Option<(Emulator, FaultProxy, Gateway, Loop)> {
    let b = emulator::for_tests(test)?;
    let em = Emulator::start(&b.hilsim, &b.firmware_elf).unwrap();
    let proxy = FaultProxy::start(em.pty().to_str().unwrap()).unwrap();
    let s = scenario(mode, n);
    let link = Link::open(proxy.path(), 115_200).unwrap();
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
        proxy.set(fault);
        for _ in 0..6 {
            lp.step(&mut g);
        }
        proxy.set(Fault::Pass);
        let before = g.stats.board_steps;
        for _ in 0..5 {
            lp.step(&mut g);
        }
        assert!(
            g.stats.board_steps >= before + 4,
            "{fault:?}: the run continues on the board"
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
    for _ in 0..60 {
        if let Step::Publish(o) = lp.step(&mut g) {
            assert_eq!(o.source, Source::Board);
        }
    }
    let _ = until_board(&mut lp, &mut g);
    let board_gains = g.gains();
    assert!(
        board_gains[0] > 0.01 && board_gains[1] > 0.01,
        "gains grew: {board_gains:?}"
    );
    proxy.set(Fault::Silent);
    assert_eq!(lp.step(&mut g), Step::Lost);
    assert_eq!(lp.step(&mut g), Step::Lost);
    // The host ASMC from the board's last gains, on the same inputs.
    let r = lp.s.reference.sample(lp.k as f64 * lp.s.dt_s);
    let mut warm = Asmc::new(&lp.s.controllers.asmc);
    warm.set_gains(board_gains);
    let expect = warm.step(&r, &lp.pose, lp.s.dt_s).u;
    let cold = Asmc::new(&lp.s.controllers.asmc)
        .step(&r, &lp.pose, lp.s.dt_s)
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
    assert_eq!(g.stats.takeovers, 1);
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
    assert_eq!(g.stats.reconnects, 1);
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
