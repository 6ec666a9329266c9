//! Adaptive sliding mode controller, paper eq. 27-43 (defaults: Table 1).
//!
//! ```text
//! s1 = ex                                                     (eq. 27)
//! s2 = ey + c eth                                             (eq. 28)
//! w  = (c + ex)^-1 (vd sin eth + c wd + l2 s2 + rho2 sw(s2))  (eq. 42)
//! v  = vd cos eth + w ey + l1 s1 + rho1 sw(s1)                (eq. 43)
//! rho1' = g1 |s1| - sigma rho1,  rho2' = g2 |s2| - sigma rho2 (eq. 40-41, sigma = 0)
//! ```
//!
//! Deviations from the literal paper, each a config switch (PAPER-NOTES section 3):
//! - **Guard.** `c + ex` is held at magnitude `c_ex_min` (keeping its sign; `+` at
//!   exactly 0, the side of the nominal `c > 0`) when it comes closer to 0, so eq. 42
//!   never divides by ~0. Always on; it only acts when `|c + ex| < c_ex_min`.
//! - **Boundary layer.** `sw(s) = sign(s)` (paper) or `sat(s / phi)` when
//!   `boundary_layer = phi > 0`, against chattering at 50 Hz.
//! - **Leakage / cap.** `sigma = leakage > 0` lets the gains decay; `rho_max` caps
//!   them. The product defaults (`asmc_cbf::config::AsmcConfig`) have both on;
//!   `configs/paper/` and [`AsmcConfig::paper`] have both off: the paper's law only
//!   grows.
//! - **Freeze while overridden** (`freeze_when_overridden`, product default on).
//!   Before each step the executor hands the controller the command the plant applied
//!   over the previous period ([`Asmc::observe_applied`]; live: `State::applied`). If
//!   it differs from the controller's own nominal command of that period
//!   ([`overridden`]: the safety filter bound or the input box clipped), the error
//!   the robot now shows is not the controller's doing, and integrating it only winds
//!   the gains up (issue 14: held at a wall, rho1 grew to 17.7 and the law asked for
//!   v = -22 m/s). So that step skips the adaptation update (conditional
//!   integration); the command itself is computed as always. The decision uses only
//!   what the controller stage has in the live ring, so lab and live agree bit for bit.
//!   **HIL:** the board runs this law; it must skip its `rho` update in a step whose
//!   host frame carries the freeze flag, and the host sets that flag from
//!   [`overridden`]`(last nominal from the board, last applied)`.
//! - **The applied yaw rate in eq. 43** (`clip_w_in_v`, product default on). Eq. 43's
//!   `w ey` cancels the coupling term of `ex' = w ey - v + vd cos eth`, in which `w`
//!   is the yaw rate the robot actually turns at. Where eq. 42 asks more than the box
//!   allows, the literal law cancels a term the robot never produces: with `w` at 6
//!   rad/s and `ey` at 1.5 m it adds 9 m/s to `v`, and a robot that fell behind a bend
//!   is driven at `v_max` on a 1.75 m circle instead of back to its reference. So `v`
//!   uses `w` clipped to `+-w_max` (`plant.w_max_radps`, given to [`Asmc::new`]); `w`
//!   itself is unchanged. **HIL:** the board gets the limit in its parameters
//!   (`w_clip`, 0 = off).
//!
//! The gains start at 0. Each step uses the current `rho_k` for `u_k`, then updates
//! `rho_{k+1} = rho_k + dt (g |s_k| - sigma rho_k)` (explicit Euler), clamped to
//! `[0, rho_max]`. `sign(0) = 0`.
//!
//! The math is [`Asmc::step_generic`], written over [`Real`] so that `lab complexity`
//! can count its floating-point operations on a counting type; [`Asmc::step`] is that
//! function on `f64`.

use crate::scalar::{body_error, Real};
use crate::{inputs_finite, ControlOutput};
use asmc_cbf::config::AsmcConfig;
use asmc_cbf::{Command, Pose, RefSample};

/// The adaptive sliding mode controller and its two adaptive gains.
#[derive(Clone, Debug, PartialEq)]
pub struct Asmc {
    /// lambda1, lambda2 (eq. 36-37), 1/s.
    lambda: [f64; 2],
    /// c (eq. 28), m/rad.
    c: f64,
    /// gamma1, gamma2 (eq. 40-41).
    gamma: [f64; 2],
    /// Smallest |c + ex| in eq. 42, m.
    c_ex_min: f64,
    /// Boundary-layer width phi; 0 = sign().
    phi: f64,
    /// Leakage sigma, 1/s; 0 = off.
    sigma: f64,
    /// Cap on each gain; +inf = none.
    rho_max: f64,
    /// Adaptive gains [rho1_hat, rho2_hat].
    rho: [f64; 2],
    /// Freeze the adaptation in a step whose previous command was overridden.
    freeze_when_overridden: bool,
    /// Eq. 43 uses `w` clipped to `+-w_clip`; `+inf` = the paper's unclipped `w`.
    w_clip: f64,
    /// The last nominal command this controller produced.
    last_u: Option<Command>,
    /// The next step skips the adaptation update.
    frozen: bool,
}

/// Relative tolerance of [`overridden`].
pub const OVERRIDE_TOL: f64 = 1e-9;

/// The applied command differs from the nominal one in some component by more than
/// [`OVERRIDE_TOL`] (relative, at least absolute 1e-9): the filter or the box changed
/// it. A non-finite nominal counts as overridden.
pub fn overridden(nominal: Command, applied: Command) -> bool {
    // Not "within the tolerance": a NaN difference counts as overridden.
    let d = |a: f64, b: f64| {
        let tol = OVERRIDE_TOL * a.abs().max(1.0);
        !matches!(
            (a - b).abs().partial_cmp(&tol),
            Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
        )
    };
    d(nominal.v_mps, applied.v_mps) || d(nominal.w_radps, applied.w_radps)
}

impl Asmc {
    /// A controller with `p`'s parameters and both gains at 0, for a robot whose yaw
    /// rate is limited to `+-w_max_radps` (`plant.w_max_radps`; used by eq. 43 when
    /// `p.clip_w_in_v`, see the module docs).
    pub fn new(p: &AsmcConfig, w_max_radps: f64) -> Self {
        Self {
            lambda: [p.lambda1, p.lambda2],
            c: p.c,
            gamma: [p.gamma1, p.gamma2],
            c_ex_min: p.c_ex_min,
            phi: p.boundary_layer,
            sigma: p.leakage,
            rho_max: p.rho_max.unwrap_or(f64::INFINITY),
            rho: [0.0; 2],
            freeze_when_overridden: p.freeze_when_overridden,
            w_clip: p.yaw_clip_radps(w_max_radps).unwrap_or(f64::INFINITY),
            last_u: None,
            frozen: false,
        }
    }

    /// Tell the controller the command applied over the previous period (see the
    /// module docs); the next [`Asmc::step`] then skips its adaptation update if that
    /// command was [`overridden`] and `freeze_when_overridden` is on.
    pub fn observe_applied(&mut self, applied: Command) {
        self.frozen =
            self.freeze_when_overridden && self.last_u.is_some_and(|u| overridden(u, applied));
    }

    /// The next step skips its adaptation update.
    pub fn is_frozen(&self) -> bool {
        self.frozen
    }

    /// Current gains `[rho1_hat, rho2_hat]`: the ones the next step uses.
    pub fn gains(&self) -> [f64; 2] {
        self.rho
    }

    /// Overwrite the gains (HIL takeover). Each is clamped to `[0, rho_max]`; a
    /// non-finite value leaves that gain unchanged.
    pub fn set_gains(&mut self, g: [f64; 2]) {
        for (rho, gi) in self.rho.iter_mut().zip(g) {
            if gi.is_finite() {
                *rho = gi.clamp(0.0, self.rho_max);
            }
        }
    }

    /// Gains back to 0 (and nothing observed).
    pub fn reset(&mut self) {
        self.rho = [0.0; 2];
        self.last_u = None;
        self.frozen = false;
    }

    /// One step: the command of eq. 42-43 for the errors of `pose` against `r`, then
    /// the adaptation update over `dt_s` (skipped when `dt_s <= 0`). Not saturated;
    /// always finite (zero command on non-finite input, see the crate docs).
    pub fn step(&mut self, r: &RefSample, pose: &Pose, dt_s: f64) -> ControlOutput {
        let gains = self.rho;
        if !inputs_finite(r, pose, dt_s) {
            return ControlOutput {
                u: Command::ZERO,
                gains,
                s: [0.0; 2],
            };
        }
        let mut rho = self.rho;
        let dt_adapt = if std::mem::take(&mut self.frozen) {
            0.0
        } else {
            dt_s
        };
        let Some([v, w, s1, s2]) = self.step_generic::<f64>(&mut rho, r, pose, dt_adapt) else {
            return ControlOutput {
                u: Command::ZERO,
                gains,
                s: [0.0; 2],
            };
        };
        self.rho = rho;
        self.last_u = Some(Command::new(v, w));
        ControlOutput {
            u: Command::new(v, w),
            gains,
            s: [s1, s2],
        }
    }

    /// The law of [`Asmc::step`] on any [`Real`]: eq. 27-28, 42-43 with this
    /// controller's parameters for the errors of `pose` against `r`, then the
    /// adaptation update of `rho` over `dt_s` (eq. 40-41, skipped when `dt_s <= 0`).
    /// Returns `[v, w, s1, s2]`, or `None` (and `rho` untouched) when the command is
    /// not finite. Inputs are not checked here ([`Asmc::step`] does).
    #[inline]
    pub fn step_generic<T: Real>(
        &self,
        rho: &mut [T; 2],
        r: &RefSample,
        pose: &Pose,
        dt_s: f64,
    ) -> Option<[T; 4]> {
        let k = T::c;
        let [ex, ey, eth] = body_error(
            k(r.x_m),
            k(r.y_m),
            k(r.theta_rad),
            k(pose.x_m),
            k(pose.y_m),
            k(pose.theta_rad),
        ); // eq. 7-8
        let (vd, wd) = (k(r.v_mps), k(r.w_radps));
        let (l1, l2) = (k(self.lambda[0]), k(self.lambda[1]));
        let c = k(self.c);
        let [rho1, rho2] = *rho;

        let s1 = ex; // eq. 27
        let s2 = ey + c * eth; // eq. 28
        let (sin_eth, cos_eth) = eth.sin_cos();
        let den = guard(c + ex, k(self.c_ex_min));
        let w = (vd * sin_eth + c * wd + l2 * s2 + rho2 * self.sw(s2)) / den; // eq. 42
        let w_applied = if self.w_clip.is_finite() {
            clamp(w, k(-self.w_clip), k(self.w_clip))
        } else {
            w
        };
        let v = vd * cos_eth + w_applied * ey + l1 * s1 + rho1 * self.sw(s1); // eq. 43
        if !(v.is_finite() && w.is_finite()) {
            return None;
        }

        if dt_s > 0.0 {
            // eq. 40-41 (+ optional leakage), explicit Euler, after computing u.
            let dt = k(dt_s);
            for (i, si) in [s1, s2].into_iter().enumerate() {
                let rate = k(self.gamma[i]) * si.abs() - k(self.sigma) * rho[i];
                let next = rho[i] + dt * rate;
                // An absurd dt or error could overflow: keep the last finite gain.
                if next.is_finite() {
                    rho[i] = clamp(next, k(0.0), k(self.rho_max));
                }
            }
        }
        Some([v, w, s1, s2])
    }

    /// The switching function: `sign(s)` (with `sign(0) = 0`), or `sat(s / phi)`.
    #[inline]
    fn sw<T: Real>(&self, s: T) -> T {
        if self.phi > 0.0 {
            clamp(s / T::c(self.phi), T::c(-1.0), T::c(1.0))
        } else {
            sign(s)
        }
    }
}

/// `sign(x)` with `sign(0) = 0` (Rust's `signum` gives 1 for +0).
#[inline]
pub fn sign<T: Real>(x: T) -> T {
    let zero = T::c(0.0);
    if x > zero {
        T::c(1.0)
    } else if x < zero {
        T::c(-1.0)
    } else {
        zero
    }
}

/// `x` clamped to `[lo, hi]`, as `f64::clamp` (NaN passes through).
#[inline]
pub fn clamp<T: Real>(x: T, lo: T, hi: T) -> T {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

/// The divisor `c + ex` of eq. 42 held at magnitude `min` when it comes closer to 0,
/// keeping its sign (`+` at exactly 0).
#[inline]
pub fn guard<T: Real>(c_plus_ex: T, min: T) -> T {
    if c_plus_ex.abs() >= min {
        c_plus_ex
    } else if c_plus_ex < T::c(0.0) {
        -min
    } else {
        min
    }
}
