//! `[controller]`: the parameters of every nominal controller (`[controller.asmc]`,
//! `[controller.pd]`, `[controller.backstepping]`, `[controller.mpc]`); `run.controller`
//! picks the one that runs.

use super::check::{Checker, Range};
use super::{one, show, yes};
use serde::{Deserialize, Serialize};

/// `controller.asmc.lambda1` and `lambda2`, 1/s.
pub const LAMBDA: Range = Range::open_lo(0.0, 100.0);
/// `controller.asmc.c`, m/rad.
pub const C: Range = Range::open_lo(0.0, 100.0);
/// `controller.asmc.gamma1` and `gamma2`.
pub const GAMMA: Range = Range::closed(0.0, 100.0);
/// `controller.asmc.boundary_layer`.
pub const BOUNDARY_LAYER: Range = Range::closed(0.0, 10.0);
/// `controller.asmc.leakage`, 1/s.
pub const LEAKAGE: Range = Range::closed(0.0, 100.0);
/// `controller.asmc.rho_max` (when not `inf`).
pub const RHO_MAX: Range = Range::open_lo(0.0, 1000.0);
/// Every gain of `[controller.pd]` and `[controller.backstepping]`.
pub const GAIN: Range = Range::closed(0.0, 1000.0);
/// `controller.pd.derivative_filter_s`, s.
pub const DERIVATIVE_FILTER_S: Range = Range::closed(0.0, 10.0);
/// `controller.mpc.horizon`, control periods.
pub const HORIZON: Range = Range::closed(1.0, 200.0);
/// `controller.mpc.q`, each.
pub const MPC_Q: Range = Range::closed(0.0, 1e6);
/// `controller.mpc.r`, each (R > 0 keeps the QP strictly convex).
pub const MPC_R: Range = Range::open_lo(0.0, 1e6);
/// `controller.mpc.terminal_factor`.
pub const TERMINAL_FACTOR: Range = Range::closed(0.0, 1e6);

/// `[controller]`: parameters of every nominal controller; `run.controller` picks one.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    #[serde(default)]
    pub asmc: AsmcConfig,
    #[serde(default)]
    pub pd: PdConfig,
    #[serde(default)]
    pub backstepping: BacksteppingConfig,
    #[serde(default)]
    pub mpc: MpcConfig,
}

/// `[controller.asmc]`: adaptive sliding mode control, eq. 27-43. Defaults: Table 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AsmcConfig {
    /// lambda1, 1/s (eq. 37). Table 1: 0.2862. Range [`LAMBDA`].
    #[serde(default = "d_l1")]
    pub lambda1: f64,
    /// lambda2, 1/s (eq. 36). Table 1: 1. Range [`LAMBDA`].
    #[serde(default = "one")]
    pub lambda2: f64,
    /// c, m/rad (eq. 28). Table 1: 1. Range [`C`].
    #[serde(default = "one")]
    pub c: f64,
    /// gamma1, adaptation rate of rho1 (eq. 40). Table 1: 0.5. Range [`GAMMA`].
    #[serde(default = "d_g1")]
    pub gamma1: f64,
    /// gamma2, adaptation rate of rho2 (eq. 41). Table 1: 1. Range [`GAMMA`].
    #[serde(default = "one")]
    pub gamma2: f64,
    /// Smallest `|c + ex|` used in eq. 42, m; the divisor is held at this magnitude
    /// (keeping its sign) when `c + ex` comes closer to 0. Default 0.05, range (0, c).
    #[serde(default = "d_guard")]
    pub c_ex_min: f64,
    /// Boundary-layer width phi: `sign(s)` becomes `sat(s/phi)`. 0 = off (the paper).
    /// Product default 0.05, range [`BOUNDARY_LAYER`].
    #[serde(default = "d_phi")]
    pub boundary_layer: f64,
    /// Leakage sigma: `rho' = gamma |s| - sigma rho`. 0 = off (the paper). Product
    /// default 0.05 1/s, range [`LEAKAGE`].
    #[serde(default = "d_leak")]
    pub leakage: f64,
    /// Cap on each adaptive gain. Product default 5, range [`RHO_MAX`]; `inf` = no cap
    /// (the paper).
    #[serde(default = "d_rho_max")]
    pub rho_max: Option<f64>,
    /// Freeze the adaptation (eq. 40-41) in a period whose previous command was
    /// overridden: the applied command differed from the nominal one (the filter bound
    /// or the box clipped), so the error is not the controller's to learn from
    /// (conditional integration against wind-up). Product default true; the paper
    /// false.
    #[serde(default = "yes")]
    pub freeze_when_overridden: bool,
    /// Evaluate eq. 43's coupling term `w ey` with `w` clipped to
    /// `+-plant.w_max_radps`, the yaw rate the robot can turn at. Eq. 43 puts `w ey` in
    /// `v` to cancel the same term of the error dynamics (`ex' = w ey - v + vd cos
    /// eth`), where `w` is the *applied* yaw rate; with eq. 42's unsaturated `w` a
    /// robot that has fallen behind a bend is driven at full speed on a wide circle
    /// (README "Safety layer": asked 12-16 m/s in the suite's slaloms). Product default
    /// true; the paper false.
    #[serde(default = "yes")]
    pub clip_w_in_v: bool,
}

fn d_phi() -> f64 {
    0.05
}
fn d_leak() -> f64 {
    0.05
}
fn d_rho_max() -> Option<f64> {
    Some(5.0)
}

fn d_l1() -> f64 {
    0.2862
}
fn d_g1() -> f64 {
    0.5
}
fn d_guard() -> f64 {
    0.05
}

impl AsmcConfig {
    /// The paper's law exactly (Table 1, `sign()`, gains that only grow, no freeze):
    /// what `configs/paper/` runs.
    pub fn paper() -> Self {
        Self {
            boundary_layer: 0.0,
            leakage: 0.0,
            rho_max: None,
            freeze_when_overridden: false,
            clip_w_in_v: false,
            ..Self::default()
        }
    }

    /// The limit eq. 43 clips `w` to for a robot whose yaw rate is limited to
    /// `+-w_max_radps`: `Some(w_max_radps)` when `clip_w_in_v`, `None` for the paper's
    /// unclipped law. The host's controller and the board's parameters both take it
    /// from here.
    pub fn yaw_clip_radps(&self, w_max_radps: f64) -> Option<f64> {
        self.clip_w_in_v.then_some(w_max_radps)
    }
}

impl Default for AsmcConfig {
    fn default() -> Self {
        Self {
            lambda1: d_l1(),
            lambda2: 1.0,
            c: 1.0,
            gamma1: d_g1(),
            gamma2: 1.0,
            c_ex_min: d_guard(),
            boundary_layer: d_phi(),
            leakage: d_leak(),
            rho_max: d_rho_max(),
            freeze_when_overridden: true,
            clip_w_in_v: true,
        }
    }
}

/// `[controller.pd]`: PD on body-frame errors (section 5 gains). Structure (the paper
/// gives none): `v = vd cos eth + kpx ex + kdx d(ex)/dt`,
/// `w = wd + kpy ey + kdy d(ey)/dt + kpth eth`, derivatives by backward difference
/// (low-pass filtered with time constant `derivative_filter_s` when it is > 0).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PdConfig {
    #[serde(default = "d_kpx")]
    pub kpx: f64,
    #[serde(default = "d_kdx")]
    pub kdx: f64,
    #[serde(default = "d_kpy")]
    pub kpy: f64,
    #[serde(default = "d_kdy")]
    pub kdy: f64,
    #[serde(default = "d_kpth")]
    pub kpth: f64,
    /// Time constant of the derivative's low-pass filter, s; 0 = the plain backward
    /// difference (default).
    #[serde(default)]
    pub derivative_filter_s: f64,
}

fn d_kpx() -> f64 {
    3.7233
}
fn d_kdx() -> f64 {
    0.8001
}
fn d_kpy() -> f64 {
    1.6151
}
fn d_kdy() -> f64 {
    0.0773
}
fn d_kpth() -> f64 {
    4.0
}

impl Default for PdConfig {
    fn default() -> Self {
        Self {
            kpx: d_kpx(),
            kdx: d_kdx(),
            kpy: d_kpy(),
            kdy: d_kdy(),
            kpth: d_kpth(),
            derivative_filter_s: 0.0,
        }
    }
}

/// `[controller.backstepping]`: Kanayama form, `v = vd cos eth + kx ex`,
/// `w = wd + vd (ky ey + kth sin eth)`. Paper: kx 2, ky 4, kth 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BacksteppingConfig {
    #[serde(default = "d_kx")]
    pub kx: f64,
    #[serde(default = "d_ky")]
    pub ky: f64,
    #[serde(default = "one")]
    pub kth: f64,
}

fn d_kx() -> f64 {
    2.0
}
fn d_ky() -> f64 {
    4.0
}

impl Default for BacksteppingConfig {
    fn default() -> Self {
        Self {
            kx: 2.0,
            ky: 4.0,
            kth: 1.0,
        }
    }
}

/// `[controller.mpc]`: the linear MPC baseline of the paper's line study (eq. 86-88).
///
/// Each period it minimises, over a horizon of `N` periods,
/// `sum_k e_k' Q e_k + du_k' R du_k + e_N' (terminal_factor Q) e_N` for the body-frame
/// error kinematics (eq. 13-15) linearised about the reference, with `du = u - (vd, wd)`
/// the deviation from the reference's feed-forward, subject to the input box and (when
/// `cbf_constraint`) the look-ahead CBF condition of `[cbf]` at every predicted pose.
/// The paper gives no horizon or weights; the defaults below are ours.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MpcConfig {
    /// Prediction horizon N, control periods. Default 10 (0.2 s at 50 Hz), range
    /// [`HORIZON`]; 0 is refused. Longer horizons see the obstacle earlier and, with the
    /// CBF rows at every predicted pose, swerve wider (measured: N = 25 doubles the
    /// ellipse RMSE).
    #[serde(default = "d_mpc_horizon")]
    pub horizon: usize,
    /// Diagonal error weights Q on `[ex, ey, eth]` (eq. 86), 1/m^2, 1/m^2, 1/rad^2.
    /// Default `[20, 20, 2]`, range [`MPC_Q`] each.
    #[serde(default = "d_mpc_q")]
    pub q: [f64; 3],
    /// Diagonal input weights R on `[v - vd, w - wd]` (eq. 86). Default `[10, 0.2]`:
    /// changing v costs more than changing w, so the MPC steers around an obstacle
    /// rather than braking in front of it (as the filter's `cbf.weights`; with
    /// `[1, 0.5]` it brakes and falls 1.7 m behind on the ellipse). Range [`MPC_R`]
    /// each.
    #[serde(default = "d_mpc_r")]
    pub r: [f64; 2],
    /// Terminal weight `Q_N = terminal_factor Q`. Default 5, range [`TERMINAL_FACTOR`].
    #[serde(default = "d_mpc_terminal")]
    pub terminal_factor: f64,
    /// Impose the CBF condition (eq. 88; our convex look-ahead form with `cbf.alpha`,
    /// `cbf.lookahead_m`, `cbf.margin_m`) at every predicted step. Default true.
    #[serde(default = "yes")]
    pub cbf_constraint: bool,
}

fn d_mpc_horizon() -> usize {
    10
}
fn d_mpc_q() -> [f64; 3] {
    [20.0, 20.0, 2.0]
}
fn d_mpc_r() -> [f64; 2] {
    [10.0, 0.2]
}
fn d_mpc_terminal() -> f64 {
    5.0
}

impl Default for MpcConfig {
    fn default() -> Self {
        Self {
            horizon: d_mpc_horizon(),
            q: d_mpc_q(),
            r: d_mpc_r(),
            terminal_factor: d_mpc_terminal(),
            cbf_constraint: true,
        }
    }
}

impl MpcConfig {
    /// Range checks of `[controller.mpc]`.
    pub fn check(&self, c: &mut Checker) {
        c.within_int("controller.mpc.horizon", self.horizon as u64, HORIZON);
        for (i, v) in self.q.iter().enumerate() {
            c.within(&format!("controller.mpc.q[{i}]"), *v, MPC_Q);
        }
        for (i, v) in self.r.iter().enumerate() {
            c.within(&format!("controller.mpc.r[{i}]"), *v, MPC_R);
        }
        c.within(
            "controller.mpc.terminal_factor",
            self.terminal_factor,
            TERMINAL_FACTOR,
        );
    }
}

impl ControllerConfig {
    /// Range checks of every controller's section.
    pub fn check(&self, c: &mut Checker) {
        self.asmc.check(c);
        self.pd.check(c);
        self.backstepping.check(c);
        self.mpc.check(c);
    }
}

impl AsmcConfig {
    /// Range checks of `[controller.asmc]`.
    pub fn check(&self, c: &mut Checker) {
        c.within("controller.asmc.lambda1", self.lambda1, LAMBDA);
        c.within("controller.asmc.lambda2", self.lambda2, LAMBDA);
        c.within("controller.asmc.c", self.c, C);
        c.within("controller.asmc.gamma1", self.gamma1, GAMMA);
        c.within("controller.asmc.gamma2", self.gamma2, GAMMA);
        if !(self.c_ex_min > 0.0 && self.c_ex_min < self.c) {
            c.fail(
                "controller.asmc.c_ex_min",
                format!(
                    "must be in (0, c = {}), got {}",
                    self.c,
                    show(self.c_ex_min)
                ),
            );
        }
        c.within(
            "controller.asmc.boundary_layer",
            self.boundary_layer,
            BOUNDARY_LAYER,
        );
        c.within("controller.asmc.leakage", self.leakage, LEAKAGE);
        // `inf` spells "no cap" in TOML (which has no null), as the paper configs do.
        if let Some(m) = self.rho_max.filter(|m| *m != f64::INFINITY) {
            c.within("controller.asmc.rho_max", m, RHO_MAX);
        }
    }
}

impl PdConfig {
    /// Range checks of `[controller.pd]`.
    pub fn check(&self, c: &mut Checker) {
        for (n, v) in [
            ("kpx", self.kpx),
            ("kdx", self.kdx),
            ("kpy", self.kpy),
            ("kdy", self.kdy),
            ("kpth", self.kpth),
        ] {
            c.within(&format!("controller.pd.{n}"), v, GAIN);
        }
        c.within(
            "controller.pd.derivative_filter_s",
            self.derivative_filter_s,
            DERIVATIVE_FILTER_S,
        );
    }
}

impl BacksteppingConfig {
    /// Range checks of `[controller.backstepping]`.
    pub fn check(&self, c: &mut Checker) {
        for (n, v) in [("kx", self.kx), ("ky", self.ky), ("kth", self.kth)] {
            c.within(&format!("controller.backstepping.{n}"), v, GAIN);
        }
    }
}
