//! The Zenoh bridge of a split run (issue 13): one `zenoh-bridge` process on each side
//! joins a stage that runs in another iceoryx2 domain (another host, or an own domain
//! on this one) to the ring.
//!
//! ```text
//!  host domain (iceoryx2)                                remote domain (iceoryx2)
//!  plant --State--> zenoh-bridge --Zenoh <id>/state-->   zenoh-bridge --State--> controller
//!  cbf <--Nominal-- (host)       <--Zenoh <id>/nominal-- (remote)    <--Nominal--
//! ```
//!
//! - [`wire`]: the versioned encoding (version byte + postcard) and the handshake's
//!   messages; [`link`]: the Zenoh session (peer mode, no scouting, one endpoint, TLS
//!   when configured); [`forward`]: the two forwarding threads.
//! - The host side is a stage of the supervisor (`runtime run --split STAGE` starts and
//!   watches it); it opens its iceoryx2 ports only after a remote passed the handshake
//!   (same wire version, same config) and reported its stage connected, so the plant
//!   starts against a whole ring or not at all. When the remote's liveliness token
//!   goes (process killed, link silent for `bridge.lease_ms`), the host bridge exits
//!   with [`LINK_LOST_EXIT`]: the supervisor reports the link loss and, with
//!   `on_stage_failure = "restart"`, starts it again, and it waits for the remote to
//!   come back. The plant's failsafe holds and brakes on its own periods meanwhile.

pub mod forward;
pub mod link;
pub mod wire;

/// Exit status of a bridge whose peer went away.
pub const LINK_LOST_EXIT: u8 = 4;

/// The services that cross the bridge when `stage` runs remotely: (to the remote,
/// from the remote).
pub fn split_services(stage: &str) -> anyhow::Result<(&'static str, &'static str)> {
    use asmc_cbf::names::suffix;
    match stage {
        "controller" => Ok((suffix::STATE, suffix::NOMINAL)),
        "cbf" => Ok((suffix::NOMINAL, suffix::SAFE)),
        "plant" => anyhow::bail!(
            "the plant cannot run remotely: it owns the clock and the robot (split the \
             controller or the cbf filter)"
        ),
        other => anyhow::bail!("unknown stage `{other}` (controller or cbf)"),
    }
}

/// Zenoh key of a ring service of run `run`.
pub fn key(run: &asmc_cbf::names::RunId, service: &str) -> String {
    run.service(service)
}
