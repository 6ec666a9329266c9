//! The serial link to the board: open the port, the handshake (Params -> Ack, checking
//! firmware version and parameter checksum), and one state/command exchange per period
//! with a deadline. Counts every bad frame, stale reply and timeout.
//!
//! The port is opened exclusively (TIOCEXCL + flock), so a port another program holds
//! is a clear "busy" error. A pty path opens the same way (`open_native`).

use crate::wire::{self, AsmcParams, CommandFrame, Decoder, Message, Params, StateFrame};
use serialport::{ClearBuffer, SerialPort, TTYPort};
use std::io::{Read, Write};
use std::time::{Duration, Instant};

/// Why the link could not be used.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("serial port {port} does not exist (is the board plugged in? `ls /dev/ttyACM* /dev/ttyUSB*` lists the candidates)")]
    NoSuchPort { port: String },
    #[error("{port} is not a serial port (a tty) but {what}")]
    NotATty { port: String, what: String },
    #[error("serial port {port} is busy (another program has it open): {detail}")]
    Busy { port: String, detail: String },
    #[error("opening serial port {port} at {baud} baud: {detail}")]
    Open {
        port: String,
        baud: u32,
        detail: String,
    },
    #[error("serial port {port}: {source}")]
    Io {
        port: String,
        source: std::io::Error,
    },
    #[error(
        "board on {port} did not acknowledge the parameters within {waited_ms} ms ({tries} tries): \
         expected an Ack frame of firmware protocol {want}, {came_back}; is it running this \
         firmware (`make -C firmware upload PORT={port}`), built with BAUD={baud}?"
    )]
    NoAck {
        port: String,
        baud: u32,
        waited_ms: u128,
        tries: u32,
        bad: u64,
        want: u16,
        /// What arrived instead, in words: nothing, or bytes that were no valid frame.
        came_back: String,
    },
    #[error("board on {port} runs firmware protocol version {got}, this gateway speaks {want}: reflash it (`make -C firmware upload PORT={port}`)")]
    Version { port: String, got: u16, want: u16 },
    #[error("board on {port} holds parameters with checksum {got:#06x}, but {want:#06x} was sent: the parameters did not arrive intact")]
    Checksum { port: String, got: u16, want: u16 },
}

/// Result of one exchange.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Reply {
    Command(CommandFrame),
    /// No reply with the state's seq before the deadline.
    Timeout,
}

/// Counters of the link (the `hil.*` report keys).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    pub sent: u64,
    pub replies: u64,
    pub timeouts: u64,
    /// Good frames with a seq other than the awaited one (late replies).
    pub stale_replies: u64,
    /// Good frames of a type the host does not expect here.
    pub unexpected: u64,
    /// Intact Acks and commands reporting [`wire::flags::WATCHDOG_TRIPPED`], awaited
    /// or not: the board reports each trip once, in its next reply of either kind, and
    /// that reply may be the Ack of a hand-back or arrive after its deadline.
    pub watchdog_trips: u64,
}

pub struct Link {
    port: TTYPort,
    name: String,
    baud: u32,
    pub decoder: Decoder,
    pub stats: LinkStats,
    inbox: std::collections::VecDeque<Message>,
    /// Bytes received since the port was opened, and the first [`FIRST_BYTES`] of them
    /// (to say what a board that never answers properly sent instead).
    pub rx_bytes: u64,
    first_rx: Vec<u8>,
}

/// How many of the first received bytes a [`Link`] keeps for error messages.
pub const FIRST_BYTES: usize = 16;

impl Link {
    /// Open `port` at `baud`, exclusively; input already buffered is dropped.
    pub fn open(port: &str, baud: u32) -> Result<Link, LinkError> {
        let meta = match std::fs::metadata(port) {
            Ok(m) => m,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(LinkError::NoSuchPort { port: port.into() })
            }
            Err(e) => {
                return Err(LinkError::Io {
                    port: port.into(),
                    source: e,
                })
            }
        };
        {
            use std::os::unix::fs::FileTypeExt;
            let t = meta.file_type();
            if !t.is_char_device() {
                let what = if t.is_dir() {
                    "a directory"
                } else if t.is_file() {
                    "a regular file"
                } else if t.is_block_device() {
                    "a block device"
                } else {
                    "a fifo or socket"
                };
                return Err(LinkError::NotATty {
                    port: port.into(),
                    what: what.into(),
                });
            }
        }
        let p = serialport::new(port, baud)
            .timeout(Duration::from_millis(1))
            .open_native()
            .map_err(|e| {
                let detail = e.to_string();
                let busy = matches!(
                    e.kind,
                    serialport::ErrorKind::Io(std::io::ErrorKind::WouldBlock)
                ) || detail.contains("busy")
                    || detail.contains("exclusive lock")
                    || detail.contains("temporarily unavailable")
                    || detail.contains("EWOULDBLOCK")
                    || detail.contains("EAGAIN");
                let not_tty =
                    matches!(e.kind, serialport::ErrorKind::Io(std::io::ErrorKind::Other))
                        && (detail.contains("Inappropriate ioctl") || detail.contains("ENOTTY"))
                        || detail.contains("Not a typewriter");
                if not_tty {
                    LinkError::NotATty {
                        port: port.into(),
                        what: format!("a device without tty settings ({detail})"),
                    }
                } else if busy {
                    LinkError::Busy {
                        port: port.into(),
                        detail,
                    }
                } else {
                    LinkError::Open {
                        port: port.into(),
                        baud,
                        detail,
                    }
                }
            })?;
        let _ = p.clear(ClearBuffer::All);
        Ok(Link {
            port: p,
            name: port.into(),
            baud,
            decoder: Decoder::new(),
            stats: LinkStats::default(),
            inbox: Default::default(),
            rx_bytes: 0,
            first_rx: Vec::new(),
        })
    }

    pub fn port_name(&self) -> &str {
        &self.name
    }

    fn io(&self, source: std::io::Error) -> LinkError {
        LinkError::Io {
            port: self.name.clone(),
            source,
        }
    }

    /// Write one frame (optionally preceded by a 0x00 sync mark that ends any partial
    /// frame the board holds).
    pub fn send(&mut self, msg: &Message, sync: bool) -> Result<(), LinkError> {
        let mut buf = Vec::with_capacity(wire::MAX_FRAME_BYTES + 1);
        if sync {
            buf.push(0);
        }
        buf.extend_from_slice(&wire::encode_vec(msg));
        self.port.write_all(&buf).map_err(|e| self.io(e))?;
        self.stats.sent += 1;
        Ok(())
    }

    /// Read until a message satisfying `want` arrives or `deadline` passes. Other good
    /// messages are handed to `skip` (for counting); bad frames are counted by the
    /// decoder.
    fn recv_until(
        &mut self,
        deadline: Instant,
        mut want: impl FnMut(&Message) -> bool,
        mut skip: impl FnMut(&mut LinkStats, &Message),
    ) -> Result<Option<Message>, LinkError> {
        let mut buf = [0u8; 256];
        loop {
            while let Some(m) = self.inbox.pop_front() {
                if want(&m) {
                    return Ok(Some(m));
                }
                skip(&mut self.stats, &m);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            self.port
                .set_timeout(deadline - now)
                .map_err(|e| LinkError::Io {
                    port: self.name.clone(),
                    source: e.into(),
                })?;
            match self.port.read(&mut buf) {
                Ok(0) => {}
                Ok(n) => {
                    self.rx_bytes += n as u64;
                    let keep = (FIRST_BYTES - self.first_rx.len()).min(n);
                    self.first_rx.extend_from_slice(&buf[..keep]);
                    let (inbox, stats) = (&mut self.inbox, &mut self.stats);
                    self.decoder.feed(&buf[..n], |r| {
                        if let Ok(m) = r {
                            let flags = match &m {
                                Message::Ack(a) => a.flags,
                                Message::Command(c) => c.flags,
                                _ => 0,
                            };
                            if flags & wire::flags::WATCHDOG_TRIPPED != 0 {
                                stats.watchdog_trips += 1;
                            }
                            inbox.push_back(m);
                        }
                    });
                }
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(self.io(e)),
            }
        }
    }

    /// Send the parameters and wait for a matching Ack; retried every `retry` until
    /// `timeout` (a real UNO resets when the port opens and its bootloader needs ~1-2 s).
    pub fn handshake(
        &mut self,
        asmc: &AsmcParams,
        seq: u32,
        timeout: Duration,
        retry: Duration,
    ) -> Result<wire::Ack, LinkError> {
        let start = Instant::now();
        let mut tries = 0;
        while start.elapsed() < timeout {
            tries += 1;
            let s = seq.wrapping_add(tries - 1);
            self.send(
                &Message::Params(Params {
                    seq: s,
                    asmc: *asmc,
                }),
                true,
            )?;
            let deadline = (Instant::now() + retry).min(start + timeout);
            let got = self.recv_until(
                deadline,
                |m| matches!(m, Message::Ack(a) if a.seq == s),
                |st, _| st.unexpected += 1,
            )?;
            if let Some(Message::Ack(a)) = got {
                if a.firmware_version != wire::FIRMWARE_VERSION {
                    return Err(LinkError::Version {
                        port: self.name.clone(),
                        got: a.firmware_version,
                        want: wire::FIRMWARE_VERSION,
                    });
                }
                if a.params_crc != asmc.checksum() {
                    return Err(LinkError::Checksum {
                        port: self.name.clone(),
                        got: a.params_crc,
                        want: asmc.checksum(),
                    });
                }
                return Ok(a);
            }
        }
        Err(LinkError::NoAck {
            port: self.name.clone(),
            baud: self.baud,
            waited_ms: start.elapsed().as_millis(),
            tries,
            bad: self.decoder.stats.bad_frames(),
            want: wire::FIRMWARE_VERSION,
            came_back: self.came_back(),
        })
    }

    /// What the port sent so far, in words (for [`LinkError::NoAck`]).
    pub fn came_back(&self) -> String {
        if self.rx_bytes == 0 {
            return "but nothing came back".into();
        }
        let hex: Vec<String> = self.first_rx.iter().map(|b| format!("{b:02x}")).collect();
        let good = self.decoder.stats.frames_ok;
        format!(
            "but {} bytes came back ({} bad frames, {good} valid frames of another kind; first: {}{}): \
             garbage like this is what a board at another baud or with other firmware sends",
            self.rx_bytes,
            self.decoder.stats.bad_frames(),
            hex.join(" "),
            if self.rx_bytes as usize > self.first_rx.len() { " ..." } else { "" }
        )
    }

    /// Send one state and wait for the command with the same seq until `deadline`.
    pub fn exchange(&mut self, state: &StateFrame, deadline: Instant) -> Result<Reply, LinkError> {
        self.send(&Message::State(*state), false)?;
        let seq = state.seq;
        let got = self.recv_until(
            deadline,
            |m| matches!(m, Message::Command(c) if c.seq == seq),
            |st, m| match m {
                Message::Command(_) => st.stale_replies += 1,
                _ => st.unexpected += 1,
            },
        )?;
        Ok(match got {
            Some(Message::Command(c)) => {
                self.stats.replies += 1;
                Reply::Command(c)
            }
            _ => {
                self.stats.timeouts += 1;
                Reply::Timeout
            }
        })
    }
}
