//! Linear model predictive control baseline with the CBF condition as a constraint
//! (paper section 5, eq. 86-88, the line study's "MPCCBF").
//!
//! The paper states the problem only as `min integral(e' Q e + u' R u)` subject to
//! `x' = A x + B u` and `hddot + 2 alpha hdot + alpha^2 h >= 0` (eq. 86-88). We build
//! it as a convex QP solved by clarabel every period:
//!
//! **Model.** The body-frame error kinematics (eq. 13-15 without disturbance)
//! `ex' = w ey - v + vd cos eth`, `ey' = -w ex + vd sin eth`, `eth' = wd - w`, linearised
//! about the reference (`e = 0`, `u = (vd, wd)`) with `du = u - (vd, wd)`:
//!
//! ```text
//! e_{k+1} = A_k e_k + B du_k,   A_k = I + dt [[0, wd_k, 0], [-wd_k, 0, vd_k], [0, 0, 0]]
//!                                B   = dt [[-1, 0], [0, 0], [0, -1]]       (explicit Euler)
//! ```
//!
//! with `vd_k, wd_k` the reference at `t + k dt` (known in advance), `e_0` the measured
//! error (eq. 7-8).
//!
//! **Cost** (eq. 86, discretised; the input term penalises the deviation from the
//! reference feed-forward so that perfect tracking costs nothing):
//! `sum_{k=1}^{N-1} e_k' Q e_k + e_N' (f Q) e_N + sum_{k=0}^{N-1} du_k' R du_k`.
//!
//! **Constraints.** The input box `|vd_k + dv_k| <= v_max`, `|wd_k + dw_k| <= w_max`
//! at every step, and, when `cbf_constraint`, the CBF condition (eq. 88) at every
//! predicted step in our convex look-ahead form (PAPER-NOTES section 5, the same
//! barrier as `cbf-proc`'s default): `hdot_l(p_k, u_k) + alpha h_l(p_k) >= 0`, linear in
//! `u_k`, evaluated at the predicted pose `p_k`. `p_0` is the measured pose; `p_k` for
//! `k >= 1` comes from rolling the unicycle forward from `p_0` with the previous
//! period's solution shifted by one (the reference feed-forward on the first period),
//! i.e. the constraint is linearised along the last plan. The paper's literal eq. 88 is
//! second order and, with its eq. 80, not convex (see PAPER-NOTES section 5).
//!
//! **Solver reuse.** Decision vector `x = [du_0 .. du_{N-1}, e_1 .. e_N]`. The sparsity
//! of `P` and `A` is fixed by `N` and the number of obstacles, so the clarabel solver
//! is built once (at the first step, from that step's real data, so its equilibration
//! is representative) and afterwards only `A`'s values and `b` are updated
//! (clarabel's data-updating API; presolve off, structural zeros kept).
//!
//! **Fallback.** If clarabel does not return `Solved`/`AlmostSolved` (e.g. a predicted
//! pose already inside an inflated obstacle, where the CBF rows cannot be met within the
//! box), the step returns the Kanayama backstepping law with the paper's gains
//! (`kx 2, ky 4, kth 1`), clipped to the box, and counts it
//! ([`Mpc::fallback_steps`]). The CBF filter downstream still enforces safety. Never
//! panics; non-finite input gives a zero command (as every controller here).

#![allow(non_snake_case)]

use crate::{inputs_finite, ControlOutput};
use asmc_cbf::config::cbf::{ALPHA, LOOKAHEAD_M};
use asmc_cbf::config::{CbfConfig, Checker, Invalid, MpcConfig, Range};
use asmc_cbf::{BodyError, Command, InputLimits, Obstacle, Pose, RefSample, Reference, Scenario};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT,
    SolverStatus, SupportedConeT, ZeroConeT,
};

/// Why an MPC could not be built from parts that were not validated together
/// ([`Mpc::new`]): every failing field, with the ranges of `asmc_cbf::config`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("mpc: {0}")]
pub struct MpcError(pub Invalid);

/// `dt_s` of [`Mpc::new`]: one control period at `run.rate_hz` (at least 1 Hz).
const DT_S: Range = Range::open_lo(0.0, 1.0);

/// Fallback gains (Kanayama form, paper section 5): `[kx, ky, kth]`.
const FALLBACK_GAINS: [f64; 3] = [2.0, 4.0, 1.0];

/// Index of one updatable non-zero of `A`, by what it holds.
#[derive(Clone, Copy, Debug)]
enum Slot {
    /// `-dt wd_k` at (row 3k, col e_k,y), k >= 1.
    NegDtWd(usize),
    /// `+dt wd_k` at (row 3k+1, col e_k,x), k >= 1.
    DtWd(usize),
    /// `-dt vd_k` at (row 3k+1, col e_k,th), k >= 1.
    NegDtVd(usize),
    /// `-a[j]` of CBF row (k, obstacle i), j = 0 (v) or 1 (w).
    Cbf { k: usize, i: usize, j: usize },
    /// A constant.
    Const(f64),
}

/// The MPC baseline and its clarabel solver (see the module docs).
pub struct Mpc {
    cfg: MpcConfig,
    cbf: CbfConfig,
    obstacles: Vec<Obstacle>,
    limits: InputLimits,
    reference: Reference,
    dt_s: f64,
    solver: Option<DefaultSolver<f64>>,
    /// What each non-zero of `A` (CSC order) holds.
    slots: Vec<Slot>,
    colptr: Vec<usize>,
    rowval: Vec<usize>,
    A_nz: Vec<f64>,
    b: Vec<f64>,
    P: CscMatrix<f64>,
    cones: Vec<SupportedConeT<f64>>,
    /// Last plan `du_0 .. du_{N-1}` (absolute commands), for the rollout.
    plan: Vec<Command>,
    solves: u64,
    fallbacks: u64,
    rows_cbf: Vec<[f64; 3]>,
}

impl std::fmt::Debug for Mpc {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mpc")
            .field("cfg", &self.cfg)
            .field("solves", &self.solves)
            .field("fallbacks", &self.fallbacks)
            .finish_non_exhaustive()
    }
}

impl Clone for Mpc {
    /// A clone starts with no solver and no plan (it builds its own solver on its
    /// first step); the counters are copied.
    fn clone(&self) -> Self {
        let mut m = Mpc::build(
            &self.cfg,
            &self.cbf,
            &self.obstacles,
            self.limits,
            self.reference.clone(),
            self.dt_s,
        );
        m.solves = self.solves;
        m.fallbacks = self.fallbacks;
        m
    }
}

impl PartialEq for Mpc {
    fn eq(&self, other: &Self) -> bool {
        self.cfg == other.cfg
            && self.cbf == other.cbf
            && self.obstacles == other.obstacles
            && self.limits == other.limits
            && self.reference == other.reference
            && self.dt_s == other.dt_s
            && self.plan == other.plan
    }
}

impl Mpc {
    /// The MPC for a validated scenario (`[controller.mpc]`, `[cbf]`, the obstacles,
    /// the input box, the reference and the period): validation has checked every
    /// range [`Mpc::new`] checks, so this cannot fail. What `Controller::from_scenario`
    /// uses.
    pub fn from_scenario(s: &Scenario) -> Mpc {
        Mpc::build(
            &s.controllers().mpc,
            s.cbf(),
            s.obstacles(),
            s.limits(),
            s.reference().clone(),
            s.dt_s(),
        )
    }

    /// The MPC from parts that were not validated together (tests, benchmarks):
    /// checks them with the ranges of `asmc_cbf::config` (`[controller.mpc]`; with
    /// `cbf_constraint` also `cbf.alpha` and `cbf.lookahead_m`; the input box; `dt_s`
    /// in (0, 1]) and sets up the problem structure; the solver itself is built at the
    /// first step.
    pub fn new(
        cfg: &MpcConfig,
        cbf: &CbfConfig,
        obstacles: &[Obstacle],
        limits: InputLimits,
        reference: Reference,
        dt_s: f64,
    ) -> Result<Mpc, MpcError> {
        let mut c = Checker::default();
        cfg.check(&mut c);
        c.within("dt_s", dt_s, DT_S);
        limits.check(&mut c);
        if cfg.cbf_constraint {
            c.within("cbf.alpha", cbf.alpha, ALPHA);
            c.within("cbf.lookahead_m", cbf.lookahead_m, LOOKAHEAD_M);
        }
        c.finish().map_err(MpcError)?;
        Ok(Mpc::build(cfg, cbf, obstacles, limits, reference, dt_s))
    }

    fn build(
        cfg: &MpcConfig,
        cbf: &CbfConfig,
        obstacles: &[Obstacle],
        limits: InputLimits,
        reference: Reference,
        dt_s: f64,
    ) -> Mpc {
        let n = cfg.horizon;
        let n_obs = if cfg.cbf_constraint {
            obstacles.len()
        } else {
            0
        };
        let nu = 2 * n; // du columns first
        let nx = nu + 3 * n;
        let col_du = |k: usize, j: usize| 2 * k + j;
        let col_e = |k: usize, i: usize| nu + 3 * (k - 1) + i; // e_k, k = 1..N
        let row_box = 3 * n;
        let row_cbf = row_box + 4 * n;
        let m = row_cbf + n_obs * n;

        // Triplets (row, col, slot).
        let mut t: Vec<(usize, usize, Slot)> = Vec::new();
        for k in 0..n {
            let r = 3 * k;
            // -B du_k
            t.push((r, col_du(k, 0), Slot::Const(dt_s)));
            t.push((r + 2, col_du(k, 1), Slot::Const(dt_s)));
            // + e_{k+1}
            for i in 0..3 {
                t.push((r + i, col_e(k + 1, i), Slot::Const(1.0)));
            }
            // - A_k e_k (k >= 1; for k = 0 it is data in b)
            if k >= 1 {
                t.push((r, col_e(k, 0), Slot::Const(-1.0)));
                t.push((r, col_e(k, 1), Slot::NegDtWd(k)));
                t.push((r + 1, col_e(k, 0), Slot::DtWd(k)));
                t.push((r + 1, col_e(k, 1), Slot::Const(-1.0)));
                t.push((r + 1, col_e(k, 2), Slot::NegDtVd(k)));
                t.push((r + 2, col_e(k, 2), Slot::Const(-1.0)));
            }
            // box: dv <= .., -dv <= .., dw <= .., -dw <= ..
            let rb = row_box + 4 * k;
            t.push((rb, col_du(k, 0), Slot::Const(1.0)));
            t.push((rb + 1, col_du(k, 0), Slot::Const(-1.0)));
            t.push((rb + 2, col_du(k, 1), Slot::Const(1.0)));
            t.push((rb + 3, col_du(k, 1), Slot::Const(-1.0)));
            for i in 0..n_obs {
                let rc = row_cbf + k * n_obs + i;
                t.push((rc, col_du(k, 0), Slot::Cbf { k, i, j: 0 }));
                t.push((rc, col_du(k, 1), Slot::Cbf { k, i, j: 1 }));
            }
        }
        t.sort_by_key(|&(r, c, _)| (c, r));
        let mut colptr = vec![0usize; nx + 1];
        for &(_, c, _) in &t {
            colptr[c + 1] += 1;
        }
        for c in 0..nx {
            colptr[c + 1] += colptr[c];
        }
        let rowval: Vec<usize> = t.iter().map(|&(r, _, _)| r).collect();
        let slots: Vec<Slot> = t.iter().map(|&(_, _, s)| s).collect();

        // P = 2 blockdiag(R .. R, Q .. Q, f Q) (diagonal, so upper triangular).
        let mut diag = Vec::with_capacity(nx);
        for _ in 0..n {
            diag.extend([2.0 * cfg.r[0], 2.0 * cfg.r[1]]);
        }
        for k in 1..=n {
            let f = if k == n { cfg.terminal_factor } else { 1.0 };
            diag.extend(cfg.q.iter().map(|q| 2.0 * f * q));
        }
        let P = CscMatrix::new(nx, nx, (0..=nx).collect(), (0..nx).collect(), diag);

        let cones = vec![ZeroConeT(3 * n), NonnegativeConeT(4 * n + n_obs * n)];
        Mpc {
            cfg: cfg.clone(),
            cbf: cbf.clone(),
            obstacles: obstacles.to_vec(),
            limits,
            reference,
            dt_s,
            solver: None,
            A_nz: vec![0.0; slots.len()],
            slots,
            colptr,
            rowval,
            b: vec![0.0; m],
            P,
            cones,
            plan: Vec::new(),
            solves: 0,
            fallbacks: 0,
            rows_cbf: vec![[0.0; 3]; n_obs * n],
        }
    }

    /// Solver settings (as the CBF filter's: presolve off, structural zeros kept, so
    /// data updates are allowed).
    pub fn settings() -> DefaultSettings<f64> {
        DefaultSettingsBuilder::default()
            .verbose(false)
            .presolve_enable(false)
            .input_sparse_dropzeros(false)
            .equilibrate_enable(true)
            .tol_gap_abs(1e-8)
            .tol_gap_rel(1e-8)
            .tol_feas(1e-8)
            .max_iter(100)
            .build()
            .expect("constant clarabel settings are valid")
    }

    /// Prediction horizon N.
    pub fn horizon(&self) -> usize {
        self.cfg.horizon
    }

    /// Periods solved by clarabel so far.
    pub fn solves(&self) -> u64 {
        self.solves
    }

    /// Periods where the QP had no usable solution and the fallback law ran.
    pub fn fallback_steps(&self) -> u64 {
        self.fallbacks
    }

    /// Forget the plan (the solver is kept).
    pub fn reset(&mut self) {
        self.plan.clear();
    }

    /// One step: build the horizon's data from the reference at `r.t_s + k dt`, the
    /// measured pose and the last plan, solve, and return the first command. Not
    /// saturated beyond the box the QP enforces; always finite.
    pub fn step(&mut self, r: &RefSample, pose: &Pose, dt_s: f64) -> ControlOutput {
        if !inputs_finite(r, pose, dt_s) {
            return ControlOutput::default();
        }
        let n = self.cfg.horizon;
        let dt = self.dt_s;
        let refs: Vec<RefSample> = (0..n)
            .map(|k| {
                if k == 0 {
                    *r
                } else {
                    self.reference.sample(r.t_s + k as f64 * dt)
                }
            })
            .collect();
        if refs
            .iter()
            .any(|s| !(s.v_mps.is_finite() && s.w_radps.is_finite()))
        {
            return ControlOutput::default();
        }
        let e0 = BodyError::between(r.x_m, r.y_m, r.theta_rad, pose); // eq. 7-8
        let e0 = [e0.ex_m, e0.ey_m, e0.eth_rad];

        // Predicted poses along the last plan (shifted), for the CBF rows.
        let n_obs = self.rows_cbf.len() / n;
        if n_obs > 0 {
            let mut p = *pose;
            for (k, rk) in refs.iter().enumerate() {
                let u = self
                    .plan
                    .get(k + 1)
                    .or(self.plan.last())
                    .copied()
                    .unwrap_or(Command::new(rk.v_mps, rk.w_radps));
                for (i, o) in self.obstacles.iter().enumerate() {
                    let (a, b) = lookahead_row(
                        &p,
                        o,
                        self.cbf.alpha,
                        self.cbf.lookahead_m,
                        self.cbf.margin_m,
                    );
                    let norm = a[0].hypot(a[1]);
                    let (a, b) = if norm > 1e-9 {
                        ([a[0] / norm, a[1] / norm], b / norm)
                    } else {
                        (a, b)
                    };
                    self.rows_cbf[k * n_obs + i] = [a[0], a[1], b];
                }
                if k + 1 < n {
                    let (s, c) = p.theta_rad.sin_cos();
                    p = Pose::new(
                        p.x_m + dt * u.v_mps * c,
                        p.y_m + dt * u.v_mps * s,
                        p.theta_rad + dt * u.w_radps,
                    );
                }
            }
        }

        // A's values.
        for (z, slot) in self.A_nz.iter_mut().zip(&self.slots) {
            *z = match *slot {
                Slot::Const(v) => v,
                Slot::NegDtWd(k) => -dt * refs[k].w_radps,
                Slot::DtWd(k) => dt * refs[k].w_radps,
                Slot::NegDtVd(k) => -dt * refs[k].v_mps,
                Slot::Cbf { k, i, j } => -self.rows_cbf[k * n_obs + i][j],
            };
        }
        // b: A_0 e_0 in the first three equality rows, zeros after; box; CBF.
        let (wd0, vd0) = (refs[0].w_radps, refs[0].v_mps);
        self.b.iter_mut().for_each(|v| *v = 0.0);
        self.b[0] = e0[0] + dt * wd0 * e0[1];
        self.b[1] = -dt * wd0 * e0[0] + e0[1] + dt * vd0 * e0[2];
        self.b[2] = e0[2];
        let row_box = 3 * n;
        let (vm, wm) = (self.limits.v_max_mps, self.limits.w_max_radps);
        for (k, s) in refs.iter().enumerate() {
            let rb = row_box + 4 * k;
            self.b[rb] = vm - s.v_mps;
            self.b[rb + 1] = vm + s.v_mps;
            self.b[rb + 2] = wm - s.w_radps;
            self.b[rb + 3] = wm + s.w_radps;
        }
        let row_cbf = row_box + 4 * n;
        for (k, rk) in refs.iter().enumerate() {
            for i in 0..n_obs {
                let [a0, a1, bb] = self.rows_cbf[k * n_obs + i];
                // a . (u_ref + du) >= b  <=>  -a . du <= a . u_ref - b
                self.b[row_cbf + k * n_obs + i] = a0 * rk.v_mps + a1 * rk.w_radps - bb;
            }
        }
        if self.A_nz.iter().chain(&self.b).any(|v| !v.is_finite()) {
            return self.fallback(r, e0);
        }

        let solved = self.solve();
        self.solves += 1;
        match solved {
            Some(x) => {
                self.plan.clear();
                for (k, s) in refs.iter().enumerate() {
                    self.plan
                        .push(Command::new(s.v_mps + x[2 * k], s.w_radps + x[2 * k + 1]));
                }
                let u = self.plan[0].saturate(&self.limits);
                ControlOutput {
                    u,
                    gains: [0.0; 2],
                    s: [0.0; 2],
                }
            }
            None => self.fallback(r, e0),
        }
    }

    /// Update (or, the first time, build) the solver and solve; `None` when clarabel
    /// gives no usable solution.
    fn solve(&mut self) -> Option<Vec<f64>> {
        let nx = self.P.n;
        if self.solver.is_none() {
            let A = CscMatrix::new(
                self.b.len(),
                nx,
                self.colptr.clone(),
                self.rowval.clone(),
                self.A_nz.clone(),
            );
            let q = vec![0.0; nx];
            let s =
                DefaultSolver::new(&self.P, &q, &A, &self.b, &self.cones, Self::settings()).ok()?;
            self.solver = Some(s);
        } else {
            let s = self.solver.as_mut()?;
            s.update_A(&self.A_nz).ok()?;
            s.update_b(&self.b).ok()?;
        }
        let s = self.solver.as_mut()?;
        s.solve();
        if !matches!(
            s.solution.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ) {
            return None;
        }
        let x = &s.solution.x;
        if x.iter().take(2 * self.cfg.horizon).all(|v| v.is_finite()) {
            Some(x[..2 * self.cfg.horizon].to_vec())
        } else {
            None
        }
    }

    /// The defined fallback (module docs): Kanayama backstepping, clipped to the box.
    fn fallback(&mut self, r: &RefSample, e: [f64; 3]) -> ControlOutput {
        self.fallbacks += 1;
        self.plan.clear();
        let [kx, ky, kth] = FALLBACK_GAINS;
        let v = r.v_mps * e[2].cos() + kx * e[0];
        let w = r.w_radps + r.v_mps * (ky * e[1] + kth * e[2].sin());
        let u = Command::new(v, w).saturate(&self.limits);
        ControlOutput {
            u,
            gains: [0.0; 2],
            s: [0.0; 2],
        }
    }
}

/// The look-ahead CBF row of PAPER-NOTES section 5 (the same as `cbf-proc`'s default
/// barrier): `a . u >= b` with `h_l = |p - c|^2 - (R + l + margin)^2`,
/// `p = (X + l cos th, Y + l sin th)`, `a = [2 (p-c).e1, 2 l (p-c).e2]`, `b = -alpha h_l`.
pub fn lookahead_row(
    pose: &Pose,
    o: &Obstacle,
    alpha: f64,
    lookahead_m: f64,
    margin_m: f64,
) -> ([f64; 2], f64) {
    let (s, c) = pose.theta_rad.sin_cos();
    let dx = pose.x_m + lookahead_m * c - o.center_x_m;
    let dy = pose.y_m + lookahead_m * s - o.center_y_m;
    let r = o.radius_m + lookahead_m + margin_m;
    let h = dx * dx + dy * dy - r * r;
    (
        [
            2.0 * (dx * c + dy * s),
            2.0 * lookahead_m * (-dx * s + dy * c),
        ],
        -alpha * h,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mpc(horizon: usize, obstacles: &[Obstacle]) -> Mpc {
        let cfg = MpcConfig {
            horizon,
            ..MpcConfig::default()
        };
        Mpc::new(
            &cfg,
            &CbfConfig::default(),
            obstacles,
            InputLimits::default(),
            Reference::paper_ellipse(),
            0.02,
        )
        .unwrap()
    }

    #[test]
    fn horizon_zero_is_refused_with_its_name() {
        let cfg = MpcConfig {
            horizon: 0,
            ..MpcConfig::default()
        };
        let e = Mpc::new(
            &cfg,
            &CbfConfig::default(),
            &[],
            InputLimits::default(),
            Reference::paper_ellipse(),
            0.02,
        )
        .unwrap_err();
        assert!(e.to_string().contains("controller.mpc.horizon"), "{e}");
    }

    #[test]
    fn on_the_reference_it_commands_the_feed_forward() {
        let mut m = mpc(10, &[]);
        let r = Reference::paper_ellipse().sample(0.0);
        let out = m.step(&r, &Pose::new(r.x_m, r.y_m, r.theta_rad), 0.02);
        assert!((out.u.v_mps - r.v_mps).abs() < 1e-5, "{out:?}");
        assert!((out.u.w_radps - r.w_radps).abs() < 1e-5, "{out:?}");
        assert_eq!(m.fallback_steps(), 0);
    }

    #[test]
    fn a_lateral_error_turns_the_robot_towards_the_reference() {
        let mut m = mpc(15, &[]);
        let r = Reference::paper_ellipse().sample(0.0);
        // Robot 0.3 m outside the ellipse (reference to its left): ey > 0 -> turn left.
        let out = m.step(&r, &Pose::new(r.x_m + 0.3, r.y_m, r.theta_rad), 0.02);
        assert!(out.u.w_radps > r.w_radps, "{out:?}");
    }

    #[test]
    fn inside_an_obstacle_the_fallback_runs_and_is_counted() {
        // The robot's look-ahead point sits inside the inflated circle and the rows
        // ask for more than the box allows: clarabel reports infeasible.
        let o = Obstacle {
            center_x_m: 6.35,
            center_y_m: 0.0,
            radius_m: 0.4,
        };
        let mut m = mpc(5, &[o]);
        let r = Reference::paper_ellipse().sample(0.0);
        let out = m.step(&r, &Pose::new(6.0, 0.0, 0.0), 0.02);
        assert!(out.u.is_finite() && out.u.within(&InputLimits::default()));
        assert_eq!(m.fallback_steps(), 1, "{out:?}");
    }

    #[test]
    fn the_updated_solver_agrees_with_a_freshly_built_one() {
        // No obstacle, so the plan does not enter the data: a solver updated over many
        // periods and one built for this period alone solve the same QP.
        let reference = Reference::paper_ellipse();
        let mut long_lived = mpc(12, &[]);
        for k in 0..60 {
            let t = k as f64 * 0.02;
            let r = reference.sample(t);
            let pose = Pose::new(
                r.x_m + 0.2 * (0.3 * t).sin(),
                r.y_m - 0.1,
                r.theta_rad + 0.05 * (0.7 * t).cos(),
            );
            let a = long_lived.step(&r, &pose, 0.02);
            let b = mpc(12, &[]).step(&r, &pose, 0.02);
            assert!(
                (a.u.v_mps - b.u.v_mps).abs() < 1e-6 && (a.u.w_radps - b.u.w_radps).abs() < 1e-6,
                "period {k}: {a:?} vs {b:?}"
            );
        }
        assert_eq!(long_lived.solves(), 60);
        assert_eq!(long_lived.fallback_steps(), 0);
    }

    #[test]
    fn non_finite_input_gives_a_stop() {
        let mut m = mpc(5, &[]);
        let r = Reference::paper_ellipse().sample(0.0);
        let out = m.step(&r, &Pose::new(f64::NAN, 0.0, 0.0), 0.02);
        assert_eq!(out.u, Command::ZERO);
    }
}
