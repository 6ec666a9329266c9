//! Scores of a run, computed from its log rows (and the plant's running minimum
//! clearance), and their flat `report.json` form.
//!
//! Definitions (N rows, period `dt`, row k sampled at `t_k = k dt`; sums over all rows
//! unless stated). Errors are the world-frame errors of the **true** pose:
//! `e_x = Xd - X`, `e_y = Yd - Y`, `e_th = wrap(thd - th)`.
//! - `rmse.a = sqrt(sum(e_a^2) / N)` (paper Table 2).
//! - `ise.a = sum(e_a^2) dt`, `iae.a = sum(|e_a|) dt`: rectangle rule with the sample at
//!   the start of each period (the paper's Table 3 reports ISE).
//! - `effort.v = sum(v^2) dt`, `effort.w = sum(w^2) dt` of the applied command (held
//!   over each period, so the rectangle rule is the exact integral).
//! - `tv.v = sum_{k>=1} |v_k - v_{k-1}|`, same for w: total variation of the applied
//!   command, a measure of chattering.
//! - `min_clearance_per_obstacle_m[i]`: smallest robot-centre-to-circle-edge distance
//!   over the plant's integrator substeps (not only the 50 Hz samples);
//!   `min_clearance_m` the smallest of those (`null` without obstacles);
//!   `collision` is true when it is negative (the centre entered a circle).
//! - `filter_active_fraction`: rows where the filter changed the command / N (box
//!   clipping included); `barrier_active_fraction`: rows where a barrier row did it
//!   (the closed form, the QP or the braking fallback decided) / N.
//! - `infeasible_steps`: rows where the barrier could not be met within the box.
//! - `max_abs_v_mps`, `max_abs_w_radps`: of the applied command.
//! - `barrier_violations`: rows where some obstacle's barrier value `h` (the filter's,
//!   at the measured pose of the sample) was negative; `barrier_deepest_m2`: the most
//!   negative such `h`, as a positive number (0 when none). `collision` stays the
//!   robot-centre-in-circle flag of the true pose.
//! - `blocked_s`: time the robot was held: rows where a barrier row decided the
//!   command and the applied forward speed was below [`BLOCKED_SPEED_FRACTION`] of the
//!   reference speed, times `dt`.

use crate::log::LogRow;
use serde_json::{Map, Value};

/// Every key [`Metrics::to_json`] writes, in order. The README documents each.
pub const REPORT_KEYS: [&str; 30] = [
    "scenario",
    "controller",
    "seed",
    "steps",
    "dt_s",
    "duration_s",
    "rmse.x",
    "rmse.y",
    "rmse.theta",
    "ise.x",
    "ise.y",
    "ise.theta",
    "iae.x",
    "iae.y",
    "iae.theta",
    "effort.v",
    "effort.w",
    "tv.v",
    "tv.w",
    "min_clearance_m",
    "min_clearance_per_obstacle_m",
    "collision",
    "filter_active_fraction",
    "barrier_active_fraction",
    "infeasible_steps",
    "max_abs_v_mps",
    "max_abs_w_radps",
    "barrier_violations",
    "barrier_deepest_m2",
    "blocked_s",
];

/// A row counts as blocked when a barrier decided its command and `|v_applied|` is
/// below this fraction of the reference speed.
pub const BLOCKED_SPEED_FRACTION: f64 = 0.1;

/// Per-axis values: X (m), Y (m), wrapped heading (rad).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Axes {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// The scores of one run (see the module docs for each definition).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Metrics {
    /// Number of control periods scored.
    pub steps: usize,
    /// Control period, s.
    pub dt_s: f64,
    /// Root mean square error, m / m / rad.
    pub rmse: Axes,
    /// Integral of squared error, m^2 s / m^2 s / rad^2 s.
    pub ise: Axes,
    /// Integral of absolute error, m s / m s / rad s.
    pub iae: Axes,
    /// Integral of v^2, m^2/s.
    pub effort_v: f64,
    /// Integral of w^2, rad^2/s.
    pub effort_w: f64,
    /// Total variation of v, m/s.
    pub tv_v: f64,
    /// Total variation of w, rad/s.
    pub tv_w: f64,
    /// Smallest clearance per obstacle over all substeps, m.
    pub min_clearance_per_obstacle_m: Vec<f64>,
    /// Smallest of those, m; `None` without obstacles.
    pub min_clearance_m: Option<f64>,
    /// The robot centre entered an obstacle (a clearance below 0).
    pub collision: bool,
    /// Fraction of periods where the filter changed the command, in [0, 1].
    pub filter_active_fraction: f64,
    /// Fraction of periods where a barrier row (not only the box) shaped the command.
    pub barrier_active_fraction: f64,
    /// Periods where the barrier could not be met within the input box.
    pub infeasible_steps: usize,
    /// Largest `|v|` applied, m/s.
    pub max_abs_v_mps: f64,
    /// Largest `|w|` applied, rad/s.
    pub max_abs_w_radps: f64,
    /// Rows where some barrier value was negative at the sample.
    pub barrier_violations: usize,
    /// Deepest barrier violation, m^2 (>= 0; 0 when none).
    pub barrier_deepest_m2: f64,
    /// Time held by the filter (module docs), s.
    pub blocked_s: f64,
}

impl Metrics {
    /// Score `rows` (period `dt_s`). `plant_min_clearance_m` is the plant's running
    /// minimum per obstacle (its substeps, initial pose included); pass `&[]` to use
    /// the rows' step clearances alone. The two agree when every period is logged;
    /// the smaller is kept.
    pub fn from_rows(rows: &[LogRow], dt_s: f64, plant_min_clearance_m: &[f64]) -> Metrics {
        let n = rows.len();
        let mut sq = Axes::default();
        let mut abs = Axes::default();
        let mut m = Metrics {
            steps: n,
            dt_s,
            ..Metrics::default()
        };
        let n_obs = rows
            .first()
            .map_or(plant_min_clearance_m.len(), |r| r.n_obstacles);
        let mut clear = vec![f64::INFINITY; n_obs];
        let (mut active, mut barrier, mut infeasible) = (0usize, 0usize, 0usize);
        for (k, r) in rows.iter().enumerate() {
            let e = [r.err_x_m, r.err_y_m, r.err_theta_rad];
            sq.x += e[0] * e[0];
            sq.y += e[1] * e[1];
            sq.theta += e[2] * e[2];
            abs.x += e[0].abs();
            abs.y += e[1].abs();
            abs.theta += e[2].abs();
            let u = r.u_applied;
            m.effort_v += u.v_mps * u.v_mps;
            m.effort_w += u.w_radps * u.w_radps;
            if k > 0 {
                let p = rows[k - 1].u_applied;
                m.tv_v += (u.v_mps - p.v_mps).abs();
                m.tv_w += (u.w_radps - p.w_radps).abs();
            }
            m.max_abs_v_mps = m.max_abs_v_mps.max(u.v_mps.abs());
            m.max_abs_w_radps = m.max_abs_w_radps.max(u.w_radps.abs());
            active += usize::from(r.filter_active);
            barrier += usize::from(r.filter_active && r.filter_path.barrier_decided());
            infeasible += usize::from(r.filter_infeasible);
            let hmin = r.h[..r.n_obstacles.min(r.h.len())]
                .iter()
                .copied()
                .fold(f64::INFINITY, f64::min);
            if hmin < 0.0 || hmin.is_nan() {
                m.barrier_violations += 1;
                m.barrier_deepest_m2 = m.barrier_deepest_m2.max(-hmin);
            }
            if r.filter_path.barrier_decided()
                && r.u_applied.v_mps.abs() < BLOCKED_SPEED_FRACTION * r.vd_mps.abs()
            {
                m.blocked_s += dt_s;
            }
            for (c, v) in clear.iter_mut().zip(r.clearance()) {
                *c = c.min(*v);
            }
        }
        for (c, v) in clear.iter_mut().zip(plant_min_clearance_m) {
            *c = c.min(*v);
        }
        if n > 0 {
            let nf = n as f64;
            m.rmse = Axes {
                x: (sq.x / nf).sqrt(),
                y: (sq.y / nf).sqrt(),
                theta: (sq.theta / nf).sqrt(),
            };
            m.filter_active_fraction = active as f64 / nf;
            m.barrier_active_fraction = barrier as f64 / nf;
        }
        m.ise = Axes {
            x: sq.x * dt_s,
            y: sq.y * dt_s,
            theta: sq.theta * dt_s,
        };
        m.iae = Axes {
            x: abs.x * dt_s,
            y: abs.y * dt_s,
            theta: abs.theta * dt_s,
        };
        m.effort_v *= dt_s;
        m.effort_w *= dt_s;
        m.infeasible_steps = infeasible;
        m.min_clearance_m = clear.iter().copied().reduce(f64::min);
        // NaN clearance counts as a collision: a broken run is never reported safe.
        m.collision = m.min_clearance_m.is_some_and(|c| c.is_nan() || c < 0.0);
        m.min_clearance_per_obstacle_m = clear;
        m
    }

    /// The flat `report.json` object: dotted keys at the top level (see
    /// [`REPORT_KEYS`]), so other writers (e.g. the live runtime's `latency.*`) can
    /// merge their keys into the same object. Non-finite numbers become `null`.
    pub fn to_json(&self, scenario: &str, controller: &str, seed: u64) -> Map<String, Value> {
        let num = |v: f64| serde_json::Number::from_f64(v).map_or(Value::Null, Value::Number);
        let mut j = Map::new();
        j.insert("scenario".into(), scenario.into());
        j.insert("controller".into(), controller.into());
        j.insert("seed".into(), seed.into());
        j.insert("steps".into(), self.steps.into());
        j.insert("dt_s".into(), num(self.dt_s));
        j.insert("duration_s".into(), num(self.steps as f64 * self.dt_s));
        for (name, a) in [("rmse", self.rmse), ("ise", self.ise), ("iae", self.iae)] {
            j.insert(format!("{name}.x"), num(a.x));
            j.insert(format!("{name}.y"), num(a.y));
            j.insert(format!("{name}.theta"), num(a.theta));
        }
        j.insert("effort.v".into(), num(self.effort_v));
        j.insert("effort.w".into(), num(self.effort_w));
        j.insert("tv.v".into(), num(self.tv_v));
        j.insert("tv.w".into(), num(self.tv_w));
        j.insert(
            "min_clearance_m".into(),
            self.min_clearance_m.map_or(Value::Null, num),
        );
        j.insert(
            "min_clearance_per_obstacle_m".into(),
            Value::Array(
                self.min_clearance_per_obstacle_m
                    .iter()
                    .map(|&c| num(c))
                    .collect(),
            ),
        );
        j.insert("collision".into(), self.collision.into());
        j.insert(
            "filter_active_fraction".into(),
            num(self.filter_active_fraction),
        );
        j.insert(
            "barrier_active_fraction".into(),
            num(self.barrier_active_fraction),
        );
        j.insert("infeasible_steps".into(), self.infeasible_steps.into());
        j.insert("max_abs_v_mps".into(), num(self.max_abs_v_mps));
        j.insert("max_abs_w_radps".into(), num(self.max_abs_w_radps));
        j.insert("barrier_violations".into(), self.barrier_violations.into());
        j.insert("barrier_deepest_m2".into(), num(self.barrier_deepest_m2));
        j.insert("blocked_s".into(), num(self.blocked_s));
        j
    }

    /// A human-readable table of the scores (what `lab sim` prints).
    pub fn table(&self) -> String {
        let mut s = String::new();
        let clear = match self.min_clearance_m {
            Some(c) => format!("{c:.4} m"),
            None => "n/a (no obstacles)".into(),
        };
        let per = self
            .min_clearance_per_obstacle_m
            .iter()
            .map(|c| format!("{c:.4}"))
            .collect::<Vec<_>>()
            .join(", ");
        let rows: [(&str, String); 14] = [
            (
                "steps",
                format!(
                    "{} x {} s = {} s",
                    self.steps,
                    self.dt_s,
                    self.steps as f64 * self.dt_s
                ),
            ),
            (
                "",
                format!("{:>10} {:>10} {:>10}", "X [m]", "Y [m]", "theta [rad]"),
            ),
            ("RMSE", axes(self.rmse)),
            ("ISE", axes(self.ise)),
            ("IAE", axes(self.iae)),
            (
                "effort v^2, w^2",
                format!("{:.4} m^2/s, {:.4} rad^2/s", self.effort_v, self.effort_w),
            ),
            (
                "total variation v, w",
                format!("{:.4} m/s, {:.4} rad/s", self.tv_v, self.tv_w),
            ),
            (
                "max |v|, |w|",
                format!(
                    "{:.4} m/s, {:.4} rad/s",
                    self.max_abs_v_mps, self.max_abs_w_radps
                ),
            ),
            ("min clearance", format!("{clear}  per obstacle [{per}] m")),
            (
                "collision",
                if self.collision {
                    "YES".into()
                } else {
                    "no".into()
                },
            ),
            (
                "filter active",
                format!(
                    "{:.1} % of steps ({:.1} % the barrier, the rest box clipping)",
                    100.0 * self.filter_active_fraction,
                    100.0 * self.barrier_active_fraction
                ),
            ),
            ("infeasible steps", format!("{}", self.infeasible_steps)),
            (
                "barrier violations",
                format!(
                    "{} steps (deepest {:.4} m^2)",
                    self.barrier_violations, self.barrier_deepest_m2
                ),
            ),
            ("blocked", format!("{:.2} s", self.blocked_s)),
        ];
        for (k, v) in rows {
            s.push_str(&format!("{k:<22} {v}\n"));
        }
        s
    }
}

fn axes(a: Axes) -> String {
    format!("{:>10.5} {:>10.5} {:>10.5}", a.x, a.y, a.theta)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Command;
    use crate::log::FilterPath;

    /// Four rows at dt = 0.5 s with hand-picked errors and commands.
    fn tiny() -> Vec<LogRow> {
        let e = [
            (1.0, 0.0, 0.5),
            (-1.0, 2.0, -0.5),
            (0.0, 0.0, 0.0),
            (2.0, -2.0, 1.0),
        ];
        let u = [(1.0, 0.0), (2.0, -1.0), (2.0, 1.0), (-1.0, 0.5)];
        let c0 = [0.5, 0.4, -0.1, 0.3];
        (0..4)
            .map(|k| {
                let mut r = LogRow {
                    seq: k as u64,
                    t_s: 0.5 * k as f64,
                    err_x_m: e[k].0,
                    err_y_m: e[k].1,
                    err_theta_rad: e[k].2,
                    u_applied: Command::new(u[k].0, u[k].1),
                    filter_active: k == 1 || k == 3,
                    filter_infeasible: k == 3,
                    // row 1 is box clipping only, row 3 the QP
                    filter_path: if k == 3 {
                        FilterPath::Qp
                    } else {
                        FilterPath::Unconstrained
                    },
                    n_obstacles: 2,
                    ..LogRow::default()
                };
                r.clearance_m[0] = c0[k];
                r.clearance_m[1] = 2.0;
                r
            })
            .collect()
    }

    #[test]
    fn metrics_match_hand_computed_values() {
        let m = Metrics::from_rows(&tiny(), 0.5, &[]);
        let close = |a: f64, b: f64| assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        // sum e_x^2 = 1 + 1 + 0 + 4 = 6 -> RMSE sqrt(6/4), ISE 6 * 0.5 = 3.
        close(m.rmse.x, 1.5f64.sqrt());
        close(m.ise.x, 3.0);
        // sum e_y^2 = 0 + 4 + 0 + 4 = 8 -> RMSE sqrt(2), ISE 4.
        close(m.rmse.y, 2.0f64.sqrt());
        close(m.ise.y, 4.0);
        // sum e_th^2 = 0.25 + 0.25 + 0 + 1 = 1.5 -> RMSE sqrt(0.375), ISE 0.75.
        close(m.rmse.theta, 0.375f64.sqrt());
        close(m.ise.theta, 0.75);
        // IAE: x (1+1+0+2) 0.5 = 2, y (0+2+0+2) 0.5 = 2, th (0.5+0.5+0+1) 0.5 = 1.
        close(m.iae.x, 2.0);
        close(m.iae.y, 2.0);
        close(m.iae.theta, 1.0);
        // Effort: v (1+4+4+1) 0.5 = 5, w (0+1+1+0.25) 0.5 = 1.125.
        close(m.effort_v, 5.0);
        close(m.effort_w, 1.125);
        // TV: v |1|+|0|+|-3| = 4, w |-1|+|2|+|-0.5| = 3.5.
        close(m.tv_v, 4.0);
        close(m.tv_w, 3.5);
        close(m.max_abs_v_mps, 2.0);
        close(m.max_abs_w_radps, 1.0);
        close(m.filter_active_fraction, 0.5);
        close(m.barrier_active_fraction, 0.25);
        assert_eq!(m.infeasible_steps, 1);
        assert_eq!(m.min_clearance_per_obstacle_m, vec![-0.1, 2.0]);
        assert_eq!(m.min_clearance_m, Some(-0.1));
        assert!(m.collision);
        assert_eq!(m.steps, 4);
    }

    #[test]
    fn plant_running_minimum_lowers_the_row_minimum() {
        let mut rows = tiny();
        for r in &mut rows {
            r.clearance_m[0] = 1.0;
        }
        let m = Metrics::from_rows(&rows, 0.5, &[0.25, 3.0]);
        assert_eq!(m.min_clearance_per_obstacle_m, vec![0.25, 2.0]);
        assert_eq!(m.min_clearance_m, Some(0.25));
        assert!(!m.collision);
    }

    #[test]
    fn no_obstacles_and_no_rows_give_null_clearance_not_nan() {
        let m = Metrics::from_rows(&[], 0.02, &[]);
        assert_eq!(m.min_clearance_m, None);
        assert!(!m.collision);
        assert_eq!(m.rmse, Axes::default());
        let j = m.to_json("s", "asmc", 1);
        assert_eq!(j["min_clearance_m"], Value::Null);
    }

    #[test]
    fn report_json_has_every_documented_key_and_no_other() {
        let j = Metrics::from_rows(&tiny(), 0.5, &[]).to_json("ellipse", "asmc", 7);
        for k in REPORT_KEYS {
            assert!(j.contains_key(k), "missing {k}");
        }
        assert_eq!(j.len(), REPORT_KEYS.len());
        assert_eq!(j["rmse.x"], serde_json::json!(1.5f64.sqrt()));
        assert_eq!(j["collision"], Value::Bool(true));
        assert_eq!(j["seed"], serde_json::json!(7));
        assert_eq!(
            j["min_clearance_per_obstacle_m"],
            serde_json::json!([-0.1, 2.0])
        );
    }

    #[test]
    fn table_names_every_score() {
        let t = Metrics::from_rows(&tiny(), 0.5, &[]).table();
        for w in [
            "RMSE",
            "ISE",
            "IAE",
            "effort",
            "total variation",
            "min clearance",
            "YES",
        ] {
            assert!(t.contains(w), "{w} missing in\n{t}");
        }
    }
}
