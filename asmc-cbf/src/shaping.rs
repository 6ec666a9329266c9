//! Preview shaping of the reference (issue 8): the reference is known ahead of time, so
//! it is deformed smoothly sideways around every obstacle *before* the controller sees
//! it. Avoidance becomes tracking; the safety filter stays the guarantee and only has
//! to act as the last line of defence.
//!
//! **Construction** (once, at load time, deterministic). On a grid of `dt = 0.01 s`
//! over the run, each base sample `p(t)` with unit tangent `t` and normal `n` is tested
//! against every obstacle's *pass radius* `rho_i` (the distance at which the filter
//! lets the robot pass tangentially without acting, plus `shaping.clearance_m`; the
//! filter computes it, see `cbf-proc`). Consecutive samples where some circle covers
//! `p(t)` form a *hump*. Each hump is widened by [`WINDOW_SIGMAS`] smoothing lengths
//! either side, and humps whose widened spans overlap are planned together, as one
//! *window*: a way round a group of circles may have to leave the path before the path
//! enters the first of them, and two circles close along the path are one decision.
//!
//! **Planning.** At each sample of a window, the normal line `p + d n`, `|d| <=
//! max_offset_m`, minus the chords of the circles (`|d + b| < sqrt(rho^2 - s^2)`, with
//! `b = (p - c).n`, `s = (p - c).t`) is a set of free intervals. A *chain* picks one
//! interval per sample such that consecutive ones overlap: a passage, between circles
//! or round them, that stays open from the window's start to its end (a pocket between
//! overlapping circles closes, so no chain runs through it). The cheapest chain is found
//! by dynamic programming ([`chain`]): cost the sum over samples of the *required
//! offset* (the interval's point nearest to 0), plus, for each step of the required
//! offset, what smoothing that step adds. So a chain threads a gap between circles
//! when that is the shorter way, passes some circles on the left and others on the
//! right, and goes round a whole group only when no gap is wide enough.
//!
//! **Smoothing.** The required offset has steps and kinks. It is fitted by a sum of
//! Gaussians `delta_s(t) = sum_j a_j exp(-((t - t_j) / sigma)^2 / 2)`, `sigma =
//! width_m / vbar` (vbar the mean reference speed over the window's humps), that stays
//! inside each sample's band (its interval, from the required offset outwards):
//! [`fit_band`] starts from the plain convolution and adds each sample's remaining miss,
//! convolved, round after round. A gap too narrow for the smoothing shows as a curve
//! that leaves its band by more than [`PLAN_TOL_M`]; its intervals are then banned for
//! a sigma either side and the next cheapest chain is planned (at most [`MAX_PLANS`]),
//! then the chain that goes round everything on one side, and failing all of those the
//! plan that went least deep (the filter is the guarantee). If no chain exists at all
//! (more than `max_offset_m` of bend needed, or the corridor closed) and no detour
//! either ([`crate::detour`]), the window is left unshaped: the filter then stops the
//! robot in front of the obstacles (`blocked`), which is the only correct outcome when
//! the corridor is closed. A window of several humps that plans as nothing is first
//! split at its widest gap between humps (in the gap's middle, outside every circle)
//! and each part planned again on its own, down to single humps, so that a closed
//! wall does not leave the circles before it unshaped too (suite seed 30, case 194:
//! a waypoint's corner between three circles, merged with a wall 2 s on).
//!
//! **Steep passages.** A clear plan whose curve turns more than
//! [`MAX_HEADING_DEV_RAD`] (0.8 rad, about 46 degrees) off the base path's direction
//! somewhere, or folds there (an offset on the inside of a bend beyond its radius of
//! curvature), is *steep*: at the task's speed it asks a yaw rate the robot does not
//! have, and a robot that cuts such a bend ends in a pocket between circles or on their
//! far side (the start of many of the suite's stalls, seen in `lab sim` plots of
//! the stalled cases). The planner then
//! bans the chain's intervals round the steep samples and plans the next cheapest
//! chain, as for a passage too narrow; the first steep plan is kept for when nothing
//! gentler is found (the round-everything chain is taken instead only if it is clear
//! and gentle). Whatever stays steep is recorded as a span ([`Shaped::steep_s`]), in
//! which the retiming ([`crate::retime`]) slows the reference's clock.
//!
//! **Loops.** An offset on the inside of a bend beyond its radius of curvature folds
//! the shaped path over itself; the smoothing rounds the fold into a small loop, which
//! the shaped path runs round at a crawl, turning most of a revolution more than the
//! task's path does there (the steep span's retiming only slows it). A robot that
//! follows spins on the spot for seconds, the wrong way round, and comes out of the
//! spin facing wherever it happens to (suite seeds 10 and 23: stalls).
//! [`Shaped::untie_loops`] (`cbf.shaping.untie_loops`) finds each such loop as the
//! outermost pair of the path's segments that cross within [`LOOP_MAX_M`] of path
//! and between which the path turns more than pi further than the base path, and
//! cuts it: between the two crossing times the reference stands at the crossing and
//! turns on the spot, on a smooth step, from the heading it entered with to the one
//! it leaves with, the short way (the loop's turn less the revolution). Position is
//! continuous; velocity drops to zero and comes back, as at a corner the robot has
//! to stop for. The cut span is steep, so the retiming keeps the turn within the
//! yaw-rate cap and runs the clock through it as fast as the turn allows (the loop
//! took the reference seconds to crawl round; the robot need not stand that long),
//! then slower until the task's clock has caught up. Kept: a loop of the task's own
//! path (its base turns as much), and a crossing that leaves more than a right angle
//! off the way it came in ([`LOOP_MAX_TURN_RAD`]: a hairpin's, where cutting the tip
//! would turn the robot back down the return leg; seed 15's `458-mixed-waypoints`
//! stalled that way in a trial).
//!
//! **The run's start.** The robot starts on the task's reference (or off it by the
//! start offset), and a window that opens the run is planned from there: a bump whose
//! smoothing leaks back to t = 0 by more than [`START_LEAK_M`] (it moves the shaped
//! start off the robot, often with a circle between: suite seed 25, case 546, 0.61 m)
//! is planned as a detour instead, which is pinned to the start ([`crate::detour`]).
//! A start the shaping leaves more than [`MAX_HEADING_DEV_RAD`] off the robot's
//! heading gets a turn on the spot before the run ([`Shaped::turn_at_start`],
//! `cbf.shaping.turn_at_start`): setting off at the reference's speed along its own
//! heading, the robot is carried past the turn (seed 27, case 619).
//!
//! The sum of Gaussians is smooth to every order, so the shaped reference's `vd`, `wd`
//! (eq. 9) are analytic: with `P = p + delta n`, `n' = -wd t`, `n'' = -wd' t - wd^2 n`
//! (`wd'` by a central difference of the base reference), `P' = p' + delta' n + delta
//! n'`, `P'' = p'' + delta'' n + 2 delta' n' + delta n''`. Outside the windows (beyond
//! about five sigma) the shaped reference is the base reference exactly.
//!
//! The metrics keep scoring against the *base* reference (the task), and the plant's
//! disturbance keeps coupling to it; only the controller tracks the shaped one.

use crate::detour::{self, Detour, DetourLimits};
use crate::reference::{RefSample, Reference};
use serde::{Deserialize, Serialize};

/// Grid step of the construction, s.
pub const GRID_S: f64 = 0.01;

/// Slowest reference speed the duration independence of [`Shaped::build`] covers, m/s.
pub const PAD_SPEED_MPS: f64 = 0.1;

/// Longest a hump may run on past the grid's end, in samples (a reference that stays
/// inside a circle for longer is cut there).
const MAX_EXTRA: usize = 100_000;

/// How far past the run [`Shaped::build`] looks for humps, s: a hump starting later
/// than `(WINDOW_SIGMAS + 6) sigma` after the run cannot reach into it (its window
/// starts `WINDOW_SIGMAS sigma` before it, its bump 6 sigma before that), and
/// `sigma = width / vbar <= width / PAD_SPEED_MPS`.
pub fn pad_s(width_m: f64) -> f64 {
    (WINDOW_SIGMAS + 6.0) * width_m / PAD_SPEED_MPS
}

/// One smoothed window: `delta(t) = sum_j amp_j exp(-((t - t_j) / sigma)^2 / 2)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Bump {
    pub sigma_s: f64,
    pub t_s: Vec<f64>,
    pub amp_m: Vec<f64>,
    /// Nothing of this bump reaches outside `[lo, hi]` (6 sigma beyond its samples).
    pub lo_s: f64,
    pub hi_s: f64,
}

/// A reference deformed sideways by [`Bump`]s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Shaped {
    pub base: Reference,
    pub bumps: Vec<Bump>,
    /// Time spans, s, in which the shaped path is *steep*: it turns more than
    /// [`MAX_HEADING_DEV_RAD`] off the base path (a passage only a sharp turn threads),
    /// from [`STEEP_PAD_S`] before the first such sample of a window to as long after
    /// its last, and the spans round a detour in which the shaped path turns faster
    /// than the cap ([`crate::detour::plan`]). The retiming ([`crate::retime`]) slows
    /// the clock there.
    pub steep_s: Vec<(f64, f64)>,
    /// Windows no chain of normal intervals passes cleanly and gently (none at all,
    /// each one the smoothing fits through a pass circle, or the only clear one
    /// steep), planned in the plane instead ([`crate::detour`]): their displacements
    /// add to the bumps' offsets.
    pub detours: Vec<Detour>,
    /// Loops the bumps and detours tied into the path, each replaced by a turn on the
    /// spot where the path crosses itself ([`Loop`]).
    pub loops: Vec<Loop>,
    /// A turn on the spot before the run ([`Shaped::turn_at_start`]): at `t < 0` (from
    /// its `t0_s < 0`) the reference stands at its start and turns from the robot's
    /// heading to its own.
    #[serde(default)]
    pub lead: Option<Loop>,
}

/// A loop of the shaped path (module docs, **Loops**): between `t0_s` and `t1_s` the
/// path runs round a loop from `at_m` back to `at_m`, turning more than half a
/// revolution more than the base path does there. There the shaped reference stands
/// at `at_m` and turns from `theta0_rad` by `turn_rad` (the loop's turn less a
/// revolution), on a smooth step in time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Loop {
    pub t0_s: f64,
    pub t1_s: f64,
    pub at_m: [f64; 2],
    pub theta0_rad: f64,
    pub turn_rad: f64,
}

impl Loop {
    /// The reference standing at the crossing and turning, at `t_s` in `[t0, t1]`.
    fn sample(&self, t_s: f64) -> RefSample {
        let span = self.t1_s - self.t0_s;
        let u = ((t_s - self.t0_s) / span).clamp(0.0, 1.0);
        let theta = self.theta0_rad + self.turn_rad * u * u * (3.0 - 2.0 * u);
        RefSample {
            t_s,
            x_m: self.at_m[0],
            y_m: self.at_m[1],
            dx_mps: 0.0,
            dy_mps: 0.0,
            ddx_mps2: 0.0,
            ddy_mps2: 0.0,
            theta_rad: crate::geometry::wrap_angle(theta),
            v_mps: 0.0,
            w_radps: self.turn_rad * 6.0 * u * (1.0 - u) / span,
        }
    }
}

/// Largest turn on the spot a loop is untied into, rad (pi / 2): a crossing that
/// leaves the loop more than a right angle off the way it came in is a hairpin's (the
/// path goes out and back), and cutting only its tip would turn the robot back
/// along the return leg; it is left to the retiming.
pub const LOOP_MAX_TURN_RAD: f64 = std::f64::consts::FRAC_PI_2;

/// Longest loop [`Shaped::untie_loops`] unties, m of path.
pub const LOOP_MAX_M: f64 = 2.0;

/// The loops of `path` (samples [`GRID_S`] apart, with the base path's samples
/// `base` at the same times): the outermost pairs of its segments that cross within
/// [`LOOP_MAX_M`] of path, where between the crossings the path turns more than pi
/// further than the base path does (a loop the base path does not have), and whose
/// turn on the spot is at most [`LOOP_MAX_TURN_RAD`].
fn find_loops(path: &[RefSample], base: &[RefSample]) -> Vec<Loop> {
    use crate::geometry::unwrap_angles;
    let n = path.len();
    let turn = unwrap_angles(path.iter().map(|s| s.theta_rad));
    let base_turn = unwrap_angles(base.iter().map(|s| s.theta_rad));
    let p = |k: usize| [path[k].x_m, path[k].y_m];
    let mut out = Vec::new();
    let mut i = 0;
    while i + 3 < n {
        let mut len = 0.0;
        let mut hit: Option<(usize, f64, f64)> = None;
        for j in i + 2..n - 1 {
            len += (p(j)[0] - p(j - 1)[0]).hypot(p(j)[1] - p(j - 1)[1]);
            if len > LOOP_MAX_M {
                break;
            }
            if let Some((a, b)) = crate::geometry::segments_cross(p(i), p(i + 1), p(j), p(j + 1)) {
                hit = Some((j, a, b));
            }
        }
        let Some((j, a, b)) = hit else {
            i += 1;
            continue;
        };
        let lerp = |k: usize, f: f64, v: &[f64]| v[k] + f * (v[k + 1] - v[k]);
        let extra = (lerp(j, b, &turn) - lerp(i, a, &turn))
            - (lerp(j, b, &base_turn) - lerp(i, a, &base_turn));
        if extra.abs() <= std::f64::consts::PI {
            i += 1;
            continue;
        }
        let revs = (extra / std::f64::consts::TAU).round();
        let turn_rad = lerp(j, b, &turn) - lerp(i, a, &turn) - revs * std::f64::consts::TAU;
        if turn_rad.abs() > LOOP_MAX_TURN_RAD {
            i += 1;
            continue;
        }
        let t0 = path[i].t_s + a * (path[i + 1].t_s - path[i].t_s);
        let t1 = path[j].t_s + b * (path[j + 1].t_s - path[j].t_s);
        out.push(Loop {
            t0_s: t0,
            t1_s: t1,
            at_m: [
                p(i)[0] + a * (p(i + 1)[0] - p(i)[0]),
                p(i)[1] + a * (p(i + 1)[1] - p(i)[1]),
            ],
            theta0_rad: crate::geometry::wrap_angle(lerp(i, a, &turn)),
            turn_rad,
        });
        i = j + 1;
    }
    out
}

/// A circle the shaped path must keep out of: centre and pass radius, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PassCircle {
    pub center_m: [f64; 2],
    pub radius_m: f64,
    /// The radius at which the filter's row lets the robot pass tangentially, m (the
    /// pass radius without the shaping's clearance: for the look-ahead rows about
    /// obstacle radius + margin + l); a narrow passage's plan may come this close
    /// ([`crate::detour::plan_narrow`]), and a gap narrower than two of them is one
    /// the filter does not let the robot through.
    pub keep_m: f64,
}

/// Frame of the base reference at one sample: position, unit tangent, unit normal.
fn frame(r: &RefSample) -> ([f64; 2], [f64; 2], [f64; 2]) {
    let v = r.v_mps.max(1e-9);
    let t = [r.dx_mps / v, r.dy_mps / v];
    ([r.x_m, r.y_m], t, [-t[1], t[0]])
}

/// The free intervals of the normal line `p + d n`, `|d| <= max`, against `circles`
/// (the complement of their chords), sorted, as `(lo, hi)`.
fn free_intervals(
    p: [f64; 2],
    t: [f64; 2],
    n: [f64; 2],
    circles: &[PassCircle],
    max: f64,
) -> Vec<(f64, f64)> {
    let mut chords: Vec<(f64, f64)> = circles
        .iter()
        .filter_map(|c| {
            let w = [p[0] - c.center_m[0], p[1] - c.center_m[1]];
            let b = w[0] * n[0] + w[1] * n[1];
            let s = w[0] * t[0] + w[1] * t[1];
            let q2 = c.radius_m * c.radius_m - s * s;
            // inside: (d + b)^2 < q2
            (q2 > 0.0).then(|| (-b - q2.sqrt(), -b + q2.sqrt()))
        })
        .collect();
    chords.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut free = Vec::new();
    let mut at = -max;
    for (lo, hi) in chords {
        if lo > at {
            free.push((at, lo.min(max)));
        }
        at = at.max(hi);
        if at >= max {
            break;
        }
    }
    if at < max {
        free.push((at, max));
    }
    free.retain(|(lo, hi)| hi > lo);
    free
}

/// The point of `(lo, hi)` nearest to 0.
fn nearest(iv: (f64, f64)) -> f64 {
    if iv.0 > 0.0 {
        iv.0
    } else if iv.1 < 0.0 {
        iv.1
    } else {
        0.0
    }
}

fn overlap(a: (f64, f64), b: (f64, f64)) -> bool {
    a.0.max(b.0) < a.1.min(b.1)
}

/// The cheapest chain of free intervals through a planning window: one interval per
/// sample, consecutive ones overlapping (so the chain is a passage, not a pocket that
/// closes). Its cost is the sum of the required offsets `|nearest(iv)|` plus, for each
/// step of the required offset between samples, what smoothing that step adds.
/// `banned[k]` lists intervals of sample `k` the chain may not use. Returns each
/// sample's interval and signed required offset, or `None` when no chain exists.
fn chain(free: &[Vec<(f64, f64)>], banned: &[Vec<usize>], sigma: f64) -> Option<Vec<(usize, f64)>> {
    // a step of the required offset by `x` is smoothed over about `+- 2 sigma`, where
    // the curve runs about `x / 2` off the required offset: `x 2 sigma / GRID_S` more
    let jump = 2.0 * sigma / GRID_S;
    let k_n = free.len();
    let mut cost: Vec<Vec<f64>> = Vec::with_capacity(k_n);
    let mut from: Vec<Vec<usize>> = Vec::with_capacity(k_n);
    for k in 0..k_n {
        let mut ck = vec![f64::INFINITY; free[k].len()];
        let mut fk = vec![usize::MAX; free[k].len()];
        for (i, iv) in free[k].iter().enumerate() {
            if banned[k].contains(&i) {
                continue;
            }
            let own = nearest(*iv).abs();
            if k == 0 {
                ck[i] = own;
                continue;
            }
            for (j, jv) in free[k - 1].iter().enumerate() {
                let c = cost[k - 1][j] + own + jump * (nearest(*iv) - nearest(*jv)).abs();
                if c < ck[i] && overlap(*jv, *iv) {
                    ck[i] = c;
                    fk[i] = j;
                }
            }
        }
        cost.push(ck);
        from.push(fk);
    }
    let last = k_n - 1;
    let mut best = (0..free[last].len())
        .filter(|i| cost[last][*i].is_finite())
        .min_by(|a, b| cost[last][*a].total_cmp(&cost[last][*b]))?;
    let mut out = vec![(0, 0.0); k_n];
    for k in (0..k_n).rev() {
        out[k] = (best, nearest(free[k][best]));
        best = from[k][best];
    }
    Some(out)
}

/// How far before a hump's first sample and after its last the plan may bend the
/// path, in smoothing lengths sigma.
const WINDOW_SIGMAS: f64 = 3.0;

/// How far the smoothed curve may come inside a pass circle before the plan counts it
/// as through it, m (the fit meets a band's ends in the limit only; the pass radius
/// holds `shaping.clearance_m`, 0.03 m by default, beyond what the filter needs).
const PLAN_TOL_M: f64 = 5e-3;

/// Largest number of plans tried for one window (each one bans the intervals its
/// smoothed curve left, so a passage too narrow for the smoothing is given up for the
/// next cheapest).
const MAX_PLANS: usize = 12;

/// Most refinement rounds of [`fit_band`].
pub const FIT_ROUNDS: usize = 60;

/// How far inside its band [`fit_band`] aims, m: the iteration approaches its target
/// from one side, so aiming a little inside lands inside in finitely many rounds.
const FIT_AIM_M: f64 = 2e-3;

/// How close to its band [`fit_band`] stops, m.
const FIT_TOL_M: f64 = 1e-6;

/// Amplitudes `a_j` (one per grid sample) whose sum of Gaussians
/// `delta(t_i) = sum_j a_j exp(-((t_i - t_j) / sigma)^2 / 2)` lies in `band[i]` at every
/// sample, with little overshoot beyond the bound nearest to 0 (the required offset).
///
/// The start is the plain convolution of the required offsets (the band's point
/// nearest to 0) with the unit-area Gaussian; it falls short at a hump's peaks. Each of
/// up to [`FIT_ROUNDS`] rounds adds every sample's remaining miss (below the band's
/// lower end or above its upper end, aimed [`FIT_AIM_M`] inside), convolved again: a
/// fixed-point iteration that a hump whose circles need 0.1 m and 0.6 m meets at
/// about 0.1 m and 0.6 m, instead of scaling the whole hump by its worst ratio. A band
/// that no smooth curve fits (a passage too narrow for `sigma`) is left missed; the
/// caller checks (`plan`).
fn fit_band(band: &[(f64, f64)], sigma: f64) -> Vec<f64> {
    let norm = GRID_S / (sigma * (2.0 * std::f64::consts::PI).sqrt());
    let aim: Vec<(f64, f64)> = band
        .iter()
        .map(|&(lo, hi)| {
            let w = (hi - lo).min(2.0 * FIT_AIM_M * 2.0);
            (lo + w / 4.0, hi - w / 4.0)
        })
        .collect();
    let miss = |s: &[f64], b: &[(f64, f64)]| -> Vec<f64> {
        s.iter()
            .zip(b)
            .map(|(si, (lo, hi))| (lo - si).max(0.0) - (si - hi).max(0.0))
            .collect()
    };
    let mut a: Vec<f64> = band.iter().map(|iv| nearest(*iv) * norm).collect();
    for _ in 0..FIT_ROUNDS {
        let s = gaussians(&a, sigma);
        if miss(&s, band).iter().all(|m| m.abs() <= FIT_TOL_M) {
            break;
        }
        for (ai, mi) in a.iter_mut().zip(miss(&s, &aim)) {
            *ai += mi * norm;
        }
    }
    a
}

/// How far a bump of a window that opens the run may move the shaped reference's
/// start off the task's before the window is planned as a (pinned) detour instead, m.
pub const START_LEAK_M: f64 = 0.01;

/// Largest angle the shaped path may turn off the base path's direction without
/// counting as *steep*, rad (about 46 degrees).
pub const MAX_HEADING_DEV_RAD: f64 = 0.8;

/// How far before its first steep sample and after its last a steep span reaches, s.
const STEEP_PAD_S: f64 = 0.5;

/// The steep span of the times `ts` (in order) at which a shaped path breaks a rule
/// (turns too far off the path, or faster than a cap): from [`STEEP_PAD_S`] before
/// the first to as long after the last; `None` when it never does.
pub(crate) fn steep_span(mut ts: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let first = ts.next()?;
    let last = ts.last().unwrap_or(first);
    Some((first - STEEP_PAD_S, last + STEEP_PAD_S))
}

/// At each sample of a window, the angle between the shaped path `p + delta n` and the
/// base path's direction, rad: `atan(|delta'| / (v (1 - kappa delta)))`, and `pi / 2`
/// where the offset curve folds back on itself (`1 - kappa delta <= 0.05`). `base[k]`
/// is the base reference's `(v, kappa)` there.
fn heading_devs(delta: &[f64], base: &[(f64, f64)]) -> Vec<f64> {
    let n = delta.len();
    (0..n)
        .map(|k| {
            let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
            let d1 = (delta[b] - delta[a]) / ((b - a).max(1) as f64 * GRID_S);
            let (v, kappa) = base[k];
            let along = v * (1.0 - kappa * delta[k]);
            if along <= 0.05 * v {
                std::f64::consts::FRAC_PI_2
            } else {
                (d1 / along).atan().abs()
            }
        })
        .collect()
}

/// Whether `delta` turns more than [`MAX_HEADING_DEV_RAD`] off the base path anywhere.
fn is_steep(delta: &[f64], base: &[(f64, f64)]) -> bool {
    heading_devs(delta, base)
        .iter()
        .any(|d| *d > MAX_HEADING_DEV_RAD)
}

/// What a plan is: clear of every pass circle and gentle, clear but steep, or the
/// least deep of plans that all enter a circle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fit {
    Clear,
    Steep,
    Deep,
}

/// The amplitudes of one window's bump and what the plan is (module docs,
/// "Planning"), or `None` when no passage of at most `max` sideways exists. `base[k]`
/// is the base reference's `(v, kappa)` at sample `k`.
fn plan(
    free: &[Vec<(f64, f64)>],
    base: &[(f64, f64)],
    max: f64,
    sigma: f64,
) -> Option<(Vec<f64>, Fit)> {
    // the smoothed curve of chain `c`, and the samples where it went through a circle
    // (more than PLAN_TOL_M outside its interval: `true` above it) with the deepest
    let smooth = |c: &[(usize, f64)]| {
        let amp = fit_band(&band(free, c, max), sigma);
        let delta = gaussians(&amp, sigma);
        let mut out = Vec::new();
        let mut depth = 0.0f64;
        for (k, ((i, _), d)) in c.iter().zip(&delta).enumerate() {
            let (lo, hi) = free[k][*i];
            // a bound at +-max is the bend limit, not a circle
            let below = if lo > -max { lo - d } else { 0.0 };
            let above = if hi < max { d - hi } else { 0.0 };
            depth = depth.max(below).max(above);
            if below > PLAN_TOL_M || above > PLAN_TOL_M {
                out.push((k, above > below));
            }
        }
        (amp, out, depth)
    };
    let mut banned = vec![Vec::new(); free.len()];
    let mut best: Option<(f64, Vec<f64>)> = None;
    // the first plan that keeps out of every circle but is steep
    let mut steep: Option<Vec<f64>> = None;
    let near = (sigma / GRID_S).ceil() as usize;
    for _ in 0..MAX_PLANS {
        let Some(c) = chain(free, &banned, sigma) else {
            break;
        };
        let (amp, mut out, depth) = smooth(&c);
        if out.is_empty() {
            let devs = heading_devs(&gaussians(&amp, sigma), base);
            if devs.iter().all(|d| *d <= MAX_HEADING_DEV_RAD) {
                return Some((amp, Fit::Clear));
            }
            // a steep passage: keep it in case nothing gentler exists, and give up the
            // chain's intervals round its steep samples (whichever side bounds them)
            steep.get_or_insert(amp);
            out = (0..devs.len())
                .filter(|k| devs[*k] > MAX_HEADING_DEV_RAD)
                .flat_map(|k| [(k, true), (k, false)])
                .collect();
        } else if best.as_ref().is_none_or(|(d, _)| depth < *d) {
            best = Some((depth, amp));
        }
        // the passage is too narrow for the smoothing there: give up the chain's
        // intervals bounded on that side, within sigma of each such sample
        let mut any = false;
        for (k, above) in out {
            for m in k.saturating_sub(near)..(k + near + 1).min(free.len()) {
                let (i, _) = c[m];
                let (lo, hi) = free[m][i];
                let bounded = if above { hi < max } else { lo > -max };
                if bounded && !banned[m].contains(&i) {
                    banned[m].push(i);
                    any = true;
                }
            }
        }
        if !any {
            break; // the next chain would be this one again
        }
    }
    // No passage the smoothing fits: round everything on one side where the path
    // leaves it (only intervals open to the bend limit, or round 0); failing that, the
    // plan that went least deep into a pass circle (the filter is the guarantee).
    let outer: Vec<Vec<usize>> = free
        .iter()
        .map(|f| {
            (0..f.len())
                .filter(|i| f[*i].0 > -max && f[*i].1 < max && nearest(f[*i]) != 0.0)
                .collect()
        })
        .collect();
    if let Some(c) = chain(free, &outer, sigma) {
        let (amp, out, depth) = smooth(&c);
        let clear = out.is_empty();
        if clear {
            let gentle = !is_steep(&gaussians(&amp, sigma), base);
            if gentle || steep.is_none() {
                return Some((amp, if gentle { Fit::Clear } else { Fit::Steep }));
            }
        }
        if let Some(s) = steep {
            return Some((s, Fit::Steep));
        }
        if best.as_ref().is_none_or(|(d, _)| depth < *d) {
            return Some((amp, Fit::Deep));
        }
    }
    steep
        .map(|s| (s, Fit::Steep))
        .or(best.map(|(_, amp)| (amp, Fit::Deep)))
}

/// The band each sample of chain `c` must keep: its interval, from the required
/// offset outwards (the side away from 0 unbounded at the bend limit `max`).
fn band(free: &[Vec<(f64, f64)>], c: &[(usize, f64)], max: f64) -> Vec<(f64, f64)> {
    c.iter()
        .enumerate()
        .map(|(k, (i, req))| {
            let (lo, hi) = free[k][*i];
            let lo = if lo <= -max { f64::NEG_INFINITY } else { lo };
            let hi = if hi >= max { f64::INFINITY } else { hi };
            if *req > 0.0 {
                (*req, hi)
            } else if *req < 0.0 {
                (lo, *req)
            } else {
                (lo, hi)
            }
        })
        .collect()
}

/// `sum_j a_j exp(-((t_i - t_j) / sigma)^2 / 2)` at the grid samples `t_i` of `a`
/// (the grid is uniform: the kernel depends on `|i - j|` only, cut at 6 sigma).
fn gaussians(a: &[f64], sigma: f64) -> Vec<f64> {
    let n = a.len();
    let reach = ((6.0 * sigma / GRID_S).ceil() as usize).min(n);
    let kernel: Vec<f64> = (0..=reach)
        .map(|k| (-0.5 * (k as f64 * GRID_S / sigma).powi(2)).exp())
        .collect();
    (0..n)
        .map(|i| {
            let (lo, hi) = (i.saturating_sub(reach), (i + reach + 1).min(n));
            (lo..hi).map(|j| a[j] * kernel[i.abs_diff(j)]).sum()
        })
        .collect()
}

/// What a window's planning needs besides its samples ([`plan_window`]).
struct WindowCtx<'a> {
    circles: &'a [PassCircle],
    max_offset_m: f64,
    detour_limits: Option<DetourLimits>,
}

/// How one planning window is shaped ([`plan_window`]).
enum WindowPlan {
    /// Planned in the plane, with the span its smoothed path turns faster than the cap.
    Detour(Detour, Option<(f64, f64)>),
    /// A sideways bump, with its steep spans.
    Bump(Bump, Option<(f64, f64)>),
    /// No chain of normal intervals and no detour: left unshaped.
    Open,
}

/// Shape the window `samples[lo..hi]` (with `reach` samples either side extended
/// already): the normal planner's bump, or a detour where that has none, goes through
/// a pass circle, is steep, or leaks to the run's start ([`Shaped::build`]).
fn plan_window(
    samples: &[RefSample],
    lo: usize,
    hi: usize,
    reach: usize,
    sigma: f64,
    ctx: &WindowCtx,
) -> WindowPlan {
    let (circles, max_offset_m) = (ctx.circles, ctx.max_offset_m);
    let around = &samples[lo.saturating_sub(reach)..hi + reach];
    let window = &samples[lo..hi];
    let free: Vec<Vec<(f64, f64)>> = window
        .iter()
        .map(|r| {
            let (p, t, nn) = frame(r);
            free_intervals(p, t, nn, circles, max_offset_m)
        })
        .collect();
    let base_vk: Vec<(f64, f64)> = window
        .iter()
        .map(|r| (r.v_mps, r.w_radps / r.v_mps.max(1e-9)))
        .collect();
    let planned = plan(&free, &base_vk, max_offset_m, sigma);
    // a window that opens the run and whose bump leaks back to t = 0 moves the
    // shaped reference's start off the task's, where the robot is: it starts
    // beside its reference, often with a circle between (suite seed 25, case
    // 546: 0.61 m off, on the far side of a circle). The detour is pinned there
    let leaks = lo == 0
        && planned
            .as_ref()
            .is_some_and(|(amp, _)| gaussians(amp, sigma)[0].abs() > START_LEAK_M);
    // no chain at all, every one the smoothing fits goes through a pass circle,
    // the only clear one is steep, or the bump leaks to the start: plan the
    // window in the plane, when allowed ([`crate::detour`]: with no chain at
    // all and no detour, through a narrow passage; then at a pace closer to
    // the task's; failing all that the bump is kept, a steep one retimed)
    if leaks || matches!(planned, None | Some((_, Fit::Deep | Fit::Steep))) {
        if let Some((d, sharp)) = ctx.detour_limits.and_then(|lim| {
            let (v, w) = (lim.v_max_mps, lim.w_max_radps);
            let narrow = lim.narrow && planned.is_none();
            detour::plan(window, around, circles, max_offset_m, v, w, sigma)
                .or_else(|| {
                    let (a, c, m) = (around, circles, max_offset_m);
                    narrow
                        .then(|| detour::plan_narrow(window, a, c, m, v, w, sigma))
                        .flatten()
                })
                .or_else(|| detour::plan_paced(window, around, circles, max_offset_m, v, w, sigma))
        }) {
            return WindowPlan::Detour(d, sharp);
        }
    }
    let Some((amp, _)) = planned else {
        return WindowPlan::Open;
    };
    let ts: Vec<f64> = window.iter().map(|r| r.t_s).collect();
    let devs = heading_devs(&gaussians(&amp, sigma), &base_vk);
    let steep = steep_span(
        ts.iter()
            .zip(&devs)
            .filter(|(_, d)| **d > MAX_HEADING_DEV_RAD)
            .map(|(t, _)| *t),
    );
    WindowPlan::Bump(
        Bump {
            sigma_s: sigma,
            lo_s: ts[0] - 6.0 * sigma,
            hi_s: ts[ts.len() - 1] + 6.0 * sigma,
            amp_m: amp,
            t_s: ts,
        },
        steep,
    )
}

impl Shaped {
    /// Shape `base` around `circles` for a run of `duration_s`; `None` when no sample
    /// of the base path comes inside any circle (nothing to shape). `detour_limits`:
    /// plan detours ([`crate::detour`]) within them; `turn_cap_radps`: a bump's span
    /// in which the shaped reference turns faster than it is steep too
    /// (`cbf.shaping.retime_yaw_spans`).
    ///
    /// The shaping does not depend on the run's length: the grid runs on past
    /// `duration_s` by [`pad_s`] (and on to the end of a hump still open there), so no
    /// hump is cut at the end and every bump that can reach back into the run is
    /// built; each window's bump depends on its own samples only. A `--duration`
    /// override therefore tracks the same shaped reference over the common interval
    /// (unless the reference moves slower than [`PAD_SPEED_MPS`] there).
    pub fn build(
        base: &Reference,
        circles: &[PassCircle],
        duration_s: f64,
        width_m: f64,
        max_offset_m: f64,
        detour_limits: Option<DetourLimits>,
        turn_cap_radps: Option<f64>,
    ) -> Option<Shaped> {
        if circles.is_empty() {
            return None;
        }
        let n = ((duration_s + pad_s(width_m)) / GRID_S).ceil() as usize + 1;
        let samples: Vec<RefSample> = (0..n).map(|j| base.sample(j as f64 * GRID_S)).collect();
        let inside = |r: &RefSample| {
            circles
                .iter()
                .any(|c| (r.x_m - c.center_m[0]).hypot(r.y_m - c.center_m[1]) < c.radius_m)
        };
        let mut samples = samples;
        let extend = |samples: &mut Vec<RefSample>, len: usize| {
            while samples.len() < len {
                samples.push(base.sample(samples.len() as f64 * GRID_S));
            }
        };
        // humps: runs of samples inside some circle
        let mut humps: Vec<(usize, usize)> = Vec::new();
        let mut j = 0;
        while j < n {
            if !inside(&samples[j]) {
                j += 1;
                continue;
            }
            let j0 = j;
            while inside(&samples[j]) && samples.len() < n + MAX_EXTRA {
                j += 1;
                extend(&mut samples, j + 1);
            }
            humps.push((j0, j));
        }
        // planning windows: each hump widened by `WINDOW_SIGMAS` sigma either side (where
        // the curve may start bending: a passage round a group can need to leave the
        // path before the path enters a circle), overlapping windows merged; a window
        // holds the humps `h0..h1`
        let sigma_of = |samples: &[RefSample], humps: &[(usize, usize)]| {
            let (v, count) = humps.iter().fold((0.0, 0usize), |(v, c), &(j0, j1)| {
                let s: f64 = samples[j0..j1].iter().map(|r| r.v_mps).sum();
                (v + s, c + (j1 - j0))
            });
            width_m / (v / count as f64).max(1e-3)
        };
        let mut windows: Vec<(usize, usize, usize, usize)> = Vec::new(); // lo, hi, h0, h1
        for (h, &(j0, j1)) in humps.iter().enumerate() {
            let reach = (WINDOW_SIGMAS * sigma_of(&samples, &[(j0, j1)]) / GRID_S).ceil() as usize;
            let (lo, hi) = (j0.saturating_sub(reach), j1 + reach);
            match windows.last_mut() {
                Some(w) if lo <= w.1 => {
                    w.1 = w.1.max(hi);
                    w.3 = h + 1;
                }
                _ => windows.push((lo, hi, h, h + 1)),
            }
        }
        let mut bumps = Vec::new();
        let mut steep_s = Vec::new();
        let mut detours = Vec::new();
        // each window, and the parts of one that plans as nothing at all (below)
        let mut todo: Vec<(usize, usize, usize, usize)> = windows.into_iter().rev().collect();
        let ctx = WindowCtx {
            circles,
            max_offset_m,
            detour_limits,
        };
        while let Some((lo, hi, h0, h1)) = todo.pop() {
            let sigma = sigma_of(&samples, &humps[h0..h1]);
            if lo as f64 * GRID_S - 6.0 * sigma > duration_s {
                continue; // reaches nothing of the run
            }
            // the detour's displacement reaches 6 sigma past the window: its yaw rate
            // is checked there too (a sharp turn of the task's just before it is one)
            let reach = (6.0 * sigma / GRID_S).ceil() as usize;
            extend(&mut samples, hi + reach);
            match plan_window(&samples, lo, hi, reach, sigma, &ctx) {
                WindowPlan::Detour(d, sharp) => {
                    detours.push(d);
                    steep_s.extend(sharp);
                }
                WindowPlan::Bump(b, steep) => {
                    bumps.push(b);
                    steep_s.extend(steep);
                }
                // a window merged from several humps of which one cannot be passed
                // (the corridor is closed there, or no path in it keeps within
                // `max_offset_m` of the task's) plans as nothing, and the humps
                // before and after it were left unshaped with it (suite seed 30,
                // case 194: a waypoint's corner between three circles, unshaped
                // because a wall of circles 2 s later closed the whole window). It is
                // split at its widest gap between humps, in the gap's middle (outside
                // every circle), and each part is planned on its own
                WindowPlan::Open if h1 - h0 > 1 => {
                    let (k, _) = (h0 + 1..h1)
                        .map(|k| (k, humps[k].0 - humps[k - 1].1))
                        .max_by_key(|&(k, gap)| (gap, std::cmp::Reverse(k)))
                        .expect("two humps or more");
                    let mid = (humps[k - 1].1 + humps[k].0) / 2;
                    todo.push((mid, hi, k, h1));
                    todo.push((lo, mid, h0, k));
                }
                WindowPlan::Open => {}
            }
        }
        let mut shaped = Shaped {
            base: base.clone(),
            bumps,
            steep_s,
            detours,
            loops: Vec::new(),
            lead: None,
        };
        // a bump may turn off the path by less than MAX_HEADING_DEV_RAD and still ask
        // more yaw rate than the robot has at the task's speed (a 0.5 m bump at 3 m/s):
        // where the shaped reference turns faster than the cap, the bump's span is steep
        if let Some(cap) = turn_cap_radps {
            let spans: Vec<(f64, f64)> = shaped
                .bumps
                .iter()
                .filter_map(|b| shaped.sharp_span(b.lo_s, b.hi_s, cap))
                .collect();
            shaped.steep_s.extend(spans);
        }
        (!shaped.bumps.is_empty() || !shaped.detours.is_empty()).then_some(shaped)
    }

    /// Untie the loops the bumps and detours tied into the path
    /// (`cbf.shaping.untie_loops`): look for them wherever a bump or detour moves the
    /// path, and where one is found (`find_loops`) stand at the crossing and turn on
    /// the spot instead ([`Loop`]); each such span is steep too, so the retiming keeps
    /// the turn within the yaw-rate cap. Calling it again changes nothing.
    pub fn untie_loops(&mut self) {
        self.loops.clear();
        let mut reach: Vec<(f64, f64)> = self
            .bumps
            .iter()
            .map(|b| (b.lo_s, b.hi_s))
            .chain(self.detours.iter().map(|d| (d.lo_s, d.hi_s)))
            .map(|(a, b)| (a.max(0.0), b))
            .filter(|(a, b)| a < b)
            .collect();
        reach.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut merged: Vec<(f64, f64)> = Vec::new();
        for (a, b) in reach {
            match merged.last_mut() {
                Some(m) if a <= m.1 => m.1 = m.1.max(b),
                _ => merged.push((a, b)),
            }
        }
        for (a, b) in merged {
            let k = ((b - a) / GRID_S).ceil() as usize;
            let ts: Vec<f64> = (0..=k).map(|j| a + j as f64 * GRID_S).collect();
            let path: Vec<RefSample> = ts.iter().map(|t| self.sample(*t)).collect();
            let on_base: Vec<RefSample> = ts.iter().map(|t| self.base.sample(*t)).collect();
            self.loops.extend(find_loops(&path, &on_base));
        }
        // a loop is crossed at the retimed pace: its turn on the spot is steep
        for span in self.loops.iter().map(|l| (l.t0_s, l.t1_s)) {
            if !self.steep_s.contains(&span) {
                self.steep_s.push(span);
            }
        }
    }

    /// Turn on the spot before the run where the shaping turns the reference's start
    /// off the robot's heading `theta0_rad` by more than [`MAX_HEADING_DEV_RAD`]
    /// (`cbf.shaping.turn_at_start`): a window that opens the run can leave the start
    /// at a steep angle, and a robot that sets off along its own heading at the
    /// reference's speed is carried past the turn, often into the circle the shaped
    /// path turns away from (suite seed 27, case 619: 1.3 rad at 1.5 m/s, beside a
    /// circle). The reference then stands at its start over `t` in `(-T, 0)` and
    /// turns from `theta0_rad` to its own start heading, the short way, on a smooth
    /// step ([`Loop`]); `T = 1.5 |turn| / turn_cap_radps` (the smooth step's peak rate
    /// is 1.5 times its mean, so the stand at rate 1 keeps inside the cap). The span
    /// is steep: the retiming ([`crate::retime::Warp::build_from`]) starts its clock
    /// at `-T`, crosses the stand as fast as the cap allows and then catches up with
    /// the task's clock. A start the shaping leaves on the task's heading gets no
    /// lead: how the robot meets a start offset of the task's own is the
    /// controller's business. Calling it again replaces the lead.
    pub fn turn_at_start(&mut self, theta0_rad: f64, turn_cap_radps: f64) {
        if let Some(l) = self.lead.take() {
            self.steep_s.retain(|s| *s != (l.t0_s, l.t1_s));
        }
        let start = self.sample(0.0);
        let task = self.base.sample(0.0).theta_rad;
        let own = start.theta_rad;
        let turn = crate::geometry::wrap_angle(own - theta0_rad);
        let moved = crate::geometry::wrap_angle(own - task).abs() > 1e-6;
        if !moved
            || turn.abs() <= MAX_HEADING_DEV_RAD
            || turn_cap_radps.is_nan()
            || turn_cap_radps <= 0.0
        {
            return;
        }
        let lead = Loop {
            t0_s: -1.5 * turn.abs() / turn_cap_radps,
            t1_s: 0.0,
            at_m: [start.x_m, start.y_m],
            theta0_rad,
            turn_rad: turn,
        };
        self.steep_s.push((lead.t0_s, lead.t1_s));
        self.lead = Some(lead);
    }

    /// Where the retimed clock starts, s: at the lead's start (at or before 0).
    pub fn clock_start_s(&self) -> f64 {
        self.lead.as_ref().map_or(0.0, |l| l.t0_s)
    }

    /// The steep span ([`steep_span`]) of the samples ([`GRID_S`] apart from `lo_s`, at
    /// t >= 0) of `[lo_s, hi_s]` at which the shaped reference turns faster than
    /// `cap_radps`.
    fn sharp_span(&self, lo_s: f64, hi_s: f64, cap_radps: f64) -> Option<(f64, f64)> {
        let n = ((hi_s - lo_s) / GRID_S).ceil() as usize;
        steep_span(
            (0..=n)
                .map(|k| lo_s + k as f64 * GRID_S)
                .filter(|t| *t >= 0.0 && self.sample(*t).w_radps.abs() > cap_radps),
        )
    }

    /// `[delta, delta', delta'']` at `t_s`: m, m/s, m/s^2.
    pub fn delta(&self, t_s: f64) -> [f64; 3] {
        let mut d = [0.0; 3];
        for b in &self.bumps {
            if t_s < b.lo_s || t_s > b.hi_s {
                continue;
            }
            let s = b.sigma_s;
            for (tj, a) in b.t_s.iter().zip(&b.amp_m) {
                let u = (t_s - tj) / s;
                let g = a * (-0.5 * u * u).exp();
                d[0] += g;
                d[1] += -u / s * g;
                d[2] += (u * u - 1.0) / (s * s) * g;
            }
        }
        d
    }

    /// The shaped reference at `t_s` (module docs).
    pub fn sample(&self, t_s: f64) -> RefSample {
        if let Some(l) = self.lead.as_ref().filter(|_| t_s < 0.0) {
            return l.sample(t_s);
        }
        if let Some(l) = self.loops.iter().find(|l| t_s > l.t0_s && t_s < l.t1_s) {
            return l.sample(t_s);
        }
        let r = self.base.sample(t_s);
        let [d0, d1, d2] = self.delta(t_s);
        let moved = self.detours.iter().any(|d| t_s >= d.lo_s && t_s <= d.hi_s);
        if d0 == 0.0 && d1 == 0.0 && d2 == 0.0 && !moved {
            return r;
        }
        let (p, t, n) = frame(&r);
        let h = 1e-4;
        let wd = r.w_radps;
        let wdd =
            (self.base.sample(t_s + h).w_radps - self.base.sample(t_s - h).w_radps) / (2.0 * h);
        let n1 = [-wd * t[0], -wd * t[1]];
        let n2 = [-wdd * t[0] - wd * wd * n[0], -wdd * t[1] - wd * wd * n[1]];
        let pos = [p[0] + d0 * n[0], p[1] + d0 * n[1]];
        let vel = [
            r.dx_mps + d1 * n[0] + d0 * n1[0],
            r.dy_mps + d1 * n[1] + d0 * n1[1],
        ];
        let acc = [
            r.ddx_mps2 + d2 * n[0] + 2.0 * d1 * n1[0] + d0 * n2[0],
            r.ddy_mps2 + d2 * n[1] + 2.0 * d1 * n1[1] + d0 * n2[1],
        ];
        let (mut pos, mut vel, mut acc) = (pos, vel, acc);
        for d in &self.detours {
            let [dp, dv, da] = d.displacement(t_s);
            for c in 0..2 {
                pos[c] += dp[c];
                vel[c] += dv[c];
                acc[c] += da[c];
            }
        }
        RefSample::derived(t_s, pos, vel, acc)
    }

    /// Position only.
    pub fn position(&self, t_s: f64) -> [f64; 2] {
        let r = self.sample(t_s);
        [r.x_m, r.y_m]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shaping_does_not_depend_on_the_run_length() {
        // The paper's ellipse with its obstacle: a run that ends where the path is
        // closest to the obstacle (inside the first hump) and runs of 15 s and 40 s
        // (which pass it again at + 4 pi s) track exactly the same shaped reference
        // over the common interval.
        let base = Reference::paper_ellipse();
        let dist = |t: f64| {
            let p = base.position(t);
            (p[0] + 4.0).hypot(p[1] - 2.0)
        };
        let t_close = (0..1200)
            .map(|k| k as f64 * 0.01)
            .min_by(|a, b| dist(*a).total_cmp(&dist(*b)))
            .unwrap();
        assert!(dist(t_close) < 0.55, "ellipse_shaped's pass circle");
        let runs: Vec<Shaped> = [t_close, 15.0, 40.0]
            .iter()
            .map(|d| ellipse_shaped(*d, None))
            .collect();
        let n = (t_close / 0.01) as usize;
        for k in 0..=n {
            let t = k as f64 * 0.01;
            let a = runs[0].sample(t);
            assert_eq!(a, runs[1].sample(t), "t = {t}");
            assert_eq!(a, runs[2].sample(t), "t = {t}");
        }
        assert!(runs[0].delta(t_close)[0].abs() > 0.05);
        assert!(runs[2].bumps.len() > runs[1].bumps.len());
    }

    fn line() -> Reference {
        Reference::Piecewise {
            start_m: [0.0, 0.0],
            segments: vec![crate::reference::Segment {
                duration_s: f64::INFINITY,
                velocity_mps: [1.0, 0.0],
            }],
            corner_blend_s: 0.0,
        }
    }

    fn circle(x: f64, y: f64, r: f64) -> PassCircle {
        PassCircle {
            center_m: [x, y],
            radius_m: r,
            keep_m: r,
        }
    }

    /// The paper's ellipse shaped round its one obstacle (pass circle 0.55 m) for
    /// `horizon_s`, with the detour limits of its plant and the turn cap `cap`.
    fn ellipse_shaped(horizon_s: f64, cap: Option<f64>) -> Shaped {
        Shaped::build(
            &Reference::paper_ellipse(),
            &[circle(-4.0, 2.0, 0.55)],
            horizon_s,
            0.6,
            1.5,
            Some(detour::TEST_LIMITS),
            cap,
        )
        .expect("the path enters the circle")
    }

    /// The reference `y = 0`, `x = t` shaped round `c` for 12 s, checked to keep out of
    /// every pass circle (to the plan's tolerance); the shaped path's `y` at each
    /// `t = x` of `at`.
    fn shaped_offsets(c: &[PassCircle], at: &[f64]) -> (Shaped, Vec<f64>) {
        let s = Shaped::build(&line(), c, 12.0, 0.6, 1.5, Some(detour::TEST_LIMITS), None)
            .expect("the path enters a circle");
        let min = (0..=(12.0 / GRID_S) as usize)
            .map(|k| {
                let p = s.position(k as f64 * GRID_S);
                c.iter()
                    .map(|c| (p[0] - c.center_m[0]).hypot(p[1] - c.center_m[1]) - c.radius_m)
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(f64::INFINITY, f64::min);
        assert!(
            min > -PLAN_TOL_M,
            "the shaped path enters a pass circle by {min}"
        );
        // sideways: the bumps' offset, or a detour's displacement
        let d = at.iter().map(|x| s.position(*x)[1]).collect();
        (s, d)
    }

    #[test]
    fn a_pocket_between_overlapping_circles_is_gone_round_not_entered() {
        // A cup of three overlapping circles open towards the robot, the path running
        // into its mouth: every normal line through the cup has a free interval inside
        // it, but the cup closes, so the plan goes round the whole cup.
        let c = [
            circle(5.0, 0.7, 0.5),
            circle(5.6, 0.0, 0.5),
            circle(5.0, -0.7, 0.5),
        ];
        let (_, d) = shaped_offsets(&c, &[5.6]);
        assert!(
            d[0].abs() > 0.5,
            "beside the cup the path is off by {} only",
            d[0]
        );
    }

    #[test]
    fn circles_on_alternate_sides_are_passed_on_alternate_sides() {
        // Two circles 4 m apart along the path, one just left of it and one just right:
        // one planning window, passed right then left, each by about its own need
        // (0.215 m), not round both on one side.
        let c = [circle(4.0, 0.3, 0.515), circle(8.0, -0.3, 0.515)];
        let (s, d) = shaped_offsets(&c, &[4.0, 8.0]);
        assert_eq!(s.bumps.len(), 1, "the two circles are one decision");
        assert!(
            d[0] < -0.2 && d[0] > -0.35,
            "first circle passed at {}",
            d[0]
        );
        assert!(
            d[1] > 0.2 && d[1] < 0.35,
            "second circle passed at {}",
            d[1]
        );
    }

    #[test]
    fn a_gap_in_a_wall_is_threaded() {
        // A wall of overlapping circles across the path with a gap right of it (edges
        // at y = -0.15 and y = -1.2): the only way through, 1.5 m of bend cannot go
        // round the wall.
        let mut c: Vec<PassCircle> = (0..4)
            .map(|k| circle(5.0, 0.3 + 0.8 * k as f64, 0.45))
            .collect();
        c.extend((0..4).map(|k| circle(5.0, -1.65 - 0.8 * k as f64, 0.45)));
        let (_, d) = shaped_offsets(&c, &[5.0]);
        assert!(
            d[0] < -0.15 && d[0] > -1.2,
            "the wall is crossed at {}",
            d[0]
        );
    }

    #[test]
    fn a_circle_before_a_closed_wall_is_still_gone_round() {
        // A circle on the path at x = 3 and, 2.5 m on, a wall of overlapping circles
        // across it, wider than any bend of 1.5 m: their windows merge, and the wall
        // leaves the merged window no plan at all. Its part before the wall is planned
        // on its own and goes round the circle; the wall is left to the filter's stop.
        let first = circle(3.0, 0.1, 0.4);
        let mut c = vec![first];
        c.extend((0..11).map(|k| circle(5.5, -2.0 + 0.4 * k as f64, 0.3)));
        let s = Shaped::build(&line(), &c, 12.0, 0.6, 1.5, Some(detour::TEST_LIMITS), None)
            .expect("the part before the wall is shaped");
        let depth = |p: [f64; 2]| first.radius_m - (p[0] - 3.0).hypot(p[1] - 0.1);
        assert!(
            depth(line().position(3.0)) > 0.3,
            "the path runs into the circle"
        );
        let deepest = (0..=(2.0 / GRID_S) as usize)
            .map(|k| depth(s.position(2.0 + k as f64 * GRID_S)))
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(
            deepest < PLAN_TOL_M,
            "the shaped path enters the circle by {deepest}"
        );
        let at_wall = s.position(5.5);
        assert!(
            at_wall[1].abs() < 0.05 && (at_wall[0] - 5.5).abs() < 0.05,
            "the wall is not shaped round: {at_wall:?}"
        );
    }

    #[test]
    fn the_heading_deviation_is_the_turn_off_the_path_and_a_fold_is_a_right_angle() {
        // delta rising at 1 m/s on a straight base path at 1 m/s: 45 degrees off it
        let delta: Vec<f64> = (0..5).map(|k| k as f64 * GRID_S).collect();
        let straight = vec![(1.0, 0.0); 5];
        for d in &heading_devs(&delta, &straight)[1..4] {
            assert!((d - std::f64::consts::FRAC_PI_4).abs() < 1e-9, "{d}");
        }
        // an offset of 1 m on the inside of a bend of radius 1 m folds the offset curve
        let folded = heading_devs(&[1.0; 3], &[(1.0, 1.0); 3]);
        assert!(folded.iter().all(|d| *d == std::f64::consts::FRAC_PI_2));
        assert!(!is_steep(&[0.3; 3], &[(1.0, 1.0); 3]));
    }

    #[test]
    fn a_gap_only_a_sharp_turn_reaches_is_threaded_and_marked_steep() {
        // A wall across the path at x = 5 with its only gap 1.35 m to the left (edges
        // at y = 1.15 and 1.55): the shaped path threads it, turning more than
        // MAX_HEADING_DEV_RAD off the path on the way, and that span is recorded round
        // t = 5 s. The paper's ellipse round its one obstacle has no steep span.
        let mut c: Vec<PassCircle> = (0..4)
            .map(|k| circle(5.0, 0.7 - 0.8 * k as f64, 0.45))
            .collect();
        c.extend((0..3).map(|k| circle(5.0, 2.0 + 0.8 * k as f64, 0.45)));
        // with detours, the steep bump is planned again in the plane: the detour
        // threads the gap too, falling behind the task's pace to turn within the cap
        let (planar, _) = shaped_offsets(&c, &[]);
        assert_eq!(planar.detours.len(), 1, "{planar:?}");
        let at_wall = (0..1200)
            .map(|k| planar.position(k as f64 * 0.01))
            .find(|p| p[0] >= 5.0)
            .expect("it reaches the wall");
        assert!(
            at_wall[1] > 1.15 && at_wall[1] < 1.55,
            "the wall is crossed at {at_wall:?}"
        );
        let fast = (0..=1200)
            .map(|k| k as f64 * 0.01)
            .filter(|t| planar.sample(*t).w_radps.abs() > 2.0);
        for t in fast {
            assert!(
                planar.steep_s.iter().any(|(a, b)| t >= *a && t <= *b),
                "t {t}"
            );
        }
        // the bump alone (no detours)
        let s = Shaped::build(&line(), &c, 12.0, 0.6, 1.5, None, None).expect("shaped");
        let d = [s.delta(5.0)[0]];
        assert!(
            d[0] > 1.15 && d[0] < 1.55,
            "the wall is crossed at {}",
            d[0]
        );
        assert!(!s.steep_s.is_empty(), "no steep span");
        assert!(
            s.steep_s.iter().any(|(a, b)| *a < 5.0 && *b > 4.0),
            "steep spans {:?}",
            s.steep_s
        );
        let ellipse = ellipse_shaped(15.0, None);
        assert!(ellipse.steep_s.is_empty(), "{:?}", ellipse.steep_s);
    }

    #[test]
    fn with_the_turn_cap_a_bump_that_turns_faster_than_it_is_steep() {
        // The paper's ellipse round its one obstacle at up to 3 m/s: its bump turns off
        // the path by less than MAX_HEADING_DEV_RAD (no steep span without the cap) but
        // asks more than 2 rad/s; with the cap those samples lie in steep spans.
        let (off, on) = (ellipse_shaped(15.0, None), ellipse_shaped(15.0, Some(2.0)));
        assert!(off.steep_s.is_empty(), "{:?}", off.steep_s);
        let fast: Vec<f64> = (0..=1500)
            .map(|k| k as f64 * 0.01)
            .filter(|t| on.bumps.iter().any(|b| *t >= b.lo_s && *t <= b.hi_s))
            .filter(|t| on.sample(*t).w_radps.abs() > 2.0)
            .collect();
        assert!(
            !fast.is_empty(),
            "the bump keeps under 2 rad/s: nothing to test"
        );
        for t in fast {
            assert!(
                on.steep_s.iter().any(|(a, b)| t >= *a && t <= *b),
                "t {t}: faster than the cap outside the steep spans {:?}",
                on.steep_s
            );
        }
        // the cap adds steep spans only: the shaped path itself is the same
        assert_eq!(on.sample(4.5), off.sample(4.5));
    }

    /// A trochoid `(a (t - b sin t), -a b cos t)`, `b > 1`, on `[-pi, pi]`: one loop
    /// round `t = 0`, sampled every `GRID_S`; with a straight base path at the same
    /// times, and the time `t1` at which it crosses itself (`sin t1 / t1 = 1 / b`,
    /// also at `-t1`).
    fn trochoid(a: f64, b: f64) -> (Vec<RefSample>, Vec<RefSample>, f64) {
        let n = (2.0 * std::f64::consts::PI / GRID_S) as usize;
        let ts: Vec<f64> = (0..=n)
            .map(|k| -std::f64::consts::PI + k as f64 * GRID_S)
            .collect();
        let path = ts
            .iter()
            .map(|&t| {
                RefSample::derived(
                    t,
                    [a * (t - b * t.sin()), -a * b * t.cos()],
                    [a * (1.0 - b * t.cos()), a * b * t.sin()],
                    [a * b * t.sin(), a * b * t.cos()],
                )
            })
            .collect();
        let base = ts
            .iter()
            .map(|&t| RefSample::derived(t, [a * t, 0.0], [a, 0.0], [0.0, 0.0]))
            .collect();
        let (mut lo, mut hi) = (1e-3, std::f64::consts::PI);
        for _ in 0..100 {
            let m = (lo + hi) / 2.0;
            if m.sin() / m > 1.0 / b {
                lo = m;
            } else {
                hi = m;
            }
        }
        (path, base, lo)
    }

    #[test]
    fn a_loop_the_base_path_does_not_have_is_cut_at_its_crossing_into_a_short_turn() {
        let (b, a) = (4.0, 0.08); // a loop of 1.6 m, crossing at 62 degrees
        let (path, base, t1) = trochoid(a, b);
        let loops = find_loops(&path, &base);
        assert_eq!(loops.len(), 1, "{loops:?}");
        let l = &loops[0];
        // the crossing, by symmetry on x = 0, at t = -t1 and t1
        assert!(l.at_m[0].abs() < 1e-3, "{l:?}");
        assert!((l.at_m[1] + a * b * t1.cos()).abs() < 1e-3, "{l:?}");
        assert!(
            (l.t0_s + t1).abs() < 0.01 && (l.t1_s - t1).abs() < 0.01,
            "{l:?}"
        );
        // enters at -phi, leaves at +phi: the loop turns 2 phi - 2 pi (clockwise), the
        // turn on the spot 2 phi (the short way, as the straight base path turns 0)
        let phi = (b * t1.sin()).atan2(1.0 - b * t1.cos());
        assert!((l.theta0_rad + phi).abs() < 0.01, "{l:?}");
        assert!((l.turn_rad - 2.0 * phi).abs() < 0.01, "{l:?}");
        // standing there, the reference turns smoothly from theta0 by turn, at the
        // rate its heading changes at
        let (mut prev, mut turned) = (l.sample(l.t0_s), 0.0);
        assert!((prev.theta_rad - l.theta0_rad).abs() < 1e-12);
        let k = 1000;
        for j in 1..=k {
            let t = l.t0_s + (l.t1_s - l.t0_s) * j as f64 / k as f64;
            let s = l.sample(t);
            assert_eq!(
                [s.x_m, s.y_m, s.v_mps, s.dx_mps, s.dy_mps],
                [l.at_m[0], l.at_m[1], 0.0, 0.0, 0.0]
            );
            let d = crate::geometry::wrap_angle(s.theta_rad - prev.theta_rad);
            assert!(d >= 0.0, "the turn goes one way: t {t}, step {d}");
            let h = (l.t1_s - l.t0_s) / k as f64;
            assert!(
                (d - h * (s.w_radps + prev.w_radps) / 2.0).abs() < 1e-6,
                "t {t}"
            );
            turned += d;
            prev = s;
        }
        assert!(
            (turned - l.turn_rad).abs() < 1e-9,
            "{turned} of {}",
            l.turn_rad
        );
    }

    #[test]
    fn a_loop_of_the_base_path_itself_a_long_one_or_a_hairpin_is_kept() {
        // the task's own loop: the shaped path turns as the base path does
        let (path, base, _) = trochoid(0.08, 4.0);
        assert!(find_loops(&path, &path).is_empty());
        assert!(find_loops(&base, &base).is_empty());
        // four times as large: 6.4 m of loop, beyond LOOP_MAX_M
        let (path, base, _) = trochoid(0.32, 4.0);
        assert!(find_loops(&path, &base).is_empty());
        // b = 2 crosses at 98 degrees: the turn on the spot would be 1.7 rad, a
        // hairpin's more than LOOP_MAX_TURN_RAD (with a 1.6 m loop too)
        let (path, base, _) = trochoid(0.25, 2.0);
        assert!(find_loops(&path, &base).is_empty());
    }

    /// The unit line with one bump of `amp` m centred at `t` s (sigma 0.5 s).
    fn line_bumped(amp: f64, t: f64) -> Shaped {
        Shaped {
            base: line(),
            bumps: vec![Bump {
                sigma_s: 0.5,
                t_s: vec![t],
                amp_m: vec![amp],
                lo_s: t - 3.0,
                hi_s: t + 3.0,
            }],
            steep_s: Vec::new(),
            detours: Vec::new(),
            loops: Vec::new(),
            lead: None,
        }
    }

    #[test]
    fn a_start_the_shaping_turns_steeply_gets_a_turn_on_the_spot_first() {
        // delta'(0) = 2 e^(-1/2) / 0.5 = 2.43 m/s at 1 m/s: the start leaves 1.18 rad
        // off the line
        let mut sh = line_bumped(2.0, 0.5);
        let own = sh.sample(0.0).theta_rad;
        assert!((own - 2.43f64.atan()).abs() < 0.01, "{own}");
        sh.turn_at_start(0.0, 2.0);
        let lead = sh.lead.clone().expect("a lead");
        assert!((lead.t0_s + 1.5 * own / 2.0).abs() < 1e-9, "{lead:?}");
        assert!(sh.steep_s.contains(&(lead.t0_s, 0.0)));
        // it stands at the start, from the robot's heading to the reference's
        let (a, b) = (sh.sample(lead.t0_s), sh.sample(-1e-9));
        assert!(a.theta_rad.abs() < 1e-9 && (b.theta_rad - own).abs() < 1e-6);
        let start = sh.sample(0.0);
        for r in [a, b] {
            assert!(r.v_mps == 0.0 && r.x_m == start.x_m && r.y_m == start.y_m);
        }
        // a robot that already faces the reference's way gets none (and the span goes)
        sh.turn_at_start(own - 0.5, 2.0);
        assert!(sh.lead.is_none() && sh.steep_s.is_empty(), "{sh:?}");
        // nor one on a start the shaping leaves alone, however the robot faces
        let mut later = line_bumped(2.0, 5.0);
        later.turn_at_start(2.0, 2.0);
        assert!(later.lead.is_none());
    }

    #[test]
    fn a_shaped_reference_stands_in_its_loops_and_is_itself_elsewhere() {
        let (path, base, _) = trochoid(0.08, 4.0);
        let l = find_loops(&path, &base).remove(0);
        let shaped = Shaped {
            base: line(),
            bumps: Vec::new(),
            steep_s: Vec::new(),
            detours: Vec::new(),
            loops: vec![l.clone()],
            lead: None,
        };
        let mid = (l.t0_s + l.t1_s) / 2.0;
        assert_eq!(shaped.sample(mid), l.sample(mid));
        assert_eq!(shaped.sample(l.t1_s + 0.1), line().sample(l.t1_s + 0.1));
        let mut again = shaped.clone();
        again.untie_loops(); // nothing to untie on a straight line: the loop goes
        assert!(again.loops.is_empty() && again.steep_s.is_empty());
    }
}
