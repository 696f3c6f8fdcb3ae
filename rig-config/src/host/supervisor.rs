use crate::validate::fmt_num;
use crate::{Checker, Validate};
use serde::{Deserialize, Serialize};

/// The supervisor (`rig`): start-up, watching, the safe state and shutdown.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorService {
    /// How long every service has to report `Running` after it was started.
    pub start_timeout_s: f64,
    /// How often the supervisor checks its children and reads the rig's topics (real time).
    pub poll_period_s: f64,
    /// A service whose heartbeat (10 Hz) is silent this long (wall time), or whose
    /// heartbeats show no main-loop iteration for this long (a main thread that hangs while
    /// the heartbeat thread lives), is taken as hung: the supervisor drives the safe state
    /// and stops the rig. Real time only (in lock-step a hung service misses its phase).
    pub heartbeat_silent_after_s: f64,
    /// Real time: a topic a service must publish (sensors: the sensor sample, plant: the rig
    /// state, motor-driver: the motor status, modulator: the impedance command) that the
    /// supervisor has not received for this long raises `topic-deadline` (a safety fault:
    /// the motor driver latches), until it flows again. Above the modulator's period and the
    /// host's stalls (on this project's VMs up to 130 ms), below `heartbeat_silent_after_s`.
    pub topic_deadline_s: f64,
    /// How often `rig up` prints the status block (0 = never).
    pub status_period_s: f64,
    /// Repeat period of the supervisor's `EStop_Host` frame while it drives the safe state.
    pub estop_repeat_s: f64,
    /// Bound on driving the safe state: the motor node must report zero applied duty within
    /// this time after the first e-stop frame, else the supervisor says so and goes on.
    pub safe_state_timeout_s: f64,
    /// After SIGTERM, how long services have to exit before they get SIGKILL.
    pub stop_grace_s: f64,
    /// Lock-step: how long one phase may take before the run is declared stuck (and the
    /// supervisor looks for the service that died).
    pub lockstep_phase_timeout_s: f64,
    /// Lock-step: run the supervisor and every service on the one CPU the supervisor starts
    /// on. In lock-step exactly one process computes at any time, so this costs no
    /// parallelism, and it saves the cross-CPU wake-up of every phase hand-over (on this
    /// project's VM 37 µs against 4 µs on one CPU: `cargo bench -p rig-contract --bench
    /// ipc_hop`), which dominates a step. Real-time runs are never pinned.
    #[serde(default = "default_true")]
    pub lockstep_one_cpu: bool,
}

fn default_true() -> bool {
    true
}

impl Validate for SupervisorService {
    fn validate(&self, c: &mut Checker) {
        c.range(
            "start_timeout_s",
            self.start_timeout_s,
            0.1,
            600.0,
            "20 s: a cold debug build's first iceoryx2 node takes seconds",
        );
        c.range(
            "poll_period_s",
            self.poll_period_s,
            1e-3,
            1.0,
            "0.1 s: children and topics checked at 10 Hz",
        );
        c.range(
            "heartbeat_silent_after_s",
            self.heartbeat_silent_after_s,
            0.3,
            60.0,
            "2 s: 20 missed heartbeats of the 10 Hz service heartbeat; at least 3",
        );
        c.range(
            "topic_deadline_s",
            self.topic_deadline_s,
            0.005,
            10.0,
            "0.5 s on this VM (stalls up to 130 ms), 50 ms on the rig",
        );
        if self.topic_deadline_s >= self.heartbeat_silent_after_s {
            c.fail(
                "topic_deadline_s",
                fmt_num(self.topic_deadline_s),
                format!(
                    "below heartbeat_silent_after_s = {} (a silent topic is a fault before its service is declared hung)",
                    fmt_num(self.heartbeat_silent_after_s)
                ),
            );
        }
        c.range(
            "status_period_s",
            self.status_period_s,
            0.0,
            3600.0,
            "1 s; 0 prints no status block",
        );
        c.range(
            "estop_repeat_s",
            self.estop_repeat_s,
            1e-3,
            0.1,
            "10 ms: EStop_Host repeated while the safe state is driven, well inside the motor node's watchdog",
        );
        c.range(
            "safe_state_timeout_s",
            self.safe_state_timeout_s,
            0.01,
            10.0,
            "2 s: zero applied duty must be reported within this (docs/safety.md)",
        );
        c.range(
            "stop_grace_s",
            self.stop_grace_s,
            0.1,
            60.0,
            "3 s between SIGTERM and SIGKILL",
        );
        c.range(
            "lockstep_phase_timeout_s",
            self.lockstep_phase_timeout_s,
            0.1,
            600.0,
            "10 s: a lock-step phase longer than this is a stuck run",
        );
    }
}
