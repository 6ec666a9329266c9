//! The simulated robot: a unicycle (paper eq. 1) driven by zero-order-held commands,
//! pushed by the disturbances of eq. 83 (in the body frame, or, with
//! `plant.disturbance.frame = "error"`, so that the error dynamics of eq. 13-15 hold
//! exactly: [`disturbed_rates`]), integrated with RK4 substeps, and observed through a seeded noisy sensor
//! with a measurement delay.
//!
//! One [`Plant`] is one run. The executor calls, once per control period `k`:
//!
//! ```
//! # let s = asmc_cbf::Scenario::from_toml_str(
//! #     "[run]\nname = \"doc\"\nduration_s = 1.0\n[reference]\nkind = \"paper_ellipse\"\n",
//! #     "doc",
//! # ).unwrap();
//! let mut plant = plant_proc::Plant::new(&s);
//! for _ in 0..s.steps() {
//!     let y = plant.measure();                      // pose the controller sees at t_k
//!     let u = asmc_cbf::Command::new(1.5, 1.0);      // (the controller + filter go here)
//!     let applied = plant.advance(u);               // t_k -> t_k+1, returns u saturated
//!     assert!(applied.within(&s.limits()) && y.is_finite());
//! }
//! assert_eq!(plant.tick(), s.steps() as u64);
//! ```
//!
//! Everything is a pure function of the scenario (including its seed) and the command
//! sequence: no clocks, threads or hash maps, so the lab executor and the live
//! multi-process runtime produce the same trajectory bit for bit.

pub mod disturbance;
pub mod noise;

pub use disturbance::{disturbance, SWITCH_TIMES_S};
pub use noise::SensorNoise;

use asmc_cbf::config::{DisturbanceConfig, DisturbanceFrame};
use asmc_cbf::geometry::{BodyError, Command, InputLimits, Obstacle, Pose};
use asmc_cbf::reference::Reference;
use asmc_cbf::Scenario;

/// Stream of the ChaCha generator used for sensor noise, so that other consumers of
/// `run.seed` (e.g. a PSO) draw from independent streams.
pub const SENSOR_NOISE_STREAM: u64 = 1;

/// The simulated unicycle with its disturbances, sensor and clearance bookkeeping.
#[derive(Debug, Clone)]
pub struct Plant {
    /// Control period, s.
    dt_s: f64,
    /// RK4 substeps per period.
    substeps: u32,
    /// Current tick `k`; the state is the true state at `t_k = k * dt`.
    k: u64,
    /// True state `[X_m, Y_m, theta_rad]` at `t_k` (theta not wrapped).
    state: [f64; 3],
    reference: Reference,
    obstacles: Vec<Obstacle>,
    limits: InputLimits,
    disturbance: DisturbanceConfig,
    /// Measurement delay, s, in `[0, dt)`.
    delay_s: f64,
    /// True pose at `t_k - delay` (recorded while integrating across that instant).
    delayed: Pose,
    noise: SensorNoise,
    /// The measurement of tick `k`, once drawn: repeated calls return it unchanged.
    measured: Option<(u64, Pose)>,
    step_clearance_m: Vec<f64>,
    min_clearance_m: Vec<f64>,
    last_applied: Command,
    /// Reference position at the end of the last RK4 step: the next step's start.
    ref_cache: Option<(f64, [f64; 2])>,
}

impl Plant {
    /// A plant at tick 0 in `s.initial`, using `s.plant`, `s.reference`,
    /// `s.obstacles`, `s.seed`, `s.dt_s` and `s.limits`. The scenario is validated, so
    /// this cannot fail.
    pub fn new(s: &Scenario) -> Plant {
        let p = &s.plant();
        let initial = s.initial();
        let clear: Vec<f64> = s
            .obstacles()
            .iter()
            .map(|o| o.clearance_m(initial.x_m, initial.y_m))
            .collect();
        Plant {
            dt_s: s.dt_s(),
            substeps: p.substeps.max(1),
            k: 0,
            state: [initial.x_m, initial.y_m, initial.theta_rad],
            reference: s.reference().clone(),
            obstacles: s.obstacles().to_vec(),
            limits: s.limits(),
            disturbance: p.disturbance.clone(),
            delay_s: p.measurement_delay_s,
            // Before t = 0 the robot rests at its initial pose, so the delayed pose of
            // tick 0 is the initial pose.
            delayed: initial,
            noise: SensorNoise::new(&p.noise, s.seed(), SENSOR_NOISE_STREAM),
            measured: None,
            step_clearance_m: clear.clone(),
            min_clearance_m: clear,
            last_applied: Command::ZERO,
            ref_cache: None,
        }
    }

    /// Time of the current tick, `k * dt`, s.
    pub fn time_s(&self) -> f64 {
        self.k as f64 * self.dt_s
    }

    /// The current tick `k` (number of completed [`Plant::advance`] calls).
    pub fn tick(&self) -> u64 {
        self.k
    }

    /// Control period, s.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }

    /// True pose at the current tick (heading not wrapped).
    pub fn true_pose(&self) -> Pose {
        Pose::new(self.state[0], self.state[1], self.state[2])
    }

    /// Body-frame errors (eq. 7-8) of the *true* pose against the reference at the
    /// current tick: what the metrics should score.
    pub fn true_error(&self) -> BodyError {
        let r = self.reference.sample(self.time_s());
        BodyError::between(r.x_m, r.y_m, r.theta_rad, &self.true_pose())
    }

    /// The disturbance `[dx, dy, dth]` this plant applies at `t_s` (eq. 83, times
    /// `scale`; zeros when disabled). Units: m/s, m/s, rad/s.
    pub fn disturbance_at(&self, t_s: f64) -> [f64; 3] {
        if self.disturbance.enabled {
            disturbance(t_s, self.disturbance.scale)
        } else {
            [0.0; 3]
        }
    }

    /// The measured pose for the current tick: the true pose at `t_k - delay`, plus
    /// seeded white Gaussian noise (when enabled). The noise is drawn once per tick;
    /// calling this again in the same tick returns the same measurement, so the
    /// noise sequence depends only on the seed and the number of ticks measured.
    /// For tick 0 with a delay, the robot is taken to rest at its initial pose
    /// before `t = 0`.
    pub fn measure(&mut self) -> Pose {
        if let Some((k, y)) = self.measured {
            if k == self.k {
                return y;
            }
        }
        let y = self.noise.corrupt(self.delayed);
        self.measured = Some((self.k, y));
        y
    }

    /// Saturate `u` to the input box (NaN -> 0), hold it over one control period and
    /// integrate with `substeps` RK4 steps, from `t_k` to `t_{k+1}`. Substeps are split
    /// at `t_{k+1} - delay` (to record the delayed measurement exactly) and at the
    /// switching times of eq. 83 (so no RK4 step straddles a jump of the disturbance).
    /// Returns the applied (saturated) command.
    pub fn advance(&mut self, u: Command) -> Command {
        let u = u.saturate(&self.limits);
        let t0 = self.time_s();
        let t1 = (self.k + 1) as f64 * self.dt_s;
        let n = self.substeps;
        let h = self.dt_s / n as f64;
        let t_meas = t1 - self.delay_s;
        let delayed_inside = self.delay_s > 0.0;

        let start = self.true_pose();
        for (i, o) in self.obstacles.iter().enumerate() {
            self.step_clearance_m[i] = o.clearance_m(start.x_m, start.y_m);
        }

        let mut t = t0;
        for j in 1..=n {
            let t_node = if j == n { t1 } else { t0 + j as f64 * h };
            // Cut points inside (t, t_node): at most the measurement instant and the
            // few switching times; kept sorted, then the node itself.
            let mut cuts = [f64::INFINITY; 1 + SWITCH_TIMES_S.len()];
            let mut nc = 0;
            if delayed_inside && t_meas > t && t_meas < t_node {
                cuts[nc] = t_meas;
                nc += 1;
            }
            if self.disturbance.enabled {
                for &ts in SWITCH_TIMES_S.iter() {
                    if ts > t && ts < t_node && ts != t_meas {
                        cuts[nc] = ts;
                        nc += 1;
                    }
                }
            }
            cuts[..nc].sort_by(f64::total_cmp);
            for &b in cuts[..nc].iter().chain(std::iter::once(&t_node)) {
                self.rk4(t, b, u);
                t = b;
                self.note_clearance();
                if delayed_inside && b == t_meas {
                    self.delayed = self.true_pose();
                }
            }
        }
        self.k += 1;
        if !delayed_inside {
            self.delayed = self.true_pose();
        }
        self.last_applied = u;
        u
    }

    /// Per obstacle, the smallest robot-centre-to-edge clearance over the substep
    /// points of the last [`Plant::advance`], including its start point, m (negative
    /// inside). Before the first advance: the clearance of the initial pose.
    pub fn step_clearance_m(&self) -> &[f64] {
        &self.step_clearance_m
    }

    /// Per obstacle, the running minimum clearance since the start (initial pose
    /// included), m.
    pub fn min_clearance_m(&self) -> &[f64] {
        &self.min_clearance_m
    }

    /// The command applied by the last advance (zero before the first).
    pub fn last_applied(&self) -> Command {
        self.last_applied
    }

    fn note_clearance(&mut self) {
        let (x, y) = (self.state[0], self.state[1]);
        for (i, o) in self.obstacles.iter().enumerate() {
            let c = o.clearance_m(x, y);
            self.step_clearance_m[i] = self.step_clearance_m[i].min(c);
            self.min_clearance_m[i] = self.min_clearance_m[i].min(c);
        }
    }

    /// One classical RK4 step of the disturbed unicycle from `a` to `b` under `u`.
    ///
    /// The time-dependent inputs (disturbance, and the reference position when the
    /// yaw-rate disturbance couples to the errors) are evaluated once per distinct
    /// stage time `a`, `a + h/2`, `b`; the reference at `a` is the previous step's `b`.
    fn rk4(&mut self, a: f64, b: f64, u: Command) {
        let h = b - a;
        if h.is_nan() || h <= 0.0 {
            return;
        }
        let m = a + 0.5 * h;
        // The disturbance piece active on the open interval (a, b): the midpoint
        // decides, so a step ending exactly on a switching time uses the left piece.
        let (da, dm, db) = if self.disturbance.enabled {
            let sc = self.disturbance.scale;
            (
                disturbance::disturbance_piece(a, m, sc),
                disturbance::disturbance_piece(m, m, sc),
                disturbance::disturbance_piece(b, m, sc),
            )
        } else {
            ([0.0; 3], [0.0; 3], [0.0; 3])
        };
        // dth is constant on a piece: the errors are needed on the whole step or not
        // at all (see `disturbed_rates`); only the paper's error frame couples them.
        let couple = dm[2] != 0.0 && self.disturbance.frame == DisturbanceFrame::Error;
        let (ra, rm, rb) = if couple {
            let ra = match self.ref_cache {
                Some((t, r)) if t == a => r,
                _ => self.ref_position(a),
            };
            let rb = self.ref_position(b);
            self.ref_cache = Some((b, rb));
            (ra, self.ref_position(m), rb)
        } else {
            ([0.0; 2], [0.0; 2], [0.0; 2])
        };
        let x0 = self.state;
        let k1 = deriv(&x0, u, da, ra, couple);
        let x1 = axpy(&x0, 0.5 * h, &k1);
        let k2 = deriv(&x1, u, dm, rm, couple);
        let x2 = axpy(&x0, 0.5 * h, &k2);
        let k3 = deriv(&x2, u, dm, rm, couple);
        let x3 = axpy(&x0, h, &k3);
        let k4 = deriv(&x3, u, db, rb, couple);
        for i in 0..3 {
            self.state[i] = x0[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }

    /// Reference position `(Xd, Yd)` at `t_s`, m.
    fn ref_position(&self, t_s: f64) -> [f64; 2] {
        self.reference.position(t_s)
    }
}

/// World-frame derivative `[X', Y', th']` of the disturbed unicycle in state `x`
/// under `u`, disturbance `d` and reference position `r` (read only when `couple`:
/// the paper's error frame with `dth != 0`). One `sin_cos` serves both the body-frame
/// errors (eq. 7-8) and the rotation back to the world frame.
#[inline]
fn deriv(x: &[f64; 3], u: Command, d: [f64; 3], r: [f64; 2], couple: bool) -> [f64; 3] {
    let (s, c) = x[2].sin_cos();
    let e = if couple {
        let (dx, dy) = (r[0] - x[0], r[1] - x[1]);
        BodyError {
            ex_m: dx * c + dy * s,  // eq. 7
            ey_m: -dx * s + dy * c, // eq. 8
            eth_rad: 0.0,           // not used by the mapping
        }
    } else {
        BodyError::default()
    };
    let [p, q, w] = disturbed_rates(u, d, &e);
    [p * c - q * s, p * s + q * c, w]
}

/// Body-frame rates `[p, q, r]` of the disturbed robot: forward speed `p`, lateral
/// (slip) speed `q`, yaw rate `r`, given the command `u = [v, w]`, the disturbance
/// `d = [dx, dy, dth]` and the body-frame errors `(ex, ey)` of the true pose against
/// the reference at the same instant.
///
/// **Derivation.** Let the robot move with `X' = p cos th - q sin th`,
/// `Y' = p sin th + q cos th`, `th' = r`. Differentiating eq. 7-8 with eq. 4 gives
///
/// ```text
/// ex'  = vd cos eth - p + r ey
/// ey'  = vd sin eth - q - r ex
/// eth' = wd - r
/// ```
///
/// Matching these with eq. 13-15 (`ex' = vd cos eth - v + w ey + dx`,
/// `ey' = vd sin eth - w ex + dy`, `eth' = wd - w + dth`) term by term:
///
/// ```text
/// r = w - dth                 (yaw-rate disturbance)
/// p = v - dx - dth ey         (longitudinal push, plus the frame-rotation term)
/// q = dth ex - dy             (lateral slip, plus the frame-rotation term)
/// ```
///
/// With `d = 0` this is eq. 1 (`p = v`, `q = 0`, `r = w`). The `dth ey`, `dth ex`
/// terms make eq. 13-14 hold exactly even though the body frame rotates at `w - dth`
/// rather than `w`; `tests/error_dynamics.rs` checks all three by finite differences.
///
/// Those two terms are the frame rotation written as a *push*: together they swing the
/// robot about the reference point at `dth |e|`, which no physical disturbance does
/// (0.7 m/s sideways for a robot held 10 m behind its reference). So this mapping is
/// used only for `plant.disturbance.frame = "error"` (`configs/paper/`); the default
/// `"body"` frame passes `e = 0`, leaving the physical part: a push `dx` back along
/// the heading, a slip `dy` sideways and a yaw-rate disturbance `dth`, all bounded by
/// eq. 83's box whatever the tracking error.
pub fn disturbed_rates(u: Command, d: [f64; 3], e: &BodyError) -> [f64; 3] {
    let [dx, dy, dth] = d;
    [
        u.v_mps - dx - dth * e.ey_m,
        dth * e.ex_m - dy,
        u.w_radps - dth,
    ]
}

fn axpy(x: &[f64; 3], a: f64, k: &[f64; 3]) -> [f64; 3] {
    [x[0] + a * k[0], x[1] + a * k[1], x[2] + a * k[2]]
}

/// The executors' view of the plant (the live plant loop drives it through this).
impl asmc_cbf::stage::PlantModel for Plant {
    fn measure(&mut self) -> Pose {
        Plant::measure(self)
    }
    fn true_pose(&self) -> Pose {
        Plant::true_pose(self)
    }
    fn advance(&mut self, u: Command) -> Command {
        Plant::advance(self, u)
    }
    fn step_clearance_m(&self) -> &[f64] {
        Plant::step_clearance_m(self)
    }
}
