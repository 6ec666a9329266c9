//! PD baseline on body-frame errors (paper section 5; gains from Table 1). The paper
//! gives no structure; we use (documented in `asmc_cbf::config::PdConfig`):
//!
//! ```text
//! v = vd cos eth + kpx ex + kdx d(ex)/dt
//! w = wd + kpy ey + kdy d(ey)/dt + kpth eth
//! ```
//!
//! Feed-forward `vd cos eth`, `wd` keeps the robot on the reference when the errors
//! are 0. The derivatives are backward differences of the errors of successive
//! steps, `(e_k - e_{k-1}) / dt`, zero on the first step (and whenever `dt <= 0`).
//! With `derivative_filter_s = tau > 0` they are low-pass filtered,
//! `D(s) = s / (tau s + 1)` discretised by backward Euler:
//! `d_k = (tau d_{k-1} + e_k - e_{k-1}) / (tau + dt)`. A backward difference of noisy
//! measurements amplifies the noise by `1 / dt`;
//! the filter trades a lag of about `tau` for that.

use crate::scalar::{body_error, Real};
use crate::{inputs_finite, ControlOutput};
use asmc_cbf::config::PdConfig;
use asmc_cbf::{Command, Pose, RefSample};

/// What the derivative remembers between steps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PdMemory<T> {
    /// The previous step's `(ex, ey)`.
    pub e: [T; 2],
    /// The previous step's derivative estimates (used by the filter only).
    pub d: [T; 2],
}

/// PD controller with its previous errors and derivatives.
#[derive(Clone, Debug, PartialEq)]
pub struct Pd {
    cfg: PdConfig,
    prev: Option<PdMemory<f64>>,
}

impl Pd {
    pub fn new(p: &PdConfig) -> Self {
        Self {
            cfg: p.clone(),
            prev: None,
        }
    }

    /// Forget the stored errors (the next derivative is 0 again).
    pub fn reset(&mut self) {
        self.prev = None;
    }

    /// One step. Not saturated; always finite (zero command on non-finite input).
    pub fn step(&mut self, r: &RefSample, pose: &Pose, dt_s: f64) -> ControlOutput {
        if !inputs_finite(r, pose, dt_s) {
            return ControlOutput::default();
        }
        let mut prev = self.prev;
        let Some([v, w]) = self.step_generic::<f64>(&mut prev, r, pose, dt_s) else {
            return ControlOutput::default();
        };
        self.prev = prev;
        ControlOutput {
            u: Command::new(v, w),
            gains: [0.0; 2],
            s: [0.0; 2],
        }
    }

    /// The law of [`Pd::step`] on any [`Real`] (for FLOP counting): returns `[v, w]`
    /// and stores this step's errors and derivatives in `prev`, or `None` (and `prev`
    /// untouched) when the command is not finite. Inputs are not checked here.
    #[inline]
    pub fn step_generic<T: Real>(
        &self,
        prev: &mut Option<PdMemory<T>>,
        r: &RefSample,
        pose: &Pose,
        dt_s: f64,
    ) -> Option<[T; 2]> {
        let c = T::c;
        let [ex, ey, eth] = body_error(
            c(r.x_m),
            c(r.y_m),
            c(r.theta_rad),
            c(pose.x_m),
            c(pose.y_m),
            c(pose.theta_rad),
        );
        let k = &self.cfg;
        let tau = k.derivative_filter_s;
        let (dex, dey) = match *prev {
            // The paper's plain backward difference (and its FLOP count) when tau = 0.
            Some(m) if dt_s > 0.0 && tau == 0.0 => {
                ((ex - m.e[0]) / c(dt_s), (ey - m.e[1]) / c(dt_s))
            }
            Some(m) if dt_s > 0.0 => {
                let den = c(tau) + c(dt_s);
                (
                    (c(tau) * m.d[0] + (ex - m.e[0])) / den,
                    (c(tau) * m.d[1] + (ey - m.e[1])) / den,
                )
            }
            _ => (c(0.0), c(0.0)),
        };
        let v = c(r.v_mps) * eth.cos() + c(k.kpx) * ex + c(k.kdx) * dex;
        let w = c(r.w_radps) + c(k.kpy) * ey + c(k.kdy) * dey + c(k.kpth) * eth;
        if !(v.is_finite() && w.is_finite()) {
            return None;
        }
        *prev = Some(PdMemory {
            e: [ex, ey],
            d: [dex, dey],
        });
        Some([v, w])
    }
}
