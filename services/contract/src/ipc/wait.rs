//! [`wait_any`]: sleeping on several [`Waitable`]s (readers, plain file descriptors) at once.

use std::os::fd::RawFd;
use std::time::{Duration, Instant};

use super::IpcError;

/// Most objects [`wait_any`] waits on at once.
pub const MAX_WAITABLES: usize = 64;

/// Something [`wait_any`] can sleep on: a file descriptor that becomes readable, and a check
/// whether it is ready.
pub trait Waitable {
    /// The descriptor to poll for `POLLIN`.
    fn poll_fd(&self) -> RawFd;
    /// Tells whether data is available now, consuming the pending wake-ups if `fd_readable`:
    /// the descriptor was reported readable (always `false` before the first sleep).
    fn check_ready(&self, fd_readable: bool) -> Result<bool, IpcError>;
}

/// A plain file descriptor (a CAN socket, a pipe, a timerfd) for [`wait_any`]: ready when
/// readable. Reading it is the caller's business.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FdWaitable(pub RawFd);

impl Waitable for FdWaitable {
    fn poll_fd(&self) -> RawFd {
        self.0
    }
    fn check_ready(&self, fd_readable: bool) -> Result<bool, IpcError> {
        Ok(fd_readable)
    }
}

/// Which of the objects given to [`wait_any`] are ready (bit i = object i).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReadySet(pub u64);

impl ReadySet {
    /// Object `i` is ready.
    pub fn is_ready(self, i: usize) -> bool {
        i < 64 && self.0 & (1 << i) != 0
    }
    /// Any object is ready (`false`: the timeout passed).
    pub fn any(self) -> bool {
        self.0 != 0
    }
    /// Indices of the ready objects.
    pub fn iter(self) -> impl Iterator<Item = usize> {
        (0..64).filter(move |&i| self.is_ready(i))
    }
}

/// Sleeps until at least one of `items` is ready or `timeout` passed, in one `ppoll` over all
/// their descriptors (nanosecond timeout); returns which are ready (empty on timeout). If some
/// are ready at once, one non-blocking poll completes the set without sleeping; zero timeout
/// checks once. A signal (EINTR) only makes it re-check.
pub fn wait_any(items: &[&dyn Waitable], timeout: Duration) -> Result<ReadySet, IpcError> {
    if items.len() > MAX_WAITABLES {
        return Err(IpcError::TooManyWaitables { count: items.len() });
    }
    let mut fds = [libc::pollfd {
        fd: -1,
        events: libc::POLLIN,
        revents: 0,
    }; MAX_WAITABLES];
    for (pfd, w) in fds.iter_mut().zip(items) {
        pfd.fd = w.poll_fd();
    }
    let fds = &mut fds[..items.len()];
    let start = Instant::now();
    let mut readable = 0u64;
    let mut polled = false;
    loop {
        let mut ready = 0u64;
        for (i, w) in items.iter().enumerate() {
            if w.check_ready(readable & (1 << i) != 0)? {
                ready |= 1 << i;
            }
        }
        if ready != 0 {
            if !polled && items.len() > 1 {
                // Complete the set: plain descriptors only tell through a poll.
                readable = poll_fds(fds, Duration::ZERO)?.unwrap_or(0);
                polled = true;
                continue;
            }
            return Ok(ReadySet(ready));
        }
        let elapsed = start.elapsed();
        if elapsed >= timeout {
            return Ok(ReadySet(0));
        }
        // EINTR: re-check with nothing readable.
        readable = poll_fds(fds, timeout - elapsed)?.unwrap_or(0);
        polled = true;
    }
}

/// One `ppoll`: the readable mask, `None` on EINTR.
fn poll_fds(fds: &mut [libc::pollfd], timeout: Duration) -> Result<Option<u64>, IpcError> {
    let ts = libc::timespec {
        tv_sec: timeout.as_secs().min(i32::MAX as u64) as libc::time_t,
        tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
    };
    for pfd in fds.iter_mut() {
        pfd.revents = 0;
    }
    // SAFETY: `fds` is a valid array of `fds.len()` pollfds, `ts` a valid timespec, and the
    // signal mask is not changed.
    let r = unsafe {
        libc::ppoll(
            fds.as_mut_ptr(),
            fds.len() as libc::nfds_t,
            &ts,
            std::ptr::null(),
        )
    };
    if r < 0 {
        let e = std::io::Error::last_os_error();
        if e.raw_os_error() == Some(libc::EINTR) {
            return Ok(None);
        }
        return Err(IpcError::Wait {
            domain: String::new(),
            topic: "",
            stage: "ppoll",
            source: rig_core::cause(e),
        });
    }
    let mut readable = 0u64;
    for (i, pfd) in fds.iter().enumerate() {
        if pfd.revents & libc::POLLNVAL != 0 {
            return Err(IpcError::NotOpen {
                fd: pfd.fd,
                index: i,
            });
        }
        if pfd.revents & (libc::POLLIN | libc::POLLERR | libc::POLLHUP) != 0 {
            readable |= 1 << i;
        }
    }
    Ok(Some(readable))
}
