//! The names of the live ring: the run id that prefixes every iceoryx2 service and node
//! name of one run, and the service suffixes. The ports themselves (quality of service,
//! opening, sending) are the live runtime's (`runtime::services`); the names are here so
//! that any process, and any outside iceoryx2 client, can compute them without IPC code.
//!
//! | service              | pattern        | payload                     | from -> to            |
//! |----------------------|----------------|-----------------------------|-----------------------|
//! | `<id>/state`         | publish/subscr | `msg::State`                | plant -> controller   |
//! | `<id>/state/ev`      | event          |                             | plant -> controller   |
//! | `<id>/nominal`       | publish/subscr | `msg::Nominal`              | controller -> filter  |
//! | `<id>/nominal/ev`    | event          |                             | controller -> filter  |
//! | `<id>/safe`          | publish/subscr | `msg::Safe`                 | filter -> plant       |
//! | `<id>/safe/ev`       | event          |                             | filter -> plant       |
//! | `<id>/record`        | publish/subscr | `msg::Record`               | plant -> supervisor   |
//! | `<id>/record/ev`     | event          |                             | plant -> supervisor   |
//!
//! Nodes are named `<id>/<stage>` (`plant`, `controller`, `cbf`, `supervisor`,
//! `bench-a`, ...).

use std::fmt;

/// A run id that is not 1 to 64 characters of `[A-Za-z0-9_-]` (the offending text,
/// cut to 80 characters).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("run id `{0}` must be 1 to 64 characters of [A-Za-z0-9_-]")]
pub struct RunIdError(pub String);

/// A run id: `[A-Za-z0-9_-]{1,64}`, the prefix of every name of one run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunId(String);

impl RunId {
    /// A fresh id from this process's pid and the monotonic clock: unique on the host.
    pub fn generate() -> Self {
        let t = crate::msg::now_ns();
        RunId(format!("rt{}x{:x}", std::process::id(), t % (1 << 40)))
    }

    /// Check a user-given id.
    pub fn parse(s: &str) -> Result<Self, RunIdError> {
        let ok = !s.is_empty()
            && s.len() <= 64
            && s.bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if ok {
            Ok(RunId(s.to_string()))
        } else {
            Err(RunIdError(s.chars().take(80).collect()))
        }
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// Name of the service `suffix` of this run.
    pub fn service(&self, suffix: &str) -> String {
        format!("{}/{suffix}", self.0)
    }

    /// Name of the node of `stage` in this run.
    pub fn node(&self, stage: &str) -> String {
        format!("{}/{stage}", self.0)
    }
}

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// Service name suffixes (see the module table).
pub mod suffix {
    pub const STATE: &str = "state";
    pub const NOMINAL: &str = "nominal";
    pub const SAFE: &str = "safe";
    pub const RECORD: &str = "record";
    /// Suffix of the event service that goes with a data service.
    pub const EVENT: &str = "ev";
    /// Bare-ring benchmark hops: `bench/0`, `bench/1`, `bench/2`.
    pub const BENCH: &str = "bench";
}
