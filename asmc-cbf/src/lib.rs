//! The project's vocabulary: the plain value types every stage exchanges, the messages
//! of the live ring and their service names, the scenario schema and its validation,
//! reference trajectories, the run log and the metrics.
//!
//! No IPC and no plotting live here: the stage libraries (`plant-proc`,
//! `controller-proc`, `cbf-proc`) depend on this crate alone, and the two executors
//! (`lab`, and the live executor and supervisor in `runtime`) wire them together.

pub mod bridge;
pub mod config;
pub mod detour;
pub mod estimate;
pub mod geometry;
pub mod govern;
pub mod layer;
pub mod layout;
pub mod log;
pub mod metrics;
pub mod msg;
pub mod names;
pub mod reference;
pub mod retime;
pub mod shaping;
pub mod stage;

pub use config::{ConfigError, Scenario};
pub use geometry::{BodyError, Command, InputLimits, Obstacle, Pose};
pub use reference::{RefSample, Reference};
