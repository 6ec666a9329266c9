//! The Zenoh session of one bridge: peer mode, multicast and gossip scouting off (the
//! two bridges find each other only through the configured endpoint), the link lease
//! of `[bridge] lease_ms`, and for `tls/` endpoints Zenoh's own TLS with mutual
//! authentication (`enable_mtls`: the listener refuses a peer without a certificate
//! signed by `root_ca`; the connecting side checks the listener's name).

use anyhow::{anyhow, bail, Context, Result};
use asmc_cbf::bridge::{endpoint_problem, Endpoint, Proto, TlsFiles};
use std::time::Duration;
use zenoh::Wait;

/// Listen (the host) or connect (the remote).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Listen,
    Connect,
}

/// What a session needs.
#[derive(Debug, Clone)]
pub struct LinkSpec {
    pub side: Side,
    pub endpoint: String,
    pub insecure: bool,
    pub tls: Option<TlsFiles>,
    pub lease_ms: u64,
    /// Connect side: give up after this long.
    pub timeout: Duration,
}

fn set(c: &mut zenoh::Config, key: &str, json: &str) -> Result<()> {
    c.insert_json5(key, json)
        .map_err(|e| anyhow!("zenoh config {key} = {json}: {e}"))
}

fn quoted(s: &str) -> String {
    serde_json::Value::String(s.to_string()).to_string()
}

/// The Zenoh config of `spec` (the security rule checked first).
pub fn config(spec: &LinkSpec) -> Result<zenoh::Config> {
    if let Some(m) = endpoint_problem(&spec.endpoint, spec.insecure, spec.tls.is_some()) {
        bail!("{m}");
    }
    let ep = Endpoint::parse(&spec.endpoint).map_err(|m| anyhow!(m))?;
    let mut c = zenoh::Config::default();
    set(&mut c, "mode", "\"peer\"")?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(&mut c, "scouting/gossip/enabled", "false")?;
    set(
        &mut c,
        "transport/link/tx/lease",
        &spec.lease_ms.to_string(),
    )?;
    set(&mut c, "transport/link/tx/keep_alive", "4")?;
    // No shared memory between the peers: the whole point is another domain.
    let _ = c.insert_json5("transport/shared_memory/enabled", "false");
    let loc = quoted(&ep.locator());
    match spec.side {
        Side::Listen => {
            set(&mut c, "listen/endpoints", &format!("[{loc}]"))?;
            set(&mut c, "listen/exit_on_failure", "true")?;
        }
        Side::Connect => {
            set(&mut c, "listen/endpoints", "[]")?;
            set(&mut c, "connect/endpoints", &format!("[{loc}]"))?;
            set(
                &mut c,
                "connect/timeout_ms",
                &spec.timeout.as_millis().max(1).to_string(),
            )?;
            set(&mut c, "connect/exit_on_failure", "true")?;
        }
    }
    if ep.proto == Proto::Tls {
        let t = spec
            .tls
            .as_ref()
            .ok_or_else(|| anyhow!("tls endpoint without certificates"))?;
        for f in [&t.root_ca, &t.cert, &t.key] {
            if !std::path::Path::new(f).is_file() {
                bail!("TLS file {f} does not exist");
            }
        }
        let tls = "transport/link/tls";
        set(
            &mut c,
            &format!("{tls}/root_ca_certificate"),
            &quoted(&t.root_ca),
        )?;
        set(
            &mut c,
            &format!("{tls}/listen_certificate"),
            &quoted(&t.cert),
        )?;
        set(
            &mut c,
            &format!("{tls}/listen_private_key"),
            &quoted(&t.key),
        )?;
        set(
            &mut c,
            &format!("{tls}/connect_certificate"),
            &quoted(&t.cert),
        )?;
        set(
            &mut c,
            &format!("{tls}/connect_private_key"),
            &quoted(&t.key),
        )?;
        set(&mut c, &format!("{tls}/enable_mtls"), "true")?;
        set(&mut c, &format!("{tls}/verify_name_on_connect"), "true")?;
    }
    Ok(c)
}

/// Open the session of `spec`. A connect that does not succeed within the timeout
/// (nobody listening, TLS refused) is an error naming the endpoint.
pub fn open(spec: &LinkSpec) -> Result<zenoh::Session> {
    let c = config(spec)?;
    let what = match spec.side {
        Side::Listen => "listening on",
        Side::Connect => "connecting to",
    };
    zenoh::open(c)
        .wait()
        .map_err(|e| anyhow!("{e}"))
        .with_context(|| {
            format!(
                "opening a Zenoh session {what} {} (within {:.1} s)",
                spec.endpoint,
                spec.timeout.as_secs_f64()
            )
        })
}
