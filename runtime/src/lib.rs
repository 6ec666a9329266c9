//! The live executor and the supervisor: each stage of the loop in its own OS process at
//! 50 Hz over iceoryx2 (`live`, `services`), and what both executors write into a run
//! folder (`report`, `plots`, and `view`: `run.mcap` and the live Foxglove view). The vocabulary (messages, config, references, log,
//! metrics) is the `asmc-cbf` crate.

pub mod live;
pub mod plots;
pub mod report;
pub mod services;
pub mod view;
