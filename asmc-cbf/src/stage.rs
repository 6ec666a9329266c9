//! What an executor needs of a stage, as traits, so that the executors (`lab` in one
//! thread, the live runtime across processes) drive the stage libraries directly,
//! without wrappers.

use crate::geometry::{Command, Pose};

/// The plant as the plant's live loop (and any other executor) drives it: one
/// measurement per tick, then one period of integration with the command held.
pub trait PlantModel {
    /// Measured pose for the current tick (draws noise: once per tick).
    fn measure(&mut self) -> Pose;
    /// True pose at the current tick.
    fn true_pose(&self) -> Pose;
    /// Integrate one period with `u` (saturated); returns the applied command.
    fn advance(&mut self, u: Command) -> Command;
    /// Per obstacle, min clearance over the substeps of the last advance, m.
    fn step_clearance_m(&self) -> &[f64];
}
