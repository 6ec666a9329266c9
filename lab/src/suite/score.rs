//! What the suite scores per run, computed from the run's log rows (definitions in
//! the README's `lab suite` section).

use crate::SimResult;
use asmc_cbf::Scenario;
use serde::Serialize;

/// Along-track lag at the end above which a run has stalled, m.
pub const STALL_LAG_M: f64 = 1.5;
/// Applied speed below which the robot counts as stopped, m/s.
pub const STOP_SPEED_MPS: f64 = 0.05;
/// Reference speed above which the reference counts as moving, m/s.
pub const MOVING_REF_MPS: f64 = 0.05;
/// A stop longer than this while the reference moves is a stall, s.
pub const STALL_STOP_S: f64 = 2.0;

/// Why a run counts as stalled.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stall {
    None,
    /// The along-track lag at the end exceeds [`STALL_LAG_M`].
    Lag,
    /// Stopped for more than [`STALL_STOP_S`] while the reference moved.
    Stopped,
    /// Both.
    LagAndStopped,
}

/// The scores of one run that do not depend on the machine.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Score {
    pub collision: bool,
    /// Smallest clearance to any obstacle's edge (RK4 substeps included), m.
    pub min_clearance_m: Option<f64>,
    /// Index of the obstacle with that clearance.
    pub closest_obstacle: Option<usize>,
    /// Stall verdict; always `none` for blocked cases (stopping is right there).
    pub stall: Stall,
    /// What the stall verdict would be without the blocked exemption.
    pub stall_raw: Stall,
    /// `(p_ref - p) . t_ref` at the last period, m (positive: behind the reference).
    pub lag_end_m: f64,
    /// Distance to the reference at the last period, m.
    pub error_end_m: f64,
    /// Longest stop while the reference moved, s.
    pub longest_stop_s: f64,
    pub rmse_x_m: f64,
    pub rmse_y_m: f64,
    pub rmse_theta_rad: f64,
    /// Per obstacle that the reference enters (closer to its centre than radius +
    /// margin at some logged period): `(index, min clearance - margin)`, m.
    pub excess_clearance_m: Vec<(usize, f64)>,
    /// The pairs of `excess_clearance_m` whose circle stands alone: its disc inflated
    /// by the margin overlaps no other circle's, so a path may pass it on either side
    /// at the margin (in a group, the path must go round the whole group).
    pub excess_isolated_m: Vec<(usize, f64)>,
    /// Per group of circles that the reference enters, one passage each: `(the group's
    /// smallest obstacle index, min clearance to any circle of the group - margin)`, m.
    /// A group is a connected set of circles whose discs inflated by the margin overlap
    /// ([`groups`]): no path passes between them, so for the robot it is one obstacle,
    /// and a path round it is as far from its far-side circles as the group is wide.
    /// An isolated circle is a group of one.
    pub excess_groups_m: Vec<(usize, f64)>,
    pub filter_active_fraction: f64,
    pub barrier_active_fraction: f64,
    pub infeasible_steps: usize,
    /// Periods in which some barrier was negative at the sample, and the deepest value
    /// (m^2; `asmc_cbf::metrics`): where the filter's guarantee fell back to its
    /// input-to-state bound.
    pub barrier_violations: usize,
    pub barrier_deepest_m2: f64,
    pub mpc_fallbacks: u64,
}

/// Controller and filter step-time percentiles of one run, ns (machine-dependent; kept
/// apart from [`Score`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Timing {
    pub controller_p99_ns: u64,
    pub filter_p99_ns: u64,
}

/// The `q`-quantile (0..=1, nearest rank) of `v`, sorted in place; `None` when empty.
pub fn quantile_u64(v: &mut [u64], q: f64) -> Option<u64> {
    if v.is_empty() {
        return None;
    }
    v.sort_unstable();
    Some(v[rank(v.len(), q)])
}

/// The `q`-quantile (nearest rank) of the finite values of `v`.
pub fn quantile(v: &[f64], q: f64) -> Option<f64> {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return None;
    }
    s.sort_by(f64::total_cmp);
    Some(s[rank(s.len(), q)])
}

fn rank(n: usize, q: f64) -> usize {
    ((q * n as f64).ceil() as usize).clamp(1, n) - 1
}

/// Score a run of `s` (blocked or not).
pub fn score(s: &Scenario, blocked: bool, r: &SimResult) -> Score {
    let m = &r.metrics;
    let dt = s.dt_s();
    let margin = s.cbf().margin_m;
    let (lag_end_m, error_end_m) = r.rows.last().map_or((0.0, 0.0), |row| {
        let (sn, cs) = row.thd_rad.sin_cos();
        (
            row.err_x_m * cs + row.err_y_m * sn,
            row.err_x_m.hypot(row.err_y_m),
        )
    });
    let (mut run, mut longest) = (0usize, 0usize);
    for row in &r.rows {
        if row.u_applied.v_mps.abs() < STOP_SPEED_MPS && row.vd_mps > MOVING_REF_MPS {
            run += 1;
            longest = longest.max(run);
        } else {
            run = 0;
        }
    }
    let longest_stop_s = longest as f64 * dt;
    let stall_raw = match (lag_end_m > STALL_LAG_M, longest_stop_s > STALL_STOP_S) {
        (false, false) => Stall::None,
        (true, false) => Stall::Lag,
        (false, true) => Stall::Stopped,
        (true, true) => Stall::LagAndStopped,
    };
    let excess_clearance_m: Vec<(usize, f64)> = s
        .obstacles()
        .iter()
        .enumerate()
        .filter(|(_, o)| {
            r.rows
                .iter()
                .any(|row| o.clearance_m(row.xd_m, row.yd_m) < margin)
        })
        .map(|(i, _)| (i, m.min_clearance_per_obstacle_m[i] - margin))
        .collect();
    let group = groups(s.obstacles(), margin);
    let size = |g: usize| group.iter().filter(|&&h| h == g).count();
    let excess_isolated_m = excess_clearance_m
        .iter()
        .copied()
        .filter(|(i, _)| size(group[*i]) == 1)
        .collect();
    let mut excess_groups_m: Vec<(usize, f64)> = Vec::new();
    for &(i, _) in &excess_clearance_m {
        let g = group[i];
        if excess_groups_m.iter().any(|(r, _)| *r == g) {
            continue;
        }
        let e = (0..group.len())
            .filter(|&j| group[j] == g)
            .map(|j| m.min_clearance_per_obstacle_m[j] - margin)
            .fold(f64::INFINITY, f64::min);
        excess_groups_m.push((g, e));
    }
    let closest_obstacle = m
        .min_clearance_per_obstacle_m
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, _)| i);
    Score {
        collision: m.collision,
        min_clearance_m: m.min_clearance_m,
        closest_obstacle,
        stall: if blocked { Stall::None } else { stall_raw },
        stall_raw,
        lag_end_m,
        error_end_m,
        longest_stop_s,
        rmse_x_m: m.rmse.x,
        rmse_y_m: m.rmse.y,
        rmse_theta_rad: m.rmse.theta,
        excess_clearance_m,
        excess_isolated_m,
        excess_groups_m,
        filter_active_fraction: m.filter_active_fraction,
        barrier_active_fraction: m.barrier_active_fraction,
        infeasible_steps: m.infeasible_steps,
        barrier_violations: m.barrier_violations,
        barrier_deepest_m2: m.barrier_deepest_m2,
        mpc_fallbacks: r.mpc_fallbacks,
    }
}

/// The group of each obstacle, named by its smallest member's index: circles `a` and
/// `b` are in one group when their discs inflated by `margin_m` overlap
/// (`|c_a - c_b| < r_a + r_b + 2 margin`), or through a chain of such circles. No path
/// of the robot's centre keeps the margin and passes between two circles of a group.
pub fn groups(obstacles: &[asmc_cbf::Obstacle], margin_m: f64) -> Vec<usize> {
    let mut g: Vec<usize> = (0..obstacles.len()).collect();
    fn root(g: &mut [usize], mut i: usize) -> usize {
        while g[i] != i {
            g[i] = g[g[i]];
            i = g[i];
        }
        i
    }
    for (i, a) in obstacles.iter().enumerate() {
        for (j, b) in obstacles.iter().enumerate().skip(i + 1) {
            let d = (a.center_x_m - b.center_x_m).hypot(a.center_y_m - b.center_y_m);
            if d < a.radius_m + b.radius_m + 2.0 * margin_m {
                let (ri, rj) = (root(&mut g, i), root(&mut g, j));
                g[ri.max(rj)] = ri.min(rj);
            }
        }
    }
    (0..g.len()).map(|i| root(&mut g, i)).collect()
}

/// The run's step-time p99s (when it was timed).
pub fn timing(r: &SimResult) -> Option<Timing> {
    let t = r.times.as_ref()?;
    Some(Timing {
        controller_p99_ns: quantile_u64(&mut t.controller_ns.clone(), 0.99)?,
        filter_p99_ns: quantile_u64(&mut t.filter_ns.clone(), 0.99)?,
    })
}

impl Stall {
    pub fn is_stall(self) -> bool {
        self != Stall::None
    }
    pub fn name(self) -> &'static str {
        match self {
            Stall::None => "none",
            Stall::Lag => "lag",
            Stall::Stopped => "stopped",
            Stall::LagAndStopped => "lag_and_stopped",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_quantiles() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), Some(50.0));
        assert_eq!(quantile(&v, 0.95), Some(95.0));
        assert_eq!(quantile(&v, 1.0), Some(100.0));
        assert_eq!(quantile(&[f64::NAN, 2.0], 0.5), Some(2.0));
        assert_eq!(quantile(&[], 0.5), None);
        assert_eq!(quantile_u64(&mut [5, 1, 3], 0.99), Some(5));
    }

    #[test]
    fn circles_whose_inflated_discs_overlap_form_one_group() {
        let o = |x: f64, y: f64, r: f64| asmc_cbf::Obstacle {
            center_x_m: x,
            center_y_m: y,
            radius_m: r,
        };
        // 0-1 apart by 0.08 < 2 x 0.05 (one group), 1-2 by 0.09 (the chain joins 2),
        // 3 stands 0.2 from 2 (its own group), 4 is 0.03 from 3 (joins it).
        let obs = [
            o(0.0, 0.0, 0.5),
            o(1.08, 0.0, 0.5),
            o(2.17, 0.0, 0.5),
            o(2.97, 0.0, 0.1),
            o(3.15, 0.0, 0.05),
        ];
        assert_eq!(groups(&obs, 0.05), vec![0, 0, 0, 3, 3]);
        assert_eq!(groups(&obs, 0.0), vec![0, 1, 2, 3, 4]);
        assert_eq!(groups(&obs[..0], 0.05), Vec::<usize>::new());
    }
}
