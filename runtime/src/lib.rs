//! Shared core of the project: the plain value types every stage exchanges, the
//! scenario schema and its validation, reference trajectories, and (added by the
//! executors) metrics, the run log and the run folder.
//!
//! Nothing here does I/O on a hot path; the stage crates (`plant-proc`,
//! `controller-proc`, `cbf-proc`) build on these types and the two executors (`lab`,
//! the live supervisor) wire the stages together.

pub mod config;
pub mod geometry;
pub mod live;
pub mod log;
pub mod metrics;
pub mod msg;
pub mod plots;
pub mod reference;
pub mod report;
pub mod services;

pub use config::{ConfigError, Scenario};
pub use geometry::{BodyError, Command, InputLimits, Obstacle, Pose};
pub use reference::{RefSample, Reference};
