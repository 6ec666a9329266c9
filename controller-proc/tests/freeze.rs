//! Issue 14 item 4: the ASMC does not wind up while its command is overridden. The
//! freeze decision uses only what the controller stage has in the live ring: its own
//! last nominal command and the applied command the plant reports in `State`.

use asmc_cbf::config::AsmcConfig;
use asmc_cbf::{Command, Pose, Reference};
use controller_proc::asmc::overridden;
use controller_proc::Asmc;

/// `plant.w_max_radps` (its default): eq. 43's clip when `clip_w_in_v` is on.
const W_MAX: f64 = 2.0;

/// A robot held still at the ellipse's start while the reference runs away; the
/// applied command is `applied(nominal)`. Gains after `n` steps.
fn held(cfg: &AsmcConfig, applied: impl Fn(Command) -> Command, n: usize) -> [f64; 2] {
    let mut c = Asmc::new(cfg, W_MAX);
    let r = Reference::paper_ellipse();
    let pose = Pose::new(6.0, 0.0, std::f64::consts::FRAC_PI_2);
    let mut last: Option<Command> = None;
    for k in 0..n {
        if let Some(u) = last {
            c.observe_applied(applied(u));
        }
        let out = c.step(&r.sample(k as f64 * 0.02), &pose, 0.02);
        last = Some(out.u);
    }
    c.gains()
}

#[test]
fn adaptation_is_frozen_while_the_filter_overrides_and_runs_when_it_does_not() {
    let cfg = AsmcConfig::default();
    assert!(cfg.freeze_when_overridden);
    // The filter stops the robot: every command overridden -> the gains never move.
    let frozen = held(&cfg, |_| Command::ZERO, 200);
    assert_eq!(frozen, [0.0, 0.0]);
    // Applied as commanded: the gains adapt (the errors grow as the reference leaves).
    let free = held(&cfg, |u| u, 200);
    assert!(free[0] > 0.0 && free[1] > 0.0, "{free:?}");
    // The paper's law adapts whatever was applied.
    let paper = held(&AsmcConfig::paper(), |_| Command::ZERO, 200);
    assert!(paper[0] > 0.0, "{paper:?}");
}

#[test]
fn overridden_compares_nominal_and_applied_componentwise() {
    let u = Command::new(1.5, -0.3);
    assert!(!overridden(u, u));
    assert!(overridden(u, Command::new(1.4, -0.3)));
    assert!(overridden(u, Command::new(1.5, -0.2)));
    // Box clipping counts: a nominal beyond the limit, applied at the limit.
    assert!(overridden(Command::new(9.0, 0.0), Command::new(3.5, 0.0)));
    assert!(overridden(Command::new(f64::NAN, 0.0), Command::ZERO));
}
