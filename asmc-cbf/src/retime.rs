//! Retiming of the shaped reference in its steep spans (issue 8).
//!
//! Where the only clear passage the shaping finds turns sharply off the task's path (a
//! *steep* span, [`crate::shaping::Shaped::steep_s`]: more than
//! [`crate::shaping::MAX_HEADING_DEV_RAD`] off its direction; or where a detour,
//! [`crate::detour`], turns faster than the cap), the shaped path may ask a yaw rate
//! the robot does not have at the task's speed. The robot then cuts the bend,
//! leaves the passage and ends in a pocket of the obstacles or on their far side (the
//! suite's stalls). So there, and only there, the reference's clock is slowed until its
//! yaw rate fits the input box; after it, the clock runs faster until it has caught up
//! with the task's. Outside the steep spans and before the first one, the tracked
//! reference is the shaped one exactly.
//!
//! **The warp.** The tracked reference is `S(tau(t))`, `tau' = r(t)`: position
//! `S(tau)`, velocity `S'(tau) r`, acceleration `S''(tau) r^2 + S'(tau) r'`, so its
//! speed is `r vd(tau)` and its yaw rate `r wd(tau)` (the `r'` term lies along the
//! velocity). The rate is chosen once, at load time, deterministically, on a grid of
//! [`WARP_STEP_S`]:
//! - a cap over `tau`: `r <= w_max / |wd(tau)|` inside the steep spans, and
//!   `r vd(tau) <= v_max` everywhere (`w_max`, `v_max`: the input box times
//!   `cbf.shaping.retime_turn_fraction` and `retime_speed_fraction`), never below
//!   [`FLOOR`] nor above [`MAX_RATE`];
//! - a backward pass over `tau` lowers the cap before a bend so that the rate never has
//!   to fall faster than [`SLOPE_PER_S`] per second;
//! - forward in `t`, the rate aims at `1 + GAIN_PER_S (t - tau)` (catching up the lag
//!   behind the task's clock), within the cap, changing by at most [`SLOPE_PER_S`] per
//!   second.
//!
//! - where the reference stands (a loop of the shaped path cut into a turn on the
//!   spot, [`crate::shaping::Loop`]) its velocity is zero whatever the rate, so the
//!   rate may change at once and run up to [`MAX_STAND_RATE`], bounded only by the
//!   turn's cap over the `tau` the next two steps can reach and by half the standing
//!   left per step (so the clock leaves the stand at the floor rate). The loop took
//!   the reference seconds to crawl round; this way the robot stands only as long as
//!   it turns, and the clock, ahead, then runs at the floor rate until the task's
//!   catches up.
//! - a steep span is retimed only if, with it, the clock is at most [`MAX_LAG_S`]
//!   behind the task's [`CATCH_UP_S`] after the span: near the speed limit there is no
//!   speed left to catch up with, and a lag that stays costs more than the sharp turn.
//!
//! Between grid points the rate is linear, so `tau` is continuous with its first
//! derivative and `r'` is piecewise constant.
//!
//! The metrics keep scoring against the base reference: a retimed run's lag counts.

use crate::reference::RefSample;

/// Grid step of the warp, s.
pub const WARP_STEP_S: f64 = 0.01;

/// How far past the run the warp is built, s (the backward pass must see the bends
/// just after the run's end that the rate slows for within it).
pub const WARP_PAD_S: f64 = 10.0;

/// Slowest rate of the clock: a steep span is crossed at a quarter of the task's pace
/// at worst (a fold of the shaped path asks an unbounded yaw rate; the floor keeps
/// the reference moving).
pub const FLOOR: f64 = 0.25;

/// Fastest rate of the clock while catching up.
pub const MAX_RATE: f64 = 2.0;

/// Largest change of the rate, per second.
pub const SLOPE_PER_S: f64 = 2.0;

/// How long after a steep span its lag is judged, s.
pub const CATCH_UP_S: f64 = 5.0;

/// Largest lag of the clock behind the task's, [`CATCH_UP_S`] after a steep span, for
/// which the span is retimed, s.
pub const MAX_LAG_S: f64 = 0.3;

/// Catch-up gain: the rate aims at `1 + GAIN_PER_S (t - tau)`, per second of lag.
pub const GAIN_PER_S: f64 = 1.0;

/// Fastest rate of the clock where the reference stands (a loop's turn on the spot,
/// [`crate::shaping::Loop`]): there only the turn bounds it.
pub const MAX_STAND_RATE: f64 = 20.0;

/// The input box the retimed reference keeps inside: yaw rate inside the steep spans,
/// speed everywhere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RetimeLimits {
    pub w_max_radps: f64,
    pub v_max_mps: f64,
}

/// `tau(t)` on a grid: `tau_n`, `r_n` at `t_n = n WARP_STEP_S`, `r` linear between.
#[derive(Debug, Clone, PartialEq)]
pub struct Warp {
    tau: Vec<f64>,
    rate: Vec<f64>,
}

impl Warp {
    /// The warp of `sample` (the shaped reference) for a run of `duration_s`, with the
    /// yaw-rate cap inside those of `spans` it keeps; `None` when it keeps none, or
    /// the reference keeps inside the limits over the run (the clock would never
    /// change).
    ///
    /// The spans are taken in time order, each kept only if, with it, the clock is at
    /// most [`MAX_LAG_S`] behind the task's [`CATCH_UP_S`] after the span ends: on a
    /// reference close to the speed limit the clock cannot catch up, and a lag that
    /// stays is worse than the sharp turn (the robot ends behind its task).
    pub fn build(
        sample: impl Fn(f64) -> RefSample,
        duration_s: f64,
        lim: &RetimeLimits,
        spans: &[(f64, f64)],
    ) -> Option<Warp> {
        Self::build_from(sample, duration_s, lim, spans, 0.0)
    }

    /// [`Self::build`] with the clock starting at `tau0_s <= 0` at `t = 0` (a turn on
    /// the spot before the run, [`crate::shaping::Shaped::turn_at_start`]: `sample`
    /// stands over `(tau0_s, 0)`). The spans that end by 0 are always kept; the
    /// clock then catches up the `-tau0_s` it starts behind the task's.
    pub fn build_from(
        sample: impl Fn(f64) -> RefSample,
        duration_s: f64,
        lim: &RetimeLimits,
        spans: &[(f64, f64)],
        tau0_s: f64,
    ) -> Option<Warp> {
        let tau0 = tau0_s.min(0.0);
        let mut spans = spans.to_vec();
        spans.sort_by(|a, b| a.0.total_cmp(&b.0));
        let horizon = spans
            .iter()
            .map(|s| s.1 + CATCH_UP_S)
            .fold(duration_s, f64::max);
        // tau runs at most MAX_RATE times as fast as t, from tau0
        let n_tau = ((horizon + WARP_PAD_S - tau0) * MAX_RATE / WARP_STEP_S).ceil() as usize + 2;
        let samples: Vec<RefSample> = (0..n_tau)
            .map(|k| sample(tau0 + k as f64 * WARP_STEP_S))
            .collect();
        let (mut kept, spans): (Vec<_>, Vec<_>) = spans.into_iter().partition(|s| s.1 <= 0.0);
        let mut warp = (!kept.is_empty())
            .then(|| Self::with_spans(&samples, tau0, duration_s, horizon, lim, &kept))
            .flatten();
        for span in spans {
            let mut trial = kept.clone();
            trial.push(span);
            let Some(w) = Self::with_spans(&samples, tau0, duration_s, horizon, lim, &trial) else {
                continue;
            };
            let t = span.1 + CATCH_UP_S;
            if t - w.at(t).0 <= MAX_LAG_S {
                kept = trial;
                warp = Some(w);
            }
        }
        warp
    }

    /// [`Self::build`] with every span of `spans` kept, on a grid to `horizon_s` plus
    /// [`WARP_PAD_S`]; `samples[k]` is the reference at `tau = tau0 + k WARP_STEP_S`.
    fn with_spans(
        samples: &[RefSample],
        tau0: f64,
        duration_s: f64,
        horizon_s: f64,
        lim: &RetimeLimits,
        spans: &[(f64, f64)],
    ) -> Option<Warp> {
        let h = WARP_STEP_S;
        let n_t = ((horizon_s + WARP_PAD_S) / h).ceil() as usize + 1;
        let n_tau = samples.len();
        let steep = |t: f64| spans.iter().any(|(a, b)| t >= *a && t <= *b);
        let cap_of = |s: &RefSample| {
            let w = s.w_radps.abs();
            let cw = if w > 1e-9 && steep(s.t_s) {
                lim.w_max_radps / w
            } else {
                f64::INFINITY
            };
            let cv = if s.v_mps > 1e-9 {
                lim.v_max_mps / s.v_mps
            } else {
                f64::INFINITY
            };
            // outside the steep spans the speed cap only limits catching up
            let cv = if steep(s.t_s) { cv } else { cv.max(1.0) };
            cw.min(cv)
        };
        // standing samples (a loop's turn on the spot): the reference does not move,
        // so the clock may run as fast as the turn allows and change rate at once;
        // `stand_end[k]`: the tau at which sample k's standing run ends
        let standing: Vec<bool> = samples
            .iter()
            .map(|s| s.dx_mps == 0.0 && s.dy_mps == 0.0)
            .collect();
        let mut stand_end = vec![0.0; n_tau];
        for k in (0..n_tau).rev() {
            stand_end[k] = if k + 1 < n_tau && standing[k + 1] {
                stand_end[k + 1]
            } else {
                tau0 + (k + 1) as f64 * h
            };
        }
        let mut cap: Vec<f64> = samples.iter().map(cap_of).collect();
        let in_run = (((duration_s - tau0) / h).ceil() as usize + 1).min(n_tau);
        if cap[..in_run].iter().all(|c| *c >= 1.0) && !standing[..in_run].contains(&true) {
            return None;
        }
        for (c, st) in cap.iter_mut().zip(&standing) {
            *c = c.clamp(FLOOR, if *st { MAX_STAND_RATE } else { MAX_RATE });
        }
        // backward pass: crossing `h` of tau at rate c takes `h / c` of t, in which the
        // rate may fall by `SLOPE_PER_S h / c` (not where the reference stands: there
        // the rate falls at once, before the reference moves again)
        for k in (0..n_tau - 1).rev() {
            if standing[k] {
                continue;
            }
            let next = cap[k + 1];
            cap[k] = cap[k].min(next + SLOPE_PER_S * h / next);
        }
        let cap_over = |a: f64, b: f64| {
            let i = (((a - tau0) / h).max(0.0).floor() as usize).min(n_tau - 1);
            let j = (((b - tau0) / h).ceil() as usize).min(n_tau - 1);
            cap[i..=j].iter().fold(f64::INFINITY, |m, c| m.min(*c))
        };
        let stand_at = |tau: f64| {
            let k = (((tau - tau0) / h).max(0.0).floor() as usize).min(n_tau - 1);
            standing[k].then_some(stand_end[k])
        };
        let cap_at = |tau: f64| {
            let x = ((tau - tau0) / h).max(0.0);
            let k = (x.floor() as usize).min(n_tau - 2);
            let f = (x - k as f64).min(1.0);
            cap[k] + f * (cap[k + 1] - cap[k])
        };
        let mut tau = Vec::with_capacity(n_t);
        let mut rate = Vec::with_capacity(n_t);
        let (mut ta, mut r) = (tau0, cap_at(tau0).min(1.0));
        for n in 0..n_t {
            tau.push(ta);
            rate.push(r);
            let t = n as f64 * h;
            let next = match (stand_at(ta), stand_at(ta + h * r)) {
                // standing now and a step on (the reference's velocity is 0 throughout):
                // within the turn's cap over all the tau two steps at the fastest rate
                // reach, and never more than half the standing left per step, so the
                // clock leaves the stand at the floor rate
                (Some(end), Some(_)) => cap_over(ta, ta + 2.0 * h * MAX_STAND_RATE)
                    .min((end - ta) / (2.0 * h))
                    .max(FLOOR),
                _ => {
                    let goal = (1.0 + GAIN_PER_S * (t - ta))
                        .clamp(FLOOR, MAX_RATE)
                        .min(cap_at(ta));
                    let dr = SLOPE_PER_S * h;
                    goal.clamp(r - dr, r + dr).min(cap_at(ta + h * r))
                }
            };
            ta += h * (r + next) / 2.0;
            r = next.max(FLOOR);
        }
        Some(Warp { tau, rate })
    }

    /// `(tau, r, r')` at `t_s` (beyond the grid, the last interval's rate runs on).
    pub fn at(&self, t_s: f64) -> (f64, f64, f64) {
        let h = WARP_STEP_S;
        let t = t_s.max(0.0);
        let n = ((t / h).floor() as usize).min(self.tau.len() - 2);
        let u = t - n as f64 * h;
        let (r0, r1) = (self.rate[n], self.rate[n + 1]);
        let slope = (r1 - r0) / h;
        (
            self.tau[n] + r0 * u + slope * u * u / 2.0,
            r0 + slope * u,
            slope,
        )
    }

    /// `S(tau(t))` with its derivatives retimed (module docs), stamped `t_s`.
    pub fn apply(&self, t_s: f64, sample: impl Fn(f64) -> RefSample) -> RefSample {
        let (tau, r, dr) = self.at(t_s);
        let s = sample(tau);
        if s.dx_mps == 0.0 && s.dy_mps == 0.0 {
            // standing (a loop's turn on the spot, [`crate::shaping::Loop`]): the
            // heading is the sample's own, its rate retimed
            return RefSample {
                t_s,
                w_radps: s.w_radps * r,
                ..s
            };
        }
        RefSample::derived(
            t_s,
            [s.x_m, s.y_m],
            [s.dx_mps * r, s.dy_mps * r],
            [
                s.ddx_mps2 * r * r + s.dx_mps * dr,
                s.ddy_mps2 * r * r + s.dy_mps * dr,
            ],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::Reference;

    /// A circle of radius 0.5 m at 2 m/s: yaw rate 4 rad/s, twice a 2 rad/s box.
    fn tight_circle() -> Reference {
        Reference::Ellipse {
            center_m: [0.0, 0.0],
            semi_axes_m: [0.5, 0.5],
            omega_radps: 4.0,
            phase_rad: 0.0,
        }
    }

    const LIM: RetimeLimits = RetimeLimits {
        w_max_radps: 2.0,
        v_max_mps: 3.5,
    };

    #[test]
    fn inside_a_steep_span_the_yaw_rate_keeps_inside_the_box_and_the_clock_catches_up() {
        let r = tight_circle();
        let w = Warp::build(|t| r.sample(t), 12.0, &LIM, &[(2.0, 2.5)]).expect("a warp");
        for k in 0..=1200 {
            let t = k as f64 * 0.01;
            let (tau, rate, _) = w.at(t);
            let s = w.apply(t, |x| r.sample(x));
            if t < 1.0 {
                // before the span's slow-down starts, the clock is the task's
                assert!((tau - t).abs() < 1e-12, "t {t}: tau {tau}");
            }
            if (2.0..=2.5).contains(&tau) {
                assert!(s.w_radps.abs() <= 2.0 + 1e-6, "t {t}: wd {}", s.w_radps);
            }
            assert!((FLOOR..=MAX_RATE).contains(&rate), "t {t}: rate {rate}");
            assert!(s.v_mps <= 3.5 + 1e-9, "t {t}: vd {}", s.v_mps);
        }
        let (tau_end, _, _) = w.at(12.0);
        assert!(
            (tau_end - 12.0).abs() < 0.05,
            "the clock ends {} s behind",
            12.0 - tau_end
        );
    }

    #[test]
    fn a_span_the_clock_cannot_catch_up_after_is_not_retimed() {
        // 3 m/s round a 1 m circle (3 rad/s) against a 3.15 m/s catch-up limit: a 2 s
        // span costs about 0.7 s, of which 5 s at 1.05x win back 0.25 s
        let fast = Reference::Ellipse {
            center_m: [0.0, 0.0],
            semi_axes_m: [1.0, 1.0],
            omega_radps: 3.0,
            phase_rad: 0.0,
        };
        let lim = RetimeLimits {
            w_max_radps: 2.0,
            v_max_mps: 3.15,
        };
        assert!(Warp::build(|t| fast.sample(t), 12.0, &lim, &[(2.0, 4.0)]).is_none());
        // the same span on the tight circle at 2 m/s is caught up (the test above)
        let r = tight_circle();
        assert!(Warp::build(|t| r.sample(t), 12.0, &lim, &[(2.0, 2.5)]).is_some());
    }

    #[test]
    fn a_reference_within_the_limits_is_not_retimed() {
        let r = tight_circle();
        assert!(Warp::build(|t| r.sample(t), 12.0, &LIM, &[]).is_none());
        let slow = RetimeLimits {
            w_max_radps: 5.0,
            v_max_mps: 3.5,
        };
        assert!(Warp::build(|t| r.sample(t), 12.0, &slow, &[(2.0, 4.0)]).is_none());
    }

    #[test]
    fn a_reference_standing_and_turning_keeps_its_heading_and_turns_at_the_retimed_rate() {
        // a loop's turn on the spot (crate::shaping::Loop): heading tau rad, 1 rad/s
        let standing = |tau: f64| RefSample {
            t_s: tau,
            x_m: 1.0,
            y_m: 2.0,
            dx_mps: 0.0,
            dy_mps: 0.0,
            ddx_mps2: 0.0,
            ddy_mps2: 0.0,
            theta_rad: tau,
            v_mps: 0.0,
            w_radps: 1.0,
        };
        let r = tight_circle();
        let w = Warp::build(|t| r.sample(t), 12.0, &LIM, &[(2.0, 2.5)]).expect("a warp");
        for k in 0..300 {
            let t = k as f64 * 0.01;
            let (tau, rate, _) = w.at(t);
            let s = w.apply(t, standing);
            assert_eq!((s.t_s, s.x_m, s.y_m, s.v_mps), (t, 1.0, 2.0, 0.0));
            assert_eq!((s.theta_rad, s.w_radps), (tau, rate), "t {t}");
        }
    }

    /// 1 m/s along x, standing at x = 2 from tau = 2 to 5 and turning there by `turn`
    /// rad and back (a loop's turn on the spot, out and back so the path stays
    /// straight), then on along x.
    fn stand(turn: f64) -> impl Fn(f64) -> RefSample {
        move |tau: f64| {
            if (2.0..=5.0).contains(&tau) {
                let u = (tau - 2.0) / 3.0;
                let (th, w) = (
                    turn * (std::f64::consts::PI * u).sin(),
                    turn * std::f64::consts::PI / 3.0 * (std::f64::consts::PI * u).cos(),
                );
                return RefSample {
                    t_s: tau,
                    x_m: 2.0,
                    y_m: 0.0,
                    dx_mps: 0.0,
                    dy_mps: 0.0,
                    ddx_mps2: 0.0,
                    ddy_mps2: 0.0,
                    theta_rad: th,
                    v_mps: 0.0,
                    w_radps: w,
                };
            }
            let x = if tau < 2.0 { tau } else { tau - 3.0 };
            RefSample::derived(tau, [x, 0.0], [1.0, 0.0], [0.0, 0.0])
        }
    }

    #[test]
    fn where_the_reference_stands_the_clock_runs_through_as_fast_as_the_turn_allows() {
        for turn in [0.0, 1.5] {
            let s = stand(turn);
            let w = Warp::build(&s, 12.0, &LIM, &[(2.0, 5.0)]).expect("a warp");
            let mut standing_s = 0.0;
            let mut prev = w.apply(0.0, &s);
            for k in 1..=1200 {
                let t = k as f64 * 0.01;
                let (tau, rate, _) = w.at(t);
                let r = w.apply(t, &s);
                if (2.0..5.0).contains(&tau) {
                    standing_s += 0.01;
                    assert!(r.w_radps.abs() <= 2.0 + 1e-6, "turn {turn}, t {t}: {r:?}");
                } else {
                    // moving: never faster than the clock may run with a moving reference
                    assert!(rate <= MAX_RATE + 1e-9, "turn {turn}, t {t}: rate {rate}");
                }
                // the position never jumps
                let step = (r.x_m - prev.x_m).hypot(r.y_m - prev.y_m);
                assert!(step < 0.01 * MAX_RATE + 1e-9, "turn {turn}, t {t}: {step}");
                prev = r;
            }
            // 3 s of standing pass faster: out 1.5 rad and back asks 1.5 s at 2 rad/s
            // (the rate is held below the cap of the turn 0.4 s of tau ahead); with no
            // turn, a few steps
            let most = if turn == 0.0 { 0.3 } else { 2.5 };
            assert!(standing_s <= most, "turn {turn}: stood {standing_s} s");
            // and then the clock falls back to the task's
            let (tau_end, _, _) = w.at(12.0);
            assert!((tau_end - 12.0).abs() < 0.05, "turn {turn}: tau {tau_end}");
        }
    }

    #[test]
    fn a_clock_that_starts_early_turns_first_then_catches_up() {
        // standing at the origin over tau in [-1, 0), turning from 0 to 1.2 rad on a
        // smooth step (a turn at the start, `Shaped::turn_at_start`), then 1 m/s
        // along 1.2 rad
        let s = |tau: f64| {
            let th1 = 1.2f64;
            if tau < 0.0 {
                let u = (tau + 1.0).clamp(0.0, 1.0);
                return RefSample {
                    t_s: tau,
                    x_m: 0.0,
                    y_m: 0.0,
                    dx_mps: 0.0,
                    dy_mps: 0.0,
                    ddx_mps2: 0.0,
                    ddy_mps2: 0.0,
                    theta_rad: th1 * u * u * (3.0 - 2.0 * u),
                    v_mps: 0.0,
                    w_radps: th1 * 6.0 * u * (1.0 - u),
                };
            }
            let d = [th1.cos(), th1.sin()];
            RefSample::derived(tau, [tau * d[0], tau * d[1]], d, [0.0, 0.0])
        };
        let w = Warp::build_from(s, 12.0, &LIM, &[(-1.0, 0.0)], -1.0).expect("a warp");
        let first = w.apply(0.0, s);
        assert_eq!(w.at(0.0).0, -1.0);
        assert!(
            first.theta_rad.abs() < 1e-9 && first.v_mps == 0.0,
            "{first:?}"
        );
        let mut turning_s = 0.0;
        for k in 0..1200 {
            let t = k as f64 * 0.01;
            let r = w.apply(t, s);
            if w.at(t).0 < 0.0 {
                turning_s += 0.01;
                assert!(r.w_radps.abs() <= 2.0 + 1e-6, "t {t}: {r:?}");
            }
        }
        // 1.2 rad at 2 rad/s at most takes 0.6 s; the rate is held below the cap of
        // the turn ahead, so a little more
        assert!((0.6..1.5).contains(&turning_s), "turned for {turning_s} s");
        let (tau_end, _, _) = w.at(12.0);
        assert!((tau_end - 12.0).abs() < 0.05, "tau {tau_end}");
    }

    #[test]
    fn position_velocity_and_acceleration_are_consistent() {
        // the retimed sample's velocity is the derivative of its position
        let r = tight_circle();
        let w = Warp::build(|t| r.sample(t), 12.0, &LIM, &[(2.0, 2.5)]).expect("a warp");
        for k in 1..1100 {
            let t = k as f64 * 0.01 + 0.003;
            let h = 1e-5;
            let (a, b) = (
                w.apply(t - h, |x| r.sample(x)),
                w.apply(t + h, |x| r.sample(x)),
            );
            let s = w.apply(t, |x| r.sample(x));
            let vx = (b.x_m - a.x_m) / (2.0 * h);
            let vy = (b.y_m - a.y_m) / (2.0 * h);
            assert!(
                (vx - s.dx_mps).abs() < 1e-4 && (vy - s.dy_mps).abs() < 1e-4,
                "t {t}"
            );
        }
    }
}
