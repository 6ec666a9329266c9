//! Nominal tracking controllers for the unicycle: the paper's adaptive sliding mode
//! controller (eq. 27-43) and the baselines of its section 5 (PD, Kanayama
//! backstepping, and [`mpc`]: linear MPC with the CBF condition as a constraint, eq.
//! 86-88). Each is a plain struct with a `step` and no I/O (STYLE 3); the
//! [`Controller`] enum picks one from the scenario. The ASMC, PD and backstepping
//! laws are written over the float trait of [`scalar`] (`step_generic`), so the
//! same code also runs on a counting number type (`lab complexity` counts FLOPs).
//!
//! Commands are **not** saturated here: the safety filter enforces the input box.
//!
//! **Finite output.** Every `step` returns a finite command. If an input is not finite
//! (a NaN or infinite pose, reference or `dt`), or the law itself overflows, the
//! step returns [`Command::ZERO`] (a stop) with `s = [0, 0]`, and leaves the
//! controller's state (adaptive gains, stored errors) unchanged.
//!
//! ```
//! use controller_proc::{Asmc, ControlOutput};
//! use asmc_cbf::{config::AsmcConfig, Pose, Reference};
//! let mut c = Asmc::new(&AsmcConfig::default(), 2.0); // plant.w_max_radps
//! let r = Reference::paper_ellipse().sample(0.0);
//! let out: ControlOutput = c.step(&r, &Pose::new(6.0, 0.0, 1.5707963267948966), 0.02);
//! // On the reference with zero error: v = vd, w = wd (eq. 42-43).
//! assert!((out.u.v_mps - 1.5).abs() < 1e-12 && (out.u.w_radps - 1.0).abs() < 1e-12);
//! ```

pub mod asmc;
pub mod backstepping;
pub mod mpc;
pub mod pd;
pub mod scalar;

pub use asmc::Asmc;
pub use backstepping::Backstepping;
pub use mpc::Mpc;
pub use pd::{Pd, PdMemory};

use asmc_cbf::config::ControllerKind;
use asmc_cbf::govern::Governor;
use asmc_cbf::msg::{Nominal, State};
use asmc_cbf::{Command, Pose, RefSample, Scenario};

/// What a controller step produces.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControlOutput {
    /// Nominal command (not saturated), always finite.
    pub u: Command,
    /// Adaptive gains `[rho1_hat, rho2_hat]` used to compute `u` (before this step's
    /// adaptation update); 0 for PD and backstepping.
    pub gains: [f64; 2],
    /// Sliding variables `[s1, s2]` (eq. 27-28); 0 where not applicable.
    pub s: [f64; 2],
}

/// One of the nominal controllers, chosen by `run.controller`.
#[derive(Clone, Debug, PartialEq)]
pub enum Controller {
    Asmc(Asmc),
    Pd(Pd),
    Backstepping(Backstepping),
    /// The MPC baseline (boxed: it owns a clarabel solver).
    Mpc(Box<Mpc>),
}

impl Controller {
    /// The controller `s.controller` names, with its parameters from `s.controllers`.
    pub fn from_scenario(s: &Scenario) -> Controller {
        let p = &s.controllers();
        match s.controller() {
            ControllerKind::Asmc => Controller::Asmc(Asmc::new(&p.asmc, s.limits().w_max_radps)),
            ControllerKind::Pd => Controller::Pd(Pd::new(&p.pd)),
            ControllerKind::Backstepping => {
                Controller::Backstepping(Backstepping::new(&p.backstepping))
            }
            ControllerKind::Mpc => Controller::Mpc(Box::new(Mpc::from_scenario(s))),
        }
    }

    /// Which controller this is.
    pub fn kind(&self) -> ControllerKind {
        match self {
            Controller::Asmc(_) => ControllerKind::Asmc,
            Controller::Pd(_) => ControllerKind::Pd,
            Controller::Backstepping(_) => ControllerKind::Backstepping,
            Controller::Mpc(_) => ControllerKind::Mpc,
        }
    }

    /// One control step for reference sample `r` and the measured pose; `dt_s` is the
    /// control period (used by the ASMC adaptation and the PD derivative). Not
    /// saturated; always finite (see the crate docs for non-finite inputs).
    pub fn step(&mut self, r: &RefSample, measured: &Pose, dt_s: f64) -> ControlOutput {
        match self {
            Controller::Asmc(c) => c.step(r, measured, dt_s),
            Controller::Pd(c) => c.step(r, measured, dt_s),
            Controller::Backstepping(c) => c.step(r, measured, dt_s),
            Controller::Mpc(c) => c.step(r, measured, dt_s),
        }
    }

    /// The live stage's answer to `state` (what `controller-proc` publishes, and what
    /// `lab replay` recomputes): the controller learns whether its last command was
    /// overridden (from tick 1 on), tracks the scenario's shaped reference as
    /// `governor` (the run's own, [`Scenario::governor`]) times it for the measured
    /// pose, and the answer carries the scenario's own reference for the filter and
    /// the log. The stamps are the stage loop's to fill.
    pub fn answer(&mut self, s: &Scenario, governor: &mut Governor, state: &State) -> Nominal {
        let r = s.reference().sample(state.t_s);
        let tracked = governor.tracked(s, state.t_s, &state.pose());
        if state.seq > 0 {
            self.observe_applied(state.applied());
        }
        let o = self.step(&tracked, &state.pose(), s.dt_s());
        Nominal::reply(state, &r, o.u, o.gains, o.s)
    }

    /// Current adaptive gains `[rho1_hat, rho2_hat]` (the ones the next step uses);
    /// `[0, 0]` for PD and backstepping.
    pub fn gains(&self) -> [f64; 2] {
        match self {
            Controller::Asmc(c) => c.gains(),
            _ => [0.0; 2],
        }
    }

    /// The command the plant applied over the previous period (ASMC: may freeze the
    /// next adaptation update, see [`asmc`]); no effect on the others.
    pub fn observe_applied(&mut self, applied: Command) {
        if let Controller::Asmc(c) = self {
            c.observe_applied(applied);
        }
    }

    /// Overwrite the adaptive gains (HIL takeover). No effect on PD or backstepping.
    /// See [`Asmc::set_gains`] for how bad values are treated.
    pub fn set_gains(&mut self, g: [f64; 2]) {
        if let Controller::Asmc(c) = self {
            c.set_gains(g);
        }
    }

    /// Back to the initial state (gains 0, no stored errors).
    pub fn reset(&mut self) {
        match self {
            Controller::Asmc(c) => c.reset(),
            Controller::Pd(c) => c.reset(),
            Controller::Backstepping(_) => {}
            Controller::Mpc(c) => c.reset(),
        }
    }
}

/// True when everything a step reads is finite.
pub(crate) fn inputs_finite(r: &RefSample, pose: &Pose, dt_s: f64) -> bool {
    pose.is_finite()
        && r.x_m.is_finite()
        && r.y_m.is_finite()
        && r.theta_rad.is_finite()
        && r.v_mps.is_finite()
        && r.w_radps.is_finite()
        && dt_s.is_finite()
}
