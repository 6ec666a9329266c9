//! What goes over Zenoh: every payload is
//!
//! ```text
//! WIRE_VERSION (one byte) | postcard(value)
//! ```
//!
//! never the `#[repr(C)]` memory of a message. postcard writes the fields in declaration
//! order (`u64`/`u32` as LEB128 varints, `u8` as one byte, `f64` as eight little-endian
//! bytes: exact, so a split run's numbers equal a local run's bit for bit). A change of
//! any message's fields changes these bytes: the pinned vector in the tests fails, and
//! [`WIRE_VERSION`] must go up with it. A peer of another version is refused in the
//! handshake with both versions named ([`WireError::Version`]).
//!
//! Keys (`<id>` is the run id): `<id>/<service>` for the ring's messages (`state`,
//! `nominal`, `safe`), `<id>/bridge/hello` for the handshake (a query: [`Hello`] out,
//! [`Welcome`] or a plain-text refusal back), `<id>/bridge/alive/host` and
//! `<id>/bridge/alive/remote` for the two sides' liveliness tokens, `<id>/bridge/end`
//! for the host's notice that the run ended (a query the remote answers, then ends
//! instead of reconnecting).

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// Version of this encoding (the first byte of every payload).
pub const WIRE_VERSION: u8 = 3;

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    #[error("an empty payload")]
    Empty,
    #[error("the peer speaks wire version {got}, this bridge version {want} (build both sides from one release)")]
    Version { got: u8, want: u8 },
    #[error("a malformed payload: {0}")]
    Malformed(String),
}

/// `version | postcard(value)`.
pub fn encode<T: Serialize>(value: &T) -> Vec<u8> {
    encode_as(WIRE_VERSION, value)
}

/// [`encode`] with a chosen version byte (the version-mismatch test's peer).
pub fn encode_as<T: Serialize>(version: u8, value: &T) -> Vec<u8> {
    let mut out = vec![version];
    // postcard into a Vec fails only on types serde cannot express (none here).
    out.extend(postcard::to_stdvec(value).expect("the wire types serialise"));
    out
}

/// Check the version byte, then decode the rest (all of it: trailing bytes are an
/// error).
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, WireError> {
    let (&v, body) = bytes.split_first().ok_or(WireError::Empty)?;
    if v != WIRE_VERSION {
        return Err(WireError::Version {
            got: v,
            want: WIRE_VERSION,
        });
    }
    let (value, rest) =
        postcard::take_from_bytes(body).map_err(|e| WireError::Malformed(e.to_string()))?;
    if !rest.is_empty() {
        return Err(WireError::Malformed(format!(
            "{} trailing bytes",
            rest.len()
        )));
    }
    Ok(value)
}

/// Remote -> host, the handshake's query.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Hello {
    /// The stage the remote runs (`controller`, `cbf`).
    pub stage: String,
    /// Hash of the remote's own config (`asmc_cbf::bridge::config_hash` of the
    /// scenario's TOML) when it was given one; `None`: it takes the host's.
    pub config_hash: Option<u64>,
}

/// Host -> remote, the handshake's answer: the config as run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Welcome {
    pub config_toml: String,
    pub config_hash: u64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use asmc_cbf::msg::{Nominal, Safe, State};

    #[test]
    fn messages_round_trip_exactly() {
        let s = State {
            seq: 12,
            stamp_ns: 99,
            t_s: 0.24,
            x_m: 1.0 / 3.0,
            y_m: -0.0,
            theta_rad: f64::MIN_POSITIVE,
            applied_v_mps: 1e-300,
            applied_w_radps: -7.5,
        };
        let back: State = decode(&encode(&s)).unwrap();
        assert_eq!(back, s);
        assert_eq!(back.y_m.to_bits(), (-0.0f64).to_bits());
        let mut n = Nominal::reply(
            &s,
            &asmc_cbf::RefSample::default(),
            asmc_cbf::Command::new(0.5, f64::NAN),
            [1.0, 2.0],
            [3.0, 4.0],
        );
        n.stamps.bridge_out_ns = 5;
        let nb: Nominal = decode(&encode(&n)).unwrap();
        assert_eq!(nb.stamps, n.stamps);
        assert!(nb.w_radps.is_nan());
        let mut safe = Safe::reply(&n);
        safe.h[63] = 0.125;
        safe.n_obstacles = 64;
        let sb: Safe = decode(&encode(&safe)).unwrap();
        assert_eq!(sb.h, safe.h);
        assert_eq!(sb.n_obstacles, 64);
    }

    #[test]
    fn the_state_encoding_is_pinned() {
        // Fails when State's fields change: bump WIRE_VERSION with the new bytes.
        let s = State {
            seq: 300,
            stamp_ns: 1,
            t_s: 1.0,
            ..State::default()
        };
        let mut want = vec![WIRE_VERSION, 0xac, 0x02, 0x01];
        want.extend(1.0f64.to_le_bytes());
        want.extend([0u8; 40]);
        assert_eq!(encode(&s), want);
    }

    #[test]
    fn another_version_and_garbage_are_refused() {
        let s = State::default();
        let e = decode::<State>(&encode_as(WIRE_VERSION + 1, &s)).unwrap_err();
        assert_eq!(
            e,
            WireError::Version {
                got: WIRE_VERSION + 1,
                want: WIRE_VERSION
            }
        );
        assert!(e.to_string().contains("wire version"));
        assert_eq!(decode::<State>(&[]).unwrap_err(), WireError::Empty);
        assert!(matches!(
            decode::<State>(&[WIRE_VERSION, 1, 2]),
            Err(WireError::Malformed(_))
        ));
        let mut long = encode(&s);
        long.push(0);
        assert!(matches!(
            decode::<State>(&long),
            Err(WireError::Malformed(_))
        ));
    }
}
