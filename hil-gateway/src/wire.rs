//! The serial wire format between the gateway and the board firmware.
//!
//! A frame on the wire is
//!
//! ```text
//! COBS( postcard(Envelope { body: &[u8], crc16: [u8; 2] }) ) 0x00
//!        = COBS( varint(len) | body | crc_lo crc_hi )       0x00
//! body = postcard(Message)
//! ```
//!
//! - `body` is the postcard encoding of one [`Message`]: a varint enum tag, then the
//!   fields in order (`u32`/`u16` as LEB128 varints, `u8` as one byte, `f32` as four
//!   little-endian bytes). The firmware (`firmware/src/wire.c`) encodes and decodes
//!   exactly these bytes; `firmware/test/vectors.h`, written by [`crate::vectors`],
//!   pins them for both sides.
//! - `crc16` is CRC-16/IBM-3740 (poly 0x1021, init 0xFFFF, no reflection; avr-libc's
//!   `_crc_xmodem_update` from init 0xFFFF) over `body`, little-endian.
//! - COBS (consistent overhead byte stuffing) removes every zero byte, so `0x00` only
//!   ends a frame and a receiver resynchronises at the next zero after any garbage.
//!   The host decodes partial reads with postcard's [`CobsAccumulator`].
//! - Every message carries a sequence number: the board answers a [`StateFrame`] with a
//!   [`CommandFrame`] of the same `seq`, and [`Params`] with an [`Ack`] of the same
//!   `seq`.

use postcard::accumulator::{CobsAccumulator, FeedResult};
use serde::{Deserialize, Serialize};

/// Firmware protocol version the host expects in [`Ack::firmware_version`]; the same
/// number is `FW_VERSION` in `firmware/src/wire.h` (a test checks both agree).
pub const FIRMWARE_VERSION: u16 = 3;

/// Largest frame on the wire, delimiter included, that either side accepts. The
/// board's receive buffer has this size; anything longer is an oversized frame.
pub const MAX_FRAME_BYTES: usize = 64;

/// CRC-16/IBM-3740 (a.k.a. CCITT-FALSE).
pub const CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);

/// [`CommandFrame::flags`] and [`Ack::flags`] bits.
pub mod flags {
    /// No valid frame for `watchdog_ms`: the board set its output to zero. Reported in
    /// the first reply after the trip.
    pub const WATCHDOG_TRIPPED: u8 = 1 << 0;
    /// A state arrived before any parameters: the output is zero.
    pub const NO_PARAMS: u8 = 1 << 1;
    /// The board dropped at least one bad frame since its last reply.
    pub const RX_ERROR: u8 = 1 << 2;
    /// `|c + ex|` was below `c_ex_min` and the eq. 42 divisor was held (the guard).
    pub const GUARD_ACTIVE: u8 = 1 << 3;
    /// An input or the result was not finite: the output is zero and the gains were
    /// not updated.
    pub const NON_FINITE: u8 = 1 << 4;
}

/// [`StateFrame::flags`] bits (host -> board).
pub mod state_flags {
    /// Freeze adaptation this period: the board computes the command with its current
    /// gains and skips the eq. 40-41 update (for a safety layer that binds or a command
    /// that saturates). The gateway sends 0 unless told otherwise.
    pub const FREEZE_ADAPTATION: u8 = 1 << 0;
}

/// ASMC parameters as the board holds them (eq. 27-43; [`asmc_cbf::config::AsmcConfig`]
/// in f32), plus the gains to start from and the board's watchdog.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AsmcParams {
    /// lambda1, 1/s (eq. 43).
    pub lambda1: f32,
    /// lambda2, 1/s (eq. 42).
    pub lambda2: f32,
    /// c, m/rad (eq. 28).
    pub c: f32,
    /// gamma1, gamma2: adaptation rates (eq. 40-41).
    pub gamma1: f32,
    pub gamma2: f32,
    /// Smallest |c + ex| used as the eq. 42 divisor, m.
    pub c_ex_min: f32,
    /// Boundary layer phi (0 = sign(s), the paper).
    pub boundary_layer: f32,
    /// Leakage sigma (0 = off, the paper).
    pub leakage: f32,
    /// Cap on each adaptive gain; 0 = no cap (the paper).
    pub rho_max: f32,
    /// Eq. 43's `w ey` uses `w` clipped to `+-w_clip`, rad/s; 0 = unclipped (the
    /// paper; `controller.asmc.clip_w_in_v`).
    pub w_clip: f32,
    /// Period of the adaptive-law Euler step, s (the run's `1 / rate_hz`; sent once
    /// here rather than in every [`StateFrame`]).
    pub dt_s: f32,
    /// Adaptive gains to start from `[rho1, rho2]` (0 at the first connect; the host's
    /// current gains when it reconnects after a takeover, so nothing jumps).
    pub rho_init: [f32; 2],
    /// No valid frame for this long and the board's output goes to zero, ms.
    pub watchdog_ms: u16,
}

/// Host -> board at connect: the controller parameters from the config.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Params {
    pub seq: u32,
    pub asmc: AsmcParams,
}

/// Board -> host: answer to [`Params`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Ack {
    /// The `seq` of the [`Params`] acknowledged.
    pub seq: u32,
    /// Protocol version of the firmware ([`FIRMWARE_VERSION`]).
    pub firmware_version: u16,
    /// CRC-16 of the board's own re-encoding of the [`AsmcParams`] it now holds; equals
    /// [`AsmcParams::checksum`] of what the host sent when both agree.
    pub params_crc: u16,
    pub flags: u8,
}

/// Host -> board each period: what the ASMC needs (eq. 7-9, 27-43), in f32. The
/// period `dt` is in [`AsmcParams::dt_s`], not here.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StateFrame {
    /// The plant's tick, low 16 bits (a varint of at most 3 bytes; replies are
    /// matched within one period, so wrapping every 65536 periods is harmless).
    pub seq: u16,
    /// Position error in the world frame, reference minus measured: Xd - X, Yd - Y
    /// (m). The difference is taken in f64 before narrowing, which keeps it exact
    /// where f32 positions far from the origin would not; the board needs nothing else
    /// of the positions (eq. 7-8 rotate this).
    pub dx_m: f32,
    pub dy_m: f32,
    /// Reference heading thd (rad).
    pub thd_rad: f32,
    /// Reference velocity in the world frame, `vd cos thd` and `vd sin thd` (m/s):
    /// the board gets `vd cos eth` and `vd sin eth` (eq. 42-43) by rotating it with the
    /// `cos th`, `sin th` it needs for eq. 7-8 anyway, instead of a second sin/cos.
    pub vxd_mps: f32,
    pub vyd_mps: f32,
    /// Reference turn rate wd (rad/s).
    pub wd_radps: f32,
    /// Measured heading, wrapped to [-pi, pi) by the host before narrowing to f32.
    pub theta_rad: f32,
    /// [`state_flags`] bits (0: a plain step).
    pub flags: u8,
}

impl StateFrame {
    /// The frame for tick `seq` (low 16 bits kept) at reference sample `r` and
    /// measured `pose`: narrowed to f32, theta wrapped first, no flags. The gateway and
    /// the firmware's test vectors both build frames here.
    pub fn new(seq: u64, r: &asmc_cbf::RefSample, pose: &asmc_cbf::Pose) -> Self {
        StateFrame {
            seq: seq as u16,
            dx_m: (r.x_m - pose.x_m) as f32,
            dy_m: (r.y_m - pose.y_m) as f32,
            thd_rad: r.theta_rad as f32,
            vxd_mps: (r.v_mps * r.theta_rad.cos()) as f32,
            vyd_mps: (r.v_mps * r.theta_rad.sin()) as f32,
            wd_radps: r.w_radps as f32,
            theta_rad: asmc_cbf::geometry::wrap_angle(pose.theta_rad) as f32,
            flags: 0,
        }
    }
}

/// Board -> host each period: the nominal command and the board's own telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CommandFrame {
    /// The `seq` of the [`StateFrame`] this answers.
    pub seq: u16,
    /// Nominal command (eq. 42-43), not saturated.
    pub v_mps: f32,
    pub w_radps: f32,
    /// Adaptive gains after this step's update (the ones the next step uses).
    pub rho1: f32,
    pub rho2: f32,
    /// Cycles of the controller step, measured by the board on Timer1 at clk/1
    /// (saturates at 65535 = 4.1 ms at 16 MHz, far above any step).
    pub step_cycles: u16,
    /// Bad frames the board has dropped since reset (saturates at 65535).
    pub rx_errors: u16,
    /// [`flags`] bits.
    pub flags: u8,
}

/// Every message of the protocol. The enum tag is the first byte of the body.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Message {
    Params(Params),
    Ack(Ack),
    State(StateFrame),
    Command(CommandFrame),
}

impl Message {
    pub fn seq(&self) -> u32 {
        match self {
            Message::Params(m) => m.seq,
            Message::Ack(m) => m.seq,
            Message::State(m) => m.seq.into(),
            Message::Command(m) => m.seq.into(),
        }
    }
}

impl AsmcParams {
    /// CRC-16 of the postcard encoding of these parameters: what the board reports in
    /// [`Ack::params_crc`] after re-encoding the values it stored.
    pub fn checksum(&self) -> u16 {
        let mut buf = [0u8; MAX_FRAME_BYTES];
        match postcard::to_slice(self, &mut buf) {
            Ok(b) => CRC16.checksum(b),
            Err(_) => 0, // cannot happen: the encoding is at most 51 bytes
        }
    }
}

impl AsmcParams {
    /// The config's ASMC parameters in f32 for the board, for a loop of period `dt_s`
    /// and a robot whose yaw rate is limited to `+-w_max_radps` (`plant.w_max_radps`).
    pub fn from_config(
        a: &asmc_cbf::config::AsmcConfig,
        w_max_radps: f64,
        rho_init: [f64; 2],
        watchdog_ms: u16,
        dt_s: f64,
    ) -> Self {
        Self {
            lambda1: a.lambda1 as f32,
            lambda2: a.lambda2 as f32,
            c: a.c as f32,
            gamma1: a.gamma1 as f32,
            gamma2: a.gamma2 as f32,
            c_ex_min: a.c_ex_min as f32,
            boundary_layer: a.boundary_layer as f32,
            leakage: a.leakage as f32,
            rho_max: a.rho_max.unwrap_or(0.0) as f32,
            w_clip: a.yaw_clip_radps(w_max_radps).unwrap_or(0.0) as f32,
            dt_s: dt_s as f32,
            rho_init: [rho_init[0] as f32, rho_init[1] as f32],
            watchdog_ms,
        }
    }
}

/// What postcard puts around the body: a length-prefixed byte string and the CRC.
#[derive(Serialize, Deserialize)]
struct Envelope<'a> {
    #[serde(borrow)]
    body: &'a [u8],
    crc16: [u8; 2],
}

/// Encoding failed (only when the output buffer is too small).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("frame does not fit in {capacity} bytes")]
pub struct EncodeError {
    pub capacity: usize,
}

/// Encode `msg` as one complete frame (COBS, trailing `0x00` included) into `out`;
/// returns the used prefix.
pub fn encode<'a>(msg: &Message, out: &'a mut [u8]) -> Result<&'a mut [u8], EncodeError> {
    let capacity = out.len();
    let mut body = [0u8; MAX_FRAME_BYTES];
    let body = postcard::to_slice(msg, &mut body).map_err(|_| EncodeError { capacity })?;
    let crc = CRC16.checksum(body).to_le_bytes();
    let env = Envelope { body, crc16: crc };
    postcard::to_slice_cobs(&env, out).map_err(|_| EncodeError { capacity })
}

/// Encode into a fresh vector (tests, vectors, the link).
pub fn encode_vec(msg: &Message) -> Vec<u8> {
    let mut buf = [0u8; 2 * MAX_FRAME_BYTES];
    match encode(msg, &mut buf) {
        Ok(b) => b.to_vec(),
        Err(_) => Vec::new(), // cannot happen: every message fits in MAX_FRAME_BYTES
    }
}

/// Why a received frame was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The frame's CRC does not match its body.
    #[error("CRC mismatch")]
    Crc,
    /// Not a valid COBS/postcard frame (bad stuffing, length, tag, field, or trailing
    /// bytes).
    #[error("malformed frame")]
    Malformed,
    /// Longer than [`MAX_FRAME_BYTES`]; dropped up to its delimiter.
    #[error("oversized frame (more than {MAX_FRAME_BYTES} bytes)")]
    Oversized,
}

/// Counters of what the decoder saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeStats {
    pub frames_ok: u64,
    pub crc_errors: u64,
    pub malformed: u64,
    pub oversized: u64,
}

impl DecodeStats {
    pub fn bad_frames(&self) -> u64 {
        self.crc_errors + self.malformed + self.oversized
    }
}

/// Decodes frames from a byte stream read in arbitrary chunks. Never panics: every
/// input either completes a frame, is buffered, or is counted as a bad frame.
pub struct Decoder {
    acc: CobsAccumulator<MAX_FRAME_BYTES>,
    /// Bytes buffered since the last delimiter (to skip empty frames, `0x00 0x00`,
    /// which senders use as a resynchronisation mark).
    pending: usize,
    /// Dropping the tail of an oversized frame until its delimiter.
    discarding: bool,
    pub stats: DecodeStats,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    pub const fn new() -> Self {
        Self {
            acc: CobsAccumulator::new(),
            pending: 0,
            discarding: false,
            stats: DecodeStats {
                frames_ok: 0,
                crc_errors: 0,
                malformed: 0,
                oversized: 0,
            },
        }
    }

    /// Forget any partial frame (after reopening the port).
    pub fn reset(&mut self) {
        self.acc = CobsAccumulator::new();
        self.pending = 0;
        self.discarding = false;
    }

    /// Feed received bytes; `on_frame` gets every complete frame, good or bad, in order.
    pub fn feed(
        &mut self,
        mut input: &[u8],
        mut on_frame: impl FnMut(Result<Message, FrameError>),
    ) {
        while !input.is_empty() {
            if self.discarding {
                match input.iter().position(|&b| b == 0) {
                    Some(n) => {
                        input = &input[n + 1..];
                        self.discarding = false;
                        self.pending = 0;
                    }
                    None => return,
                }
                continue;
            }
            let zero = input.iter().position(|&b| b == 0);
            if zero == Some(0) && self.pending == 0 {
                input = &input[1..]; // empty frame: a sync mark, not an error
                continue;
            }
            let before = input.len();
            let result = match self.acc.feed_ref::<Envelope>(input) {
                FeedResult::Consumed => {
                    self.pending += before;
                    return;
                }
                FeedResult::OverFull(rest) => {
                    let used = before - rest.len();
                    // Overflowed before reaching a delimiter: skip to the next one.
                    self.discarding = !input[..used].contains(&0);
                    input = rest;
                    Err(FrameError::Oversized)
                }
                FeedResult::DeserError(rest) => {
                    input = rest;
                    Err(FrameError::Malformed)
                }
                FeedResult::Success { data, remaining } => {
                    // postcard ignores bytes after the envelope; we refuse them, so
                    // one frame has exactly one encoding (as on the board).
                    let wire_len = self.pending + before - remaining.len();
                    input = remaining;
                    if wire_len != encoded_len(data.body.len()) {
                        Err(FrameError::Malformed)
                    } else {
                        check_envelope(&data)
                    }
                }
            };
            self.pending = 0;
            match &result {
                Ok(_) => self.stats.frames_ok += 1,
                Err(FrameError::Crc) => self.stats.crc_errors += 1,
                Err(FrameError::Malformed) => self.stats.malformed += 1,
                Err(FrameError::Oversized) => self.stats.oversized += 1,
            }
            on_frame(result);
        }
    }
}

/// Bytes on the wire (COBS overhead and delimiter included) of a frame whose body has
/// `body_len` bytes.
pub const fn encoded_len(body_len: usize) -> usize {
    let varint = if body_len < 128 { 1 } else { 2 };
    let raw = varint + body_len + 2;
    raw + 1 + raw / 254 + 1
}

fn check_envelope(env: &Envelope<'_>) -> Result<Message, FrameError> {
    if CRC16.checksum(env.body).to_le_bytes() != env.crc16 {
        return Err(FrameError::Crc);
    }
    match postcard::take_from_bytes::<Message>(env.body) {
        Ok((msg, [])) => Ok(msg),
        _ => Err(FrameError::Malformed),
    }
}

/// Decode exactly one complete frame (tests and vectors).
pub fn decode_one(frame: &[u8]) -> Result<Message, FrameError> {
    let mut d = Decoder::new();
    let mut out = None;
    d.feed(frame, |r| {
        if out.is_none() {
            out = Some(r);
        }
    });
    out.unwrap_or(Err(FrameError::Malformed))
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn sample_state() -> StateFrame {
        StateFrame {
            seq: 300,
            dx_m: 0.1,
            dy_m: -0.1,
            thd_rad: 1.5707964,
            vxd_mps: 0.0,
            vyd_mps: 1.5,
            wd_radps: 0.33333334,
            theta_rad: 1.5,
            flags: 0,
        }
    }

    #[test]
    fn frames_round_trip_and_contain_one_zero_at_the_end() {
        let m = Message::State(sample_state());
        let f = encode_vec(&m);
        assert_eq!(f.iter().filter(|&&b| b == 0).count(), 1);
        assert_eq!(*f.last().unwrap(), 0);
        assert_eq!(decode_one(&f), Ok(m));
    }

    #[test]
    fn decoder_reassembles_frames_split_at_every_byte() {
        let a = encode_vec(&Message::State(sample_state()));
        let b = encode_vec(&Message::Ack(Ack {
            seq: 7,
            firmware_version: FIRMWARE_VERSION,
            params_crc: 0xBEEF,
            flags: 0,
        }));
        let stream = [a.clone(), b.clone()].concat();
        for cut in 0..stream.len() {
            let mut d = Decoder::new();
            let mut got = Vec::new();
            d.feed(&stream[..cut], |r| got.push(r));
            d.feed(&stream[cut..], |r| got.push(r));
            assert_eq!(got.len(), 2, "cut at {cut}");
            assert!(got.iter().all(|r| r.is_ok()), "cut at {cut}: {got:?}");
        }
    }

    #[test]
    fn a_flipped_bit_is_a_counted_bad_frame_and_the_next_frame_still_decodes() {
        let good = encode_vec(&Message::State(sample_state()));
        for byte in 0..good.len() - 1 {
            for bit in 0..8 {
                let mut bad = good.clone();
                bad[byte] ^= 1 << bit;
                let mut d = Decoder::new();
                let mut got = Vec::new();
                d.feed(&bad, |r| got.push(r));
                d.feed(&[0], |r| got.push(r)); // a flip to 0 splits the frame in two
                d.feed(&good, |r| got.push(r));
                assert_eq!(got.last(), Some(&Ok(Message::State(sample_state()))));
                let bad_seen = got.iter().filter(|r| r.is_err()).count() as u64;
                assert!(bad_seen >= 1, "byte {byte} bit {bit}: {got:?}");
                assert_eq!(d.stats.bad_frames(), bad_seen);
                assert_eq!(d.stats.frames_ok, 1, "byte {byte} bit {bit}");
            }
        }
    }

    #[test]
    fn oversized_frame_is_counted_once_and_resyncs() {
        let good = encode_vec(&Message::State(sample_state()));
        let mut stream = vec![0x55u8; 3 * MAX_FRAME_BYTES];
        stream.push(0);
        stream.extend_from_slice(&good);
        for chunk in [1usize, 7, 64, stream.len()] {
            let mut d = Decoder::new();
            let mut got = Vec::new();
            for c in stream.chunks(chunk) {
                d.feed(c, |r| got.push(r));
            }
            assert_eq!(
                got,
                vec![
                    Err(FrameError::Oversized),
                    Ok(Message::State(sample_state()))
                ],
                "chunk {chunk}"
            );
        }
    }

    #[test]
    fn truncated_frame_is_malformed_and_empty_frames_are_ignored() {
        let good = encode_vec(&Message::State(sample_state()));
        let mut stream = good[..good.len() / 2].to_vec();
        stream.extend_from_slice(&[0, 0, 0]);
        stream.extend_from_slice(&good);
        let mut d = Decoder::new();
        let mut got = Vec::new();
        d.feed(&stream, |r| got.push(r));
        assert_eq!(got.len(), 2, "{got:?}");
        assert!(got[0].is_err());
        assert_eq!(got[1], Ok(Message::State(sample_state())));
    }

    #[test]
    fn params_checksum_changes_with_any_parameter() {
        let base = AsmcParams::from_config(&Default::default(), 2.0, [0.0, 0.0], 100, 0.02);
        let mut other = base;
        other.lambda1 += 1e-3;
        assert_ne!(base.checksum(), other.checksum());
        assert_eq!(base.checksum(), base.checksum());
    }
}
