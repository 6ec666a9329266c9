//! The passage of last resort (issue 8): a planning window for which the shaping
//! planner ([`crate::shaping`]) finds no chain of normal intervals at all (a lobe of a
//! figure-eight inside a cluster, a way round that needs more than a sideways bend),
//! or only chains whose smoothed curve still goes through a pass circle, or only a
//! steep one (a sideways bend that turns sharply off the path), is planned in the
//! plane instead, as a *time-indexed* path, then smoothed. Before, such a window was
//! left unshaped, or shaped through a circle, and the reactive filter had to find the
//! way alone; in clutter it often ended in a pocket (suite stalls). A steep bend that
//! gets no detour is kept, and retimed ([`crate::retime`]).
//!
//! **Search.** Every [`STEP_S`] of the window the path holds one cell of a
//! [`CELL_M`] grid: a cell free of every pass circle (grown by [`SLACK_M`]) and within
//! `max_offset_m` of the base reference at that time (the same bend limit the normal
//! shaping has, now as a disc: the path may also fall behind or run ahead). Between
//! steps it moves at most `v_max dt` (the speed cap, `cbf.shaping.retime_speed_fraction`
//! of `plant.v_max_mps`), and the midpoint of the move must be free too. It starts
//! and ends on the base reference at the window's ends (which are outside every circle:
//! the windows are built that way). Dynamic programming over (step, cell) finds the
//! path of least cost, the cost of a step being its distance from the base reference
//! plus [`SPEED_WEIGHT`] times how far its move differs from the reference's own move:
//! it stays close and keeps the reference's pace where it can. No path = the window
//! keeps what the normal planner gave (nothing, when the corridor is closed: the filter
//! stops the robot in front, the `blocked` outcome).
//!
//! **Smoothing.** The displacement from the base reference, `D(t) = q(t) - p(t)`, is
//! fitted by a sum of Gaussians with 2-vector amplitudes, `sum_j A_j exp(-((t - t_j) /
//! sigma)^2 / 2)` (the sigma of the window's normal shaping, amplitudes every
//! [`FIT_STRIDE`] samples), starting from the plain convolution and pushing each point
//! that smoothing left inside a pass circle out along the circle's radius, round after
//! round. The result is smooth to every order, so the shaped reference's derivatives
//! stay analytic: `P = p + D`, `P' = p' + D'`, `P'' = p'' + D''`. A smoothed path that
//! still enters a pass circle by more than [`MAX_DEPTH_M`], or slows below
//! [`MIN_SPEED_MPS`] (eq. 9 divides by `vd^2`), is not used.
//!
//! **Sharp turns.** The search does not bound the turn rate, so where the smoothed
//! path asks a yaw rate above `retime_turn_fraction` of `plant.w_max_radps`, that span
//! is returned as steep and retimed like a steep passage ([`crate::retime`]) rather
//! than the detour being dropped. It is looked for wherever the displacement reaches
//! (6 sigma either side of the window), so a sharp corner of the task's own just
//! before the detour is slowed with it: a robot that comes out of the corner late
//! cuts inside the detour, into the pocket it goes round (suite seed 26, case 284).
//!
//! **Narrow passages.** The pass circles hold the filter's tangential-pass radius and
//! the shaping clearance (R + 0.11 m with the product defaults) and the search grows
//! them by [`SLACK_M`]: a gap of up to about 0.28 m between two obstacles is closed to
//! the plan, though the filter's own pass discs (`keep_m`, about R + margin + l, the
//! pass circles without the clearance) leave it room above 0.16 m. A
//! window with no chain of normal intervals and no detour is planned once more
//! through such gaps ([`plan_narrow`]): each circle of a pair whose grown pass discs
//! reach past the middle of the gap their keep discs leave is cut back to leave a
//! channel of [`NARROW_HALF_M`] either side of that middle ([`narrowed`]); the search
//! runs on the cut circles eased by [`NARROW_EASE_M`] (never inside a keep disc), and
//! the smoothing must keep out of the cut circles to [`NARROW_DEPTH_M`]. Within
//! [`NECK_M`] of each such gap's middle the path must cross square to the gap (its
//! direction at most [`NECK_MAX_SIN`] off the gap's normal): a robot that turns
//! inside a gap this narrow swings its look-ahead point into one side and stops
//! there, and the window is better left to the filter (suite seeds 17, 28 and 32:
//! the reference turned into gaps of a cluster, and the robot stood in them). The
//! search and the smoothing already turn a path square to a slanted gap before it
//! and back after it, and a path that curves round one circle of its gap crosses it
//! a little skewed, 24 to 30 degrees in a cluster of the suite (seed 63's 227,
//! in lab/tests/suite.rs): the limit lets those through (a wall turned 60 degrees from square to the
//! path is planned) and refuses a path that turns in the gap itself (a 60 degree
//! corner of the reference at the gap's middle is not; both in the tests). The
//! reference then leads the robot through the gap's middle, where the filter's rows
//! are furthest from binding; before, the window was left unshaped and the filter
//! alone met the gap, often at an angle it could not turn out of. A gap the keep
//! discs close has no plan: the `blocked` outcome stays the filter's safe stop.
//! `cbf.shaping.narrow` switches this off.
//!
//! **The run's start.** A window that opens the run is pinned there: the smoothing
//! also pulls the displacement at t = 0 back to zero ([`PIN_TOL_M`]), so the shaped
//! reference starts where the robot does.
//!
//! **Paced search.** The search keeps close to the base reference at each step, so
//! it may swing round a circle and back faster than the smoothing's `sigma` can
//! follow, and the smoothed path then cuts through the circle (more so from a pinned
//! start beside it). When [`plan`] (and [`plan_narrow`]) give nothing, [`plan_paced`]
//! searches again with the pace mismatch weighed 4 and then 16 times as much
//! ([`PACED_WEIGHTS`]): the displacement then changes more slowly, the path falling
//! behind or running ahead of the task instead, back on it by the window's end.
//!
//! **Replans from the robot** ([`replan`], run by the governor while the robot drives,
//! [`crate::govern`]): the same search and smoothing over a window of the tracked
//! reference, but from the robot's position instead of the window's first sample,
//! with the bend limit widened round the start to take the robot in
//! ([`REPLAN_SLACK_M`]), the displacement pinned to the robot's offset at the start,
//! and the pass circles the robot is already inside shrunk to leave it outside. Its
//! moves keep inside the cone of headings the robot can have turned to by then (its
//! measured heading, plus or minus its turn rate times the time, widened by
//! [`HEADING_TOL_RAD`] and half a cell across the move for the grid): a robot that
//! heads away from its reference at speed cannot turn to it on the spot, and a path
//! that asks it to is one it overshoots, out to the far side of the next circle
//! (suite seeds 41, 42 and 54, cases 106, 040 and 040: fast `paper_ellipse` runs
//! that stalled with replans that planned positions alone, and pass now).
//!
//! Nothing else changes: windows with a clear plan keep their bumps, and the filter
//! stays the guarantee under every reference.

use crate::reference::RefSample;
use crate::shaping::{steep_span, PassCircle, GRID_S};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Grid cell edge of the search, m.
pub const CELL_M: f64 = 0.04;
/// Time between the search's steps, s.
pub const STEP_S: f64 = 0.1;
/// How much the search grows each pass circle, m (about a cell's half diagonal, so a
/// free cell centre keeps its whole cell out).
pub const SLACK_M: f64 = 0.03;
/// Weight of a step's pace mismatch (its move minus the reference's move, m) against
/// its distance from the reference, m.
pub const SPEED_WEIGHT: f64 = 2.0;
/// The heavier pace weights [`plan_paced`] searches with, in order.
pub const PACED_WEIGHTS: [f64; 2] = [4.0 * SPEED_WEIGHT, 16.0 * SPEED_WEIGHT];
/// Deepest the smoothed path may come inside a pass circle, m (beyond this the
/// detour is not used).
pub const MAX_DEPTH_M: f64 = 0.02;
/// Half-width of the channel a narrow passage keeps open round a gap's middle, m
/// ([`narrowed`]).
pub const NARROW_HALF_M: f64 = 0.01;
/// How much the narrow search eases the narrowed circles, m, so that the grid's
/// cells find the channel ([`plan_narrow`]; never inside what the robot keeps).
pub const NARROW_EASE_M: f64 = 0.02;
/// Deepest a narrow passage's smoothed path may come inside a narrowed circle, m.
pub const NARROW_DEPTH_M: f64 = 0.005;
/// Radius round a narrow gap's middle in which a narrow plan must cross it square, m.
pub const NECK_M: f64 = 0.3;
/// Largest sine of the angle between a narrow plan's direction and its gap's line
/// within [`NECK_M`] of the gap's middle (0.5: 30 degrees off square; 0.25 and then
/// 0.4 before, both 2026-12-24).
pub const NECK_MAX_SIN: f64 = 0.5;
/// How far beyond the robot's distance from its sample a replan's bend limit starts,
/// m ([`replan`]).
pub const REPLAN_SLACK_M: f64 = 0.5;
/// A replan's moves keep within the cone of headings the robot can turn to
/// ([`replan`]), widened by this (and by half a cell across each move) for the
/// grid's rounding, rad.
pub const HEADING_TOL_RAD: f64 = 0.2;
/// Slowest the smoothed path may move, m/s.
pub const MIN_SPEED_MPS: f64 = 0.05;
/// Longest window a detour is planned for, s: the search's table grows with the
/// window's steps and the smoothing's kernel with their square (120 s: about 60 MB and
/// 50 MB). A reference inside the circles for longer is left to the normal planner.
pub const MAX_WINDOW_S: f64 = 120.0;
/// Most push-out rounds of the smoothing.
const FIT_ROUNDS: usize = 300;
/// Share of a point's miss added to its amplitude per round (beyond the plain
/// convolution's 1: a miss a few samples long moves the smoothed curve by a small
/// part of itself per round).
const FIT_GAIN: f64 = 3.0;
/// Grid samples between the smoothing's amplitudes.
pub const FIT_STRIDE: usize = 5;
/// How far from the run's start a detour that opens the run may begin, m.
pub const PIN_TOL_M: f64 = 1e-3;
/// How far outside a pass circle the push-out aims, m.
const FIT_AIM_M: f64 = 2e-3;

/// What a detour may ask of the robot ([`crate::shaping::Shaped::build`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetourLimits {
    /// The search's speed cap, m/s.
    pub v_max_mps: f64,
    /// Yaw rate above which the smoothed path's span is steep (retimed), rad/s.
    pub w_max_radps: f64,
    /// Plan through narrow passages when nothing else passes ([`plan_narrow`],
    /// `cbf.shaping.narrow`).
    pub narrow: bool,
}

/// The product plant's limits (0.75 v_max, w_max) with narrow passages, for tests.
#[cfg(test)]
pub(crate) const TEST_LIMITS: DetourLimits = DetourLimits {
    v_max_mps: 2.625,
    w_max_radps: 2.0,
    narrow: true,
};

/// One window's detour: `D(t) = sum_j amp_j exp(-((t - t_j) / sigma)^2 / 2)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detour {
    pub sigma_s: f64,
    pub t_s: Vec<f64>,
    pub amp_m: Vec<[f64; 2]>,
    /// Nothing of this detour reaches outside `[lo, hi]` (6 sigma beyond its samples).
    pub lo_s: f64,
    pub hi_s: f64,
}

impl Detour {
    /// `[D, D', D'']` at `t_s` (m, m/s, m/s^2), zero outside `[lo_s, hi_s]`.
    pub fn displacement(&self, t_s: f64) -> [[f64; 2]; 3] {
        let mut d = [[0.0; 2]; 3];
        if t_s < self.lo_s || t_s > self.hi_s {
            return d;
        }
        let s = self.sigma_s;
        for (tj, a) in self.t_s.iter().zip(&self.amp_m) {
            let u = (t_s - tj) / s;
            let g = (-0.5 * u * u).exp();
            let (g1, g2) = (-u / s * g, (u * u - 1.0) / (s * s) * g);
            for c in 0..2 {
                d[0][c] += a[c] * g;
                d[1][c] += a[c] * g1;
                d[2][c] += a[c] * g2;
            }
        }
        d
    }
}

/// The detour through `window` (the base reference's samples, [`GRID_S`] apart, whose
/// first and last lie outside every circle) and the steep span, s, in which the shaped
/// path turns faster than `w_max_radps` (if any; padded as `shaping::steep_span`
/// pads) over `around` (the base's samples from
/// the Gaussians' reach, 6 sigma, before the window to as far after it); `None` when
/// no path exists or its smoothing does not keep out (module docs).
pub fn plan(
    window: &[RefSample],
    around: &[RefSample],
    circles: &[PassCircle],
    max_offset_m: f64,
    v_max_mps: f64,
    w_max_radps: f64,
    sigma_s: f64,
) -> Option<(Detour, Option<(f64, f64)>)> {
    let limits = [max_offset_m, v_max_mps, w_max_radps, sigma_s];
    plan_weighted(window, around, circles, limits, &[SPEED_WEIGHT])
}

/// [`plan`] searched again at a pace closer to the task's ([`PACED_WEIGHTS`]): a path
/// that goes round a circle and back faster than the smoothing's `sigma` can follow
/// is smoothed through that circle, and [`plan`] drops it; the same search with the
/// pace mismatch weighed more goes round more slowly, falling behind or running
/// ahead of the task instead (suite seed 25, case 546: a window that opens the run
/// beside a circle, whose pinned start leaves no room for a quick swing round it).
/// The shaping tries it after [`plan`] and [`plan_narrow`].
pub fn plan_paced(
    window: &[RefSample],
    around: &[RefSample],
    circles: &[PassCircle],
    max_offset_m: f64,
    v_max_mps: f64,
    w_max_radps: f64,
    sigma_s: f64,
) -> Option<(Detour, Option<(f64, f64)>)> {
    let limits = [max_offset_m, v_max_mps, w_max_radps, sigma_s];
    plan_weighted(window, around, circles, limits, &PACED_WEIGHTS)
}

/// A path in the plane from `from` (the robot, at `window`'s start) back onto
/// `window` (the tracked reference's samples, [`GRID_S`] apart, whose last lies
/// outside every circle) at its end, round `circles`, smoothed as [`plan`] smooths
/// (sigma `sigma_s`), its displacement from the window pinned at the start to the
/// robot's offset (`D(t0) = from - p(t0)`, within ten [`PIN_TOL_M`]) and zero at the
/// end; `None` when no path exists or its smoothing does not keep out
/// ([`crate::govern`]). A circle the robot is already inside (the filter lets it
/// closer than a pass circle) is shrunk to leave it outside, so a robot the filter
/// holds beside a circle has a way out. `heading` is the robot's measured heading and
/// the fastest it turns (rad, rad/s): the search's moves keep inside the cone of
/// headings it can have turned to (module docs); a non-finite one leaves them free.
pub fn replan(
    window: &[RefSample],
    circles: &[PassCircle],
    from: [f64; 2],
    heading: (f64, f64),
    max_offset_m: f64,
    v_max_mps: f64,
    sigma_s: f64,
) -> Option<Detour> {
    let n = window.len();
    if n < 2
        || (n - 1) as f64 * GRID_S > MAX_WINDOW_S
        || !(from[0].is_finite() && from[1].is_finite())
    {
        return None;
    }
    let circles: Vec<PassCircle> = circles
        .iter()
        .map(|c| {
            let d = (from[0] - c.center_m[0]).hypot(from[1] - c.center_m[1]);
            PassCircle {
                radius_m: c.radius_m.min(d - SLACK_M - CELL_M).max(0.0),
                ..*c
            }
        })
        .collect();
    let p0 = pos(&window[0]);
    let pin = [from[0] - p0[0], from[1] - p0[1]];
    let q = search(
        window,
        &grown(&circles),
        max_offset_m,
        v_max_mps,
        SPEED_WEIGHT,
        Some((from, heading)),
    )?;
    let limits = [max_offset_m, v_max_mps, f64::INFINITY, sigma_s];
    smooth_detour(window, window, &circles, &q, MAX_DEPTH_M, limits, Some(pin)).map(|(d, _)| d)
}

/// [`plan`] with the search's pace weights `speed_weights`, tried in order.
fn plan_weighted(
    window: &[RefSample],
    around: &[RefSample],
    circles: &[PassCircle],
    limits: [f64; 4],
    speed_weights: &[f64],
) -> Option<(Detour, Option<(f64, f64)>)> {
    let grown = grown(circles);
    plan_in(
        window,
        around,
        circles,
        &grown,
        MAX_DEPTH_M,
        limits,
        speed_weights,
    )
}

/// `circles` grown by the search's [`SLACK_M`].
fn grown(circles: &[PassCircle]) -> Vec<PassCircle> {
    circles
        .iter()
        .map(|c| PassCircle {
            radius_m: c.radius_m + SLACK_M,
            ..*c
        })
        .collect()
}

/// [`plan`] through the narrow passages of `circles` ([`narrowed`]): the detour of a
/// window that [`plan`] found none for, threading a gap between two circles whose
/// pass discs close it through the gap's middle. `None` when no pair of circles is
/// narrow, or no path exists, or its smoothing does not keep out of the narrowed
/// circles to [`NARROW_DEPTH_M`].
pub fn plan_narrow(
    window: &[RefSample],
    around: &[RefSample],
    circles: &[PassCircle],
    max_offset_m: f64,
    v_max_mps: f64,
    w_max_radps: f64,
    sigma_s: f64,
) -> Option<(Detour, Option<(f64, f64)>)> {
    let narrow = narrowed(circles)?;
    // the search's circles: the narrowed ones eased by NARROW_EASE_M (never inside
    // what the robot must keep) so that the grid has cells in the passage, the others
    // grown by the slack as in `plan`
    let search: Vec<PassCircle> = narrow
        .iter()
        .zip(circles)
        .map(|(n, c)| PassCircle {
            radius_m: if n.radius_m < c.radius_m {
                (n.radius_m - NARROW_EASE_M).max(n.keep_m)
            } else {
                c.radius_m + SLACK_M
            },
            ..*c
        })
        .collect();
    let limits = [max_offset_m, v_max_mps, w_max_radps, sigma_s];
    let (detour, sharp) = plan_in(
        window,
        around,
        &narrow,
        &search,
        NARROW_DEPTH_M,
        limits,
        &[SPEED_WEIGHT],
    )?;
    // the path must cross each gap it threads square to it: a robot that turns into
    // a gap this narrow sweeps its look-ahead point into one side and stops there
    let worst = necks(&narrow, circles)
        .iter()
        .map(|(m, u)| {
            window
                .iter()
                .filter_map(|r| {
                    let [d, d1, _] = detour.displacement(r.t_s);
                    let p = [r.x_m + d[0] - m[0], r.y_m + d[1] - m[1]];
                    let v = [r.dx_mps + d1[0], r.dy_mps + d1[1]];
                    let speed = v[0].hypot(v[1]);
                    (p[0].hypot(p[1]) <= NECK_M && speed > 0.0)
                        .then(|| ((v[0] * u[0] + v[1] * u[1]) / speed).abs())
                })
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    (worst <= NECK_MAX_SIN).then_some((detour, sharp))
}

/// The narrow gaps of `narrow` (the cut circles of [`narrowed`] beside `circles`):
/// each pair of cut circles' gap middle and the unit vector along their centres.
fn necks(narrow: &[PassCircle], circles: &[PassCircle]) -> Vec<([f64; 2], [f64; 2])> {
    let cut = |k: usize| narrow[k].radius_m < circles[k].radius_m;
    let mut out = Vec::new();
    for i in 0..narrow.len() {
        for j in i + 1..narrow.len() {
            let (a, b) = (&narrow[i], &narrow[j]);
            let ab = [b.center_m[0] - a.center_m[0], b.center_m[1] - a.center_m[1]];
            let d = ab[0].hypot(ab[1]);
            let g = 0.5 * (d - a.keep_m - b.keep_m);
            // a pair whose cut discs leave the channel (not two far circles)
            if !(cut(i) && cut(j) && g > 0.0 && a.radius_m + b.radius_m > d - 4.0 * NARROW_HALF_M) {
                continue;
            }
            let u = [ab[0] / d, ab[1] / d];
            let s = a.keep_m + g;
            out.push(([a.center_m[0] + s * u[0], a.center_m[1] + s * u[1]], u));
        }
    }
    out
}

/// `circles` with every circle shrunk where a neighbour leaves a narrow passage: the
/// two circles' pass discs, grown by the search's [`SLACK_M`], reach past the middle
/// of the gap between the discs the robot must keep (`keep_m`), but those leave one
/// (`g = (|c_i - c_j| - keep_i - keep_j) / 2 > 0`). Each is then cut to `keep + g -
/// NARROW_HALF_M` (at least `keep + g / 2`), so a channel of `2 NARROW_HALF_M` stays
/// open round the gap's middle, where the filter's rows are furthest from binding.
/// `None` when no circle shrinks.
pub fn narrowed(circles: &[PassCircle]) -> Option<Vec<PassCircle>> {
    let mut out = circles.to_vec();
    let mut any = false;
    for i in 0..circles.len() {
        for j in i + 1..circles.len() {
            let (a, b) = (&circles[i], &circles[j]);
            let d = (a.center_m[0] - b.center_m[0]).hypot(a.center_m[1] - b.center_m[1]);
            let g = 0.5 * (d - a.keep_m - b.keep_m);
            if g <= 0.0 {
                continue; // closed: the robot fits nowhere between them
            }
            let cut = (g - NARROW_HALF_M).max(0.5 * g);
            for k in [i, j] {
                let c = &circles[k];
                if c.radius_m + SLACK_M > c.keep_m + g && c.keep_m + cut < out[k].radius_m {
                    out[k].radius_m = c.keep_m + cut;
                    any = true;
                }
            }
        }
    }
    any.then_some(out)
}

/// [`plan`] and [`plan_narrow`]: search on `search` (grown already), smooth against
/// `circles`, keep the result when it enters none of them deeper than `max_depth_m`.
fn plan_in(
    window: &[RefSample],
    around: &[RefSample],
    circles: &[PassCircle],
    search_circles: &[PassCircle],
    max_depth_m: f64,
    limits: [f64; 4],
    speed_weights: &[f64],
) -> Option<(Detour, Option<(f64, f64)>)> {
    let n = window.len();
    if n < 2 || (n - 1) as f64 * GRID_S > MAX_WINDOW_S {
        return None;
    }
    let [max_offset_m, v_max_mps, ..] = limits;
    speed_weights.iter().find_map(|w| {
        let q = search(window, search_circles, max_offset_m, v_max_mps, *w, None)?;
        // a window that opens the run is pinned to its start: the robot starts on the
        // task's reference, and a detour whose smoothing leaks back to t = 0 would ask
        // it to be elsewhere at once (suite seed 38, case 527: 0.43 m off, beside a
        // circle)
        let pin = (window[0].t_s <= 0.0).then_some([0.0; 2]);
        smooth_detour(window, around, circles, &q, max_depth_m, limits, pin)
    })
}

/// The smoothed detour of the searched path `q` ([`plan_in`]), when it keeps out.
fn smooth_detour(
    window: &[RefSample],
    around: &[RefSample],
    circles: &[PassCircle],
    q: &[[f64; 2]],
    max_depth_m: f64,
    [_, _, w_max_radps, sigma_s]: [f64; 4],
    pin: Option<[f64; 2]>,
) -> Option<(Detour, Option<(f64, f64)>)> {
    let n = window.len();
    // displacement targets at every sample: the path between its steps, linearly
    let stride = (STEP_S / GRID_S).round() as usize;
    let steps = step_indices(n, stride);
    let mut target = vec![[0.0; 2]; n];
    for w in 0..steps.len() - 1 {
        let (i0, i1) = (steps[w], steps[w + 1]);
        for (i, t) in target.iter_mut().enumerate().take(i1 + 1).skip(i0) {
            let f = (i - i0) as f64 / (i1 - i0) as f64;
            for c in 0..2 {
                let qc = q[w][c] + f * (q[w + 1][c] - q[w][c]);
                t[c] = qc - pos(&window[i])[c];
            }
        }
    }
    let pin_m = pin.unwrap_or([0.0; 2]);
    target[0] = pin_m;
    target[n - 1] = [0.0; 2];
    // amplitudes on every FIT_STRIDE-th sample (and the last): sigma spans tens of them
    let idx = step_indices(n, FIT_STRIDE);
    let m = idx.len();
    let ts: Vec<f64> = idx.iter().map(|i| window[*i].t_s).collect();
    let kernel: Vec<f64> = (0..m * m)
        .map(|e| (-0.5 * ((ts[e / m] - ts[e % m]) / sigma_s).powi(2)).exp())
        .collect();
    let unit = FIT_STRIDE as f64 * GRID_S / (sigma_s * (2.0 * std::f64::consts::PI).sqrt());
    let mut amp: Vec<[f64; 2]> = idx
        .iter()
        .map(|i| [target[*i][0] * unit, target[*i][1] * unit])
        .collect();
    let smoothed = |amp: &[[f64; 2]]| -> Vec<[f64; 2]> {
        (0..m)
            .map(|a| {
                let row = &kernel[a * m..(a + 1) * m];
                let p = pos(&window[idx[a]]);
                let d = row
                    .iter()
                    .zip(amp)
                    .fold([0.0, 0.0], |d, (g, x)| [d[0] + g * x[0], d[1] + g * x[1]]);
                [p[0] + d[0], p[1] + d[1]]
            })
            .collect()
    };
    // the deepest circle a point is in: (depth, outward unit vector)
    let miss = |p: [f64; 2], aim: f64| -> Option<(f64, [f64; 2])> {
        circles
            .iter()
            .filter_map(|c| {
                let w = [p[0] - c.center_m[0], p[1] - c.center_m[1]];
                let d = w[0].hypot(w[1]);
                let depth = c.radius_m + aim - d;
                (depth > 0.0).then(|| (depth, [w[0] / d.max(1e-12), w[1] / d.max(1e-12)]))
            })
            .max_by(|a, b| a.0.total_cmp(&b.0))
    };
    // a pinned window's displacement starts at `pin`: 0 for a window that opens the
    // run ([`plan_in`]), the robot's offset for a replan ([`replan`])
    let pinned = pin.is_some();
    for _ in 0..FIT_ROUNDS {
        let mut any = false;
        let now = smoothed(&amp);
        for (a, p) in now.iter().enumerate() {
            if let Some((depth, u)) = miss(*p, FIT_AIM_M) {
                any = true;
                amp[a][0] += depth * u[0] * unit * FIT_GAIN;
                amp[a][1] += depth * u[1] * unit * FIT_GAIN;
            }
        }
        let start = pos(&window[0]);
        let off = [
            now[0][0] - start[0] - pin_m[0],
            now[0][1] - start[1] - pin_m[1],
        ];
        if pinned && off[0].hypot(off[1]) > PIN_TOL_M {
            any = true;
            amp[0][0] -= off[0] * unit * FIT_GAIN;
            amp[0][1] -= off[1] * unit * FIT_GAIN;
        }
        if !any {
            break;
        }
    }
    let detour = Detour {
        sigma_s,
        lo_s: ts[0] - 6.0 * sigma_s,
        hi_s: ts[m - 1] + 6.0 * sigma_s,
        amp_m: amp,
        t_s: ts,
    };
    // checked on every sample of the window
    let path: Vec<[f64; 2]> = window
        .iter()
        .map(|r| {
            let d = detour.displacement(r.t_s)[0];
            [r.x_m + d[0], r.y_m + d[1]]
        })
        .collect();
    let depth = path
        .iter()
        .filter_map(|p| miss(*p, 0.0).map(|(d, _)| d))
        .fold(0.0, f64::max);
    // the shaped reference's speed and yaw rate (eq. 9) on every sample
    let speed_turn = |r: &RefSample| {
        let [_, d1, d2] = detour.displacement(r.t_s);
        let v = [r.dx_mps + d1[0], r.dy_mps + d1[1]];
        let a = [r.ddx_mps2 + d2[0], r.ddy_mps2 + d2[1]];
        let v2 = v[0] * v[0] + v[1] * v[1];
        (v2.sqrt(), (v[0] * a[1] - v[1] * a[0]) / v2.max(1e-12))
    };
    let slowest = window
        .iter()
        .map(|r| speed_turn(r).0)
        .fold(f64::INFINITY, f64::min);
    let sharp = steep_span(
        around
            .iter()
            .filter(|r| speed_turn(r).1.abs() > w_max_radps)
            .map(|r| r.t_s),
    );
    // a pinned start the smoothing did not bring home is not used either
    let start = detour.displacement(window[0].t_s)[0];
    let (ox, oy) = (start[0] - pin_m[0], start[1] - pin_m[1]);
    let home = !pinned || ox.hypot(oy) <= 10.0 * PIN_TOL_M;
    (depth <= max_depth_m && slowest >= MIN_SPEED_MPS && home).then_some((detour, sharp))
}
fn pos(r: &RefSample) -> [f64; 2] {
    [r.x_m, r.y_m]
}

/// The sample indices of the search's steps: every `stride`-th, and the last.
fn step_indices(n: usize, stride: usize) -> Vec<usize> {
    let mut s: Vec<usize> = (0..n).step_by(stride.max(1)).collect();
    if *s.last().expect("n >= 1") != n - 1 {
        s.push(n - 1);
    }
    s
}

/// The least-cost time-indexed path (module docs) outside `circles` (grown by the
/// caller): one point per step of [`step_indices`], or `None`. From `from` instead of
/// the window's first sample ([`replan`]), the bend limit at step `k` is widened to
/// `d0 + REPLAN_SLACK_M - v_max t_k / 2` (`d0` the robot's distance from that sample,
/// `t_k` the step's time into the window), so the robot's start is inside it and the
/// limit closes in on `max_offset_m` at half the speed cap; and with a finite heading
/// `(th, w)` beside `from`, a move ending at `t_k` points at most `w t_k` (plus the
/// rounding allowance) off `th`.
fn search(
    window: &[RefSample],
    circles: &[PassCircle],
    max_offset_m: f64,
    v_max_mps: f64,
    speed_weight: f64,
    from: Option<([f64; 2], (f64, f64))>,
) -> Option<Vec<[f64; 2]>> {
    // the cone's axis (cos, sin) and turn rate, once
    let heading = from
        .map(|f| f.1)
        .filter(|(th, w)| th.is_finite() && w.is_finite())
        .map(|(th, w)| (th.cos(), th.sin(), w));
    let from = from.map(|f| f.0);
    let n = window.len();
    let steps = step_indices(n, (STEP_S / GRID_S).round() as usize);
    let centres: Vec<[f64; 2]> = steps.iter().map(|i| pos(&window[*i])).collect();
    let reach = (v_max_mps * STEP_S / CELL_M).floor() as isize;
    let d0 = from.map_or(0.0, |f| (f[0] - centres[0][0]).hypot(f[1] - centres[0][1]));
    let limit = |k: usize| {
        let t = (steps[k] - steps[0]) as f64 * GRID_S;
        match from {
            Some(_) => max_offset_m.max(d0 + REPLAN_SLACK_M - 0.5 * v_max_mps * t),
            None => max_offset_m,
        }
    };
    let pad = limit(0) + (reach + 2) as f64 * CELL_M;
    let ([x0, y0], [x1, y1]) = crate::geometry::padded_bounds(&centres, pad);
    let nx = ((x1 - x0) / CELL_M).ceil() as usize + 1;
    let ny = ((y1 - y0) / CELL_M).ceil() as usize + 1;
    let at = |i: usize, j: usize| [x0 + i as f64 * CELL_M, y0 + j as f64 * CELL_M];
    let cell = |p: [f64; 2]| {
        let i = ((p[0] - x0) / CELL_M).round() as usize;
        let j = ((p[1] - y0) / CELL_M).round() as usize;
        (i.min(nx - 1), j.min(ny - 1))
    };
    let mut free = vec![true; nx * ny];
    for c in circles {
        let r = c.radius_m;
        let (i0, j0) = cell([c.center_m[0] - r, c.center_m[1] - r]);
        let (i1, j1) = cell([c.center_m[0] + r, c.center_m[1] + r]);
        for j in j0..=j1 {
            for i in i0..=i1 {
                let p = at(i, j);
                if (p[0] - c.center_m[0]).hypot(p[1] - c.center_m[1]) <= r {
                    free[j * nx + i] = false;
                }
            }
        }
    }
    // the moves of one step, as flat index offsets: (cell offset, its midpoint's
    // offset, move vector)
    let dxy = |c: usize| (c % nx, c / nx);
    let moves: Vec<(isize, isize, [f64; 2])> = (-reach..=reach)
        .flat_map(|dj| (-reach..=reach).map(move |di| (di, dj)))
        .filter(|(di, dj)| {
            ((di * di + dj * dj) as f64).sqrt() * CELL_M <= v_max_mps * STEP_S + 1e-9
        })
        .map(|(di, dj)| {
            (
                dj * nx as isize + di,
                (dj / 2) * nx as isize + di / 2,
                [di as f64 * CELL_M, dj as f64 * CELL_M],
            )
        })
        .collect();
    let disc = |k: usize| -> Vec<u32> {
        let c = centres[k];
        let max_offset_m = limit(k);
        let (i0, j0) = cell([c[0] - max_offset_m, c[1] - max_offset_m]);
        let (i1, j1) = cell([c[0] + max_offset_m, c[1] + max_offset_m]);
        let mut out = Vec::new();
        for j in j0..=j1 {
            for i in i0..=i1 {
                let p = at(i, j);
                if free[j * nx + i] && (p[0] - c[0]).hypot(p[1] - c[1]) <= max_offset_m {
                    out.push((j * nx + i) as u32);
                }
            }
        }
        out
    };
    let start = {
        let (i, j) = cell(from.unwrap_or(centres[0]));
        j * nx + i
    };
    let end = {
        let (i, j) = cell(centres[centres.len() - 1]);
        j * nx + i
    };
    if !free[start] || !free[end] {
        return None;
    }
    // per step: candidate cells, their costs and parents (index into the previous step)
    let mut cands: Vec<Vec<u32>> = vec![vec![start as u32]];
    let mut costs: Vec<Vec<f32>> = vec![vec![0.0]];
    let mut parents: Vec<Vec<u32>> = vec![vec![u32::MAX]];
    let mut slot = vec![u32::MAX; nx * ny]; // cell -> index in the previous step
    for k in 1..steps.len() {
        // clear the step before's marks (the cells of step k - 1 were never marked)
        if k >= 2 {
            for c in &cands[k - 2] {
                slot[*c as usize] = u32::MAX;
            }
        }
        for (m, c) in cands[k - 1].iter().enumerate() {
            if costs[k - 1][m].is_finite() {
                slot[*c as usize] = m as u32;
            }
        }
        let dt = (steps[k] - steps[k - 1]) as f64 * GRID_S;
        let lim = v_max_mps * dt + 1e-9;
        let dp = [
            centres[k][0] - centres[k - 1][0],
            centres[k][1] - centres[k - 1][1],
        ];
        // this step's moves and their pace cost
        // from a robot heading `th` that turns at most `w`: a move that ends `t` into
        // the window points at most `w t` off `th` (its chord lies inside the cone
        // the headings sweep), give or take the grid's rounding: HEADING_TOL_RAD,
        // and half a cell across the move
        let t = (steps[k] - steps[0]) as f64 * GRID_S;
        let step_moves: Vec<(isize, isize, f32)> = moves
            .iter()
            .filter(|m| {
                let len = m.2[0].hypot(m.2[1]);
                len <= lim
                    && heading.is_none_or(|(c, s, w)| {
                        let b = w * t + HEADING_TOL_RAD + (0.5 * CELL_M / len).atan();
                        len == 0.0 || b >= PI || m.2[0] * c + m.2[1] * s >= b.cos() * len
                    })
            })
            .map(|(o, mid, v)| {
                (
                    *o,
                    *mid,
                    (speed_weight * (v[0] - dp[0]).hypot(v[1] - dp[1])) as f32,
                )
            })
            .collect();
        let here = if k == steps.len() - 1 {
            vec![end as u32]
        } else {
            disc(k)
        };
        let prev = &costs[k - 1];
        let mut ck = Vec::with_capacity(here.len());
        let mut pk = Vec::with_capacity(here.len());
        for c in &here {
            let c = *c as usize;
            let (i, j) = dxy(c);
            let p = at(i, j);
            let own = (p[0] - centres[k][0]).hypot(p[1] - centres[k][1]) as f32;
            let mut best = (f32::INFINITY, u32::MAX);
            for (o, mid, w) in &step_moves {
                // in the grid by construction (its padding covers a move)
                let m = slot[(c as isize - o) as usize];
                if m == u32::MAX || !free[(c as isize - mid) as usize] {
                    continue;
                }
                let total = prev[m as usize] + w;
                if total < best.0 {
                    best = (total, m);
                }
            }
            ck.push(best.0 + own);
            pk.push(best.1);
        }
        if ck.iter().all(|c| !c.is_finite()) {
            return None;
        }
        cands.push(here);
        costs.push(ck);
        parents.push(pk);
    }
    let last = steps.len() - 1;
    if !costs[last][0].is_finite() {
        return None;
    }
    let mut out = vec![[0.0; 2]; steps.len()];
    let mut m = 0u32;
    for k in (0..=last).rev() {
        let c = cands[k][m as usize] as usize;
        out[k] = at(c % nx, c / nx);
        m = parents[k][m as usize];
    }
    out[0] = from.unwrap_or(centres[0]);
    out[last] = centres[last];
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::{Reference, Segment};
    use crate::shaping::Shaped;

    /// A lobe of a figure-eight that runs through a cluster of eight circles (suite
    /// seed 17, case 359): no sideways bend of up to 1.5 m passes it (no chain of
    /// normal intervals), but a path in the plane does, under the cluster.
    fn lobe() -> (Reference, Vec<PassCircle>) {
        let base = Reference::FigureEight {
            center_m: [1.3412561725771153, 0.03192366346979014],
            amplitude_m: [4.547811745517479, 1.859589341948093],
            omega_radps: 0.18613194298326843,
        };
        let circles = pass_circles(&[
            ([5.576, -0.155], 0.338),
            ([6.505, 2.316], 0.341),
            ([4.474, 0.808], 0.269),
            ([5.736, 1.040], 0.295),
            ([4.270, 2.440], 0.433),
            ([5.199, 1.647], 0.286),
            ([5.858, 1.495], 0.569),
            ([4.932, 1.193], 0.541),
        ]);
        (base, circles)
    }

    /// Pass circles of obstacles `(centre, radius)`, the radius grown as the product
    /// defaults grow it (margin 0.05, look-ahead 0.03, shaping clearance 0.03), the
    /// keep radius without the clearance.
    fn pass_circles(obstacles: &[([f64; 2], f64)]) -> Vec<PassCircle> {
        obstacles
            .iter()
            .map(|(c, r)| PassCircle {
                center_m: *c,
                radius_m: r + 0.11,
                keep_m: r + 0.08,
            })
            .collect()
    }

    fn depth(p: [f64; 2], circles: &[PassCircle]) -> f64 {
        circles
            .iter()
            .map(|c| c.radius_m - (p[0] - c.center_m[0]).hypot(p[1] - c.center_m[1]))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    #[test]
    fn a_lobe_no_sideways_bend_passes_is_planned_in_the_plane_and_keeps_out() {
        let (base, circles) = lobe();
        // without the detour no bend passes the cluster: a part of the window outside
        // it may be bent (its windows split), but the path still runs through it
        let off = Shaped::build(&base, &circles, 12.0, 0.6, 1.5, None, None);
        let through = (0..=1200)
            .map(|k| {
                let t = k as f64 * 0.01;
                let p = off.as_ref().map_or(base.position(t), |s| s.position(t));
                depth(p, &circles)
            })
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(
            through > 0.1,
            "without the detour the cluster is passed (depth {through}): {off:?}"
        );
        let s = Shaped::build(&base, &circles, 12.0, 0.6, 1.5, Some(TEST_LIMITS), None)
            .expect("the detour shapes the window");
        assert!(s.bumps.is_empty());
        assert_eq!(s.detours.len(), 1);
        let d = &s.detours[0];
        let (mut deepest, mut slowest, mut fastest, mut farthest, mut sharpest) =
            (f64::NEG_INFINITY, f64::INFINITY, 0.0f64, 0.0f64, 0.0f64);
        let h = 1e-4;
        for k in 0..=1200 {
            let t = k as f64 * 0.01;
            let r = s.sample(t);
            deepest = deepest.max(depth([r.x_m, r.y_m], &circles));
            slowest = slowest.min(r.v_mps);
            fastest = fastest.max(r.v_mps);
            if !s.steep_s.iter().any(|(a, b)| t >= *a && t <= *b) {
                sharpest = sharpest.max(r.w_radps.abs());
            }
            let p = base.position(t);
            farthest = farthest.max((r.x_m - p[0]).hypot(r.y_m - p[1]));
            // the analytic derivatives are the displacement's
            let [_, d1, d2] = d.displacement(t);
            let (a, b) = (d.displacement(t - h), d.displacement(t + h));
            for c in 0..2 {
                let fd1 = (b[0][c] - a[0][c]) / (2.0 * h);
                let fd2 = (b[1][c] - a[1][c]) / (2.0 * h);
                assert!((fd1 - d1[c]).abs() < 1e-5, "t {t}: D' {} vs {fd1}", d1[c]);
                assert!((fd2 - d2[c]).abs() < 1e-4, "t {t}: D'' {} vs {fd2}", d2[c]);
            }
        }
        assert!(
            deepest <= MAX_DEPTH_M,
            "the detour enters a pass circle by {deepest}"
        );
        assert!(slowest >= MIN_SPEED_MPS, "it slows to {slowest} m/s");
        // outside its steep spans (retimed) it asks no more yaw rate than the cap
        assert!(sharpest <= 2.0, "it turns at {sharpest} rad/s");
        // the search's caps, with what smoothing and quantisation add
        assert!(fastest < 2.625 * 1.2, "it runs at {fastest} m/s");
        assert!(farthest < 1.5 + 0.2, "it leaves the base by {farthest} m");
        // before the detour's reach it is the base reference exactly
        let before = d.lo_s - 0.01;
        assert_eq!(s.sample(before), base.sample(before), "lo {}", d.lo_s);
    }

    /// The deepest the shaped path of `s` comes into `circles` over `[0, 15]` s, m.
    fn deepest(s: &Shaped, circles: &[PassCircle]) -> f64 {
        (0..=1500)
            .map(|k| s.position(k as f64 * 0.01))
            .map(|p| depth(p, circles))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    #[test]
    fn where_the_best_sideways_bend_enters_a_circle_the_detour_keeps_out() {
        // A figure-eight through 13 circles (suite seed 18, case 425): every chain of
        // normal intervals the smoothing fits goes through a pass circle somewhere (the
        // plan the filter would have had to correct), the plane has a clear way.
        let base = Reference::FigureEight {
            center_m: [1.7463503533977094, 1.0062308279721752],
            amplitude_m: [3.811250468473694, 2.7537885676099165],
            omega_radps: 0.25897663026720147,
        };
        let circles = pass_circles(&[
            ([4.187, -0.325], 0.356),
            ([4.463, -0.277], 0.245),
            ([4.985, 4.155], 0.219),
            ([3.818, 3.521], 0.236),
            ([2.180, -1.088], 0.433),
            ([4.370, 5.164], 0.278),
            ([4.712, 3.434], 0.227),
            ([4.252, 4.456], 0.313),
            ([5.224, 3.015], 0.331),
            ([5.569, 4.028], 0.273),
            ([4.503, 3.775], 0.225),
            ([5.537, 1.411], 0.307),
            ([5.115, -0.570], 0.250),
        ]);
        let off = Shaped::build(&base, &circles, 15.0, 0.6, 1.5, None, None).expect("bends");
        assert!(off.detours.is_empty());
        let bent = deepest(&off, &circles);
        assert!(bent > 0.01, "the bends keep out ({bent}): nothing to test");
        let on = Shaped::build(&base, &circles, 15.0, 0.6, 1.5, Some(TEST_LIMITS), None).unwrap();
        assert!(!on.detours.is_empty(), "no detour");
        let now = deepest(&on, &circles);
        assert!(
            now <= MAX_DEPTH_M,
            "the detour enters a pass circle by {now}"
        );
        assert!(
            on.bumps.len() < off.bumps.len(),
            "the detour replaces a bump"
        );
        // it turns faster than w_max in places: those are steep spans, retimed
        let d = &on.detours[0];
        let sharp: Vec<f64> = (0..=1500)
            .map(|k| k as f64 * 0.01)
            .filter(|t| *t >= d.lo_s && *t <= d.hi_s && on.sample(*t).w_radps.abs() > 2.0)
            .collect();
        assert!(
            !sharp.is_empty(),
            "no sharp turn: the retiming is not tested here"
        );
        for t in sharp {
            assert!(
                on.steep_s.iter().any(|(a, b)| t >= *a && t <= *b),
                "t {t}: a turn above w_max outside the steep spans {:?}",
                on.steep_s
            );
        }
    }

    /// A wall of r 0.4 circles across the straight 1 m/s path `y = 0`, at x = 5, with a
    /// gap of `gap_m` centred at y = 0.03 (as the suite's `narrow_gap` builds it), the
    /// pass discs grown as the product defaults grow them (`pass_circles`).
    fn gap_wall(gap_m: f64) -> (Reference, Vec<PassCircle>) {
        gap_wall_at(gap_m, 0.0)
    }

    /// [`gap_wall`] with the wall turned by `angle_rad` about the gap's middle (0: the
    /// wall runs along y, square to the path).
    fn gap_wall_at(gap_m: f64, angle_rad: f64) -> (Reference, Vec<PassCircle>) {
        let base = Reference::Piecewise {
            start_m: [0.0, 0.0],
            segments: vec![Segment {
                duration_s: f64::INFINITY,
                velocity_mps: [1.0, 0.0],
            }],
            corner_blend_s: 0.0,
        };
        let r = 0.4;
        let wall: Vec<([f64; 2], f64)> = (0..4)
            .flat_map(|k| {
                let y = gap_m / 2.0 + r + k as f64 * 2.0 * r * 0.95;
                [y, -y]
            })
            .map(|y| ([5.0 - y * angle_rad.sin(), 0.03 + y * angle_rad.cos()], r))
            .collect();
        (base, pass_circles(&wall))
    }

    #[test]
    fn a_gap_slanted_to_the_path_is_crossed_square_and_a_turn_inside_it_gets_no_plan() {
        // The same 0.20 m gap with the wall turned 60 degrees: the plan still crosses it
        // within NECK_MAX_SIN of square (the search and the smoothing turn the path
        // before the gap and back after it; lab/tests/suite.rs runs this wall).
        let window = |base: &Reference| -> Vec<RefSample> {
            (0..1000).map(|k| base.sample(k as f64 * 0.01)).collect()
        };
        let (base, wall) = gap_wall_at(0.20, 60f64.to_radians());
        let w = window(&base);
        assert!(narrowed(&wall).is_some(), "the slanted gap is narrow too");
        assert!(plan_narrow(&w, &w, &wall, 1.5, 2.625, 2.0, 0.6).is_some());
        // A reference that turns 60 degrees in the gap's middle of the square wall: a
        // plan near it would turn inside the gap, where a robot swings into one side and
        // stops (suite seeds 17, 28, 32, before the neck check). None is kept.
        let (_, wall) = gap_wall_at(0.20, 0.0);
        let a = 60f64.to_radians();
        let corner = Reference::Piecewise {
            start_m: [0.0, 0.03],
            segments: vec![
                Segment {
                    duration_s: 5.0,
                    velocity_mps: [1.0, 0.0],
                },
                Segment {
                    duration_s: f64::INFINITY,
                    velocity_mps: [a.cos(), a.sin()],
                },
            ],
            corner_blend_s: 0.5,
        };
        let w = window(&corner);
        assert!(plan_narrow(&w, &w, &wall, 1.5, 2.625, 2.0, 0.6).is_none());
    }

    #[test]
    fn a_gap_the_pass_discs_close_is_threaded_through_its_middle() {
        // A 0.20 m gap (suite seed 41, case 626, 0.19 m, stalled in front of it): the
        // pass discs (R + 0.11, and the search's slack) close it, so neither a
        // sideways bend nor the plane's detour passes; the filter's own pass discs
        // (R + 0.08) leave 0.04 m, and the narrow plan threads it through the middle.
        let (base, wall) = gap_wall(0.20);
        let window: Vec<RefSample> = (0..1000).map(|k| base.sample(k as f64 * 0.01)).collect();
        assert!(plan(&window, &window, &wall, 1.5, 2.625, 2.0, 0.6).is_none());
        let s = Shaped::build(&base, &wall, 10.0, 0.6, 1.5, Some(TEST_LIMITS), None)
            .expect("the narrow plan shapes the window");
        assert_eq!(s.detours.len(), 1, "{s:?}");
        // every sample keeps what the robot must keep, with the channel's room
        let keep = (0..=1000)
            .map(|k| s.position(k as f64 * 0.01))
            .map(|p| {
                wall.iter()
                    .map(|c| (p[0] - c.center_m[0]).hypot(p[1] - c.center_m[1]) - c.keep_m)
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(f64::INFINITY, f64::min);
        // the gap leaves 0.02 m either side of its middle beyond the keep discs; the
        // channel is 0.01 either side, the smoothing may enter it by NARROW_DEPTH_M
        assert!(
            keep >= 0.02 - NARROW_HALF_M - NARROW_DEPTH_M - 1e-9,
            "the path comes {keep} m from a keep disc"
        );
        // where it crosses the wall's line it is in the channel round the middle
        let k = (0..=1000)
            .min_by(|a, b| {
                let x = |k: &i32| (s.position(*k as f64 * 0.01)[0] - 5.0).abs();
                x(a).total_cmp(&x(b))
            })
            .unwrap();
        let y = s.position(k as f64 * 0.01)[1];
        assert!(
            (y - 0.03).abs() <= NARROW_HALF_M + NARROW_DEPTH_M,
            "it crosses the wall at y = {y}, the gap's middle is 0.03"
        );
    }

    #[test]
    fn a_gap_narrower_than_the_robots_own_need_has_no_narrow_plan() {
        // 0.15 m < 2 (margin + l): the filter's own pass discs overlap (it stops the
        // robot in front), nothing narrows, no plan
        let (base, wall) = gap_wall(0.15);
        assert!(narrowed(&wall).is_none());
        assert!(Shaped::build(&base, &wall, 10.0, 0.6, 1.5, Some(TEST_LIMITS), None).is_none());
    }

    #[test]
    fn a_detour_that_opens_the_run_starts_where_the_task_starts() {
        // Suite seed 38, case 527: a figure-eight that starts beside the end of a
        // wall of eight circles; its first window opens at t = 0 and is detoured
        // under the wall. The smoothing's Gaussians reached back to t = 0 and moved
        // the shaped start 0.43 m off the robot's start, beside the wall's end circle:
        // the robot went the other way round and stood at the wall.
        let base = Reference::FigureEight {
            center_m: [1.3790757257710005, -0.21046870552024588],
            amplitude_m: [3.0327213550310215, 2.36915464326614],
            omega_radps: 0.26931346020826424,
        };
        let wall: Vec<([f64; 2], f64)> = [
            [4.2654716733933595, 2.4206408472473604],
            [3.6423075853209976, 1.7707989613344466],
            [4.7244707166325135, 2.899289745025499],
            [3.183308542081843, 1.292150063556308],
            [5.183469759871668, 3.3779386428036373],
            [2.724309498842689, 0.8135011657781694],
            [5.642468803110822, 3.856587540581776],
            [2.265310455603535, 0.334852268000031],
        ]
        .iter()
        .map(|c| (*c, 0.3490330485581352))
        .collect();
        let circles = pass_circles(&wall);
        let s = Shaped::build(&base, &circles, 12.0, 0.6, 1.5, Some(TEST_LIMITS), None)
            .expect("shaped");
        assert!(!s.detours.is_empty(), "no detour: nothing to test");
        assert!(
            s.detours.iter().any(|d| d.lo_s < 0.0),
            "no detour opens the run"
        );
        let (p, q) = (s.position(0.0), base.position(0.0));
        let off = (p[0] - q[0]).hypot(p[1] - q[1]);
        assert!(
            off <= PIN_TOL_M,
            "the shaped start is {off} m off the task's"
        );
        assert!(deepest(&s, &circles) <= MAX_DEPTH_M);
    }

    /// A straight 1 m/s path along x from the origin.
    fn line_along_x() -> Reference {
        Reference::Piecewise {
            start_m: [0.0, 0.0],
            segments: vec![Segment {
                duration_s: f64::INFINITY,
                velocity_mps: [1.0, 0.0],
            }],
            corner_blend_s: 0.0,
        }
    }

    #[test]
    fn a_wall_that_closes_the_corridor_has_no_detour() {
        // a straight 1 m/s path into overlapping circles from y = -3 to 3: no path
        // within 1.5 m of the reference passes, so the window stays unshaped (the
        // filter stops the robot in front: blocked)
        let base = line_along_x();
        let wall: Vec<PassCircle> = (-6..=6)
            .map(|k| PassCircle {
                center_m: [5.0, k as f64 * 0.5],
                radius_m: 0.4,
                keep_m: 0.4,
            })
            .collect();
        let window: Vec<RefSample> = (0..1000).map(|k| base.sample(k as f64 * 0.01)).collect();
        assert!(plan(&window, &window, &wall, 1.5, 2.625, 2.0, 0.6).is_none());
        assert!(Shaped::build(&base, &wall, 10.0, 0.6, 1.5, Some(TEST_LIMITS), None).is_none());
    }

    #[test]
    fn a_replan_sets_off_the_way_the_robot_heads_and_turns_no_faster_than_it_can() {
        // a 1 m/s line along x; the robot 0.8 m below its sample, heading straight
        // down, away from it. Its heading turns at most 2 rad/s, so for the first
        // steps the path goes on down and only then turns back up; a path that went
        // straight for the reference would ask the robot to turn on the spot
        let base = line_along_x();
        let window: Vec<RefSample> = (0..=300).map(|k| base.sample(k as f64 * 0.01)).collect();
        let from = [0.0, -0.8];
        let (th, w) = (-std::f64::consts::FRAC_PI_2, 2.0);
        let from_heading = |th: f64| {
            search(
                &window,
                &[],
                1.5,
                2.625,
                SPEED_WEIGHT,
                Some((from, (th, w))),
            )
            .expect("a path in the open")
        };
        let q = from_heading(th);
        // (from the second step: the first starts at the robot, off the grid)
        for k in 2..q.len() {
            let t = k as f64 * STEP_S;
            let m = [q[k][0] - q[k - 1][0], q[k][1] - q[k - 1][1]];
            let len = m[0].hypot(m[1]);
            let b = w * t + HEADING_TOL_RAD + (0.5 * CELL_M / len).atan();
            if len > 0.0 && b < PI {
                let off = (m[0] * th.cos() + m[1] * th.sin()) / len;
                assert!(off >= b.cos() - 1e-9, "step {k}: {:?}", &q[..4]);
            }
        }
        // it may stand and turn, but it does not make for the reference until it has
        // turned: 0.3 s in, it is no higher than where it started (give or take a cell)
        assert!(q[3][1] <= from[1] + CELL_M, "{:?}", &q[..4]);
        // without a heading the same search makes for the reference at once
        let q = from_heading(f64::NAN);
        assert!(q[3][1] > from[1] + 0.2, "{:?}", &q[..4]);
        // and the smoothed replan exists and starts at the robot
        let d = replan(&window, &[], from, (th, w), 1.5, 2.625, 0.6).expect("a replan");
        let d0 = d.displacement(0.0)[0];
        assert!((d0[0] - from[0]).hypot(d0[1] - from[1]) < 10.0 * PIN_TOL_M);
    }
}
