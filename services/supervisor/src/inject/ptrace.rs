//! `hang`: the ptrace of a service's main thread ([`Traced`]), and the process checks it needs.

/// A service's main thread held in a ptrace-stop by this thread (the `hang` fault). Only the
/// thread whose tid is the pid is traced; the process's other threads run on. Detached by
/// [`Traced::detach`] or on drop (and by the kernel if the tracer dies).
#[derive(Debug)]
pub struct Traced {
    /// The pid (= the main thread's tid).
    pub pid: i32,
    /// A signal the stop took from the thread (a signal-delivery-stop), given back at the
    /// detach; 0: none.
    signal: i32,
    /// The `waitpid` status of the stop that was consumed.
    status: i32,
    /// This process is also the tracee's parent (`rig up`): an exit is left to the parent's
    /// own reaping instead of being consumed here.
    parent: bool,
    detached: bool,
}

/// A numeric field of /proc/<pid>/status (`PPid`, `TracerPid`).
pub(super) fn proc_status_field(pid: i32, field: &str) -> Option<i32> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    text.lines()
        .find_map(|l| l.strip_prefix(field)?.strip_prefix(':'))
        .and_then(|v| v.trim().parse().ok())
}

/// Whether `pid` is a live process (not gone, not a zombie waiting for its parent).
pub(super) fn alive(pid: i32) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    let state = stat
        .rfind(')')
        .and_then(|i| stat[i + 1..].trim_start().chars().next());
    !matches!(state, None | Some('Z' | 'X'))
}

/// What allows tracing here (for an EPERM).
pub(super) fn ptrace_policy() -> String {
    match std::fs::read_to_string("/proc/sys/kernel/yama/ptrace_scope") {
        Ok(v) => format!(
            "kernel.yama.ptrace_scope = {} (0: any process of the same user, 1: only descendants, 2: only with CAP_SYS_PTRACE, 3: none)",
            v.trim()
        ),
        Err(_) => "no Yama LSM: a process of the same user, or CAP_SYS_PTRACE".into(),
    }
}

pub(super) fn ptrace_error(call: &str, pid: i32, e: &std::io::Error) -> String {
    match e.raw_os_error() {
        Some(libc::EPERM) => match proc_status_field(pid, "TracerPid") {
            Some(tracer) if tracer != 0 => {
                format!("{call}: {e}: it is already traced by pid {tracer}")
            }
            _ => format!(
                "{call}: {e}: this process may not trace it: tracing needs CAP_SYS_PTRACE (root) or a ptrace policy that allows it ({}); `rig up` traces its own children, `rig inject` traces a process that is not its child",
                ptrace_policy()
            ),
        },
        Some(libc::ESRCH) => {
            format!("{call}: {e}: no such process (or not stopped for this tracer)")
        }
        _ => format!("{call}: {e}"),
    }
}

impl Traced {
    /// Stops the main thread of `pid`: `PTRACE_SEIZE` (no options: a tracer that dies
    /// detaches, it does not kill), `PTRACE_INTERRUPT`, and at once the `waitpid(__WALL)`
    /// that consumes the resulting ptrace-stop, so that the parent's own reaping
    /// (`Child::try_wait`) never sees it. Err: the call that failed and why.
    pub fn stop_main_thread(pid: i32) -> Result<Self, String> {
        let parent = proc_status_field(pid, "PPid") == i32::try_from(std::process::id()).ok();
        let null = std::ptr::null_mut::<libc::c_void>();
        // SAFETY: ptrace(2) PTRACE_SEIZE takes no pointers here (addr unused, data = 0: no
        // options); it only attaches this thread as the tracer of the thread `pid`.
        if unsafe { libc::ptrace(libc::PTRACE_SEIZE, pid, null, null) } == -1 {
            return Err(ptrace_error(
                "PTRACE_SEIZE",
                pid,
                &std::io::Error::last_os_error(),
            ));
        }
        let mut t = Self {
            pid,
            signal: 0,
            status: 0,
            parent,
            detached: false,
        };
        // SAFETY: PTRACE_INTERRUPT of the thread just seized; addr and data unused.
        if unsafe { libc::ptrace(libc::PTRACE_INTERRUPT, pid, null, null) } == -1 {
            let e = std::io::Error::last_os_error();
            // Not stopped: PTRACE_DETACH cannot release it; the kernel does when the tracee
            // or this process ends.
            t.detached = true;
            return Err(ptrace_error("PTRACE_INTERRUPT", pid, &e));
        }
        if let Err(e) = t.wait_stop() {
            t.detached = true;
            return Err(e);
        }
        Ok(t)
    }

    /// Waits for the stop the interrupt causes and consumes it.
    fn wait_stop(&mut self) -> Result<(), String> {
        let pid_t = libc::id_t::try_from(self.pid).map_err(|_| format!("pid {}", self.pid))?;
        loop {
            // Look first without consuming (WNOWAIT): an exit must stay for the parent's
            // reaping when the parent is this process.
            // SAFETY: siginfo_t is plain data; all zeroes is a valid value.
            let mut info: libc::siginfo_t = unsafe { std::mem::zeroed() };
            // SAFETY: waitid(2) writes one siginfo_t into `info`, which outlives the call.
            let r = unsafe {
                libc::waitid(
                    libc::P_PID,
                    pid_t,
                    &mut info,
                    libc::WEXITED | libc::WSTOPPED | libc::WNOWAIT | libc::__WALL,
                )
            };
            if r == -1 {
                let e = std::io::Error::last_os_error();
                if e.kind() == std::io::ErrorKind::Interrupted {
                    continue;
                }
                return Err(format!(
                    "waitid(WNOWAIT | __WALL) after PTRACE_INTERRUPT: {e}"
                ));
            }
            if matches!(
                info.si_code,
                libc::CLD_EXITED | libc::CLD_KILLED | libc::CLD_DUMPED
            ) {
                if !self.parent {
                    // Not our child: taking the tracer's report hands the exit to its parent.
                    let mut status = 0;
                    // SAFETY: waitpid(2) writes one int into `status`.
                    unsafe { libc::waitpid(self.pid, &mut status, libc::WNOHANG | libc::__WALL) };
                }
                return Err("it exited before its main thread stopped".into());
            }
            let mut status = 0;
            // SAFETY: waitpid(2) writes one int into `status`, which outlives the call.
            let r = unsafe { libc::waitpid(self.pid, &mut status, libc::__WALL) };
            if r == -1 {
                let e = std::io::Error::last_os_error();
                if e.kind() == std::io::ErrorKind::Interrupted {
                    continue;
                }
                return Err(format!("waitpid(__WALL) after PTRACE_INTERRUPT: {e}"));
            }
            if !libc::WIFSTOPPED(status) {
                return Err(format!(
                    "it exited before its main thread stopped (wait status {status:#x})"
                ));
            }
            self.status = status;
            if (status >> 16) != libc::PTRACE_EVENT_STOP {
                // A signal-delivery-stop: the thread is stopped as well; the signal it was
                // about to take is given back at the detach.
                self.signal = libc::WSTOPSIG(status);
            }
            return Ok(());
        }
    }

    /// How the thread stopped (for the log).
    pub fn describe_stop(&self) -> String {
        let event = self.status >> 16;
        if event == libc::PTRACE_EVENT_STOP {
            format!("PTRACE_EVENT_STOP ({event}), consumed by waitpid(__WALL)")
        } else {
            format!(
                "signal-delivery-stop (signal {}, given back at the detach), consumed by waitpid(__WALL)",
                libc::WSTOPSIG(self.status)
            )
        }
    }

    /// `PTRACE_DETACH`: the thread runs again (with the signal its stop took, if any).
    /// `Ok(false)`: there was nothing to detach, the process had died (a SIGKILL ends the
    /// stop; its exit is left to its parent). Err: it could not be detached.
    pub fn detach(mut self) -> Result<bool, String> {
        self.release()
    }

    fn release(&mut self) -> Result<bool, String> {
        if std::mem::replace(&mut self.detached, true) {
            return Ok(true);
        }
        let null = std::ptr::null_mut::<libc::c_void>();
        let sig = self.signal as usize as *mut libc::c_void;
        // SAFETY: PTRACE_DETACH of this thread's tracee; data is a signal number (0: none)
        // passed in the pointer-sized argument, addr is unused.
        if unsafe { libc::ptrace(libc::PTRACE_DETACH, self.pid, null, sig) } == -1 {
            let e = std::io::Error::last_os_error();
            if !self.parent {
                // A killed tracee reports its death to the tracer first: take the report so
                // that its parent gets its own.
                let mut status = 0;
                // SAFETY: waitpid(2) writes one int into `status`.
                unsafe { libc::waitpid(self.pid, &mut status, libc::WNOHANG | libc::__WALL) };
            }
            if e.raw_os_error() == Some(libc::ESRCH) && !alive(self.pid) {
                return Ok(false);
            }
            return Err(ptrace_error("PTRACE_DETACH", self.pid, &e));
        }
        Ok(true)
    }
}

impl Drop for Traced {
    fn drop(&mut self) {
        if let Err(e) = self.release() {
            tracing::warn!("rig: detaching pid {}: {e}", self.pid);
        }
    }
}
