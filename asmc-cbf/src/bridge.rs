//! `[bridge]`: a split run (`runtime run --split controller`), where a stage runs in
//! another iceoryx2 domain, on this host or another, joined to the ring by two Zenoh
//! peers (the `zenoh-bridge` process of the `bridge` crate). This module is the schema
//! and its checks only; the Zenoh side is in `bridge/`.
//!
//! Nobody gets in by default: the host's bridge listens on a loopback address. A
//! non-local endpoint must be `tls/...` with the certificates in `[bridge.tls]`; a
//! plain `tcp/...` one on a non-local address is refused unless `insecure = true`.

use serde::{Deserialize, Serialize};
use std::net::IpAddr;

/// `[bridge]` (optional; the defaults are a loopback-only bridge).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BridgeConfig {
    /// Zenoh endpoint the host's bridge listens on, `tcp/HOST:PORT` or
    /// `tls/HOST:PORT`. Port 0 (the default, `tcp/127.0.0.1:0`): `runtime run
    /// --split` picks a free port on this host.
    #[serde(default = "d_listen")]
    pub listen: String,
    /// Accept a plain `tcp/` endpoint on a non-local address (anyone who reaches the
    /// port can drive the robot). Default false.
    #[serde(default)]
    pub insecure: bool,
    /// Zenoh's link lease, ms: a peer silent this long counts as gone (the run
    /// reports the link loss). Default 1000, range [100, 60000]. The plant's failsafe
    /// does not wait for it: it holds, then brakes, after its own periods.
    #[serde(default = "d_lease")]
    pub lease_ms: u64,
    /// Certificates for `tls/` endpoints (mutual TLS: both peers present a
    /// certificate signed by `root_ca`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tls: Option<TlsFiles>,
}

/// `[bridge.tls]`: PEM files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsFiles {
    /// The CA that signed the peers' certificates.
    pub root_ca: String,
    /// This peer's certificate and private key.
    pub cert: String,
    pub key: String,
}

fn d_listen() -> String {
    "tcp/127.0.0.1:0".to_string()
}
fn d_lease() -> u64 {
    1000
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            listen: d_listen(),
            insecure: false,
            lease_ms: d_lease(),
            tls: None,
        }
    }
}

/// Transport of an endpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Proto {
    Tcp,
    Tls,
}

/// A parsed `tcp/HOST:PORT` or `tls/HOST:PORT` endpoint.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint {
    pub proto: Proto,
    pub host: String,
    pub port: u16,
}

impl Endpoint {
    pub fn parse(s: &str) -> Result<Endpoint, String> {
        let (proto, rest) = s
            .split_once('/')
            .ok_or_else(|| format!("`{s}` must look like tcp/HOST:PORT or tls/HOST:PORT"))?;
        let proto = match proto {
            "tcp" => Proto::Tcp,
            "tls" => Proto::Tls,
            other => {
                return Err(format!(
                    "`{s}`: transport `{other}` is not supported (tcp or tls)"
                ))
            }
        };
        let (host, port) = rest
            .rsplit_once(':')
            .ok_or_else(|| format!("`{s}` has no :PORT"))?;
        let port: u16 = port
            .parse()
            .map_err(|_| format!("`{s}`: port `{port}` is not a number in [0, 65535]"))?;
        let host = host.trim_start_matches('[').trim_end_matches(']');
        if host.is_empty() {
            return Err(format!("`{s}` has no host"));
        }
        Ok(Endpoint {
            proto,
            host: host.to_string(),
            port,
        })
    }

    /// The host is a loopback address (127.0.0.0/8, ::1, `localhost`).
    pub fn is_local(&self) -> bool {
        self.host == "localhost" || self.host.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
    }

    /// Zenoh's locator text.
    pub fn locator(&self) -> String {
        let proto = match self.proto {
            Proto::Tcp => "tcp",
            Proto::Tls => "tls",
        };
        if self.host.contains(':') {
            format!("{proto}/[{}]:{}", self.host, self.port)
        } else {
            format!("{proto}/{}:{}", self.host, self.port)
        }
    }
}

/// Why `endpoint` may not be used with these security settings (`None`: it may).
/// The same rule holds for the host's `listen` and a remote stage's `--connect`.
pub fn endpoint_problem(endpoint: &str, insecure: bool, has_tls: bool) -> Option<String> {
    let e = match Endpoint::parse(endpoint) {
        Ok(e) => e,
        Err(m) => return Some(m),
    };
    match e.proto {
        Proto::Tcp if !e.is_local() && !insecure => Some(format!(
            "`{endpoint}` is plain TCP on a non-local address: anyone who reaches it could \
             drive the robot. Use tls/{}:{} with [bridge.tls] certificates, or set \
             insecure = true if the network is yours alone",
            e.host, e.port
        )),
        Proto::Tls if !has_tls => Some(format!(
            "`{endpoint}` is TLS: it needs the certificates (root_ca, cert, key) of \
             [bridge.tls]"
        )),
        _ => None,
    }
}

impl BridgeConfig {
    /// Field errors, as `(field, message)`.
    pub fn problems(&self) -> Vec<(String, String)> {
        let mut out = Vec::new();
        if let Some(m) = endpoint_problem(&self.listen, self.insecure, self.tls.is_some()) {
            out.push(("bridge.listen".to_string(), m));
        }
        if !(100..=60_000).contains(&self.lease_ms) {
            out.push((
                "bridge.lease_ms".to_string(),
                format!("must be in [100, 60000], got {}", self.lease_ms),
            ));
        }
        if let Some(t) = &self.tls {
            for (k, v) in [("root_ca", &t.root_ca), ("cert", &t.cert), ("key", &t.key)] {
                if v.trim().is_empty() {
                    out.push((format!("bridge.tls.{k}"), "must name a PEM file".into()));
                }
            }
        }
        out
    }
}

/// FNV-1a, 64 bit: the config hash the two bridges compare in their handshake (a
/// remote stage built from another config is refused).
pub fn config_hash(text: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_listens_on_loopback_and_is_valid() {
        let b = BridgeConfig::default();
        assert!(Endpoint::parse(&b.listen).unwrap().is_local());
        assert!(b.problems().is_empty(), "{:?}", b.problems());
    }

    #[test]
    fn plain_tcp_on_a_non_local_address_needs_insecure() {
        let m = endpoint_problem("tcp/0.0.0.0:7447", false, false).unwrap();
        assert!(m.contains("insecure = true") && m.contains("tls/"), "{m}");
        assert!(endpoint_problem("tcp/192.168.1.5:7447", true, false).is_none());
        assert!(endpoint_problem("tcp/[::1]:7447", false, false).is_none());
        assert!(endpoint_problem("tcp/localhost:7447", false, false).is_none());
    }

    #[test]
    fn tls_needs_the_certificates() {
        let m = endpoint_problem("tls/10.0.0.2:7447", false, false).unwrap();
        assert!(m.contains("[bridge.tls]"), "{m}");
        assert!(endpoint_problem("tls/10.0.0.2:7447", false, true).is_none());
    }

    #[test]
    fn bad_endpoints_say_the_form() {
        for bad in [
            "127.0.0.1:7447",
            "udp/127.0.0.1:1",
            "tcp/127.0.0.1",
            "tcp/:80",
            "tcp/h:x",
        ] {
            assert!(Endpoint::parse(bad).is_err(), "{bad}");
        }
        let e = Endpoint::parse("tls/[::1]:9").unwrap();
        assert_eq!(e.locator(), "tls/[::1]:9");
    }

    #[test]
    fn the_hash_tells_configs_apart() {
        assert_eq!(config_hash("a"), config_hash("a"));
        assert_ne!(config_hash("rate_hz = 50"), config_hash("rate_hz = 51"));
    }
}
