use crate::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// The recorder (`recorder`, `rig up --record DIR`): how it writes a run to its file.
/// Optional in a configuration file: a missing `[host.recorder]` is [`RecorderService::default`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderService {
    /// Size of the write buffer; the recorder's memory for data not yet written is bounded
    /// by it (a record is written through when the buffer is full).
    pub buffer_bytes: u64,
    /// The buffer is handed to the file system at least this often (wall time, real-time
    /// runs; lock-step runs flush every `flush_period_s` of simulated time). A crash of the
    /// recorder loses at most this much; every record before it stays readable.
    pub flush_period_s: f64,
    /// `fsync` on every flush (survives power loss; costs a disk round trip per flush).
    pub fsync: bool,
    /// A counters record (received and lost per topic, CAN frames received and lost) is
    /// written this often.
    pub stats_period_s: f64,
    /// After SIGTERM in a real-time run, how long the recorder keeps reading while the
    /// services drive their safe state and stop (it stops earlier once every writer is gone).
    pub stop_drain_s: f64,
}

impl Default for RecorderService {
    fn default() -> Self {
        Self {
            buffer_bytes: 1 << 20,
            flush_period_s: 0.1,
            fsync: false,
            stats_period_s: 1.0,
            stop_drain_s: 1.0,
        }
    }
}

impl Validate for RecorderService {
    fn validate(&self, c: &mut Checker) {
        c.int_range(
            "buffer_bytes",
            self.buffer_bytes,
            4096,
            1 << 30,
            "1 MiB; from one page to 1 GiB of memory",
        );
        c.range(
            "flush_period_s",
            self.flush_period_s,
            1e-3,
            60.0,
            "0.1 s: what a crash of the recorder may lose",
        );
        c.range("stats_period_s", self.stats_period_s, 1e-3, 3600.0, "1 s");
        c.range(
            "stop_drain_s",
            self.stop_drain_s,
            0.0,
            60.0,
            "1 s: the services' safe state and exit after SIGTERM",
        );
    }
}
