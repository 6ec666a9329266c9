//! The safety filter's pose observer under sensor noise, and the margin it needs.
//!
//! # Why
//!
//! The filter evaluates its barriers at a pose it measures. With white noise of
//! per-axis standard deviation `s_p` and heading `s_th`, a row at the raw measurement
//! must inflate every radius by `m0 = n (sqrt(2) s_p + l s_th)` ([`crate::layer`]):
//! 0.13 m at the paper's HIL variances, a berth the robot then keeps from every
//! obstacle. But the filter knows the command the plant applied, and the plant moves by
//! the unicycle's kinematics plus a disturbance that `[cbf.robust]` bounds. So it can
//! predict the pose from its last estimate and blend the measurement in:
//!
//! ```text
//! x-_k = Phi(x_{k-1}, u)            the unicycle over the period, no disturbance
//! x_k  = x-_k + K (z_k - x-_k)      position gain K_p, heading gain K_th (wrapped)
//! ```
//!
//! # The error, and the margin that covers it
//!
//! With `e = x - x_true`: `e_k = (1 - K)(e_{k-1} + eta_k) + K n_k`, where `n_k` is
//! the measurement noise and `eta_k` the prediction's error over the period. For the
//! heading `|eta| <= dt dth_bar`; for the position `|eta| <= dt (|(dx_bar, dy_bar)| +
//! dth_bar |e_r| + v_max |e_th|)`: the disturbance's push and slip, the error frame's
//! rotation term `dth |e_r|` (only in that frame: `e_r` is the tracking error against
//! the reference, taken each period at the prediction plus the last margin, so a
//! robot held far behind its reference gets the wider bound it needs), and the heading
//! error turning the predicted velocity. So `e` is the sum of
//! - a noise part, Gaussian, per axis of variance `V_k = (1 - K)^2 V_{k-1} + K^2 s^2`
//!   (stationary `K s^2 / (2 - K)`), and
//! - a drift part of norm at most `B_k = (1 - K)(B_{k-1} + eta_bar)` (stationary
//!   `(1 - K) eta_bar / K`), whatever the disturbance does inside the box.
//!
//! The filter inflates every radius by
//! `m_k = n sqrt(2 V_p) + B_p + l (n sqrt(V_th) + B_th)`, plus the delay term of
//! [`crate::layer`] unchanged: the raw margin's statistical statement (`n` standard
//! deviations of the noise part) plus a hard bound on the drift part. In `eta_p` the
//! heading error is taken at its margin `n sqrt(V_th) + B_th + dt dth_bar`. The delay
//! is modelled, not estimated away: the estimate is of the pose at `t_k - delay`,
//! predicted with the command applied before `t_{k-1}` for the first `delay` of the
//! period and the one applied after it for the rest.
//!
//! # Gains, and the start
//!
//! The gains minimise the stationary margin over a grid of `[K_MIN, 1]` (in the error
//! frame at `|e_r| = error_bound_m`). `K = 1` is
//! the raw measurement, so the design never needs more than the raw margin; the
//! floor [`K_MIN`] keeps its memory within 0.4 s at 50 Hz, for a model that is only
//! as good as the bound. It starts at the first measurement with
//! `K_k = max(K, 1 / (k + 1))` (the running mean until the gain is reached): `m_0` is
//! the raw margin, and `m_k` falls to the stationary value within about `1 / K`
//! periods. The recursions give `m_k` exactly, period by period, independent of the
//! data in the body frame (in the error frame `|e_r|` enters).
//!
//! # Never more than the raw margin
//!
//! In the error frame a robot far behind its reference drifts fast (`dth |e_r|`), and
//! `m_k` can exceed the raw margin. Such a period hands the filter the raw
//! measurement and the raw margin instead (both statements hold period by period);
//! the observer runs on underneath.
//!
//! # When the model is wrong
//!
//! An innovation beyond [`GATE_SIGMAS`] standard deviations of its noise plus the drift
//! bound (a robot pushed or lifted, a command the plant did not apply, a gap in the
//! ticks) restarts the observer at that measurement: the margin returns to the raw one
//! and falls again. Nothing else changes, so a wrong model costs berth, not safety
//! beyond what the raw rows give.

use crate::geometry::{wrap_angle, Command, Pose};

/// Smallest gain the design chooses.
pub const K_MIN: f64 = 0.05;
/// Innovation gate, standard deviations (of the innovation's noise part).
pub const GATE_SIGMAS: f64 = 5.0;
/// Grid of the gain search (steps over `[K_MIN, 1]`).
const GRID: usize = 200;

/// The observer's design: what it assumes and the gains chosen from it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObserverDesign {
    /// Control period, s.
    pub dt_s: f64,
    /// Measurement delay, s, in `[0, dt)`.
    pub delay_s: f64,
    /// Position noise standard deviation per axis, m.
    pub sigma_p_m: f64,
    /// Heading noise standard deviation, rad.
    pub sigma_th_rad: f64,
    /// Standard deviations covered (`cbf.robust.noise_sigmas`).
    pub n_sigma: f64,
    /// Position drift rate the model leaves out, apart from the heading error's and the
    /// tracking error's parts: `|(dx_bar, dy_bar)|`, m/s.
    pub drift_p_mps: f64,
    /// The error frame's coupling: drift `dth_bar |e_r|` per metre of tracking error,
    /// 1/s (0 in the body frame).
    pub drift_e_per_s: f64,
    /// The tracking error the gains are designed at (`error_bound_m`; error frame), m.
    pub error_design_m: f64,
    /// Heading drift rate the model leaves out, `dth_bar`, rad/s.
    pub drift_th_radps: f64,
    /// `|v|` bound, m/s: how fast a heading error turns the predicted position.
    pub v_max_mps: f64,
    /// The barrier point's look-ahead `l`, m.
    pub lookahead_m: f64,
    /// The delay term `(v_max + l w_max) delay`, m ([`crate::layer`]).
    pub delay_margin_m: f64,
    /// Position gain.
    pub k_p: f64,
    /// Heading gain.
    pub k_th: f64,
}

/// Variance and drift bound of the estimate's error.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Spread {
    var_p: f64,
    var_th: f64,
    b_p: f64,
    b_th: f64,
}

impl ObserverDesign {
    /// The design for these assumptions, with the gains that minimise the stationary
    /// margin (module docs).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        dt_s: f64,
        delay_s: f64,
        sigma_p_m: f64,
        sigma_th_rad: f64,
        n_sigma: f64,
        drift_p_mps: f64,
        drift_e_per_s: f64,
        error_design_m: f64,
        drift_th_radps: f64,
        v_max_mps: f64,
        lookahead_m: f64,
        delay_margin_m: f64,
    ) -> Self {
        let mut d = Self {
            dt_s,
            delay_s,
            sigma_p_m,
            sigma_th_rad,
            n_sigma,
            drift_p_mps,
            drift_e_per_s,
            error_design_m,
            drift_th_radps,
            v_max_mps,
            lookahead_m,
            delay_margin_m,
            k_p: 1.0,
            k_th: 1.0,
        };
        let mut best = d.stationary_margin_m();
        let gain = |i: usize| K_MIN + (1.0 - K_MIN) * i as f64 / GRID as f64;
        for i in 0..=GRID {
            for j in 0..=GRID {
                let trial = Self {
                    k_p: gain(i),
                    k_th: gain(j),
                    ..d
                };
                let m = trial.stationary_margin_m();
                if m < best {
                    best = m;
                    d = trial;
                }
            }
        }
        d
    }

    /// The margin once the observer has settled, m (delay term included).
    pub fn stationary_margin_m(&self) -> f64 {
        let (kp, kt) = (self.k_p, self.k_th);
        let s = Spread {
            var_p: kp * self.sigma_p_m.powi(2) / (2.0 - kp),
            var_th: kt * self.sigma_th_rad.powi(2) / (2.0 - kt),
            b_p: 0.0,
            b_th: (1.0 - kt) / kt * self.eta_th(),
        };
        let s = Spread {
            b_p: (1.0 - kp) / kp * self.eta_p(&s, self.error_design_m),
            ..s
        };
        self.margin(&s)
    }

    /// The raw margin (the observer's first period), m.
    pub fn raw_margin_m(&self) -> f64 {
        self.margin(&self.first())
    }

    fn first(&self) -> Spread {
        Spread {
            var_p: self.sigma_p_m.powi(2),
            var_th: self.sigma_th_rad.powi(2),
            b_p: 0.0,
            b_th: 0.0,
        }
    }

    fn heading_error(&self, s: &Spread) -> f64 {
        self.n_sigma * s.var_th.sqrt() + s.b_th
    }

    fn eta_th(&self) -> f64 {
        self.dt_s * self.drift_th_radps
    }

    /// The position prediction's error bound over one period from spread `s`, with the
    /// tracking error at most `e_r_m`.
    fn eta_p(&self, s: &Spread, e_r_m: f64) -> f64 {
        let e_th = self.heading_error(s) + self.eta_th();
        self.dt_s * (self.drift_p_mps + self.drift_e_per_s * e_r_m + self.v_max_mps * e_th)
    }

    fn margin(&self, s: &Spread) -> f64 {
        self.n_sigma * (2.0 * s.var_p).sqrt()
            + s.b_p
            + self.lookahead_m * self.heading_error(s)
            + self.delay_margin_m
    }
}

/// The observer itself: one [`PoseObserver::update`] per control period.
#[derive(Debug, Clone)]
pub struct PoseObserver {
    design: ObserverDesign,
    /// The estimate and the tick it is for; `None` before the first measurement.
    estimate: Option<(u64, Pose)>,
    /// Measurements blended since the last start.
    samples: u64,
    spread: Spread,
    /// The command applied over the period before the last (the delay's first part).
    before: Command,
    restarts: u64,
}

/// One period's answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The pose estimate (at the measurement's instant; heading on the measurement's
    /// branch).
    pub pose: Pose,
    /// The margin the rows must add this period, m.
    pub margin_m: f64,
    /// This period's measurement restarted the observer (the first one included).
    pub restarted: bool,
}

impl PoseObserver {
    pub fn new(design: ObserverDesign) -> Self {
        Self {
            design,
            estimate: None,
            samples: 0,
            spread: Spread::default(),
            before: Command::ZERO,
            restarts: 0,
        }
    }

    pub fn design(&self) -> &ObserverDesign {
        &self.design
    }

    /// Restarts after the first start: innovations beyond the gate and gaps in the
    /// ticks.
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// Blend tick `tick`'s measurement `z`; `applied` is the command the plant applied
    /// over the period before it (tick - 1 to tick), `reference_xy` the position the
    /// error frame's disturbance couples the tracking error to (read only in that
    /// frame; `None` there counts the error at the design's bound). A tick that does
    /// not follow the last one, a non-finite input or an innovation beyond the gate
    /// restarts the observer at `z`.
    pub fn update(
        &mut self,
        tick: u64,
        z: &Pose,
        applied: Command,
        reference_xy: Option<[f64; 2]>,
    ) -> Estimate {
        let d = self.design;
        let before = std::mem::replace(&mut self.before, applied);
        let follows = match self.estimate {
            Some((k, x)) if tick == k.wrapping_add(1) && applied.is_finite() => Some(x),
            _ => None,
        };
        let blended = follows.and_then(|x| {
            let mut p = arc(&x, before, d.delay_s);
            p = arc(&p, applied, d.dt_s - d.delay_s);
            let s = self.spread;
            let e_r = match reference_xy {
                _ if d.drift_e_per_s == 0.0 => 0.0,
                Some([xr, yr]) => (xr - p.x_m).hypot(yr - p.y_m) + d.margin(&s),
                None => d.error_design_m,
            };
            let eta_p = d.eta_p(&s, e_r);
            let eta_th = d.eta_th();
            let nu = [z.x_m - p.x_m, z.y_m - p.y_m];
            let nu_th = wrap_angle(z.theta_rad - p.theta_rad);
            let gate_p =
                GATE_SIGMAS * (2.0 * (d.sigma_p_m.powi(2) + s.var_p)).sqrt() + s.b_p + eta_p;
            let gate_th =
                GATE_SIGMAS * (d.sigma_th_rad.powi(2) + s.var_th).sqrt() + s.b_th + eta_th;
            if !(nu[0].hypot(nu[1]) <= gate_p && nu_th.abs() <= gate_th) {
                return None;
            }
            let run = 1.0 / (self.samples + 1) as f64;
            let (kp, kt) = (d.k_p.max(run), d.k_th.max(run));
            self.spread = Spread {
                var_p: (1.0 - kp).powi(2) * s.var_p + kp * kp * d.sigma_p_m.powi(2),
                var_th: (1.0 - kt).powi(2) * s.var_th + kt * kt * d.sigma_th_rad.powi(2),
                b_p: (1.0 - kp) * (s.b_p + eta_p),
                b_th: (1.0 - kt) * (s.b_th + eta_th),
            };
            self.samples += 1;
            let th = p.theta_rad + kt * nu_th;
            Some(Pose::new(
                p.x_m + kp * nu[0],
                p.y_m + kp * nu[1],
                z.theta_rad + wrap_angle(th - z.theta_rad),
            ))
        });
        let restarted = blended.is_none();
        let pose = blended.unwrap_or_else(|| {
            if self.estimate.is_some() {
                self.restarts += 1;
            }
            self.samples = 1;
            self.spread = d.first();
            *z
        });
        self.estimate = pose.is_finite().then_some((tick, pose));
        let (margin, raw) = (d.margin(&self.spread), d.raw_margin_m());
        if margin > raw {
            return Estimate {
                pose: *z,
                margin_m: raw,
                restarted,
            };
        }
        Estimate {
            pose,
            margin_m: margin,
            restarted,
        }
    }
}

/// The unicycle from `x` under `u` for `h` seconds, on the exact arc.
fn arc(x: &Pose, u: Command, h: f64) -> Pose {
    if h <= 0.0 {
        return *x;
    }
    let (v, w) = (u.v_mps, u.w_radps);
    let th1 = x.theta_rad + w * h;
    let (dx, dy) = if (w * h).abs() < 1e-6 {
        let mid = x.theta_rad + 0.5 * w * h;
        (v * h * mid.cos(), v * h * mid.sin())
    } else {
        (
            v / w * (th1.sin() - x.theta_rad.sin()),
            -v / w * (th1.cos() - x.theta_rad.cos()),
        )
    };
    Pose::new(x.x_m + dx, x.y_m + dy, th1)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's HIL noise, eq. 83's box, v_max 3.5, l 0.3, no delay; with the yaw
    /// term coupled to a tracking error designed at `error_m` (the error frame; 0: the
    /// body frame).
    fn paper_hil_at(error_m: f64) -> ObserverDesign {
        let drift_e = if error_m > 0.0 { 0.07 } else { 0.0 };
        ObserverDesign::new(
            0.02,
            0.0,
            0.002f64.sqrt(),
            0.0025f64.sqrt(),
            2.0,
            0.1f64.hypot(0.05),
            drift_e,
            error_m,
            0.07,
            3.5,
            0.3,
            0.0,
        )
    }

    fn paper_hil() -> ObserverDesign {
        paper_hil_at(0.0)
    }

    #[test]
    fn the_design_never_needs_more_than_the_raw_margin_and_here_needs_far_less() {
        let d = paper_hil();
        let raw = 2.0 * (2f64.sqrt() * 0.002f64.sqrt() + 0.3 * 0.05);
        assert!((d.raw_margin_m() - raw).abs() < 1e-12);
        let m = d.stationary_margin_m();
        assert!(m < 0.6 * raw, "stationary {m} raw {raw}");
        assert!(d.k_p < 1.0 && d.k_th < 1.0);
        // Without noise the raw margin is 0 and the design keeps it (K = 1).
        let quiet = ObserverDesign::new(
            0.02, 0.0, 0.0, 0.0, 2.0, 0.11, 0.0, 0.0, 0.07, 3.5, 0.3, 0.0,
        );
        assert_eq!(quiet.stationary_margin_m(), 0.0);
    }

    #[test]
    fn the_margin_starts_raw_and_falls_to_the_stationary_value() {
        let d = paper_hil();
        let mut o = PoseObserver::new(d);
        let z = Pose::new(1.0, 2.0, 0.5);
        let first = o.update(0, &z, Command::ZERO, None);
        assert!(first.restarted && (first.margin_m - d.raw_margin_m()).abs() < 1e-12);
        // The noise part falls as the drift part grows: never above the raw margin,
        // not always monotone.
        let mut last = first.margin_m;
        for k in 1..200 {
            let e = o.update(k, &z, Command::ZERO, None);
            assert!(!e.restarted);
            assert!(e.margin_m < first.margin_m, "margin back at raw at {k}");
            last = e.margin_m;
        }
        assert!((last - d.stationary_margin_m()).abs() < 1e-6 * d.raw_margin_m());
        // A gap in the ticks restarts it, at the raw margin again.
        let e = o.update(300, &z, Command::ZERO, None);
        assert!(e.restarted && (e.margin_m - d.raw_margin_m()).abs() < 1e-12);
        assert_eq!(o.restarts(), 1);
    }

    #[test]
    fn far_behind_its_reference_in_the_error_frame_it_falls_back_to_the_measurement() {
        // The yaw term coupled to the error (error_bound_m 0.5).
        let d = paper_hil_at(0.5);
        let mut o = PoseObserver::new(d);
        let z = Pose::new(0.0, 0.0, 0.0);
        let (mut near, mut far) = (0.0, 0.0);
        for k in 0..200 {
            near = o.update(k, &z, Command::ZERO, Some([0.5, 0.0])).margin_m;
        }
        for k in 200..400 {
            let e = o.update(k, &z, Command::ZERO, Some([40.0, 0.0]));
            assert!(e.margin_m <= d.raw_margin_m() && !e.restarted);
            far = e.margin_m;
            if k == 399 {
                assert_eq!(e.pose, z);
            }
        }
        assert!(near < 0.6 * d.raw_margin_m());
        assert_eq!(far, d.raw_margin_m());
    }

    #[test]
    fn a_jump_beyond_the_gate_restarts_at_the_measurement() {
        let mut o = PoseObserver::new(paper_hil());
        for k in 0..50 {
            o.update(k, &Pose::new(0.0, 0.0, 0.0), Command::ZERO, None);
        }
        let z = Pose::new(1.0, 0.0, 0.0);
        let e = o.update(50, &z, Command::ZERO, None);
        assert!(e.restarted && e.pose == z && o.restarts() == 1);
    }

    #[test]
    fn the_arc_is_the_unicycle() {
        let x = Pose::new(0.0, 0.0, 0.0);
        let q = arc(&x, Command::new(1.0, std::f64::consts::PI), 1.0);
        assert!(q.x_m.abs() < 1e-12 && (q.y_m - 2.0 / std::f64::consts::PI).abs() < 1e-12);
        let s = arc(&x, Command::new(2.0, 0.0), 0.5);
        assert!((s.x_m - 1.0).abs() < 1e-12 && s.y_m == 0.0);
    }
}
