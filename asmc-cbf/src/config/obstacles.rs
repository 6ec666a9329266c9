//! `[[obstacles]]`: the circles the filter keeps the robot out of.

use super::check::{Checker, Range};
use super::MAX_OBSTACLES;
use crate::geometry::Obstacle;
use serde::{Deserialize, Serialize};

/// `obstacles[i].radius_m`, m.
pub const RADIUS_M: Range = Range::open_lo(0.0, 1000.0);

/// `[[obstacles]]`: one circle each.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleConfig {
    pub center_m: [f64; 2],
    /// Radius, m. Range [`RADIUS_M`].
    pub radius_m: f64,
}

impl ObstacleConfig {
    pub fn obstacle(&self) -> Obstacle {
        Obstacle {
            center_x_m: self.center_m[0],
            center_y_m: self.center_m[1],
            radius_m: self.radius_m,
        }
    }
}

/// At most [`MAX_OBSTACLES`], each centre inside the workspace, each radius in
/// [`RADIUS_M`]; the fields are named as in the TOML (`obstacles[i].radius_m`).
pub fn check_obstacles(c: &mut Checker, obstacles: &[Obstacle]) {
    if obstacles.len() > MAX_OBSTACLES {
        c.fail(
            "obstacles",
            format!(
                "{} obstacles given, at most {MAX_OBSTACLES} are supported",
                obstacles.len()
            ),
        );
    }
    for (i, o) in obstacles.iter().enumerate() {
        c.position(&format!("obstacles[{i}].center_m[0]"), o.center_x_m);
        c.position(&format!("obstacles[{i}].center_m[1]"), o.center_y_m);
        c.within(&format!("obstacles[{i}].radius_m"), o.radius_m, RADIUS_M);
    }
}
