//! The [`ServiceStatus`] heartbeat: the counters a service's loop updates ([`LiveStats`]) and
//! the thread that publishes them every [`HEARTBEAT_PERIOD`].

use std::sync::Arc;
use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::Duration;

use rig_contract::ipc::Writer;
use rig_contract::{ServiceId, ServiceStateCode, ServiceStatus, Stamp};

/// How often the heartbeat is published.
pub const HEARTBEAT_PERIOD: Duration = Duration::from_millis(100);

/// Counters a service's loop updates and its heartbeat publishes (relaxed atomics: a few ns).
#[derive(Debug, Default)]
pub struct LiveStats {
    iterations: AtomicU64,
    published: AtomicU64,
    rejected: AtomicU64,
    state: AtomicU8,
}

impl LiveStats {
    /// One more main-loop iteration.
    pub fn iteration(&self) {
        self.iterations.fetch_add(1, Ordering::Relaxed);
    }
    /// `n` more messages published.
    pub fn published(&self, n: u64) {
        self.published.fetch_add(n, Ordering::Relaxed);
    }
    /// Sets the rejected-inputs counter.
    pub fn set_rejected(&self, n: u64) {
        self.rejected.store(n, Ordering::Relaxed);
    }
    /// `n` more inputs rejected.
    pub fn rejected(&self, n: u64) {
        self.rejected.fetch_add(n, Ordering::Relaxed);
    }
    /// Sets the lifecycle state.
    pub fn set_state(&self, s: ServiceStateCode) {
        self.state.store(s as u8, Ordering::Relaxed);
    }
    fn snapshot(&self, service: ServiceId) -> ServiceStatus {
        ServiceStatus {
            stamp: Stamp {
                seq: 0,
                t_ns: rig_core::monotonic_ns(),
            },
            service: service as u8,
            state: self.state.load(Ordering::Relaxed),
            reserved: [0; 6],
            iterations: self.iterations.load(Ordering::Relaxed),
            published: self.published.load(Ordering::Relaxed),
            rejected: self.rejected.load(Ordering::Relaxed),
            pid: u64::from(std::process::id()),
        }
    }
}

pub(crate) struct Heartbeat {
    stop: Option<mpsc::Sender<()>>,
    thread: Option<JoinHandle<()>>,
}

impl Heartbeat {
    pub(crate) fn start(
        mut writer: Writer<ServiceStatus>,
        service: ServiceId,
        stats: Arc<LiveStats>,
    ) -> Self {
        let (tx, rx) = mpsc::channel::<()>();
        let thread = std::thread::Builder::new()
            .name("heartbeat".into())
            .spawn(move || {
                let mut failed = false;
                loop {
                    if let Err(e) = writer.publish(stats.snapshot(service))
                        && !failed
                    {
                        tracing::warn!("{}: heartbeat: {e}", service.name());
                        failed = true;
                    }
                    match rx.recv_timeout(HEARTBEAT_PERIOD) {
                        Err(mpsc::RecvTimeoutError::Timeout) => {}
                        // A last beat with the final state, then done.
                        Ok(()) | Err(mpsc::RecvTimeoutError::Disconnected) => {
                            let _ = writer.publish(stats.snapshot(service));
                            return;
                        }
                    }
                }
            })
            .ok();
        Self {
            stop: Some(tx),
            thread,
        }
    }

    pub(crate) fn stop(&mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Heartbeat {
    fn drop(&mut self) {
        self.stop();
    }
}
