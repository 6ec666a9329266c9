//! Time for the live loop, on CLOCK_MONOTONIC in ns (the clock every stamp uses):
//! an absolute-deadline sleep and a wait for a file descriptor (an iceoryx2 listener)
//! that gives up at an absolute deadline.
//!
//! Deadlines are absolute (`start + k * period`, STYLE 15): a late wake-up never
//! shifts the following ticks.

use asmc_cbf::msg::now_ns;

fn timespec_of(ns: u64) -> libc::timespec {
    libc::timespec {
        tv_sec: (ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (ns % 1_000_000_000) as libc::c_long,
    }
}

/// Sleep until CLOCK_MONOTONIC reaches `deadline_ns` (`clock_nanosleep` with
/// `TIMER_ABSTIME`, restarted after signals). Returns how late it woke, ns.
pub fn sleep_until(deadline_ns: u64) -> u64 {
    let ts = timespec_of(deadline_ns);
    loop {
        // SAFETY: `ts` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            break;
        }
    }
    now_ns().saturating_sub(deadline_ns)
}

/// What [`wait_readable_until`] saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// The descriptor is readable.
    Ready,
    /// The deadline passed.
    Timeout,
    /// A signal interrupted the wait (the caller checks its stop flag).
    Interrupted,
}

/// Wait until `fd` is readable or CLOCK_MONOTONIC reaches `deadline_ns` (`ppoll`,
/// nanosecond timeout on the high-resolution timer).
pub fn wait_readable_until(fd: i32, deadline_ns: u64) -> Wake {
    let now = now_ns();
    if now >= deadline_ns {
        // Still report readiness without blocking.
        return poll_once(fd, Some(0));
    }
    poll_once(fd, Some(deadline_ns - now))
}

/// Wait until `fd` is readable, at most `timeout_ns` (None: for ever).
pub fn poll_once(fd: i32, timeout_ns: Option<u64>) -> Wake {
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ts = timeout_ns.map(timespec_of);
    let tsp = ts
        .as_ref()
        .map_or(std::ptr::null(), |t| t as *const libc::timespec);
    // SAFETY: one valid pollfd, a valid or null timespec, no signal mask change.
    let rc = unsafe { libc::ppoll(&mut pfd, 1, tsp, std::ptr::null()) };
    if rc > 0 {
        Wake::Ready
    } else if rc == 0 {
        Wake::Timeout
    } else {
        Wake::Interrupted
    }
}

/// Wait until any of `fds` is readable or `deadline_ns` passes; returns the readable
/// ones' indices (empty on timeout or signal).
pub fn wait_any_until(fds: &[i32], deadline_ns: u64) -> Vec<usize> {
    let mut pfds: Vec<libc::pollfd> = fds
        .iter()
        .map(|&fd| libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    let ts = timespec_of(deadline_ns.saturating_sub(now_ns()));
    // SAFETY: `pfds` is a valid array of its length; valid timespec.
    let rc = unsafe {
        libc::ppoll(
            pfds.as_mut_ptr(),
            pfds.len() as libc::nfds_t,
            &ts,
            std::ptr::null(),
        )
    };
    if rc <= 0 {
        return Vec::new();
    }
    pfds.iter()
        .enumerate()
        .filter(|(_, p)| p.revents != 0)
        .map(|(i, _)| i)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleep_until_never_returns_early() {
        let d = now_ns() + 2_000_000;
        sleep_until(d);
        assert!(now_ns() >= d);
    }

    #[test]
    fn a_past_deadline_does_not_block() {
        let (r, w) = {
            let mut fds = [0i32; 2];
            // SAFETY: valid array of two ints.
            assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
            (fds[0], fds[1])
        };
        assert_eq!(wait_readable_until(r, now_ns()), Wake::Timeout);
        // SAFETY: writing one byte from a valid buffer to a valid pipe end.
        assert_eq!(unsafe { libc::write(w, b"x".as_ptr().cast(), 1) }, 1);
        assert_eq!(
            wait_readable_until(r, now_ns() + 1_000_000_000),
            Wake::Ready
        );
        assert!(wait_any_until(&[w, r], now_ns() + 1_000_000).contains(&1));
        // SAFETY: closing the two descriptors we opened.
        unsafe {
            libc::close(r);
            libc::close(w);
        }
    }
}
