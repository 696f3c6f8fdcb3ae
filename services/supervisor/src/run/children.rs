//! The rig's child processes: finding their binaries, starting them, signalling and reaping.

use rig_contract::ServiceId;
use std::ffi::OsString;
use std::os::fd::AsFd;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use crate::SupervisorError;

/// The cargo package that builds a service's binary.
pub fn package_of(service: ServiceId) -> &'static str {
    match service {
        ServiceId::Emulator => "rig-emulator",
        ServiceId::Sensors => "rig-sensors",
        ServiceId::MotorDriver => "rig-motor-driver",
        ServiceId::Plant => "rig-plant",
        ServiceId::Modulator => "rig-modulator",
        ServiceId::Supervisor => "rig-supervisor",
        ServiceId::Recorder => "rig-recorder",
    }
}

/// The directory of the running `rig` executable, where the services' binaries are.
pub fn bin_dir() -> Result<PathBuf, SupervisorError> {
    let exe = std::env::current_exe().map_err(|e| SupervisorError::Setup {
        what: "finding the rig executable".into(),
        reason: e.to_string(),
    })?;
    exe.parent()
        .map(Path::to_path_buf)
        .ok_or_else(|| SupervisorError::Setup {
            what: "finding the rig executable's directory".into(),
            reason: format!("{} has no parent directory", exe.display()),
        })
}

/// The binary of `service` in `dir`, or an error naming it and the command that builds it.
pub fn find_binary(dir: &Path, service: ServiceId) -> Result<PathBuf, SupervisorError> {
    let path = dir.join(service.name());
    if path.is_file() {
        return Ok(path);
    }
    let release = dir.file_name().is_some_and(|n| n == "release");
    Err(SupervisorError::MissingBinary {
        service: service.name(),
        path,
        build: format!(
            "cargo build{} -p {} --bin {}",
            if release { " --release" } else { "" },
            package_of(service),
            service.name()
        ),
    })
}

/// A started service process.
#[derive(Debug)]
pub struct ServiceChild {
    /// Which service.
    pub service: ServiceId,
    child: Child,
    /// Its exit status once reaped.
    pub exited: Option<ExitStatus>,
}

/// An exit status as "exit code 1" or "killed by signal 9 (SIGKILL)".
pub fn describe_status(s: &ExitStatus) -> String {
    if let Some(code) = s.code() {
        return format!("exit code {code}");
    }
    match s.signal() {
        Some(sig) => format!("killed by signal {sig} ({})", signal_name(sig)),
        None => s.to_string(),
    }
}

fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGINT => "SIGINT",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGHUP => "SIGHUP",
        _ => "signal",
    }
}

impl ServiceChild {
    /// Starts `binary` with `args`: in a process group of its own (a terminal's Ctrl-C
    /// reaches only the supervisor, which drives the safe state before it stops the
    /// services), with SIGTERM as its parent-death signal (a supervisor that is killed
    /// still stops its services), stdout to the supervisor's stderr.
    pub fn spawn(
        service: ServiceId,
        binary: &Path,
        args: &[OsString],
    ) -> Result<Self, SupervisorError> {
        let mut cmd = Command::new(binary);
        cmd.args(args).stdin(Stdio::null());
        if let Ok(fd) = std::io::stderr().as_fd().try_clone_to_owned() {
            cmd.stdout(Stdio::from(fd));
        }
        cmd.process_group(0);
        let parent = std::process::id();
        // SAFETY: the closure runs in the forked child before exec and only calls the
        // async-signal-safe prctl(2), getppid(2) and _exit(2).
        unsafe {
            cmd.pre_exec(move || {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                if libc::getppid() as u32 != parent {
                    libc::_exit(1);
                }
                Ok(())
            });
        }
        let child = cmd.spawn().map_err(|e| SupervisorError::Spawn {
            service: service.name(),
            path: binary.to_path_buf(),
            reason: e.to_string(),
        })?;
        Ok(Self {
            service,
            child,
            exited: None,
        })
    }

    /// Process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Reaps the process if it exited; returns its status (also on later calls).
    pub fn try_wait(&mut self) -> Option<ExitStatus> {
        if self.exited.is_none()
            && let Ok(Some(s)) = self.child.try_wait()
        {
            self.exited = Some(s);
        }
        self.exited
    }

    /// Sends a signal if the process has not been reaped.
    pub fn signal(&mut self, sig: i32) {
        if self.try_wait().is_none() {
            // SAFETY: kill(2) on our own child, not yet reaped (so the pid is still ours).
            unsafe { libc::kill(self.child.id() as libc::pid_t, sig) };
        }
    }
}

/// SIGTERM to every child still running, a bounded wait for them to exit, SIGKILL for the
/// stragglers (named in the returned list).
pub fn stop_all(children: &mut [ServiceChild], grace: Duration) -> Vec<&'static str> {
    for c in children.iter_mut() {
        c.signal(libc::SIGTERM);
    }
    let start = Instant::now();
    while children.iter_mut().any(|c| c.try_wait().is_none()) && start.elapsed() < grace {
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut killed = Vec::new();
    for c in children.iter_mut() {
        if c.try_wait().is_none() {
            c.signal(libc::SIGKILL);
            let _ = c.child.wait().map(|s| c.exited = Some(s));
            killed.push(c.service.name());
        }
    }
    killed
}
