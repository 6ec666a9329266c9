//! Reference trajectories with analytic first and second derivatives, and the desired
//! speed, yaw rate and heading they imply (eq. 9).
//!
//! Kinds:
//! - [`Reference::Ellipse`]: `Xd = cx + a cos(w t + phi)`, `Yd = cy + b sin(w t + phi)`;
//!   the paper's ellipse (eq. 81-82) is `a = 6, b = 3, w = 0.5`.
//! - [`Reference::FigureEight`]: `Xd = cx + a sin(w t)`, `Yd = cy + b sin(2 w t)`.
//! - [`Reference::Piecewise`]: constant-velocity segments (a straight line is one
//!   segment; the paper's line of eq. 84-85 is two; waypoints at a speed are many).
//!
//! **Corner treatment.** A corner between two constant-velocity segments makes `wd` an
//! impulse (eq. 9). We smooth it: across a window of `corner_blend_s` centred on the
//! corner time the velocity ramps linearly from one segment's velocity to the next.
//! A symmetric linear ramp has the same integral as the unsmoothed step, so outside the
//! windows the position is *exactly* the paper's path; inside, the corner is cut by a
//! parabola and `wd` is finite (for the paper's line with the default 0.5 s window,
//! peak `|wd|` is about 0.93 rad/s). The last segment continues for ever.

use serde::{Deserialize, Serialize};

/// The reference and what eq. 9 derives from it, at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RefSample {
    pub t_s: f64,
    /// Desired position `Xd`, `Yd`, m.
    pub x_m: f64,
    pub y_m: f64,
    /// First derivatives `Xd'`, `Yd'`, m/s.
    pub dx_mps: f64,
    pub dy_mps: f64,
    /// Second derivatives `Xd''`, `Yd''`, m/s^2.
    pub ddx_mps2: f64,
    pub ddy_mps2: f64,
    /// `thd = atan2(Yd', Xd')`, rad, in (-pi, pi] (eq. 9).
    pub theta_rad: f64,
    /// `vd = sqrt(Xd'^2 + Yd'^2)`, m/s (eq. 9).
    pub v_mps: f64,
    /// `wd = (Xd' Yd'' - Xd'' Yd') / vd^2`, rad/s (eq. 9); 0 where `vd = 0`.
    pub w_radps: f64,
}

impl RefSample {
    /// The sample with position `p`, first and second derivatives `d`, `dd` (eq. 9).
    pub fn derived(t_s: f64, p: [f64; 2], d: [f64; 2], dd: [f64; 2]) -> Self {
        Self::from_derivatives(t_s, p, d, dd)
    }

    fn from_derivatives(t_s: f64, p: [f64; 2], d: [f64; 2], dd: [f64; 2]) -> Self {
        let v2 = d[0] * d[0] + d[1] * d[1];
        let v = v2.sqrt();
        let w = if v2 > 0.0 {
            (d[0] * dd[1] - dd[0] * d[1]) / v2
        } else {
            0.0
        };
        Self {
            t_s,
            x_m: p[0],
            y_m: p[1],
            dx_mps: d[0],
            dy_mps: d[1],
            ddx_mps2: dd[0],
            ddy_mps2: dd[1],
            theta_rad: d[1].atan2(d[0]),
            v_mps: v,
            w_radps: w,
        }
    }
}

/// One constant-velocity segment of a [`Reference::Piecewise`] path.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// Duration, s; ignored for the last segment, which continues for ever.
    pub duration_s: f64,
    /// Velocity over the segment, m/s.
    pub velocity_mps: [f64; 2],
}

/// A validated reference trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Reference {
    Ellipse {
        center_m: [f64; 2],
        semi_axes_m: [f64; 2],
        omega_radps: f64,
        phase_rad: f64,
    },
    FigureEight {
        center_m: [f64; 2],
        amplitude_m: [f64; 2],
        omega_radps: f64,
    },
    Piecewise {
        start_m: [f64; 2],
        segments: Vec<Segment>,
        corner_blend_s: f64,
    },
}

impl Reference {
    /// The paper's ellipse, eq. 81-82.
    pub fn paper_ellipse() -> Self {
        Reference::Ellipse {
            center_m: [0.0, 0.0],
            semi_axes_m: [6.0, 3.0],
            omega_radps: 0.5,
            phase_rad: 0.0,
        }
    }

    /// The paper's line, eq. 84-85: `Xd = t`, `Yd = t/2` for t <= 6, `Yd = 3` after,
    /// with the corner at t = 6 smoothed over `corner_blend_s` (see module docs).
    pub fn paper_line(corner_blend_s: f64) -> Self {
        Reference::Piecewise {
            start_m: [0.0, 0.0],
            segments: vec![
                Segment {
                    duration_s: 6.0,
                    velocity_mps: [1.0, 0.5],
                },
                Segment {
                    duration_s: f64::INFINITY,
                    velocity_mps: [1.0, 0.0],
                },
            ],
            corner_blend_s,
        }
    }

    /// Waypoints visited in order at a constant speed; the path continues past the last
    /// waypoint along the last segment.
    pub fn waypoints(points_m: &[[f64; 2]], speed_mps: f64, corner_blend_s: f64) -> Self {
        let segments = points_m
            .windows(2)
            .map(|w| {
                let d = [w[1][0] - w[0][0], w[1][1] - w[0][1]];
                let len = d[0].hypot(d[1]);
                let duration_s = len / speed_mps;
                Segment {
                    duration_s,
                    velocity_mps: [d[0] / duration_s, d[1] / duration_s],
                }
            })
            .collect();
        Reference::Piecewise {
            start_m: points_m[0],
            segments,
            corner_blend_s,
        }
    }

    /// Sample the reference at time `t_s`.
    pub fn sample(&self, t_s: f64) -> RefSample {
        match self {
            Reference::Ellipse {
                center_m,
                semi_axes_m: [a, b],
                omega_radps: w,
                phase_rad,
            } => {
                let (s, c) = (w * t_s + phase_rad).sin_cos();
                RefSample::from_derivatives(
                    t_s,
                    [center_m[0] + a * c, center_m[1] + b * s],
                    [-a * w * s, b * w * c],
                    [-a * w * w * c, -b * w * w * s],
                )
            }
            Reference::FigureEight {
                center_m,
                amplitude_m: [a, b],
                omega_radps: w,
            } => {
                let (s1, c1) = (w * t_s).sin_cos();
                let (s2, c2) = (2.0 * w * t_s).sin_cos();
                RefSample::from_derivatives(
                    t_s,
                    [center_m[0] + a * s1, center_m[1] + b * s2],
                    [a * w * c1, 2.0 * b * w * c2],
                    [-a * w * w * s1, -4.0 * b * w * w * s2],
                )
            }
            Reference::Piecewise {
                start_m,
                segments,
                corner_blend_s,
            } => piecewise_sample(t_s, *start_m, segments, *corner_blend_s),
        }
    }

    /// Reference position `(Xd, Yd)` at `t_s`, m: the same numbers as
    /// `sample(t_s).{x_m, y_m}` without the derivatives, atan2 and `vd`, `wd` (the
    /// plant needs only this, four times per RK4 step).
    pub fn position(&self, t_s: f64) -> [f64; 2] {
        match self {
            Reference::Ellipse {
                center_m,
                semi_axes_m: [a, b],
                omega_radps: w,
                phase_rad,
            } => {
                let (s, c) = (w * t_s + phase_rad).sin_cos();
                [center_m[0] + a * c, center_m[1] + b * s]
            }
            Reference::FigureEight {
                center_m,
                amplitude_m: [a, b],
                omega_radps: w,
            } => [
                center_m[0] + a * (w * t_s).sin(),
                center_m[1] + b * (2.0 * w * t_s).sin(),
            ],
            Reference::Piecewise { .. } => {
                let r = self.sample(t_s);
                [r.x_m, r.y_m]
            }
        }
    }

    /// Smallest `vd` on a grid of `n` samples over `[0, duration_s]`, with the time.
    pub fn min_speed(&self, duration_s: f64, n: usize) -> (f64, f64) {
        (0..=n)
            .map(|i| duration_s * i as f64 / n as f64)
            .map(|t| (self.sample(t).v_mps, t))
            .fold((f64::INFINITY, 0.0), |a, b| if b.0 < a.0 { b } else { a })
    }
}

fn piecewise_sample(t: f64, start: [f64; 2], segs: &[Segment], tau: f64) -> RefSample {
    // Unsmoothed position: start + sum of full segments before t + partial segment.
    let mut p = start;
    let mut t0 = 0.0;
    let mut idx = segs.len() - 1;
    for (i, s) in segs.iter().enumerate() {
        let last = i + 1 == segs.len();
        if last || t < t0 + s.duration_s {
            idx = i;
            break;
        }
        p[0] += s.velocity_mps[0] * s.duration_s;
        p[1] += s.velocity_mps[1] * s.duration_s;
        t0 += s.duration_s;
    }
    let vel = segs[idx].velocity_mps;
    let tau_t = t - t0;
    p[0] += vel[0] * tau_t;
    p[1] += vel[1] * tau_t;
    let mut d = vel;
    let mut dd = [0.0, 0.0];
    let half = 0.5 * tau;
    if half > 0.0 {
        // Corner at the start of segment idx (time t0), from the segment before.
        if idx > 0 && tau_t < half {
            let (pos, vel_b, acc) = blend(tau_t, segs[idx - 1].velocity_mps, vel, half);
            return RefSample::from_derivatives(t, [p[0] + pos[0], p[1] + pos[1]], vel_b, acc);
        }
        // Corner at the end of segment idx (time t0 + duration), to the next one.
        if idx + 1 < segs.len() {
            let tc = segs[idx].duration_s;
            if tau_t > tc - half {
                let (pos, vel_b, acc) = blend(tau_t - tc, vel, segs[idx + 1].velocity_mps, half);
                // Positions in `blend` are relative to the unsmoothed path of the
                // segment on the *left* of the corner, which is the current one.
                return RefSample::from_derivatives(t, [p[0] + pos[0], p[1] + pos[1]], vel_b, acc);
            }
        }
        d = vel;
        dd = [0.0, 0.0];
    }
    RefSample::from_derivatives(t, p, d, dd)
}

/// Linear velocity ramp from `va` to `vb` over `[-half, half]` around a corner at
/// relative time 0. Returns (position correction relative to the unsmoothed path of
/// the segment the time `r` lies in, velocity, acceleration).
fn blend(r: f64, va: [f64; 2], vb: [f64; 2], half: f64) -> ([f64; 2], [f64; 2], [f64; 2]) {
    let mut pos = [0.0; 2];
    let mut vel = [0.0; 2];
    let mut acc = [0.0; 2];
    let s = (r + half) / (2.0 * half); // 0..1 across the window
    for i in 0..2 {
        let dv = vb[i] - va[i];
        acc[i] = dv / (2.0 * half);
        vel[i] = va[i] + dv * s;
        // Smoothed minus unsmoothed position: the integral of (vel - step) from -half.
        // For r < 0 the unsmoothed velocity is va: dv/(4 half) (r + half)^2.
        // For r >= 0 it is vb: dv/(4 half) (r + half)^2 - dv r, symmetric about 0.
        let q = dv * (r + half) * (r + half) / (4.0 * half);
        pos[i] = if r < 0.0 { q } else { q - dv * r };
    }
    (pos, vel, acc)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn num_deriv(r: &Reference, t: f64) -> ([f64; 2], [f64; 2]) {
        let h = 1e-5;
        let a = r.sample(t - h);
        let b = r.sample(t + h);
        (
            [(b.x_m - a.x_m) / (2.0 * h), (b.y_m - a.y_m) / (2.0 * h)],
            [
                (b.dx_mps - a.dx_mps) / (2.0 * h),
                (b.dy_mps - a.dy_mps) / (2.0 * h),
            ],
        )
    }

    #[test]
    fn paper_ellipse_matches_eq_81_82_and_eq_9() {
        let r = Reference::paper_ellipse();
        let s = r.sample(0.0);
        assert_eq!((s.x_m, s.y_m), (6.0, 0.0));
        // vd = sqrt((3 sin)^2 + (1.5 cos)^2) = 1.5 at t = 0; thd = pi/2.
        assert!((s.v_mps - 1.5).abs() < 1e-12);
        assert!((s.theta_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // wd = (Xd'Yd'' - Xd''Yd')/vd^2 = (0 - (-1.5)(1.5))/2.25 = 1 at t = 0.
        assert!((s.w_radps - 1.0).abs() < 1e-12);
        let t = 2.0;
        let s = r.sample(t);
        assert!((s.x_m - 6.0 * (0.5f64 * t).cos()).abs() < 1e-12);
        assert!((s.y_m - 3.0 * (0.5f64 * t).sin()).abs() < 1e-12);
    }

    #[test]
    fn analytic_derivatives_match_finite_differences() {
        let refs = [
            Reference::paper_ellipse(),
            Reference::FigureEight {
                center_m: [1.0, -1.0],
                amplitude_m: [4.0, 2.0],
                omega_radps: 0.3,
            },
            Reference::paper_line(0.5),
            Reference::waypoints(&[[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 4.0]], 1.0, 0.4),
        ];
        for r in &refs {
            for k in 0..300 {
                let t = 0.037 + 0.05 * k as f64;
                let s = r.sample(t);
                let (d, dd) = num_deriv(r, t);
                assert!((d[0] - s.dx_mps).abs() < 1e-6, "{r:?} t={t}");
                assert!((d[1] - s.dy_mps).abs() < 1e-6, "{r:?} t={t}");
                // Skip the kinks of the ramp ends, where the acceleration jumps.
                let near_kink =
                    matches!(r, Reference::Piecewise { .. }) && (dd[0] - s.ddx_mps2).abs() > 1e-3;
                if !near_kink {
                    assert!((dd[0] - s.ddx_mps2).abs() < 1e-4, "{r:?} t={t}");
                    assert!((dd[1] - s.ddy_mps2).abs() < 1e-4, "{r:?} t={t}");
                }
            }
        }
    }

    #[test]
    fn position_equals_sample_bit_for_bit() {
        let refs = [
            Reference::paper_ellipse(),
            Reference::FigureEight {
                center_m: [1.0, -1.0],
                amplitude_m: [4.0, 2.0],
                omega_radps: 0.3,
            },
            Reference::paper_line(0.5),
        ];
        for r in &refs {
            for k in 0..500 {
                let t = 0.013 * k as f64;
                let s = r.sample(t);
                assert_eq!(r.position(t), [s.x_m, s.y_m], "{r:?} t={t}");
            }
        }
    }

    #[test]
    fn paper_line_is_exact_outside_the_corner_window() {
        let r = Reference::paper_line(0.5);
        for &t in &[0.0, 1.0, 5.7, 6.3, 9.0, 15.0] {
            let s = r.sample(t);
            let yd = if t <= 6.0 { t / 2.0 } else { 3.0 };
            assert!((s.x_m - t).abs() < 1e-12, "t={t}");
            assert!((s.y_m - yd).abs() < 1e-12, "t={t} y={}", s.y_m);
        }
        // Inside the window the path is continuous and wd is finite and negative
        // (a right turn from slope 1/2 to slope 0).
        let s = r.sample(6.0);
        assert!(s.w_radps < 0.0 && s.w_radps.is_finite());
        let peak = (0..100)
            .map(|i| r.sample(5.75 + 0.005 * i as f64).w_radps.abs())
            .fold(0.0, f64::max);
        assert!((0.8..1.0).contains(&peak), "peak wd {peak}");
    }

    #[test]
    fn waypoints_pass_through_the_points_at_speed() {
        let r = Reference::waypoints(&[[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]], 0.5, 0.2);
        let s = r.sample(2.0);
        assert!((s.x_m - 1.0).abs() < 1e-12 && s.y_m.abs() < 1e-12);
        assert!((s.v_mps - 0.5).abs() < 1e-12);
        let s = r.sample(6.0);
        assert!((s.x_m - 2.0).abs() < 1e-12 && (s.y_m - 1.0).abs() < 1e-12);
        let (vmin, _) = r.min_speed(10.0, 1000);
        assert!(vmin > 0.3, "corner blend keeps speed up, got {vmin}");
    }
}
