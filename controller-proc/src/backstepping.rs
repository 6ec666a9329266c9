//! Backstepping baseline in Kanayama's form (paper section 5, gains kx 2, ky 4,
//! kth 1):
//!
//! ```text
//! v = vd cos eth + kx ex
//! w = wd + vd (ky ey + kth sin eth)
//! ```
//!
//! Memoryless: `dt` is not used.

use crate::scalar::{body_error, Real};
use crate::{inputs_finite, ControlOutput};
use asmc_cbf::config::BacksteppingConfig;
use asmc_cbf::{Command, Pose, RefSample};

/// Kanayama tracking controller.
#[derive(Clone, Debug, PartialEq)]
pub struct Backstepping {
    cfg: BacksteppingConfig,
}

impl Backstepping {
    pub fn new(p: &BacksteppingConfig) -> Self {
        Self { cfg: p.clone() }
    }

    /// One step. Not saturated; always finite (zero command on non-finite input).
    pub fn step(&mut self, r: &RefSample, pose: &Pose, dt_s: f64) -> ControlOutput {
        if !inputs_finite(r, pose, dt_s) {
            return ControlOutput::default();
        }
        let Some([v, w]) = self.step_generic::<f64>(r, pose) else {
            return ControlOutput::default();
        };
        ControlOutput {
            u: Command::new(v, w),
            gains: [0.0; 2],
            s: [0.0; 2],
        }
    }

    /// The law of [`Backstepping::step`] on any [`Real`] (for FLOP counting):
    /// `[v, w]`, or `None` when not finite. Inputs are not checked here.
    #[inline]
    pub fn step_generic<T: Real>(&self, r: &RefSample, pose: &Pose) -> Option<[T; 2]> {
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
        let vd = c(r.v_mps);
        let v = vd * eth.cos() + c(k.kx) * ex;
        let w = c(r.w_radps) + vd * (c(k.ky) * ey + c(k.kth) * eth.sin());
        if !(v.is_finite() && w.is_finite()) {
            return None;
        }
        Some([v, w])
    }
}
