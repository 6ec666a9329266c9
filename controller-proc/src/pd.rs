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

use crate::{inputs_finite, ControlOutput};
use runtime::config::PdConfig;
use runtime::{BodyError, Command, Pose, RefSample};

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
        let e = BodyError::between(r.x_m, r.y_m, r.theta_rad, pose);
        let (dex, dey) = match self.prev {
            Some([px, py]) if dt_s > 0.0 => ((e.ex_m - px) / dt_s, (e.ey_m - py) / dt_s),
            _ => (0.0, 0.0),
        };
        let k = &self.cfg;
        let v = r.v_mps * e.eth_rad.cos() + k.kpx * e.ex_m + k.kdx * dex;
        let w = r.w_radps + k.kpy * e.ey_m + k.kdy * dey + k.kpth * e.eth_rad;
        if !(v.is_finite() && w.is_finite()) {
            return ControlOutput::default();
        }
        self.prev = Some([e.ex_m, e.ey_m]);
        ControlOutput {
            u: Command::new(v, w),
            gains: [0.0; 2],
            s: [0.0; 2],
        }
    }
}
