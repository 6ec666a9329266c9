//! The live executor: each stage of the loop in its own OS process, wired by iceoryx2
//! (see [`asmc_cbf::msg`] for the messages and [`crate::services`] for the names).
//!
//! The stage binaries (`plant-proc`, `controller-proc`, `cbf-proc`) are thin: they
//! parse [`StageArgs`], load the scenario, build their stage from its library and hand
//! it to a loop here ([`plant::run`], [`stage::run_controller`], [`stage::run_filter`]),
//! so every line of protocol, timing and failsafe logic is in one tested place.
//! [`supervisor`] is the `runtime run` command that starts and watches them; [`bench`]
//! is `runtime bench`; [`latency`] turns the plant's records into histograms, the
//! latency section of `report.json` and its plot.
//!
//! The process shells use `anyhow` (errors end a process with a message), the pure
//! parts ([`failsafe`]) plain types.

pub mod bench;
pub mod clock;
pub mod failsafe;
pub mod latency;
pub mod lock;
pub mod ls;
pub mod plant;
pub mod recover;
pub mod remote;
pub mod rows;
pub mod stage;
mod stages;
pub mod supervisor;

use crate::services::RunId;
use anyhow::{Context, Result};
use asmc_cbf::Scenario;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

/// Arguments every stage binary takes (the supervisor passes them).
#[derive(Debug, Clone, clap::Parser)]
pub struct StageArgs {
    /// Scenario file (the supervisor writes the config as run into the run folder).
    #[arg(long)]
    pub config: PathBuf,
    /// Prefix of every iceoryx2 service and node of this run.
    #[arg(long)]
    pub run_id: String,
    /// Plant only: the folder to stream `log.csv` and `live.csv` into (the run folder;
    /// see [`rows`]).
    #[arg(long)]
    pub rows: Option<PathBuf>,
}

impl StageArgs {
    /// Load and validate the scenario, check the run id.
    pub fn load(&self) -> Result<(Scenario, RunId)> {
        let s = Scenario::load(&self.config)?;
        let run = RunId::parse(&self.run_id)?;
        Ok((s, run))
    }
}

static STOP: AtomicBool = AtomicBool::new(false);
static PARENT_DIED: AtomicBool = AtomicBool::new(false);

/// The signal a stage gets when its supervisor dies (`PR_SET_PDEATHSIG`, set when the
/// supervisor spawns it): its own, so that a stage can tell "the supervisor is gone"
/// from "the supervisor told me to stop" (SIGTERM). It also sets the stop flag.
pub const PARENT_DEATH_SIGNAL: i32 = libc::SIGUSR2;

extern "C" fn on_parent_death(_: libc::c_int) {
    // Atomic stores are async-signal-safe.
    PARENT_DIED.store(true, Ordering::SeqCst);
    STOP.store(true, Ordering::SeqCst);
}

/// Install the SIGINT/SIGTERM/SIGHUP handler and the [`PARENT_DEATH_SIGNAL`] handler
/// (once per process) and return the flag they set. Loops check it at least every
/// [`STOP_POLL_NS`].
pub fn stop_flag() -> &'static AtomicBool {
    static INSTALLED: std::sync::Once = std::sync::Once::new();
    INSTALLED.call_once(|| {
        // A second handler (tests in one process) is not an error worth failing on.
        let _ = ctrlc::set_handler(|| STOP.store(true, Ordering::SeqCst));
        // SAFETY: the handler only stores to atomics.
        unsafe {
            libc::signal(
                PARENT_DEATH_SIGNAL,
                on_parent_death as extern "C" fn(libc::c_int) as libc::sighandler_t,
            );
        }
    });
    &STOP
}

/// True once [`PARENT_DEATH_SIGNAL`] arrived: the supervisor died.
pub fn parent_died() -> bool {
    PARENT_DIED.load(Ordering::SeqCst)
}

/// How often a waiting loop looks at the stop flag, ns.
pub const STOP_POLL_NS: u64 = 50_000_000;

/// An error that ends a stage with a chosen exit status (others exit 1). The stage
/// loops return it from a step, so the process leaves through `main` (destructors run,
/// the iceoryx2 node is released) instead of calling `process::exit` inside the loop.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct StageExit {
    pub code: u8,
    pub message: String,
}

/// The stage's standard `main`: parse args, run `body`, print the error chain and
/// exit 1 on failure ([`StageExit`]'s code when the error is one). First installs the
/// stop and [`PARENT_DEATH_SIGNAL`] handlers (the supervisor sets `PR_SET_PDEATHSIG`
/// when it spawns the stage, so the stage stops when the supervisor dies; the plant
/// logs its stop row first) and sets the iceoryx2 log level.
pub fn stage_main<A: clap::Parser>(
    name: &str,
    body: impl FnOnce(A) -> Result<()>,
) -> std::process::ExitCode {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    // Before anything else: a stop or the supervisor's death must find the handlers.
    let _ = stop_flag();
    let args = A::parse();
    let result = crate::services::use_iceoryx2_config_from_env().and_then(|()| body(args));
    match result.with_context(|| format!("{name} failed")) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            match e.downcast_ref::<StageExit>() {
                Some(x) => std::process::ExitCode::from(x.code),
                None => std::process::ExitCode::FAILURE,
            }
        }
    }
}
