//! The reference governor (issue 8): the tracked reference's clock waits for a robot
//! that has fallen behind it along the track, and catches up once the robot is back.
//!
//! **Why.** The shaping ([`crate::shaping`]) and its retiming ([`crate::retime`]) are
//! planned once, at load time, for a robot that is on its reference. When the safety
//! filter brakes the robot at a circle, or a turn costs it ground, the robot falls
//! behind; a time-indexed tracking law then drives it at the speed limit along the
//! chord to where the reference is *now*, and on a shaped reference that chord cuts the
//! passage: the robot turns wider than the bend it is late for, reaches the far side of
//! a circle or a pocket the reference goes round, and stalls there (the suite's fast
//! `paper_ellipse` loop-outs and its wrong-side pockets). The governor keeps the
//! reference the robot tracks near the robot instead, so the robot follows the passage
//! in order; the time it loses is then won back where the reference and the speed limit
//! leave room for it.
//!
//! **Off by default** (`cbf.shaping.govern`, an experiment). On the suite it fixes
//! stalls of that kind, and makes more of another: on a reference near the speed limit
//! (the paper's ellipse runs at up to 3 m/s against `v_max` 3.5) the clock cannot win
//! back what it waited, so a robot that follows its passage ends more than 1.5 m
//! behind, where the ungoverned robot had caught up along a clear chord (README,
//! "Safety layer", for the counts).
//!
//! **The law** (once per control period `dt`, deterministic, from what the controller
//! stage has: the time `t` and the measured pose `p`). The governor keeps a lag `L >= 0`
//! of its clock behind the task's, 0 at the start, and a clock rate `g`, 1 at the start.
//! The tracked sample is the shaped (and retimed) reference `R` at `t - L`, its
//! velocity times `g` and its acceleration times `g^2`. With `e` the robot's distance
//! behind that sample along its tangent (`(R - p) . (cos thd, sin thd)`):
//! - catch-up goal `up = min(1 + GAIN_PER_S L, MAX_RATE, v_max / vd)`, at least
//!   `FLOOR` (the retiming's constants, [`crate::retime`]: the clock runs at most twice
//!   as fast as the task's and never asks more than `v_max`);
//! - if `e > DEAD_BAND_M`, the goal is `min(up, max(FLOOR, 1 - SLOW_PER_M (e -
//!   DEAD_BAND_M)))`: the further behind, the slower the reference moves on, down to a
//!   quarter of its pace (it never stands: a robot the filter holds at a wall still
//!   sees its reference leave, and a blocked run still ends, as it must);
//! - `g` moves towards the goal by at most `SLOPE_PER_S dt` per period, and `L` grows
//!   by `dt (1 - (g_old + g_new) / 2)` (the trapezoid of the rate).
//!
//! When the lag is back below 1e-9 s with the rate within 1e-9 of 1, both snap back to
//! exactly 0 and 1: outside its episodes the governed reference *is* the ungoverned one,
//! bit for bit (a run whose robot never falls `DEAD_BAND_M` behind is unchanged). A
//! period whose time is more than one `dt` after the last one's (a live tick the stage
//! missed) advances the clock by the missed periods at the last rate first.
//!
//! **Replans from the robot** (`cbf.shaping.replan`, on by default since 2026-12-24:
//! on the suite's seeds 1 to 64 they fix three stalls and make one, README, "Safety
//! layer"; not with the clock above: a config error). The shaping plans once, from the task's
//! reference; a robot the filter made late or pushed aside is then somewhere the plan
//! never looked from, and tracking a sample that has moved on drives it along the
//! straight line to it, round the near side of whatever is in between (the suite's
//! wrong-side pockets and loop-outs). So, in a period in which the measured robot is
//! more than [`REPLAN_TRIGGER_M`] from its tracked sample (and [`REPLAN_COOLDOWN_S`]
//! after the last attempt), the governor plans a path in the plane from where the
//! robot is back onto the tracked reference: the window runs from now to the first
//! sample at least [`REPLAN_MIN_S`] on (longer for a robot far behind: long enough to
//! close the distance at half the speed cap) that lies clear of every pass circle, at
//! most [`REPLAN_MAX_S`]; [`crate::detour::replan`] searches it as a detour is searched
//! (the pass circles, the speed cap, the bend limit widened to reach the robot) with
//! the start at the robot and its moves inside the cone of headings the robot can
//! turn to from its own (`retime_turn_fraction` of `plant.w_max_radps`), and smooths
//! it with the displacement pinned to the robot's offset at the start and to zero at
//! the end. The search runs on a thread of its own and is taken up in the first
//! period [`REPLAN_DELAY_S`] after the one that started it (five periods at 50 Hz):
//! the period that starts it answers on time, and every executor takes it up in the
//! same period, so they stay equal (a realtime stage whose search is not done by
//! then waits for it, a late answer the plant's failsafe covers; the search takes
//! tens of ms, `cargo bench -p controller-proc --bench replan`). Until the window's
//! Gaussians have died out, the robot tracks the tracked reference plus that
//! displacement; then the tracked reference again. The sample in the period it is
//! taken up is where the path has the robot by then, which it left from
//! [`REPLAN_DELAY_S`] before. No path (the corridor closed, the robot boxed in)
//! leaves the last one in place. A robot that never gets that far from its sample
//! tracks the tracked reference bit for bit.
//!
//! **The guarantee is untouched.** The governor changes only the reference the nominal
//! controller tracks; the safety filter's rows, and so its forward invariance
//! ([`crate::layer`]), do not depend on it. The metrics keep scoring against the task's
//! reference: a governed run's lag counts.
//!
//! **Where it runs.** Every executor that tracks the shaped reference runs the same
//! governor on the same inputs: the lab loop, the controller stage (`controller-proc`,
//! so a lockstep live run equals `lab sim` bit for bit), `lab replay`, and the HIL
//! gateway (on the host side: the board tracks the sample the host sends). The plots
//! run it again over the log's measured poses to draw the reference as it was tracked.

use crate::detour::{self, Detour};
use crate::geometry::Pose;
use crate::reference::RefSample;
use crate::retime::{FLOOR, GAIN_PER_S, MAX_RATE, SLOPE_PER_S};
use crate::shaping::{PassCircle, GRID_S};
use crate::Scenario;
use std::sync::Arc;
use std::thread::JoinHandle;

/// How far the robot may be behind its tracked sample along the track before the
/// governed clock slows, m.
pub const DEAD_BAND_M: f64 = 0.25;

/// How much the clock slows per metre behind beyond [`DEAD_BAND_M`], 1/m (so at 0.625 m
/// behind it runs at [`FLOOR`]).
pub const SLOW_PER_M: f64 = 2.0;

/// How far the measured robot may be from its tracked sample before a replan, m.
pub const REPLAN_TRIGGER_M: f64 = 0.5;

/// Farthest the robot may be from the tracked reference's sample for a replan, m (the
/// search's cost grows with the square of it; a robot further off is held at a wall,
/// or lost).
pub const REPLAN_MAX_OFF_M: f64 = 3.0;

/// Least time between two replans, s; after a replan that found no path the wait
/// doubles, up to [`REPLAN_MAX_WAIT_S`], and a replan that finds one resets it.
pub const REPLAN_COOLDOWN_S: f64 = 1.0;
pub const REPLAN_MAX_WAIT_S: f64 = 8.0;

/// How long after the period it starts in a replan is taken up, s: the search runs
/// on a thread of its own meanwhile, so the period that starts it answers on time,
/// and every executor takes it up in the same period (five 50 Hz periods; the
/// search takes tens of ms, `cargo bench -p controller-proc --bench replan`).
pub const REPLAN_DELAY_S: f64 = 0.1;

/// Shortest and longest replan window, s: it ends at the first sample at least
/// [`REPLAN_MIN_S`] on that lies outside every pass circle.
pub const REPLAN_MIN_S: f64 = 2.0;
pub const REPLAN_MAX_S: f64 = 10.0;

/// Lag and rate this close to 0 and 1 snap back to exactly 0 and 1.
const SNAP: f64 = 1e-9;

/// The governed clock of one run, and its replans from the robot (module docs). With
/// both off (`cbf.shaping.govern` and `cbf.shaping.replan` false, or no preview), it
/// passes the scenario's tracked reference through unchanged.
#[derive(Debug)]
pub struct Governor {
    on: bool,
    dt_s: f64,
    v_max_mps: f64,
    /// How far the governed clock is behind the task's, s.
    lag_s: f64,
    /// Its rate.
    rate: f64,
    /// The time of the last period, s.
    last_t_s: Option<f64>,
    /// The replans from the robot (`cbf.shaping.replan`), when on.
    replan: Option<Box<Replanner>>,
}

/// The replans of one run (module docs).
#[derive(Debug)]
struct Replanner {
    /// The scenario, shared with the searches' threads.
    scenario: Arc<Scenario>,
    /// The scenario's pass circles ([`Scenario::pass_circles`]), built once.
    circles: Arc<[PassCircle]>,
    /// The displacement of the tracked reference the last replan gave.
    active: Option<Detour>,
    /// The replan under way, if any.
    pending: Option<Pending>,
    /// No replan before this time, s.
    next_s: f64,
    /// The wait after the next attempt, s.
    wait_s: f64,
    /// Replans so far.
    count: usize,
}

/// A replan started in the period at `start_s`, taken up in the first period at or
/// after `apply_s` ([`REPLAN_DELAY_S`] on).
#[derive(Debug)]
struct Pending {
    start_s: f64,
    apply_s: f64,
    job: Job,
}

/// A replan's search: on its own thread, or its answer when no thread could be
/// started and it ran in the period, or taken.
#[derive(Debug)]
enum Job {
    Thread(JoinHandle<Option<Detour>>),
    Done(Option<Detour>),
}

impl Pending {
    /// The search's answer, waiting for it if it is still running (a search that
    /// panicked counts as no path).
    fn take(&mut self) -> Option<Detour> {
        match std::mem::replace(&mut self.job, Job::Done(None)) {
            Job::Thread(job) => job.join().ok().flatten(),
            Job::Done(d) => d,
        }
    }
}

impl Drop for Pending {
    /// A run that ends with a replan under way waits for it, so no search outlives
    /// its governor.
    fn drop(&mut self) {
        self.take();
    }
}

impl Replanner {
    /// The tracked reference at `t_s` with the active replan's displacement.
    fn sample(&self, s: &Scenario, t_s: f64) -> RefSample {
        let base = s.tracked_sample(t_s);
        let Some(d) = &self.active else {
            return base;
        };
        if t_s > d.hi_s {
            return base;
        }
        let [d0, d1, d2] = d.displacement(t_s);
        let v = [base.dx_mps + d1[0], base.dy_mps + d1[1]];
        if v[0] == 0.0 && v[1] == 0.0 {
            return RefSample {
                x_m: base.x_m + d0[0],
                y_m: base.y_m + d0[1],
                ..base
            };
        }
        RefSample::derived(
            t_s,
            [base.x_m + d0[0], base.y_m + d0[1]],
            v,
            [base.ddx_mps2 + d2[0], base.ddy_mps2 + d2[1]],
        )
    }

    /// Start a plan from the robot at `at` at `t_s` under the speed cap `v_max_mps`
    /// ([`plan_from`]) on a thread of its own (or here, when no thread can be
    /// started), to be taken up [`REPLAN_DELAY_S`] on.
    fn start(&mut self, t_s: f64, at: &Pose, v_max_mps: f64) {
        let (s, circles, at) = (Arc::clone(&self.scenario), Arc::clone(&self.circles), *at);
        let search = move || plan_from(&s, &circles, t_s, &at, v_max_mps);
        let job = match std::thread::Builder::new()
            .name("replan".into())
            .spawn(search.clone())
        {
            Ok(job) => Job::Thread(job),
            Err(_) => Job::Done(search()),
        };
        self.pending = Some(Pending {
            start_s: t_s,
            apply_s: t_s + REPLAN_DELAY_S,
            job,
        });
    }

    /// Take up the replan under way if its time has come (`t_s` at or after its
    /// `apply_s`): a path becomes the active displacement and resets the wait, no
    /// path doubles it.
    fn collect(&mut self, t_s: f64) {
        let due = self
            .pending
            .as_ref()
            .is_some_and(|p| t_s >= p.apply_s - 1e-9);
        if !due {
            return;
        }
        let mut pending = self.pending.take().expect("due");
        match pending.take() {
            Some(d) => {
                self.active = Some(d);
                self.count += 1;
                self.wait_s = REPLAN_COOLDOWN_S;
                self.next_s = pending.start_s + self.wait_s;
            }
            None => {
                // no path: try again later, later each time (a robot held at a wall
                // whose reference runs on has none for as long as it is held)
                self.next_s = pending.start_s + self.wait_s;
                self.wait_s = (2.0 * self.wait_s).min(REPLAN_MAX_WAIT_S);
            }
        }
    }
}

/// The replan from the robot at `at` at `t_s` under the speed cap `v_max_mps`
/// (module docs): its window of `s`'s tracked reference, searched and smoothed round
/// `circles` ([`detour::replan`]); `None` when the robot is too far off, no window end
/// is clear of the circles, or no path exists.
fn plan_from(
    s: &Scenario,
    circles: &[PassCircle],
    t_s: f64,
    at: &Pose,
    v_max_mps: f64,
) -> Option<Detour> {
    let p = [at.x_m, at.y_m];
    // the search's end cell must be free of its grown circles
    let outside = |r: &RefSample| {
        circles.iter().all(|c| {
            (r.x_m - c.center_m[0]).hypot(r.y_m - c.center_m[1])
                > c.radius_m + detour::SLACK_M + detour::CELL_M
        })
    };
    // long enough to close the distance at half the speed cap
    let r0 = s.tracked_sample(t_s);
    let off = (p[0] - r0.x_m).hypot(p[1] - r0.y_m);
    if off > REPLAN_MAX_OFF_M {
        return None;
    }
    let least = REPLAN_MIN_S.max(off / (0.5 * v_max_mps));
    let min = (least / GRID_S).round() as usize;
    let max = (REPLAN_MAX_S / GRID_S).round() as usize;
    let mut window = Vec::with_capacity(max + 1);
    window.push(r0);
    for i in 1..=max {
        let r = s.tracked_sample(t_s + i as f64 * GRID_S);
        let done = i >= min && outside(&r);
        window.push(r);
        if done {
            break;
        }
    }
    if !outside(window.last()?) {
        return None;
    }
    let vbar = window.iter().map(|r| r.v_mps).sum::<f64>() / window.len() as f64;
    let shaping = &s.cbf().shaping;
    let sigma = shaping.width_m / vbar.max(0.1);
    let heading = (
        at.theta_rad,
        shaping.retime_turn_fraction * s.plant().w_max_radps,
    );
    detour::replan(
        &window,
        circles,
        p,
        heading,
        shaping.max_offset_m,
        v_max_mps,
        sigma,
    )
}

impl Governor {
    /// The governor of `s`: on when `s` tracks a governed reference
    /// ([`Scenario::governed`]), with `s`'s period and its speed cap
    /// (`cbf.shaping.retime_speed_fraction` of `plant.v_max_mps`).
    pub fn of(s: &Scenario) -> Governor {
        Governor {
            on: s.governed() || s.replans(),
            dt_s: s.dt_s(),
            v_max_mps: s.cbf().shaping.retime_speed_fraction * s.plant().v_max_mps,
            lag_s: 0.0,
            rate: 1.0,
            last_t_s: None,
            replan: s.replans().then(|| {
                Box::new(Replanner {
                    scenario: Arc::new(s.clone()),
                    circles: Scenario::pass_circles(s.cbf(), &s.robust(), s.obstacles()).into(),
                    active: None,
                    pending: None,
                    next_s: f64::NEG_INFINITY,
                    wait_s: REPLAN_COOLDOWN_S,
                    count: 0,
                })
            }),
        }
    }

    /// How many times the governor replanned from the robot (0 when off).
    pub fn replans(&self) -> usize {
        self.replan.as_ref().map_or(0, |r| r.count)
    }

    /// How far the governed clock is behind the task's, s (0 when off).
    pub fn lag_s(&self) -> f64 {
        self.lag_s
    }

    /// The governed clock's rate (1 when off).
    pub fn rate(&self) -> f64 {
        self.rate
    }

    /// The sample the controller tracks in the period at `t_s`, for the robot measured
    /// at `measured`, and the governor's step to the next period (module docs). Off:
    /// [`Scenario::tracked_sample`]`(t_s)`.
    pub fn tracked(&mut self, s: &Scenario, t_s: f64, measured: &Pose) -> RefSample {
        if !self.on {
            return s.tracked_sample(t_s);
        }
        let v_max = self.v_max_mps;
        if let Some(rp) = &mut self.replan {
            rp.collect(t_s);
            let sample = rp.sample(s, t_s);
            let p = [measured.x_m, measured.y_m];
            let off = (sample.x_m - p[0]).hypot(sample.y_m - p[1]);
            if off.is_finite() && off > REPLAN_TRIGGER_M && t_s >= rp.next_s && rp.pending.is_none()
            {
                rp.start(t_s, measured, v_max);
            }
            return sample;
        }
        let dt = self.dt_s;
        // periods missed since the last call run on at the last rate
        if let Some(last) = self.last_t_s {
            let missed = ((t_s - last) / dt).round() - 1.0;
            if missed >= 1.0 && missed.is_finite() {
                self.lag_s += missed * dt * (1.0 - self.rate);
            }
        }
        self.last_t_s = Some(t_s);
        let (lag, g) = (self.lag_s, self.rate);
        let a = s.tracked_sample(t_s - lag);
        let (sin, cos) = a.theta_rad.sin_cos();
        let behind = (a.x_m - measured.x_m) * cos + (a.y_m - measured.y_m) * sin;
        let behind = if behind.is_finite() { behind } else { 0.0 };
        let cap = if a.v_mps > 1e-6 {
            self.v_max_mps / a.v_mps
        } else {
            MAX_RATE
        };
        let up = (1.0 + GAIN_PER_S * lag).min(MAX_RATE).min(cap).max(FLOOR);
        let goal = if behind > DEAD_BAND_M {
            up.min((1.0 - SLOW_PER_M * (behind - DEAD_BAND_M)).clamp(FLOOR, 1.0))
        } else {
            up
        };
        let sample = if lag == 0.0 && g == 1.0 {
            a // the task's clock: the ungoverned sample itself
        } else if a.dx_mps == 0.0 && a.dy_mps == 0.0 {
            // standing (a loop's turn on the spot): the heading is the sample's own
            RefSample {
                t_s,
                w_radps: a.w_radps * g,
                ..a
            }
        } else {
            RefSample::derived(
                t_s,
                [a.x_m, a.y_m],
                [a.dx_mps * g, a.dy_mps * g],
                [a.ddx_mps2 * g * g, a.ddy_mps2 * g * g],
            )
        };
        let next = if goal.is_finite() {
            goal.clamp(g - SLOPE_PER_S * dt, g + SLOPE_PER_S * dt)
        } else {
            g
        };
        self.lag_s += dt * (1.0 - (g + next) / 2.0);
        self.rate = next;
        if self.lag_s.abs() < SNAP && (self.rate - 1.0).abs() < SNAP {
            self.lag_s = 0.0;
            self.rate = 1.0;
        }
        sample
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 1 m/s line for 60 s, the product defaults but `cbf.shaping.govern`, and no
    /// replans from the robot (the clock's tests).
    fn line(govern: bool) -> Scenario {
        Scenario::from_toml_str(
            &format!(
                "[run]\nname = \"g\"\nduration_s = 60.0\n\
                 [reference]\nkind = \"waypoints\"\npoints_m = [[0.0, 0.0], [80.0, 0.0]]\n\
                 speed_mps = 1.0\n[cbf.shaping]\ngovern = {govern}\nreplan = false\n"
            ),
            "g",
        )
        .unwrap()
    }

    fn at(r: &RefSample) -> Pose {
        Pose::new(r.x_m, r.y_m, r.theta_rad)
    }

    /// A 1 m/s line for 30 s past a circle of radius 0.4 at x = 12, on the path, with
    /// replans from the robot on or off.
    fn line_past_a_circle(replan: bool) -> Scenario {
        Scenario::from_toml_str(
            &format!(
                "[run]\nname = \"r\"\nduration_s = 30.0\n\
                 [reference]\nkind = \"waypoints\"\npoints_m = [[0.0, 0.0], [80.0, 0.0]]\n\
                 speed_mps = 1.0\n[cbf.shaping]\nreplan = {replan}\n\
                 [[obstacles]]\ncenter_m = [12.0, 0.0]\nradius_m = 0.4\n"
            ),
            "r",
        )
        .unwrap()
    }

    #[test]
    fn a_robot_on_its_reference_never_replans() {
        let s = line_past_a_circle(true);
        assert!(s.replans() && !s.governed());
        let mut g = s.governor();
        for k in 0..s.steps() {
            let t = s.t_of(k);
            let want = s.tracked_sample(t);
            // 0.4 m off to the side: inside the trigger
            let pose = Pose::new(want.x_m, want.y_m - 0.4, want.theta_rad);
            assert_eq!(g.tracked(&s, t, &pose), want, "t = {t}");
        }
        assert_eq!(g.replans(), 0);
    }

    #[test]
    fn a_robot_far_from_its_sample_gets_a_path_from_where_it_is_round_the_circle_and_back() {
        let s = line_past_a_circle(true);
        let mut g = s.governor();
        let circles = Scenario::pass_circles(s.cbf(), &s.robust(), s.obstacles());
        // at t = 10 the sample is at x = 10; the robot is 1.2 m behind and 0.3 m to the
        // side, on the far side of nothing yet: the straight way back to the shaped
        // reference is clear, the way on goes round the circle
        for k in 0..500 {
            let t = s.t_of(k);
            let r = s.tracked_sample(t);
            assert_eq!(g.tracked(&s, t, &at(&r)), r);
        }
        // the replan starts at t0 and is taken up REPLAN_DELAY_S on: until then the
        // robot tracks the shaped reference
        let t0 = s.t_of(500);
        let robot = Pose::new(8.8, -0.3, 0.0);
        let delay = (REPLAN_DELAY_S / s.dt_s()).round() as usize;
        for k in 500..500 + delay {
            let t = s.t_of(k);
            assert_eq!(g.tracked(&s, t, &robot), s.tracked_sample(t));
            assert_eq!(g.replans(), 0, "t = {t}");
        }
        let t1 = s.t_of(500 + delay);
        let r1 = g.tracked(&s, t1, &robot);
        assert_eq!(g.replans(), 1);
        // the path starts at the robot at t0 and moves on from it at no more than the
        // speed cap
        let v_max = s.cbf().shaping.retime_speed_fraction * s.plant().v_max_mps;
        let miss = (r1.x_m - robot.x_m).hypot(r1.y_m - robot.y_m);
        assert!(
            miss < v_max * (t1 - t0) + 0.02,
            "the replan starts at the robot: {miss} m off"
        );
        // followed exactly, it keeps out of every pass circle (within the smoothing's
        // depth) and rejoins the shaped reference; no second replan
        let mut rejoined = None;
        for k in 501 + delay..s.steps() {
            let t = s.t_of(k);
            let r = g.tracked(&s, t, &at(&s.tracked_sample(t)));
            let r = if rejoined.is_none() {
                r
            } else {
                s.tracked_sample(t)
            };
            assert!(r.x_m.is_finite() && r.v_mps.is_finite());
            for c in &circles {
                let d = (r.x_m - c.center_m[0]).hypot(r.y_m - c.center_m[1]);
                assert!(
                    d > c.radius_m - detour::MAX_DEPTH_M - 1e-9,
                    "t {t}: {d} m from the centre"
                );
            }
            if rejoined.is_none() && r == s.tracked_sample(t) {
                rejoined = Some(t);
            }
        }
        let rejoined = rejoined.expect("the replan rejoins the shaped reference");
        assert!(rejoined > t0 + REPLAN_MIN_S, "{rejoined}");
        assert_eq!(g.replans(), 1);
    }

    #[test]
    fn replans_wait_out_their_cooldown_and_a_non_finite_pose_starts_none() {
        let s = line_past_a_circle(true);
        let mut g = s.governor();
        for k in 0..100 {
            let t = s.t_of(k);
            let r = g.tracked(&s, t, &Pose::new(f64::NAN, 0.0, 0.0));
            assert!(r.x_m.is_finite() && r.v_mps.is_finite());
        }
        assert_eq!(g.replans(), 0);
        // held 1 m to the side of its start for 1.9 s: one replan at once, one more
        // after the cooldown, however far the sample runs off meanwhile
        let held = Pose::new(2.0, -1.0, 0.0);
        for k in 100..195 {
            g.tracked(&s, s.t_of(k), &held);
        }
        assert_eq!(g.replans(), 2);
    }

    #[test]
    fn a_robot_on_its_reference_tracks_the_ungoverned_reference_bit_for_bit() {
        let s = line(true);
        let mut g = s.governor();
        for k in 0..s.steps() {
            let t = s.t_of(k);
            let want = s.tracked_sample(t);
            // 0.2 m behind: inside the dead band
            let pose = Pose::new(want.x_m - 0.2, want.y_m, want.theta_rad);
            assert_eq!(g.tracked(&s, t, &pose), want, "t = {t}");
        }
        assert_eq!((g.lag_s(), g.rate()), (0.0, 1.0));
    }

    #[test]
    fn off_it_passes_the_tracked_reference_through() {
        let s = line(false);
        assert!(!s.governed());
        let mut g = s.governor();
        let held = Pose::new(0.0, 0.0, 0.0);
        for k in 0..s.steps() {
            let t = s.t_of(k);
            assert_eq!(g.tracked(&s, t, &held), s.tracked_sample(t));
        }
        assert_eq!(g.lag_s(), 0.0);
    }

    #[test]
    fn a_held_robot_sees_its_reference_slow_to_the_floor_then_catch_up_once_it_is_back() {
        let s = line(true);
        let (dt, v_max) = (s.dt_s(), s.plant().v_max_mps);
        let mut g = s.governor();
        let held = Pose::new(0.0, 0.0, 0.0);
        let mut last_rate = 1.0;
        // held at the start for 5 s: the clock slows, never below the floor
        for k in 0..250 {
            let r = g.tracked(&s, s.t_of(k), &held);
            assert!((g.rate() - last_rate).abs() <= SLOPE_PER_S * dt + 1e-12);
            assert!(g.rate() >= FLOOR - 1e-12);
            assert!(
                r.v_mps <= last_rate * 1.0 + 1e-9,
                "t {}: {}",
                r.t_s,
                r.v_mps
            );
            last_rate = g.rate();
        }
        assert_eq!(g.rate(), FLOOR);
        let lag = g.lag_s();
        // past the dead band the reference moved on at a quarter pace: the lag is
        // short of the 5 s (1 - FLOOR) it would be at the floor throughout
        assert!(lag > 3.0 && lag < 5.0 * (1.0 - FLOOR), "{lag}");
        // then on the sample each period: the clock runs faster, within 2x and v_max,
        // and the lag comes back to exactly 0 (the catch-up closes it exponentially,
        // at GAIN_PER_S, so the snap comes some 20 s on)
        let mut k = 250;
        let mut fastest: f64 = 0.0;
        let mut pose = held;
        while g.lag_s() != 0.0 {
            assert!(k < s.steps(), "no catch-up: lag {}", g.lag_s());
            let r = g.tracked(&s, s.t_of(k), &pose);
            pose = at(&r);
            assert!((g.rate() - last_rate).abs() <= SLOPE_PER_S * dt + 1e-12);
            assert!(r.v_mps <= v_max + 1e-9);
            fastest = fastest.max(g.rate());
            last_rate = g.rate();
            k += 1;
        }
        assert!(fastest > 1.5 && fastest <= MAX_RATE, "{fastest}");
        assert_eq!(g.rate(), 1.0);
        let (t, r) = (s.t_of(k), g.tracked(&s, s.t_of(k), &pose));
        assert_eq!(r, s.tracked_sample(t));
    }

    #[test]
    fn a_missed_period_advances_the_clock_at_the_last_rate() {
        let s = line(true);
        let dt = s.dt_s();
        let mut g = s.governor();
        let held = Pose::new(0.0, 0.0, 0.0);
        for k in 0..200 {
            g.tracked(&s, s.t_of(k), &held);
        }
        assert_eq!(g.rate(), FLOOR);
        let lag = g.lag_s();
        g.tracked(&s, s.t_of(201), &held); // period 200 missed
        let want = lag + 2.0 * dt * (1.0 - FLOOR);
        assert!((g.lag_s() - want).abs() < 1e-12, "{} vs {want}", g.lag_s());
    }

    #[test]
    fn a_non_finite_pose_leaves_the_clock_as_it_was_and_the_sample_finite() {
        let s = line(true);
        let mut g = s.governor();
        for k in 0..100 {
            let r = g.tracked(&s, s.t_of(k), &Pose::new(f64::NAN, 0.0, f64::INFINITY));
            assert!(r.x_m.is_finite() && r.v_mps.is_finite());
        }
        assert_eq!((g.lag_s(), g.rate()), (0.0, 1.0));
    }
}
