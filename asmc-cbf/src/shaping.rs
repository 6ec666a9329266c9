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
//! `p(t)` form a *hump*. For each hump one side is chosen for its whole length: for
//! both sides the smallest sideways offset `delta(t) >= 0` that puts `p + side delta n`
//! outside every circle is found (interval jumping over the excluded intervals
//! `|b + delta| < sqrt(rho^2 - s^2)`, with `b = (p - c).n`, `s = (p - c).t`); a side
//! that needs more than `max_offset_m` anywhere is out; the side with the smaller peak
//! wins. If neither side works the hump is left unshaped: the filter then stops the
//! robot in front of the obstacles (`blocked`), which is the only correct outcome when
//! the corridor is closed.
//!
//! **Smoothing.** The required offset is a hump with kinks at its ends. It is
//! convolved with a Gaussian of standard deviation `sigma = width_m / vbar` (vbar the
//! mean reference speed over the hump); the shortfall against the required offset is
//! convolved and added again, round after round, and a last factor `beta >= 1` puts
//! the curve at or above the required offset at every grid sample of the hump
//! ([`fit_amplitudes`]): `delta_s(t) = sum_j a_j exp(-((t - t_j) / sigma)^2 / 2)`. That
//! is a sum of Gaussians, smooth to every order, so the shaped reference's `vd`, `wd` (eq. 9) are
//! analytic: with `P = p + delta n`, `n' = -wd t`, `n'' = -wd' t - wd^2 n` (`wd'` by a
//! central difference of the base reference), `P' = p' + delta' n + delta n'`,
//! `P'' = p'' + delta'' n + 2 delta' n' + delta n''`. Outside the humps (beyond about
//! five sigma) the shaped reference is the base reference exactly.
//!
//! The metrics keep scoring against the *base* reference (the task), and the plant's
//! disturbance keeps coupling to it; only the controller tracks the shaped one.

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
/// than `6 sigma` after the run cannot reach into it, and `sigma = width / vbar <=
/// width / PAD_SPEED_MPS`.
pub fn pad_s(width_m: f64) -> f64 {
    6.0 * width_m / PAD_SPEED_MPS
}

/// One smoothed hump: `delta(t) = sum_j amp_j exp(-((t - t_j) / sigma)^2 / 2)`.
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
}

/// A circle the shaped path must keep out of: centre and pass radius, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PassCircle {
    pub center_m: [f64; 2],
    pub radius_m: f64,
}

/// Frame of the base reference at one sample: position, unit tangent, unit normal.
fn frame(r: &RefSample) -> ([f64; 2], [f64; 2], [f64; 2]) {
    let v = r.v_mps.max(1e-9);
    let t = [r.dx_mps / v, r.dy_mps / v];
    ([r.x_m, r.y_m], t, [-t[1], t[0]])
}

/// Smallest `delta >= 0` putting `p + side delta n` outside every circle, if at most
/// `max`.
fn offset(
    p: [f64; 2],
    t: [f64; 2],
    n: [f64; 2],
    side: f64,
    circles: &[PassCircle],
    max: f64,
) -> Option<f64> {
    let mut d = 0.0f64;
    for _ in 0..(4 * circles.len() + 4) {
        let mut moved = false;
        for c in circles {
            let w = [p[0] - c.center_m[0], p[1] - c.center_m[1]];
            let b = side * (w[0] * n[0] + w[1] * n[1]);
            let s = w[0] * t[0] + w[1] * t[1];
            let q2 = c.radius_m * c.radius_m - s * s;
            if q2 <= 0.0 {
                continue;
            }
            let q = q2.sqrt();
            // excluded: -b - q < d < -b + q
            if d > -b - q && d < -b + q {
                d = -b + q + 1e-9;
                moved = true;
            }
        }
        if !moved {
            return (d <= max).then_some(d);
        }
    }
    None
}

/// Refinement rounds of [`fit_amplitudes`].
pub const FIT_ROUNDS: usize = 40;

/// Amplitudes `a_j` (one per grid sample of a hump, all of `req`'s sign) whose sum of
/// Gaussians `delta(t_i) = sum_j a_j exp(-((t_i - t_j) / sigma)^2 / 2)` stays at or
/// above the required offsets `req` at every sample, with little overshoot.
///
/// The plain convolution of `req` with the unit-area Gaussian falls short at a hump's
/// peaks, and scaling all of it by one factor until the peaks are covered inflates the
/// low parts by that factor too: a hump whose circles need 0.1 m and 0.6 m would pass
/// the first at several times its need. So the convolution is only the start:
/// [`FIT_ROUNDS`] rounds add each sample's remaining shortfall, convolved again, and a
/// final factor `beta >= 1` (now close to 1) makes `delta >= req` exact at every sample.
fn fit_amplitudes(req: &[f64], sigma: f64) -> Vec<f64> {
    let n = req.len();
    let sign = if req.iter().sum::<f64>() < 0.0 {
        -1.0
    } else {
        1.0
    };
    let r: Vec<f64> = req.iter().map(|d| sign * d).collect();
    let norm = GRID_S / (sigma * (2.0 * std::f64::consts::PI).sqrt());
    // the grid is uniform: the kernel depends on |i - j| only (cut at 6 sigma)
    let reach = ((6.0 * sigma / GRID_S).ceil() as usize).min(n);
    let kernel: Vec<f64> = (0..=reach)
        .map(|k| (-0.5 * (k as f64 * GRID_S / sigma).powi(2)).exp())
        .collect();
    let eval = |a: &[f64]| -> Vec<f64> {
        (0..n)
            .map(|i| {
                let (lo, hi) = (i.saturating_sub(reach), (i + reach + 1).min(n));
                (lo..hi).map(|j| a[j] * kernel[i.abs_diff(j)]).sum()
            })
            .collect()
    };
    let peak = r.iter().cloned().fold(0.0, f64::max);
    let mut a: Vec<f64> = r.iter().map(|d| d * norm).collect();
    for _ in 0..FIT_ROUNDS {
        let s = eval(&a);
        let short: Vec<f64> = r
            .iter()
            .zip(&s)
            .map(|(ri, si)| (ri - si).max(0.0))
            .collect();
        if short.iter().all(|x| *x <= 1e-3 * peak) {
            break;
        }
        for (ai, di) in a.iter_mut().zip(&short) {
            *ai += di * norm;
        }
    }
    let s = eval(&a);
    let mut beta: f64 = 1.0;
    for (ri, si) in r.iter().zip(&s) {
        if *ri > 1e-12 && *si > 1e-12 {
            beta = beta.max(ri / si);
        }
    }
    a.iter().map(|x| sign * beta * x).collect()
}

impl Shaped {
    /// Shape `base` around `circles` for a run of `duration_s`; `None` when no sample
    /// of the base path comes inside any circle (nothing to shape).
    ///
    /// The shaping does not depend on the run's length: the grid runs on past
    /// `duration_s` by [`pad_s`] (and on to the end of a hump still open there), so no
    /// hump is cut at the end and every bump that can reach back into the run is
    /// built; each hump's bump depends on its own samples only. A `--duration`
    /// override therefore tracks the same shaped reference over the common interval
    /// (unless the reference moves slower than [`PAD_SPEED_MPS`] there).
    pub fn build(
        base: &Reference,
        circles: &[PassCircle],
        duration_s: f64,
        width_m: f64,
        max_offset_m: f64,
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
        let mut bumps = Vec::new();
        let mut j = 0;
        while j < n {
            if !inside(&samples[j]) {
                j += 1;
                continue;
            }
            let j0 = j;
            while inside(&samples[j]) && samples.len() < n + MAX_EXTRA {
                j += 1;
                if j == samples.len() {
                    samples.push(base.sample(j as f64 * GRID_S));
                }
            }
            let hump = &samples[j0..j];
            let mut best: Option<(f64, Vec<f64>)> = None;
            for side in [1.0, -1.0] {
                let req: Option<Vec<f64>> = hump
                    .iter()
                    .map(|r| {
                        let (p, t, nn) = frame(r);
                        offset(p, t, nn, side, circles, max_offset_m)
                    })
                    .collect();
                if let Some(req) = req {
                    let peak = req.iter().cloned().fold(0.0, f64::max);
                    if best.as_ref().is_none_or(|(bp, _)| peak < *bp) {
                        best = Some((peak, req.iter().map(|d| side * d).collect()));
                    }
                }
            }
            let Some((_, req)) = best else { continue };
            let vbar = hump.iter().map(|r| r.v_mps).sum::<f64>() / hump.len() as f64;
            let sigma = width_m / vbar.max(1e-3);
            let ts: Vec<f64> = hump.iter().map(|r| r.t_s).collect();
            if ts[0] - 6.0 * sigma > duration_s {
                continue; // reaches nothing of the run
            }
            let amp = fit_amplitudes(&req, sigma);
            bumps.push(Bump {
                sigma_s: sigma,
                lo_s: ts[0] - 6.0 * sigma,
                hi_s: ts[ts.len() - 1] + 6.0 * sigma,
                amp_m: amp,
                t_s: ts,
            });
        }
        (!bumps.is_empty()).then(|| Shaped {
            base: base.clone(),
            bumps,
        })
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
        let r = self.base.sample(t_s);
        let [d0, d1, d2] = self.delta(t_s);
        if d0 == 0.0 && d1 == 0.0 && d2 == 0.0 {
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
        let c = [PassCircle {
            center_m: [-4.0, 2.0],
            radius_m: 0.55,
        }];
        let dist = |t: f64| {
            let p = base.position(t);
            (p[0] + 4.0).hypot(p[1] - 2.0)
        };
        let t_close = (0..1200)
            .map(|k| k as f64 * 0.01)
            .min_by(|a, b| dist(*a).total_cmp(&dist(*b)))
            .unwrap();
        assert!(dist(t_close) < c[0].radius_m);
        let runs: Vec<Shaped> = [t_close, 15.0, 40.0]
            .iter()
            .map(|d| Shaped::build(&base, &c, *d, 0.6, 1.5).expect("the path enters the circle"))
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
}
