//! A fault-injecting serial proxy for tests: sits between the gateway and the board
//! (board pty <-> a fresh pty the gateway opens) and corrupts frames on demand, in each
//! direction independently: random-byte frames, bit flips, truncated and oversized
//! frames, or silence. [`FaultProxy::set`] chooses what happens to the board's replies
//! (board -> host), [`FaultProxy::set_to_board`] what happens to the gateway's frames
//! (host -> board: states and parameters). It counts what it did per direction
//! ([`FaultProxy::counts`], [`FaultProxy::to_board_counts`]) so tests can check that
//! every bad frame was counted by its receiver.
//!
//! A frame is the bytes up to and including a `0x00`. Empty frames (a lone `0x00`, the
//! resynchronisation mark the gateway sends before its parameters) carry nothing; they
//! are passed in every mode and not counted. Every frame counted as `corrupted` is one
//! the wire decoder refuses (checked with [`crate::wire::decode_one`]), so a receiver
//! must drop exactly one frame for each.

use crate::wire;
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// What happens to the frames of one direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    Pass,
    /// Insert a frame of random non-zero bytes before every frame (which stays intact).
    RandomFrame,
    /// Flip one bit of every frame (never into a `0x00`, which would split it).
    BitFlip,
    /// Cut every frame in half (delimiter kept).
    Truncate,
    /// Replace every frame by 100 non-zero bytes and a delimiter.
    Oversize,
    /// Drop every frame.
    Silent,
}

/// What the proxy did to the frames of one direction.
#[derive(Debug, Default)]
pub struct ProxyCounts {
    /// Frames passed intact (with [`Fault::RandomFrame`], the intact frame after the
    /// injected one).
    pub forwarded: AtomicU64,
    /// Frames replaced by a bad frame (bit flip, truncation, oversize).
    pub corrupted: AtomicU64,
    /// Random frames inserted.
    pub injected: AtomicU64,
    /// Frames not passed at all.
    pub dropped: AtomicU64,
}

/// A copy of [`ProxyCounts`] at one moment.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    pub forwarded: u64,
    pub corrupted: u64,
    pub injected: u64,
    pub dropped: u64,
}

impl Counts {
    /// Bad frames the receiver saw: corrupted and injected ones.
    pub fn bad(&self) -> u64 {
        self.corrupted + self.injected
    }

    /// Frames the sender sent (each one is forwarded, corrupted or dropped).
    pub fn sent(&self) -> u64 {
        self.forwarded + self.corrupted + self.dropped
    }
}

impl ProxyCounts {
    pub fn snapshot(&self) -> Counts {
        Counts {
            forwarded: self.forwarded.load(Ordering::SeqCst),
            corrupted: self.corrupted.load(Ordering::SeqCst),
            injected: self.injected.load(Ordering::SeqCst),
            dropped: self.dropped.load(Ordering::SeqCst),
        }
    }
}

pub struct FaultProxy {
    path: String,
    to_host_fault: Arc<Mutex<Fault>>,
    to_board_fault: Arc<Mutex<Fault>>,
    /// Board -> host (the board's replies).
    pub counts: Arc<ProxyCounts>,
    /// Host -> board (the gateway's states and parameters).
    pub to_board_counts: Arc<ProxyCounts>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// A new pseudo-terminal: `(master fd, slave fd, slave path)`, both fds owned by the
/// caller. Shared by the proxy, `hil-gateway bench`'s bare-pty floor and the tests' fake
/// boards.
pub fn openpty() -> std::io::Result<(i32, i32, String)> {
    let (mut m, mut s) = (0, 0);
    let mut name = [0 as libc::c_char; 128];
    // SAFETY: openpty writes two fds and a NUL-terminated name into our buffers.
    let r = unsafe {
        libc::openpty(
            &mut m,
            &mut s,
            name.as_mut_ptr(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    if r != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: openpty NUL-terminated it.
    let name = unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) }
        .to_string_lossy()
        .into_owned();
    Ok((m, s, name))
}

/// [`openpty`] with the slave in raw mode and the master non-blocking.
fn raw_pty() -> std::io::Result<(i32, i32, String)> {
    let (m, s, name) = openpty()?;
    // SAFETY: `s` is an open tty; termios is plain data.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        libc::tcgetattr(s, &mut t);
        libc::cfmakeraw(&mut t);
        libc::tcsetattr(s, libc::TCSANOW, &t);
        libc::fcntl(
            m,
            libc::F_SETFL,
            libc::fcntl(m, libc::F_GETFL) | libc::O_NONBLOCK,
        );
    }
    Ok((m, s, name))
}

/// Write all of `b` to a non-blocking fd, waiting while it is full; gives up when the
/// other end is gone (so the proxy can always be stopped).
fn write_all(fd: i32, mut b: &[u8], stop: &AtomicBool) {
    while !b.is_empty() && !stop.load(Ordering::SeqCst) {
        // SAFETY: writing from a valid slice to an open fd.
        let n = unsafe { libc::write(fd, b.as_ptr().cast(), b.len()) };
        if n > 0 {
            b = &b[n as usize..];
            continue;
        }
        let e = std::io::Error::last_os_error();
        if n < 0
            && !matches!(
                e.kind(),
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::Interrupted
            )
        {
            return;
        }
        std::thread::sleep(std::time::Duration::from_micros(200));
    }
}

/// One direction of the proxy: reassembles frames and applies its fault to each.
struct Direction {
    fault: Arc<Mutex<Fault>>,
    counts: Arc<ProxyCounts>,
    frame: Vec<u8>,
    rng: u64,
}

impl Direction {
    fn new(fault: Arc<Mutex<Fault>>, counts: Arc<ProxyCounts>, seed: u64) -> Self {
        Direction {
            fault,
            counts,
            frame: Vec::new(),
            rng: seed,
        }
    }

    fn rand(&mut self) -> u64 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        self.rng
    }

    /// Bytes read from one side, written (as the fault decides) to `out`.
    fn feed(&mut self, bytes: &[u8], out: i32, stop: &AtomicBool) {
        for &b in bytes {
            self.frame.push(b);
            if b == 0 {
                let frame = std::mem::take(&mut self.frame);
                self.frame_done(&frame, out, stop);
            }
        }
    }

    /// A bit flip that the decoder refuses and that keeps the frame one frame (no new
    /// `0x00`). CRC-16 catches every single-bit error in the body; a flip in a COBS
    /// code byte or the length can, rarely, still leave a frame that decodes, so the
    /// result is checked and another bit flipped until it does not.
    fn bit_flip(&mut self, frame: &[u8]) -> Vec<u8> {
        let mut f = frame.to_vec();
        let body = f.len() - 1; // the delimiter stays
        loop {
            let i = (self.rand() as usize) % body;
            let mut bit = (self.rand() % 8) as u32;
            if f[i] ^ (1 << bit) == 0 {
                bit = (bit + 1) % 8; // f[i] is that one bit: flip another one
            }
            f[i] ^= 1 << bit;
            if wire::decode_one(&f).is_err() {
                return f;
            }
        }
    }

    fn frame_done(&mut self, frame: &[u8], out: i32, stop: &AtomicBool) {
        if frame.len() == 1 {
            // A sync mark (empty frame): nothing to corrupt, not counted.
            write_all(out, frame, stop);
            return;
        }
        let mode = *self.fault.lock().unwrap_or_else(|e| e.into_inner());
        let c = self.counts.clone();
        // Counted before writing: once the receiver can react, the count is visible.
        match mode {
            Fault::Pass => {
                c.forwarded.fetch_add(1, Ordering::SeqCst);
                write_all(out, frame, stop);
            }
            Fault::RandomFrame => {
                let n = 8 + self.rand() % 40;
                let mut g: Vec<u8> = (0..n).map(|_| (self.rand() % 255 + 1) as u8).collect();
                g.push(0);
                g.extend_from_slice(frame);
                c.injected.fetch_add(1, Ordering::SeqCst);
                c.forwarded.fetch_add(1, Ordering::SeqCst);
                write_all(out, &g, stop);
            }
            Fault::BitFlip => {
                let f = self.bit_flip(frame);
                c.corrupted.fetch_add(1, Ordering::SeqCst);
                write_all(out, &f, stop);
            }
            Fault::Truncate => {
                let mut f = frame[..frame.len() / 2].to_vec();
                f.push(0);
                c.corrupted.fetch_add(1, Ordering::SeqCst);
                write_all(out, &f, stop);
            }
            Fault::Oversize => {
                let mut f = vec![0x5Au8; 100];
                f.push(0);
                c.corrupted.fetch_add(1, Ordering::SeqCst);
                write_all(out, &f, stop);
            }
            Fault::Silent => {
                c.dropped.fetch_add(1, Ordering::SeqCst);
            }
        }
    }
}

impl FaultProxy {
    /// Proxy the board at `board_pty`; the gateway opens [`FaultProxy::path`]. Both
    /// directions start in [`Fault::Pass`].
    pub fn start(board_pty: &str) -> std::io::Result<FaultProxy> {
        let board = serialport::new(board_pty, crate::budget::DEFAULT_BAUD)
            .open_native()
            .map_err(std::io::Error::other)?;
        let (master, slave, path) = raw_pty()?;
        let to_host_fault = Arc::new(Mutex::new(Fault::Pass));
        let to_board_fault = Arc::new(Mutex::new(Fault::Pass));
        let counts = Arc::new(ProxyCounts::default());
        let to_board_counts = Arc::new(ProxyCounts::default());
        let stop = Arc::new(AtomicBool::new(false));
        let mut up = Direction::new(
            to_board_fault.clone(),
            to_board_counts.clone(),
            0x2545_F491_4F6C_DD1D,
        );
        let mut down = Direction::new(to_host_fault.clone(), counts.clone(), 0x9E37_79B9_7F4A_7C15);
        let s2 = stop.clone();
        let thread = std::thread::spawn(move || {
            let bfd = board.as_raw_fd();
            // SAFETY: plain fcntl on an fd we own.
            unsafe {
                libc::fcntl(
                    bfd,
                    libc::F_SETFL,
                    libc::fcntl(bfd, libc::F_GETFL) | libc::O_NONBLOCK,
                )
            };
            let mut buf = [0u8; 512];
            while !s2.load(Ordering::SeqCst) {
                let mut fds = [
                    libc::pollfd {
                        fd: bfd,
                        events: libc::POLLIN,
                        revents: 0,
                    },
                    libc::pollfd {
                        fd: master,
                        events: libc::POLLIN,
                        revents: 0,
                    },
                ];
                // SAFETY: two valid pollfds.
                unsafe { libc::poll(fds.as_mut_ptr(), 2, 20) };
                // host -> board
                // SAFETY: reading into our buffer from an open fd.
                let n = unsafe { libc::read(master, buf.as_mut_ptr().cast(), buf.len()) };
                if n > 0 {
                    up.feed(&buf[..n as usize], bfd, &s2);
                }
                // board -> host
                // SAFETY: reading into our buffer from an open fd.
                let n = unsafe { libc::read(bfd, buf.as_mut_ptr().cast(), buf.len()) };
                if n > 0 {
                    down.feed(&buf[..n as usize], master, &s2);
                }
            }
            // SAFETY: closing fds we own.
            unsafe {
                libc::close(master);
                libc::close(slave);
            }
            drop(board);
        });
        Ok(FaultProxy {
            path,
            to_host_fault,
            to_board_fault,
            counts,
            to_board_counts,
            stop,
            thread: Some(thread),
        })
    }

    /// The pty the gateway opens.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// What happens to board -> host frames (the board's replies) from now on.
    pub fn set(&self, f: Fault) {
        *self.to_host_fault.lock().unwrap_or_else(|e| e.into_inner()) = f;
    }

    /// What happens to host -> board frames (the gateway's states and parameters) from
    /// now on; independent of [`FaultProxy::set`].
    pub fn set_to_board(&self, f: Fault) {
        *self
            .to_board_fault
            .lock()
            .unwrap_or_else(|e| e.into_inner()) = f;
    }
}

impl Drop for FaultProxy {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
