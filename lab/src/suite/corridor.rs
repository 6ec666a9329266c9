//! Blockedness, decided geometrically from the reference and the inflated obstacles.
//!
//! **The corridor.** At time `t` the corridor is the disc of radius
//! [`CORRIDOR_HALF_WIDTH_M`] (`W`) around the reference point `p(t)`. An obstacle of
//! radius `R` is *inflated* by the filter's margin (`cbf.margin_m`): the robot centre
//! must stay at least `R + margin` from its centre, which is what the filter promises.
//!
//! **Blocked.** A scenario is blocked when no collision-free path follows the
//! corridor: there is no way to stay inside the moving disc, from `t = 0` to the end of
//! the run, without entering an inflated obstacle. Speed limits and the robot's
//! dynamics are ignored (the robot may move arbitrarily fast), so *not blocked* is a
//! generous verdict and *blocked* a certain one. The robot's own start pose does not
//! matter: the first disc is where it must rejoin the reference.
//!
//! It is computed on a grid of [`CELL_M`] cells, a cell being free when its centre is
//! outside every inflated obstacle. With the reference sampled every [`STEP_S`],
//! `R_0` is the free cells of the first disc and `R_k` the free cells of disc `k`
//! reachable from `R_(k-1)` through free, 4-connected cells of discs `k-1` and `k`.
//! Blocked when some `R_k` is empty. A reference that moves more than `W` in one step
//! would skip over obstacles; the references of the suite move at most 0.4 m.

use asmc_cbf::{Obstacle, Reference};
use std::collections::VecDeque;

/// Half-width `W` of the corridor: the radius of the disc around the reference, m.
pub const CORRIDOR_HALF_WIDTH_M: f64 = 1.0;
/// Grid cell edge, m.
pub const CELL_M: f64 = 0.02;
/// Time between the corridor discs, s.
pub const STEP_S: f64 = 0.1;

/// True when no collision-free path follows the corridor of `reference` over
/// `[0, duration_s]` (see the module docs).
pub fn blocked(
    reference: &Reference,
    duration_s: f64,
    obstacles: &[Obstacle],
    margin_m: f64,
) -> bool {
    let n = (duration_s / STEP_S).ceil() as usize;
    let centres: Vec<[f64; 2]> = (0..=n)
        .map(|k| reference.position((k as f64 * STEP_S).min(duration_s)))
        .collect();
    Grid::new(&centres, obstacles, margin_m).blocked(&centres)
}

struct Grid {
    x0: f64,
    y0: f64,
    nx: usize,
    ny: usize,
    free: Vec<bool>,
    /// Step at which a cell was last visited by the flood fill (+1; 0 = never).
    visit: Vec<u32>,
    /// Step whose reachable set holds the cell (+1; 0 = none).
    reach: Vec<u32>,
}

impl Grid {
    fn new(centres: &[[f64; 2]], obstacles: &[Obstacle], margin_m: f64) -> Self {
        let w = CORRIDOR_HALF_WIDTH_M + 2.0 * CELL_M;
        let ([x0, y0], [x1, y1]) = asmc_cbf::geometry::padded_bounds(centres, w);
        let nx = ((x1 - x0) / CELL_M).ceil() as usize + 1;
        let ny = ((y1 - y0) / CELL_M).ceil() as usize + 1;
        let mut free = vec![true; nx * ny];
        for o in obstacles {
            let r = o.radius_m + margin_m;
            let (i0, j0) = cell_of(x0, y0, o.center_x_m - r, o.center_y_m - r);
            let (i1, j1) = cell_of(x0, y0, o.center_x_m + r, o.center_y_m + r);
            for j in j0.max(0)..=j1.min(ny as i64 - 1) {
                for i in i0.max(0)..=i1.min(nx as i64 - 1) {
                    let (x, y) = centre_of(x0, y0, i as usize, j as usize);
                    if (x - o.center_x_m).hypot(y - o.center_y_m) <= r {
                        free[j as usize * nx + i as usize] = false;
                    }
                }
            }
        }
        Grid {
            x0,
            y0,
            nx,
            ny,
            free,
            visit: vec![0; nx * ny],
            reach: vec![0; nx * ny],
        }
    }

    /// Cells (i, j) of the bounding box of the disc around `c`, clipped to the grid.
    fn bbox(&self, c: [f64; 2]) -> (usize, usize, usize, usize) {
        let w = CORRIDOR_HALF_WIDTH_M;
        let (i0, j0) = cell_of(self.x0, self.y0, c[0] - w, c[1] - w);
        let (i1, j1) = cell_of(self.x0, self.y0, c[0] + w, c[1] + w);
        (
            i0.max(0) as usize,
            j0.max(0) as usize,
            (i1.max(0) as usize).min(self.nx - 1),
            (j1.max(0) as usize).min(self.ny - 1),
        )
    }

    fn in_disc(&self, i: usize, j: usize, c: [f64; 2]) -> bool {
        let (x, y) = centre_of(self.x0, self.y0, i, j);
        (x - c[0]).hypot(y - c[1]) <= CORRIDOR_HALF_WIDTH_M
    }

    fn blocked(&mut self, centres: &[[f64; 2]]) -> bool {
        // R_0: the free cells of the first disc.
        let (i0, j0, i1, j1) = self.bbox(centres[0]);
        let mut any = false;
        for j in j0..=j1 {
            for i in i0..=i1 {
                if self.free[j * self.nx + i] && self.in_disc(i, j, centres[0]) {
                    self.reach[j * self.nx + i] = 1;
                    any = true;
                }
            }
        }
        if !any {
            return true;
        }
        let mut queue = VecDeque::new();
        for k in 1..centres.len() {
            let (prev, cur) = (centres[k - 1], centres[k]);
            let stamp = k as u32 + 1;
            let (a0, b0, a1, b1) = self.bbox(prev);
            for j in b0..=b1 {
                for i in a0..=a1 {
                    let id = j * self.nx + i;
                    if self.reach[id] == k as u32 {
                        self.visit[id] = stamp;
                        queue.push_back((i, j));
                    }
                }
            }
            let mut reached = false;
            while let Some((i, j)) = queue.pop_front() {
                if self.in_disc(i, j, cur) {
                    self.reach[j * self.nx + i] = stamp;
                    reached = true;
                }
                let neighbours = [
                    (i.wrapping_sub(1), j),
                    (i + 1, j),
                    (i, j.wrapping_sub(1)),
                    (i, j + 1),
                ];
                for (a, b) in neighbours {
                    if a >= self.nx || b >= self.ny {
                        continue;
                    }
                    let id = b * self.nx + a;
                    if self.visit[id] == stamp || !self.free[id] {
                        continue;
                    }
                    if self.in_disc(a, b, prev) || self.in_disc(a, b, cur) {
                        self.visit[id] = stamp;
                        queue.push_back((a, b));
                    }
                }
            }
            if !reached {
                return true;
            }
        }
        false
    }
}

fn cell_of(x0: f64, y0: f64, x: f64, y: f64) -> (i64, i64) {
    (
        ((x - x0) / CELL_M).floor() as i64,
        ((y - y0) / CELL_M).floor() as i64,
    )
}

fn centre_of(x0: f64, y0: f64, i: usize, j: usize) -> (f64, f64) {
    (
        x0 + (i as f64 + 0.5) * CELL_M,
        y0 + (j as f64 + 0.5) * CELL_M,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use asmc_cbf::reference::Segment;

    fn line() -> Reference {
        Reference::Piecewise {
            start_m: [0.0, 0.0],
            segments: vec![Segment {
                duration_s: f64::INFINITY,
                velocity_mps: [1.0, 0.0],
            }],
            corner_blend_s: 0.0,
        }
    }

    fn o(x: f64, y: f64, r: f64) -> Obstacle {
        Obstacle {
            center_x_m: x,
            center_y_m: y,
            radius_m: r,
        }
    }

    #[test]
    fn one_obstacle_narrower_than_the_corridor_leaves_a_way_round() {
        assert!(!blocked(&line(), 10.0, &[o(4.0, 0.0, 0.8)], 0.05));
        assert!(!blocked(&line(), 10.0, &[], 0.05));
    }

    #[test]
    fn an_obstacle_wider_than_the_corridor_blocks_it() {
        assert!(blocked(&line(), 10.0, &[o(4.0, 0.0, 0.96)], 0.05));
    }

    #[test]
    fn a_gap_is_open_only_when_wider_than_twice_the_margin() {
        // Two circles r 0.5 either side of the path, edges `gap` apart.
        let pair = |gap: f64| [o(4.0, 0.5 + gap / 2.0, 0.5), o(4.0, -0.5 - gap / 2.0, 0.5)];
        assert!(blocked(&line(), 10.0, &pair(0.08), 0.05));
        assert!(!blocked(&line(), 10.0, &pair(0.2), 0.05));
    }

    #[test]
    fn a_wall_behind_the_end_of_the_run_does_not_block() {
        let wall: Vec<Obstacle> = (0..7)
            .map(|i| o(12.0, -2.4 + 0.8 * i as f64, 0.4))
            .collect();
        assert!(!blocked(&line(), 10.0, &wall, 0.05));
        assert!(blocked(&line(), 13.0, &wall, 0.05));
    }
}
