//! The safety filter: `u* = argmin (u - u_nom)' W (u - u_nom)` subject to one barrier
//! row per obstacle and the input box (eq. 73 / 77 with a weighted cost), tried in
//! order of cost:
//!
//! 1. **Unconstrained**: `clip(u_nom)` already satisfies every row. With a diagonal `W`
//!    the box-only problem separates per component, so this is the optimum. (With
//!    `cbf.keep_curvature` the target is `k u_nom` instead, scaled into the box along
//!    its ray, and every step below measures the change from it: the rows are the
//!    same, so what is safe is the same.)
//! 2. **ClosedForm**: some row `i` is violated; the W-metric projection of `u_nom` onto
//!    its half-plane ([`crate::barrier::project`]) lies in the box and satisfies every
//!    other row. It is the optimum of a relaxation (row `i` only) and feasible for the
//!    full problem, hence the full problem's unique optimum. Every violated row is
//!    tried (at most [`MAX_OBSTACLES`]).
//! 3. **Qp**: the QP with one slack per row (see `qp.rs`), so it is always feasible.
//!    The exact solver ([`crate::exact`], Seidel's algorithm, expected `O(n)`) answers
//!    it wherever the slack is unused (the rows can be met in the box and every row's
//!    multiplier is at most `rho`); clarabel answers the rest (slack used, or a
//!    degenerate multiplier check). `infeasible` is set when the returned command
//!    still violates a row by more than [`VIOLATION_TOL`] (the barrier cannot be met
//!    inside the box).
//! 4. **Fallback**: the pose, the rows or clarabel gave nothing usable: brake,
//!    `u = 0`, `infeasible = true` (clarabel's error kind in
//!    [`FilterOutput::solver_error`]). Braking is always safe for the look-ahead barrier:
//!    its row at `u = 0` reads `0 >= -alpha h_l`, met whenever `h_l >= 0` (and a robot
//!    that stands still does not approach anything).
//!
//! Where two obstacles squeeze the robot in a gap that the untightened rows fit
//! through but the robust ones do not, the two rows' tightening is dropped for that
//! step (`cbf.relax_squeezes`, [`SafetyFilter`] `mark_squeezes`): input-to-state
//! safety there instead of a deadlock in front of the gap.
//!
//! Non-finite input never propagates: a NaN component of `u_nom` counts as 0, an
//! infinite one (or one beyond [`NOMINAL_CLAMP`] times its limit) as that bound; a
//! non-finite pose gives the Fallback with `h = 0`.
//!
//! The paper's formulation ([`CbfFormulation::Paper`]) is nonconvex (`barrier.rs`).
//! It is solved locally from `u_nom`: linearise every `g_i` at the current command,
//! solve the convex problem above (closed form, exact solver or clarabel), repeat up to
//! [`PAPER_ITERATIONS`] times or until the command moves less than 1e-9, then verify
//! `g_i(u) >= 0` for every obstacle at the result. If the check fails and braking
//! meets every condition (`g_i(0) = alpha^2 h_i > 0`), the filter brakes (Fallback,
//! `infeasible = true`); otherwise it keeps the last iterate with `infeasible = true`.

use crate::barrier::{self, PaperBarrier, Row};
use crate::exact::{Exact, ExactQp};
use crate::qp::{BuildError, CbfQp, QpError};
pub use crate::qp::{MAX_ROWS, NOMINAL_CLAMP};
use asmc_cbf::config::{CbfConfig, CbfFormulation, Invalid, PlantConfig, MAX_OBSTACLES};
use asmc_cbf::estimate::PoseObserver;
use asmc_cbf::layer::Robustness;
use asmc_cbf::{Command, InputLimits, Obstacle, Pose, Scenario};

/// Largest row violation (in units of the normalised row, i.e. of command, m/s or
/// rad/s) still counted as meeting it.
pub const VIOLATION_TOL: f64 = 1e-6;

/// Linearise-and-solve rounds for [`CbfFormulation::Paper`].
pub const PAPER_ITERATIONS: usize = 8;
/// Backing speed the escape asks for when the robot is wedged (its rows forbid the
/// turn too), m/s ([`SafetyFilter`]'s escape).
pub const WEDGE_BACK_MPS: f64 = 0.3;

/// For how many periods in a row (1 s at 50 Hz) the escape for a robot held backing
/// asks its turn at the speed the rows allow, per binding obstacle; after that a
/// robot still held there is blocked, and it is asked at the nominal's speed, which
/// lets the robot settle ([`SafetyFilter`]'s escape).
pub const BACKING_TURN_PERIODS: usize = 50;

/// Which step of the filter produced the command: the log's own enum, so the
/// filter, the lab and the live logger share one definition.
pub use asmc_cbf::log::FilterPath;

/// One filter step's result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterOutput {
    /// Safe command, finite, within limits.
    pub u: Command,
    /// Barrier value per obstacle, m^2: `h_l` for the look-ahead formulation, the
    /// paper's `h` (eq. 78) for the paper's; 0 beyond `n_obstacles` and for a
    /// non-finite pose.
    pub h: [f64; MAX_OBSTACLES],
    pub n_obstacles: usize,
    /// `u` differs from `u_nom` by more than 1e-9 in a component (clipping counts).
    pub active: bool,
    /// The barrier could not be met within the box: slack was used (a row is violated
    /// by more than [`VIOLATION_TOL`]) or the Fallback was taken.
    pub infeasible: bool,
    pub path: FilterPath,
    /// Why clarabel gave nothing usable, when it did not (then `path` is `Fallback`).
    pub solver_error: Option<QpError>,
    /// The pose the rows were built at: the pose observer's estimate under sensor
    /// noise ([`SafetyFilter::filter_measured`]), else the measured pose given.
    pub pose: Pose,
    /// The sensor margin this step's rows added to every radius, m.
    pub sensor_margin_m: f64,
}

/// Why a filter could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    /// Parts that were not validated together ([`SafetyFilter::new`]) are out of the
    /// ranges of `asmc_cbf::config`: every failing field.
    #[error("cbf filter: {0}")]
    Invalid(Invalid),
    #[error("cbf filter: {0}")]
    Solver(#[from] BuildError),
}

/// The safety filter of eq. 73/77. Plain struct, no I/O; see the module docs.
pub struct SafetyFilter {
    cfg: CbfConfig,
    obstacles: Vec<Obstacle>,
    limits: InputLimits,
    qp: Option<CbfQp>,
    /// [`CbfFormulation::Centre`]: the solvers for the hard and the soft rows together.
    qp_both: Option<CbfQp>,
    exact_both: ExactQp,
    exact: ExactQp,
    fast_path: bool,
    solver_error: Option<QpError>,
    rows: Vec<Row>,
    /// [`CbfFormulation::Centre`]: hard centre rows, then soft look-ahead rows.
    both: Vec<Row>,
    paper: Vec<PaperBarrier>,
    robust: Robustness,
    /// The pose observer under sensor noise ([`Robustness::observer`]); read only by
    /// [`SafetyFilter::filter_measured`].
    observer: Option<PoseObserver>,
    /// Per obstacle, at this step's pose: `[cos, side]`, the cosine between the heading
    /// and the direction to the obstacle's centre, and which side it lies on (+1 left,
    /// -1 right, 0 dead ahead or behind). Read by the escape ([`Self::escape`]).
    bearing: Vec<[f64; 2]>,
    /// Per obstacle, the turn direction the escape keeps while that row binds (0: none).
    escape_side: Vec<f64>,
    /// Per obstacle, the periods in a row the backing turn has been asked at the
    /// allowed speed while that row binds ([`BACKING_TURN_PERIODS`]).
    escape_periods: Vec<usize>,
    /// Per row of `rows`, the robust tightening `kappa` it holds (normalised units, as
    /// [`Row::normalized`] scales it; look-ahead rows, only with `relax_squeezes`): what a
    /// squeeze relaxes.
    kappa: Vec<f64>,
    /// Scratch: `rows` with the squeezed rows' tightening dropped.
    relaxed: Vec<Row>,
    /// Per obstacle, the look-ahead point's distance-form barrier `|p - c| - (R +
    /// margin + l)` (m) and its tightening `kappa` in the same form (m/s), at this
    /// step's pose; read by the squeeze test.
    dist: Vec<[f64; 2]>,
    /// Per row: its obstacle and another one squeeze the robot between them this step
    /// ([`Self::mark_squeezes`]), so the row's tightening is dropped in `relaxed`.
    squeezed: Vec<bool>,
    /// Some row is squeezed this step (`relaxed` then holds this step's rows).
    squeeze: bool,
    /// Scratch: obstacles near enough for the squeeze test.
    near: Vec<usize>,
}

impl SafetyFilter {
    /// The filter for a validated scenario (`s.cbf`, `s.obstacles`, `s.limits`).
    /// Validation has checked every range [`SafetyFilter::new`] checks; only
    /// building the clarabel solver can fail.
    pub fn from_scenario(s: &Scenario) -> Result<Self, FilterError> {
        let mut f = Self::build(s.cbf(), s.obstacles(), s.limits())?;
        f.set_robustness(s.robust());
        Ok(f)
    }

    /// Replace the robust tightening ([`SafetyFilter::new`] derives it from
    /// `cfg.robust` and the default plant: eq. 83 at scale 1, no noise, no delay).
    pub fn set_robustness(&mut self, r: Robustness) {
        self.robust = r;
        self.observer = r.observer.map(PoseObserver::new);
    }

    pub fn robustness(&self) -> Robustness {
        self.robust
    }

    /// The filter from parts that were not validated together (tests, benchmarks):
    /// checks them with the ranges of `asmc_cbf::config`
    /// ([`CbfConfig::check_filter`]), then builds the clarabel solver once for
    /// `obstacles.len()` rows.
    pub fn new(
        cfg: &CbfConfig,
        obstacles: &[Obstacle],
        limits: InputLimits,
    ) -> Result<Self, FilterError> {
        cfg.check_filter(obstacles, limits)
            .map_err(FilterError::Invalid)?;
        Self::build(cfg, obstacles, limits)
    }

    fn build(
        cfg: &CbfConfig,
        obstacles: &[Obstacle],
        limits: InputLimits,
    ) -> Result<Self, FilterError> {
        let rho = cfg.slack_weight;
        let n = obstacles.len();
        let qp = if n > 0 {
            Some(CbfQp::new(n, cfg.weights, rho, limits)?)
        } else {
            None
        };
        let qp_both = if n > 0 && cfg.formulation == CbfFormulation::Centre {
            Some(CbfQp::new(2 * n, cfg.weights, rho, limits)?)
        } else {
            None
        };
        let plant = PlantConfig {
            v_max_mps: limits.v_max_mps,
            w_max_radps: limits.w_max_radps,
            ..PlantConfig::default()
        };
        Ok(SafetyFilter {
            cfg: cfg.clone(),
            obstacles: obstacles.to_vec(),
            limits,
            qp,
            qp_both,
            exact: ExactQp::new(n, cfg.weights, rho, limits),
            exact_both: ExactQp::new(2 * n, cfg.weights, rho, limits),
            fast_path: true,
            solver_error: None,
            rows: vec![Row::default(); n],
            both: vec![Row::default(); 2 * n],
            paper: Vec::with_capacity(n),
            // the default plant has no noise, so the period (for the observer) is not read
            robust: cfg.robust.resolve(&plant, cfg.lookahead_m, 0.02),
            observer: None,
            bearing: vec![[0.0; 2]; n],
            escape_side: vec![0.0; n],
            escape_periods: vec![0; n],
            kappa: vec![0.0; n],
            relaxed: vec![Row::default(); n],
            dist: vec![[f64::INFINITY, 0.0]; n],
            squeezed: vec![false; n],
            squeeze: false,
            near: Vec::with_capacity(n),
        })
    }

    /// `false`: skip the closed form and the exact solver and send every constrained
    /// step to clarabel (the cross-check of tests and benchmarks). Default `true`.
    pub fn set_fast_path(&mut self, enabled: bool) {
        self.fast_path = enabled;
    }

    pub fn config(&self) -> &CbfConfig {
        &self.cfg
    }

    pub fn obstacles(&self) -> &[Obstacle] {
        &self.obstacles
    }

    pub fn limits(&self) -> InputLimits {
        self.limits
    }

    /// [`SafetyFilter::filter_tracking`] with no reference known: the robust
    /// tightening takes the tracking error as 0 (the yaw disturbance's coupling to the
    /// error is then not covered). The executors pass the reference.
    pub fn filter(&mut self, pose: &Pose, u_nom: Command) -> FilterOutput {
        self.filter_tracking(pose, None, u_nom)
    }

    /// One filter step for tick `tick`'s measured pose, as the executors call it.
    /// With the pose observer (sensor noise on, [`Robustness::observer`]) the rows are
    /// built at its estimate with its margin (`asmc_cbf::estimate`); without it this is
    /// [`SafetyFilter::filter_tracking`] at `measured`. `applied` is the command the
    /// plant applied over the period before (tick - 1 to tick; zero at tick 0).
    pub fn filter_measured(
        &mut self,
        tick: u64,
        measured: &Pose,
        applied: Command,
        reference_xy: Option<[f64; 2]>,
        u_nom: Command,
    ) -> FilterOutput {
        let Some(observer) = self.observer.as_mut() else {
            return self.filter_tracking(measured, reference_xy, u_nom);
        };
        let e = observer.update(tick, measured, applied, reference_xy);
        self.step(&e.pose, e.margin_m, reference_xy, u_nom)
    }

    /// One filter step at the measured `pose`, with the raw measurement's sensor
    /// margin (no observer); `reference_xy` is the position the plant's disturbance
    /// couples the tracking error to (the scenario's reference at this tick), used by
    /// the robust tightening. Never panics; the command is always finite and within
    /// limits.
    pub fn filter_tracking(
        &mut self,
        pose: &Pose,
        reference_xy: Option<[f64; 2]>,
        u_nom: Command,
    ) -> FilterOutput {
        self.step(pose, self.robust.sensor_margin_m, reference_xy, u_nom)
    }

    fn step(
        &mut self,
        pose: &Pose,
        sensor_margin_m: f64,
        reference_xy: Option<[f64; 2]>,
        u_nom: Command,
    ) -> FilterOutput {
        let mut out = FilterOutput {
            u: Command::ZERO,
            h: [0.0; MAX_OBSTACLES],
            n_obstacles: self.obstacles.len(),
            active: false,
            infeasible: true,
            path: FilterPath::Fallback,
            solver_error: None,
            pose: *pose,
            sensor_margin_m,
        };
        self.solver_error = None;
        let target = self.nominal_target(u_nom);
        if !pose.is_finite() || !self.build_rows(pose, sensor_margin_m, reference_xy, &mut out.h) {
            out.h = [0.0; MAX_OBSTACLES];
            out.active = differs(out.u, u_nom);
            return out;
        }
        if !self.cfg.enabled {
            out.u = target.saturate(&self.limits);
            out.infeasible = false;
            out.path = FilterPath::Disabled;
            out.active = differs(out.u, u_nom);
            return out;
        }
        let (u, path, infeasible) = match self.cfg.formulation {
            CbfFormulation::Lookahead | CbfFormulation::Heading => self.escape(target),
            CbfFormulation::Paper => self.solve_paper(target),
            CbfFormulation::Centre => {
                // Hard and soft rows together; when they cannot both be met, the hard
                // rows alone (the soft steering row is dropped, the guarantee kept).
                let (u, path, infeasible) = solve(
                    target,
                    &self.both,
                    self.cfg.weights,
                    &self.limits,
                    self.fast_path,
                    Some(&self.exact_both),
                    self.qp_both.as_mut(),
                    &mut self.solver_error,
                );
                if infeasible {
                    self.solve_rows(target)
                } else {
                    (u, path, infeasible)
                }
            }
        };
        // Belt and braces: whatever happened above, never emit a non-finite command.
        let (u, path, infeasible) = if u.is_finite() && u.within(&self.limits) {
            (u, path, infeasible)
        } else {
            (Command::ZERO, FilterPath::Fallback, true)
        };
        out.u = u;
        out.path = path;
        out.infeasible = infeasible;
        out.solver_error = self.solver_error;
        out.active = differs(u, u_nom);
        out
    }

    /// The barrier value of every obstacle into `h`, and the formulation's rows into
    /// `self.rows` / `self.both` / `self.paper`, every radius grown by `margin +
    /// sensor_margin_m`; `false` when any is not finite.
    fn build_rows(
        &mut self,
        pose: &Pose,
        sensor_margin_m: f64,
        reference_xy: Option<[f64; 2]>,
        h: &mut [f64; MAX_OBSTACLES],
    ) -> bool {
        let mut finite = true;
        self.paper.clear();
        let err_m = match reference_xy {
            Some([xd, yd]) if self.robust.error_coupling => {
                let e = asmc_cbf::BodyError::between(xd, yd, 0.0, pose);
                [e.ex_m, e.ey_m]
            }
            _ => [0.0; 2],
        };
        let d = barrier::Disturbance {
            bound: self.robust.bound,
            err_m,
        };
        let (alpha, l) = (self.cfg.alpha, self.cfg.lookahead_m);
        let margin = self.cfg.margin_m + sensor_margin_m;
        let n = self.obstacles.len();
        let (sn, cs) = pose.theta_rad.sin_cos();
        for (i, o) in self.obstacles.iter().enumerate() {
            if self.cfg.escape {
                // only the escape reads where the obstacle lies
                let w = [o.center_x_m - pose.x_m, o.center_y_m - pose.y_m];
                let dist = w[0].hypot(w[1]).max(1e-9);
                let cross = (cs * w[1] - sn * w[0]) / dist;
                let side = if cross.abs() < 1e-9 {
                    0.0
                } else {
                    cross.signum()
                };
                self.bearing[i] = [(cs * w[0] + sn * w[1]) / dist, side];
            }
            if self.cfg.formulation == CbfFormulation::Paper {
                let b = barrier::paper(pose, o, alpha);
                finite &= b.h.is_finite() && b.dpar_m.is_finite();
                h[i] = b.h;
                self.paper.push(b);
                continue;
            }
            if self.cfg.formulation == CbfFormulation::Heading {
                let (hh, row) = barrier::heading_robust(pose, o, alpha, l, margin, &d);
                finite &= hh.is_finite() && row.is_finite();
                h[i] = hh;
                self.rows[i] = row.normalized();
                continue;
            }
            let distance = self.cfg.distance_barrier;
            let (hl, look, kappa) =
                barrier::lookahead_robust(pose, o, alpha, l, margin, &d, distance);
            finite &= hl.is_finite() && look.is_finite() && kappa.is_finite();
            if self.cfg.formulation == CbfFormulation::Lookahead {
                h[i] = hl;
                self.rows[i] = look.normalized();
                if self.cfg.relax_squeezes {
                    // only the squeeze test reads kappa and the distance form
                    self.kappa[i] = Row {
                        a: look.a,
                        b: kappa,
                    }
                    .normalized()
                    .b;
                    let r = o.radius_m + margin + l;
                    let dist = (hl + r * r).max(0.0).sqrt();
                    // the distance form's kappa is the squared form's over 2 |p - c|
                    let kd = if distance {
                        kappa
                    } else {
                        kappa / (2.0 * dist).max(1e-9)
                    };
                    self.dist[i] = [dist - r, kd];
                }
            } else {
                // Centre: the hard centre row, the look-ahead row as the soft one.
                let (hc, row) = barrier::centre(pose, o, alpha, margin, &d, distance);
                finite &= hc.is_finite() && row.is_finite();
                h[i] = hc;
                self.rows[i] = row.normalized();
                self.both[i] = self.rows[i];
                self.both[n + i] = look.normalized();
            }
        }
        self.mark_squeezes(pose, margin);
        finite
    }

    /// **Squeeze relaxation** (look-ahead formulation, `cbf.relax_squeezes`). Two
    /// obstacles `i`, `j` whose inflated discs leave a passage for the untightened rows,
    /// `g = (|c_i - c_j| - R_i - R_j) / 2 - (margin + l)` above 0, but not for the
    /// tightened ones, `2 alpha g < kappa_i + kappa_j` (at the passage's middle both rows
    /// would ask the robot to move away from both obstacles at once), stop the robot in
    /// front of a gap it fits through: a deadlock, not a block. When the look-ahead
    /// point is near both (each barrier below `2 kappa / alpha`) and between them (its
    /// projection onto the segment of the centres falls inside it), both rows are
    /// marked and `relaxed` gets this step's rows with their tightening dropped, which
    /// [`Self::solve_rows`] tries first. The guarantee that
    /// remains is input-to-state safety (`asmc_cbf::layer`, "Squeezes"): `hdot >= -alpha
    /// h - kappa`, so `h` stays above `-kappa / alpha` for every disturbance in the box,
    /// a few millimetres inside the margin and never inside an obstacle while `kappa /
    /// alpha < margin`.
    fn mark_squeezes(&mut self, pose: &Pose, margin: f64) {
        self.squeezed.fill(false);
        self.squeeze = false;
        if !self.cfg.relax_squeezes || self.cfg.formulation != CbfFormulation::Lookahead {
            return;
        }
        let (alpha, l) = (self.cfg.alpha, self.cfg.lookahead_m);
        self.near.clear();
        for (i, [d, kd]) in self.dist.iter().enumerate() {
            if *kd > 0.0 && *d < 2.0 * kd / alpha {
                self.near.push(i);
            }
        }
        let (sn, cs) = pose.theta_rad.sin_cos();
        let p = [pose.x_m + l * cs, pose.y_m + l * sn];
        for (k, &i) in self.near.iter().enumerate() {
            for &j in &self.near[k + 1..] {
                let (a, b) = (&self.obstacles[i], &self.obstacles[j]);
                let ab = [b.center_x_m - a.center_x_m, b.center_y_m - a.center_y_m];
                let len2 = ab[0] * ab[0] + ab[1] * ab[1];
                let g = 0.5 * (len2.sqrt() - a.radius_m - b.radius_m) - (margin + l);
                let (ki, kj) = (self.dist[i][1], self.dist[j][1]);
                if !(g > 0.0 && 2.0 * alpha * g < ki + kj) {
                    continue;
                }
                let t = ((p[0] - a.center_x_m) * ab[0] + (p[1] - a.center_y_m) * ab[1])
                    / len2.max(1e-18);
                if t > 0.0 && t < 1.0 {
                    self.squeezed[i] = true;
                    self.squeezed[j] = true;
                    self.squeeze = true;
                }
            }
        }
        if self.squeeze {
            for (((out, r), k), sq) in self
                .relaxed
                .iter_mut()
                .zip(&self.rows)
                .zip(&self.kappa)
                .zip(&self.squeezed)
            {
                *out = Row {
                    a: r.a,
                    b: if *sq { r.b - k } else { r.b },
                };
            }
        }
    }

    /// `u_nom` as it enters the cost: NaN -> 0, clamped to `NOMINAL_CLAMP` x limits.
    fn nominal_target(&self, u: Command) -> Command {
        let c = |x: f64, m: f64| {
            if x.is_nan() {
                0.0
            } else {
                x.clamp(-NOMINAL_CLAMP * m, NOMINAL_CLAMP * m)
            }
        };
        let (v, w) = (
            c(u.v_mps, self.limits.v_max_mps),
            c(u.w_radps, self.limits.w_max_radps),
        );
        if self.cfg.keep_curvature {
            // One factor for both: the largest k <= 1 with |k v| <= v_max, |k w| <= w_max.
            let k = (self.limits.v_max_mps / v.abs())
                .min(self.limits.w_max_radps / w.abs())
                .min(1.0);
            return Command::new(v * k, w * k);
        }
        Command::new(v, w)
    }

    /// Steps 1-4 of the module docs for the rows in `self.rows`; first with the
    /// tightening of a squeeze's rows dropped ([`Self::mark_squeezes`]), when there is
    /// one and those rows can be met in the box. When the rows
    /// cannot be met inside the box (slack used), the problem is solved again with the
    /// target `u = 0`: the least-violating command closest to a stop, not to the
    /// nominal command (blocked means stopped; a nominal command that asks for full
    /// speed into the obstacle must not pull the slack solution along).
    fn solve_rows(&mut self, target: Command) -> (Command, FilterPath, bool) {
        if self.squeeze {
            let relaxed = self.solve_own(target, true);
            if !relaxed.2 {
                return relaxed;
            }
        }
        let first = self.solve_own(target, false);
        if !first.2 || self.cfg.formulation == CbfFormulation::Paper {
            return first;
        }
        let (u, path, _) = self.solve_own(Command::ZERO, false);
        (u, path, true)
    }

    /// [`solve`] for `self.rows`, or `self.relaxed` when `relaxed`, with this filter's
    /// solvers.
    fn solve_own(&mut self, target: Command, relaxed: bool) -> (Command, FilterPath, bool) {
        let rows = if relaxed { &self.relaxed } else { &self.rows };
        solve(
            target,
            rows,
            self.cfg.weights,
            &self.limits,
            self.fast_path,
            Some(&self.exact),
            self.qp.as_mut(),
            &mut self.solver_error,
        )
    }

    /// **Escape** (`cbf.escape`): [`Self::solve_rows`], with the deadlock in front of
    /// an obstacle broken. A one-step filter whose nominal command heads straight at an
    /// obstacle brakes: turning barely changes the row's value head-on, so stopping is
    /// the smallest change, and the stop is a stable equilibrium of controller and
    /// filter (Reis et al., "CBF-based QPs introduce undesirable asymptotically stable
    /// equilibria", 2021). So when the feasible solution keeps less than half of the
    /// forward speed the nominal asks for, and the binding obstacle (the violated row
    /// with the largest right-hand side, i.e. the smallest `h`) lies ahead, the
    /// problem is solved again with the target turn rate `w = side w_max`: a full
    /// turn away from that obstacle, to the side it
    /// chose first for as long as its row stays violated by the nominal command (no
    /// dithering between sides). A robot nosed into the V between two circles is
    /// *wedged*: the look-ahead point's swing would cut into one row or the other, so
    /// the turn re-solve stops it again (`|v| < 0.05`, `|w| < w_max / 4`). Then the
    /// target is [`WEDGE_BACK_MPS`] backwards at the same full turn, kept when it
    /// turns more (suite seed 17, case 062: it stood 3.6 s in such a V; lab's
    /// `tests/suite.rs`). Backing is the mirror image (`cbf.escape_backing`): a
    /// nominal that backs at more than 0.1 m/s, held to less than half of that by an
    /// obstacle behind, gets the full turn that swings the rear away from it (and,
    /// wedged, pulls forward at [`WEDGE_BACK_MPS`] while turning). A tracking law
    /// whose reference lies straight behind the robot backs it at full speed, and its
    /// heading error sits at its wrap (`+-pi`), so its turn rate changes sign from
    /// period to period and the held robot stands; the turn takes it off the wrap, and
    /// the law turns it round (suite seed 55, case 656). The backing turn is asked at
    /// the speed the first solve allowed, not at the nominal's (which, far beyond the
    /// box, would buy its speed back with the turn rate), for the first
    /// [`BACKING_TURN_PERIODS`] periods that row binds. Only the target changes: the
    /// rows, and so the guarantee, are the same, and a re-solve that cannot meet them
    /// is discarded.
    fn escape(&mut self, target: Command) -> (Command, FilterPath, bool) {
        let u0 = target.saturate(&self.limits);
        for ((side, periods), r) in self
            .escape_side
            .iter_mut()
            .zip(self.escape_periods.iter_mut())
            .zip(&self.rows)
        {
            if r.residual(u0) >= 0.0 {
                *side = 0.0;
                *periods = 0;
            }
        }
        let first = self.solve_rows(target);
        // the way the nominal drives: +1 forwards, -1 backwards
        let dir = u0.v_mps.signum();
        let v_goal = u0.v_mps.abs();
        if !self.cfg.escape
            || (dir < 0.0 && !self.cfg.escape_backing)
            || first.2
            || v_goal <= 0.1
            || dir * first.0.v_mps > 0.5 * v_goal
        {
            return first;
        }
        // the most demanding row ahead (behind, backing), `b = -alpha h + kappa`
        // (normalised): smallest `h`
        let binding = (0..self.rows.len())
            .filter(|&i| self.rows[i].residual(u0) < 0.0 && dir * self.bearing[i][0] > 0.0)
            .max_by(|&i, &j| self.rows[i].b.total_cmp(&self.rows[j].b));
        let Some(i) = binding else { return first };
        if self.escape_side[i] == 0.0 {
            // the front turns away from an obstacle ahead, the rear from one behind
            let away = -dir * self.bearing[i][1];
            self.escape_side[i] = if away == 0.0 { 1.0 } else { away };
        }
        // Backing, the turn keeps the speed the rows allowed (`first`'s), not the
        // nominal's: a tracking law whose reference lies far behind asks for many times
        // the box (it is clamped to `NOMINAL_CLAMP` times it only), and in the cost `W`,
        // whose cheap component is the turn rate, the projection of that speed onto
        // the binding row buys back a sliver of it with the turn rate and undoes the
        // turn (held-out seed 3, `h0031`: a target turn of +2 rad/s came out -0.19,
        // and the robot crept backwards along the circle for 7 s). For
        // `BACKING_TURN_PERIODS` only: held at a wall, the full turn swings the robot
        // along it from circle to circle for good, where a blocked robot must settle
        // (lab's `tests/layer.rs`). Forwards the nominal's speed stays in the target:
        // what it buys back there carries a robot through a narrow gap (README,
        // "Safety layer", item 3).
        let v_turn = if dir < 0.0 && self.escape_periods[i] < BACKING_TURN_PERIODS {
            self.escape_periods[i] += 1;
            first.0.v_mps
        } else {
            target.v_mps
        };
        let turn = Command::new(v_turn, self.escape_side[i] * self.limits.w_max_radps);
        let second = self.solve_rows(turn);
        if second.2 {
            return first;
        }
        // wedged (a pocket whose rows forbid the turn as well): back off (or, backing,
        // pull forward) while turning
        let w_max = self.limits.w_max_radps;
        if second.0.v_mps.abs() < 0.05 && second.0.w_radps.abs() < 0.25 * w_max {
            let back = Command::new(-dir * WEDGE_BACK_MPS, self.escape_side[i] * w_max);
            let third = self.solve_rows(back);
            if !third.2 && third.0.w_radps.abs() > second.0.w_radps.abs() {
                return third;
            }
        }
        second
    }

    /// The paper's eq. 77 condition, solved locally (module docs).
    fn solve_paper(&mut self, target: Command) -> (Command, FilterPath, bool) {
        let lim = self.limits;
        let mut u = target.saturate(&lim);
        let met = |p: &[PaperBarrier], u: Command| {
            p.iter().all(|b| {
                let g = b.g(u);
                let scale = b.grad(u)[0].hypot(b.grad(u)[1]).max(1.0);
                g >= -VIOLATION_TOL * scale
            })
        };
        if met(&self.paper, u) {
            return (u, FilterPath::Unconstrained, false);
        }
        let mut path = FilterPath::ClosedForm;
        for _ in 0..PAPER_ITERATIONS {
            for (row, b) in self.rows.iter_mut().zip(&self.paper) {
                *row = b.linearized(u).normalized();
            }
            let (next, p, _) = self.solve_rows(target);
            match p {
                FilterPath::Fallback => break,
                FilterPath::Qp => path = FilterPath::Qp,
                _ => {}
            }
            let step = (next.v_mps - u.v_mps)
                .abs()
                .max((next.w_radps - u.w_radps).abs());
            u = next;
            if step < 1e-9 {
                break;
            }
        }
        if met(&self.paper, u) {
            return (u, path, false);
        }
        if self.paper.iter().all(|b| b.h > 0.0) {
            (Command::ZERO, FilterPath::Fallback, true)
        } else {
            (u, path, true)
        }
    }
}

/// Steps 1-4 of the module docs for `rows` with the exact solver `exact` (built for
/// `rows.len()` rows) and clarabel `qp`; a clarabel error is kept in `solver_error`.
#[allow(clippy::too_many_arguments)]
fn solve(
    target: Command,
    rows: &[Row],
    weights: [f64; 2],
    lim: &InputLimits,
    fast_path: bool,
    exact: Option<&ExactQp>,
    qp: Option<&mut CbfQp>,
    solver_error: &mut Option<QpError>,
) -> (Command, FilterPath, bool) {
    let u0 = target.saturate(lim);
    if rows.iter().all(|r| r.residual(u0) >= 0.0) {
        return (u0, FilterPath::Unconstrained, false);
    }
    if fast_path {
        if let Some(u) = closed_form(target, rows, weights, lim) {
            return (u, FilterPath::ClosedForm, false);
        }
        // Exact where the slack problem equals the hard one; else clarabel.
        if let Some(Exact::Optimal(u)) = exact.map(|e| e.solve(target, rows)) {
            return (u, FilterPath::Qp, false);
        }
    }
    let Some(qp) = qp else {
        // Unreachable with rows present (the solver exists iff n > 0); brake anyway.
        return (Command::ZERO, FilterPath::Fallback, true);
    };
    match qp.solve(target, rows) {
        Ok(sol) => (sol.u, FilterPath::Qp, sol.max_violation > VIOLATION_TOL),
        Err(e) => {
            *solver_error = Some(e);
            (Command::ZERO, FilterPath::Fallback, true)
        }
    }
}

/// Step 2 of the module docs: the W-metric projection of `target` onto one violated
/// row that lands in the box and meets every other row, if there is one. `rows` should
/// be normalised. `None` when no single row does it (then the QP decides).
pub fn closed_form(
    target: Command,
    rows: &[Row],
    weights: [f64; 2],
    limits: &InputLimits,
) -> Option<Command> {
    let u0 = target.saturate(limits);
    for (i, r) in rows.iter().enumerate() {
        if r.residual(target) >= 0.0 && r.residual(u0) >= 0.0 {
            continue; // not violated: projecting onto it cannot help
        }
        let x = barrier::project(target, r, weights);
        if !(x.is_finite() && x.within(limits)) {
            continue;
        }
        let others_met = rows
            .iter()
            .enumerate()
            .all(|(j, rj)| j == i || rj.residual(x) >= -1e-12);
        if others_met {
            return Some(x);
        }
    }
    None
}

fn differs(u: Command, u_nom: Command) -> bool {
    !((u.v_mps - u_nom.v_mps).abs() <= 1e-9 && (u.w_radps - u_nom.w_radps).abs() <= 1e-9)
}
