//! The filter as a stage of the live ring: one filter step answers one `Nominal` with
//! one `Safe` (the stage loop in `runtime::live::stage` stamps and publishes it).

use crate::filter::{FilterOutput, SafetyFilter};
use asmc_cbf::msg::{path_to_u8, Nominal, Safe};

impl FilterOutput {
    /// This output as the answer to `n`: the safe command and the barrier fields, with
    /// everything else carried forward from `n`.
    pub fn to_safe(&self, n: &Nominal) -> Safe {
        Safe {
            v_mps: self.u.v_mps,
            w_radps: self.u.w_radps,
            h: self.h,
            n_obstacles: self.n_obstacles as u32,
            active: self.active as u8,
            infeasible: self.infeasible as u8,
            path: path_to_u8(self.path),
            filter_pose: [self.pose.x_m, self.pose.y_m, self.pose.theta_rad],
            sensor_margin_m: self.sensor_margin_m,
            ..Safe::reply(n)
        }
    }
}

impl SafetyFilter {
    /// Filter the nominal command of `n` at the pose `n` was computed from (through the
    /// pose observer, with the command `n` says was applied, when sensor noise is on);
    /// the robust rows couple to the scenario's reference `n` carries.
    pub fn answer(&mut self, n: &Nominal) -> Safe {
        let reference_xy = Some([n.reference.x_m, n.reference.y_m]);
        self.filter_measured(n.seq, &n.pose(), n.applied(), reference_xy, n.command())
            .to_safe(n)
    }
}
