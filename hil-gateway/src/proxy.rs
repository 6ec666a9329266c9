//! A fault-injecting serial proxy for tests: sits between the gateway and the board
//! (board pty <-> a fresh pty the gateway opens) and corrupts the board's replies on
//! demand: random-byte frames, bit flips, truncated and oversized frames, or silence.
//! It counts what it did so tests can check that every bad frame was counted.

use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// What happens to board -> host frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    Pass,
    /// Insert a frame of random non-zero bytes before every reply (the reply is intact).
    RandomFrame,
    /// Flip one bit of every reply.
    BitFlip,
    /// Cut every reply in half (delimiter kept).
    Truncate,
    /// Replace every reply by 100 non-zero bytes and a delimiter.
    Oversize,
    /// Drop every reply.
    Silent,
}

#[derive(Debug, Default)]
pub struct ProxyCounts {
    pub forwarded: AtomicU64,
    pub corrupted: AtomicU64,
    pub injected: AtomicU64,
    pub dropped: AtomicU64,
}

pub struct FaultProxy {
    path: String,
    fault: Arc<Mutex<Fault>>,
    pub counts: Arc<ProxyCounts>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

fn raw_pty() -> std::io::Result<(i32, i32, String)> {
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
    // SAFETY: openpty NUL-terminated it.
    let name = unsafe { std::ffi::CStr::from_ptr(name.as_ptr()) }
        .to_string_lossy()
        .into_owned();
    Ok((m, s, name))
}

fn write_all(fd: i32, mut b: &[u8]) {
    while !b.is_empty() {
        // SAFETY: writing from a valid slice to an open fd.
        let n = unsafe { libc::write(fd, b.as_ptr().cast(), b.len()) };
        if n <= 0 {
            std::thread::sleep(std::time::Duration::from_micros(200));
            continue;
        }
        b = &b[n as usize..];
    }
}

impl FaultProxy {
    /// Proxy the board at `board_pty`; the gateway opens [`FaultProxy::path`].
    pub fn start(board_pty: &str) -> std::io::Result<FaultProxy> {
        let board = serialport::new(board_pty, 115_200)
            .open_native()
            .map_err(std::io::Error::other)?;
        let (master, slave, path) = raw_pty()?;
        let fault = Arc::new(Mutex::new(Fault::Pass));
        let counts = Arc::new(ProxyCounts::default());
        let stop = Arc::new(AtomicBool::new(false));
        let (f2, c2, s2) = (fault.clone(), counts.clone(), stop.clone());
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
            let mut frame = Vec::new();
            let mut buf = [0u8; 512];
            let mut rng: u64 = 0x9E37_79B9_7F4A_7C15;
            let mut rand = move || {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                rng
            };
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
                // host -> board: pass through
                // SAFETY: reading into our buffer from open fds.
                let n = unsafe { libc::read(master, buf.as_mut_ptr().cast(), buf.len()) };
                if n > 0 {
                    write_all(bfd, &buf[..n as usize]);
                }
                let n = unsafe { libc::read(bfd, buf.as_mut_ptr().cast(), buf.len()) };
                if n <= 0 {
                    continue;
                }
                for &b in &buf[..n as usize] {
                    frame.push(b);
                    if b != 0 {
                        continue;
                    }
                    let mode = *f2.lock().unwrap_or_else(|e| e.into_inner());
                    match mode {
                        Fault::Pass => {
                            write_all(master, &frame);
                            c2.forwarded.fetch_add(1, Ordering::SeqCst);
                        }
                        Fault::RandomFrame => {
                            let mut g: Vec<u8> = (0..(8 + rand() % 40))
                                .map(|_| (rand() % 255 + 1) as u8)
                                .collect();
                            g.push(0);
                            write_all(master, &g);
                            write_all(master, &frame);
                            c2.injected.fetch_add(1, Ordering::SeqCst);
                            c2.forwarded.fetch_add(1, Ordering::SeqCst);
                        }
                        Fault::BitFlip => {
                            let mut f = frame.clone();
                            let i = (rand() as usize) % (f.len() - 1);
                            f[i] ^= 1 << (rand() % 8);
                            if f[i] == 0 {
                                f[i] = 0x01; // keep it one frame: a flip to 0 would split it
                            }
                            write_all(master, &f);
                            c2.corrupted.fetch_add(1, Ordering::SeqCst);
                        }
                        Fault::Truncate => {
                            let mut f = frame[..frame.len() / 2].to_vec();
                            f.push(0);
                            write_all(master, &f);
                            c2.corrupted.fetch_add(1, Ordering::SeqCst);
                        }
                        Fault::Oversize => {
                            let mut f = vec![0x5Au8; 100];
                            f.push(0);
                            write_all(master, &f);
                            c2.corrupted.fetch_add(1, Ordering::SeqCst);
                        }
                        Fault::Silent => {
                            c2.dropped.fetch_add(1, Ordering::SeqCst);
                        }
                    }
                    frame.clear();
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
            fault,
            counts,
            stop,
            thread: Some(thread),
        })
    }

    /// The pty the gateway opens.
    pub fn path(&self) -> &str {
        &self.path
    }

    pub fn set(&self, f: Fault) {
        *self.fault.lock().unwrap_or_else(|e| e.into_inner()) = f;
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
