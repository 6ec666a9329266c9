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
//!   them. Both off by default: the paper's law only grows.
//!
//! The gains start at 0. Each step uses the current `rho_k` for `u_k`, then updates
//! `rho_{k+1} = rho_k + dt (g |s_k| - sigma rho_k)` (explicit Euler), clamped to
//! `[0, rho_max]`. `sign(0) = 0`.

use crate::{inputs_finite, ControlOutput};
use runtime::config::AsmcConfig;
use runtime::{BodyError, Command, Pose, RefSample};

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
}

impl Asmc {
    /// A controller with `p`'s parameters and both gains at 0.
    pub fn new(p: &AsmcConfig) -> Self {
        Self {
            lambda: [p.lambda1, p.lambda2],
            c: p.c,
            gamma: [p.gamma1, p.gamma2],
            c_ex_min: p.c_ex_min,
            phi: p.boundary_layer,
            sigma: p.leakage,
            rho_max: p.rho_max.unwrap_or(f64::INFINITY),
            rho: [0.0; 2],
        }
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

    /// Gains back to 0.
    pub fn reset(&mut self) {
        self.rho = [0.0; 2];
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
        let e = BodyError::between(r.x_m, r.y_m, r.theta_rad, pose); // eq. 7-8
        let (ex, ey, eth) = (e.ex_m, e.ey_m, e.eth_rad);
        let (vd, wd) = (r.v_mps, r.w_radps);
        let [l1, l2] = self.lambda;
        let c = self.c;
        let [rho1, rho2] = self.rho;

        let s1 = ex; // eq. 27
        let s2 = ey + c * eth; // eq. 28
        let (sin_eth, cos_eth) = eth.sin_cos();
        let den = guard(c + ex, self.c_ex_min);
        let w = (vd * sin_eth + c * wd + l2 * s2 + rho2 * self.sw(s2)) / den; // eq. 42
        let v = vd * cos_eth + w * ey + l1 * s1 + rho1 * self.sw(s1); // eq. 43
        if !(v.is_finite() && w.is_finite()) {
            return ControlOutput {
                u: Command::ZERO,
                gains,
                s: [0.0; 2],
            };
        }

        if dt_s > 0.0 {
            // eq. 40-41 (+ optional leakage), explicit Euler, after computing u.
            for (i, si) in [s1, s2].into_iter().enumerate() {
                let rate = self.gamma[i] * si.abs() - self.sigma * self.rho[i];
                let next = self.rho[i] + dt_s * rate;
                // An absurd dt or error could overflow: keep the last finite gain.
                if next.is_finite() {
                    self.rho[i] = next.clamp(0.0, self.rho_max);
                }
            }
        }
        ControlOutput {
            u: Command::new(v, w),
            gains,
            s: [s1, s2],
        }
    }

    /// The switching function: `sign(s)` (with `sign(0) = 0`), or `sat(s / phi)`.
    #[inline]
    fn sw(&self, s: f64) -> f64 {
        if self.phi > 0.0 {
            (s / self.phi).clamp(-1.0, 1.0)
        } else {
            sign(s)
        }
    }
}

/// `sign(x)` with `sign(0) = 0` (Rust's `signum` gives 1 for +0).
#[inline]
pub fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// The divisor `c + ex` of eq. 42 held at magnitude `min` when it comes closer to 0,
/// keeping its sign (`+` at exactly 0).
#[inline]
pub fn guard(c_plus_ex: f64, min: f64) -> f64 {
    if c_plus_ex.abs() >= min {
        c_plus_ex
    } else if c_plus_ex < 0.0 {
        -min
    } else {
        min
    }
}
