//! Backstepping baseline in Kanayama's form (paper section 5, gains kx 2, ky 4,
//! kth 1):
//!
//! ```text
//! v = vd cos eth + kx ex
//! w = wd + vd (ky ey + kth sin eth)
//! ```
//!
//! Memoryless: `dt` is not used.

use crate::{inputs_finite, ControlOutput};
use runtime::config::BacksteppingConfig;
use runtime::{BodyError, Command, Pose, RefSample};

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
        let e = BodyError::between(r.x_m, r.y_m, r.theta_rad, pose);
        let k = &self.cfg;
        let v = r.v_mps * e.eth_rad.cos() + k.kx * e.ex_m;
        let w = r.w_radps + r.v_mps * (k.ky * e.ey_m + k.kth * e.eth_rad.sin());
        if !(v.is_finite() && w.is_finite()) {
            return ControlOutput::default();
        }
        ControlOutput {
            u: Command::new(v, w),
            gains: [0.0; 2],
            s: [0.0; 2],
        }
    }
}
