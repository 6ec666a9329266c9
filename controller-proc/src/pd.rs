//! PD baseline on body-frame errors (paper section 5; gains from Table 1). The paper
//! gives no structure; we use (documented in `runtime::config::PdConfig`):
//!
//! ```text
//! v = vd cos eth + kpx ex + kdx d(ex)/dt
//! w = wd + kpy ey + kdy d(ey)/dt + kpth eth
//! ```
//!
//! Feed-forward `vd cos eth`, `wd` keeps the robot on the reference when the errors
//! are 0. The derivatives are backward differences of the errors of successive
//! steps, `(e_k - e_{k-1}) / dt`, zero on the first step (and whenever `dt <= 0`).

use crate::scalar::{body_error, Real};
use crate::{inputs_finite, ControlOutput};
use runtime::config::PdConfig;
use runtime::{Command, Pose, RefSample};

/// PD controller with its previous errors `(ex, ey)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Pd {
    cfg: PdConfig,
    prev: Option<[f64; 2]>,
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
    /// and stores this step's `(ex, ey)` in `prev`, or `None` (and `prev` untouched)
    /// when the command is not finite. Inputs are not checked here.
    #[inline]
    pub fn step_generic<T: Real>(
        &self,
        prev: &mut Option<[T; 2]>,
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
        let (dex, dey) = match *prev {
            Some([px, py]) if dt_s > 0.0 => ((ex - px) / c(dt_s), (ey - py) / c(dt_s)),
            _ => (c(0.0), c(0.0)),
        };
        let k = &self.cfg;
        let v = c(r.v_mps) * eth.cos() + c(k.kpx) * ex + c(k.kdx) * dex;
        let w = c(r.w_radps) + c(k.kpy) * ey + c(k.kdy) * dey + c(k.kpth) * eth;
        if !(v.is_finite() && w.is_finite()) {
            return None;
        }
        *prev = Some([ex, ey]);
        Some([v, w])
    }
}
