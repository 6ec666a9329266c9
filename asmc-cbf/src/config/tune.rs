//! `[tune]`: the PSO tuner's settings (`lab tune`) and its search box.

use super::cbf::{ALPHA, LOOKAHEAD_M, SHAPING_WIDTH_M, WEIGHT};
use super::check::{Checker, Range};
use super::controller::{C, GAMMA, LAMBDA};
use super::run::default_seed;
use super::show;
use serde::{Deserialize, Serialize};

/// `tune.particles`, swarm size.
pub const PARTICLES: Range = Range::closed(1.0, 10_000.0);
/// `tune.iterations`.
pub const ITERATIONS: Range = Range::closed(1.0, 100_000.0);
/// `tune.q` and `tune.b`, each.
pub const WEIGHT_Q_B: Range = Range::closed(0.0, 1e6);
/// `tune.safety_margin_m`, m.
pub const SAFETY_MARGIN_M: Range = Range::closed(0.0, 10.0);
/// `tune.penalty_weight` and `tune.collision_penalty`.
pub const PENALTY: Range = Range::closed(0.0, 1e12);

/// `[tune]`: particle swarm optimisation of the ASMC parameters jointly with the CBF
/// parameters (`lab tune`), over the paper's cost eq. 63 plus a safety penalty:
///
/// `J = sum_k (q1 ex^2 + q2 ey^2 + q3 eth^2 + b1 v^2 + b2 w^2) dt`
/// `  + penalty_weight * sum_k max(0, safety_margin_m - clearance_k) dt`
/// `  + collision_penalty` (once, if the robot centre entered an obstacle),
///
/// with the body-frame errors of the true pose (eq. 7-8) and the applied command.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TuneConfig {
    /// Swarm size. Paper: not given; default 30. Range [`PARTICLES`]; 0 is refused.
    #[serde(default = "d_particles")]
    pub particles: usize,
    /// PSO iterations. Paper: 50. Range [`ITERATIONS`].
    #[serde(default = "d_iterations")]
    pub iterations: u64,
    /// Seed of the swarm's random numbers; the same seed repeats the run exactly.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Error weights `[q1, q2, q3]` of eq. 63. Paper: 5, 5, 5. Range [`WEIGHT_Q_B`].
    #[serde(default = "d_tune_q")]
    pub q: [f64; 3],
    /// Input weights `[b1, b2]` of eq. 63. Paper: 2, 10. Range [`WEIGHT_Q_B`].
    #[serde(default = "d_tune_b")]
    pub b: [f64; 2],
    /// Clearance below which the penalty applies, m. Default 0.05 (the default
    /// `cbf.margin_m`). Range [`SAFETY_MARGIN_M`].
    #[serde(default = "d_safety_margin")]
    pub safety_margin_m: f64,
    /// Weight of the margin violation, per m s. Default 1e4. Range [`PENALTY`].
    #[serde(default = "d_penalty")]
    pub penalty_weight: f64,
    /// Added once when the run collides. Default 1e6. Range [`PENALTY`].
    #[serde(default = "d_collision_penalty")]
    pub collision_penalty: f64,
    #[serde(default)]
    pub bounds: TuneBounds,
}

fn d_safety_margin() -> f64 {
    0.05
}
fn d_particles() -> usize {
    30
}
fn d_iterations() -> u64 {
    50
}
fn d_tune_q() -> [f64; 3] {
    [5.0, 5.0, 5.0]
}
fn d_tune_b() -> [f64; 2] {
    [2.0, 10.0]
}
fn d_penalty() -> f64 {
    1e4
}
fn d_collision_penalty() -> f64 {
    1e6
}

impl Default for TuneConfig {
    fn default() -> Self {
        Self {
            particles: d_particles(),
            iterations: d_iterations(),
            seed: default_seed(),
            q: d_tune_q(),
            b: d_tune_b(),
            safety_margin_m: d_safety_margin(),
            penalty_weight: d_penalty(),
            collision_penalty: d_collision_penalty(),
            bounds: TuneBounds::default(),
        }
    }
}

/// `[tune.bounds]`: the search box, `[lower, upper]` per parameter (lower <= upper;
/// lower = upper fixes a parameter). The filter weights enter as the ratio
/// `weight_ratio = W_v / W_w` (the tuned config gets `weights = [ratio, 1]`): the QP's
/// optimum is unchanged when `W` is scaled, so only the ratio is a real parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TuneBounds {
    /// lambda1, 1/s. Default [0.05, 5].
    #[serde(default = "d_b_lambda")]
    pub lambda1: [f64; 2],
    /// lambda2, 1/s. Default [0.05, 5].
    #[serde(default = "d_b_lambda")]
    pub lambda2: [f64; 2],
    /// c, m/rad. Default [0.2, 5]; the lower bound must exceed `controller.asmc.c_ex_min`.
    #[serde(default = "d_b_c")]
    pub c: [f64; 2],
    /// gamma1. Default [0, 5].
    #[serde(default = "d_b_gamma")]
    pub gamma1: [f64; 2],
    /// gamma2. Default [0, 5].
    #[serde(default = "d_b_gamma")]
    pub gamma2: [f64; 2],
    /// CBF alpha, 1/s. Default [0.25, 10].
    #[serde(default = "d_b_alpha")]
    pub alpha: [f64; 2],
    /// Filter weight ratio W_v / W_w. Default [0.1, 100].
    #[serde(default = "d_b_ratio")]
    pub weight_ratio: [f64; 2],
    /// Look-ahead distance of the safety layer's rows, m. Default [0.03, 0.3] (the
    /// default lever up to the old filter's; below about 0.026 m eq. 83 cannot be
    /// rejected, see `cbf.lookahead_m`).
    #[serde(default = "d_b_look")]
    pub lookahead_m: [f64; 2],
    /// Smoothing length of the preview shaping, m. Default [0.2, 2].
    #[serde(default = "d_b_width")]
    pub shaping_width_m: [f64; 2],
}

fn d_b_look() -> [f64; 2] {
    [0.03, 0.3]
}
fn d_b_width() -> [f64; 2] {
    [0.2, 2.0]
}

fn d_b_lambda() -> [f64; 2] {
    [0.05, 5.0]
}
fn d_b_c() -> [f64; 2] {
    [0.2, 5.0]
}
fn d_b_gamma() -> [f64; 2] {
    [0.0, 5.0]
}
fn d_b_alpha() -> [f64; 2] {
    [0.25, 10.0]
}
fn d_b_ratio() -> [f64; 2] {
    [0.1, 100.0]
}

impl Default for TuneBounds {
    fn default() -> Self {
        Self {
            lambda1: d_b_lambda(),
            lambda2: d_b_lambda(),
            c: d_b_c(),
            gamma1: d_b_gamma(),
            gamma2: d_b_gamma(),
            alpha: d_b_alpha(),
            weight_ratio: d_b_ratio(),
            lookahead_m: d_b_look(),
            shaping_width_m: d_b_width(),
        }
    }
}

impl TuneBounds {
    /// Parameter names in the order of [`TuneBounds::as_array`].
    pub const NAMES: [&'static str; 9] = [
        "lambda1",
        "lambda2",
        "c",
        "gamma1",
        "gamma2",
        "alpha",
        "weight_ratio",
        "lookahead_m",
        "shaping_width_m",
    ];

    /// The bounds in the order of [`TuneBounds::NAMES`].
    pub fn as_array(&self) -> [[f64; 2]; 9] {
        [
            self.lambda1,
            self.lambda2,
            self.c,
            self.gamma1,
            self.gamma2,
            self.alpha,
            self.weight_ratio,
            self.lookahead_m,
            self.shaping_width_m,
        ]
    }
}

impl TuneConfig {
    /// Range checks of `[tune]`. Each bound must lie inside the range its parameter
    /// accepts elsewhere in this schema, with lower <= upper.
    pub fn check(&self, c: &mut Checker) {
        c.within_int("tune.particles", self.particles as u64, PARTICLES);
        c.within_int("tune.iterations", self.iterations, ITERATIONS);
        for (i, v) in self.q.iter().enumerate() {
            c.within(&format!("tune.q[{i}]"), *v, WEIGHT_Q_B);
        }
        for (i, v) in self.b.iter().enumerate() {
            c.within(&format!("tune.b[{i}]"), *v, WEIGHT_Q_B);
        }
        c.within(
            "tune.safety_margin_m",
            self.safety_margin_m,
            SAFETY_MARGIN_M,
        );
        c.within("tune.penalty_weight", self.penalty_weight, PENALTY);
        c.within("tune.collision_penalty", self.collision_penalty, PENALTY);
        // The parameter's own range elsewhere in the schema.
        let allowed: [Range; 9] = [
            LAMBDA,
            LAMBDA,
            C,
            GAMMA,
            GAMMA,
            ALPHA,
            WEIGHT,
            LOOKAHEAD_M,
            SHAPING_WIDTH_M,
        ];
        for ((name, [lo, hi]), range) in TuneBounds::NAMES
            .iter()
            .zip(self.bounds.as_array())
            .zip(allowed)
        {
            let field = format!("tune.bounds.{name}");
            if !(range.contains(lo) && range.contains(hi)) {
                c.fail(
                    &field,
                    format!(
                        "both bounds must be in {range}, got [{}, {}]",
                        show(lo),
                        show(hi)
                    ),
                );
            } else if lo > hi {
                c.fail(
                    &field,
                    format!("lower bound {lo} is greater than upper bound {hi}"),
                );
            }
        }
    }
}
