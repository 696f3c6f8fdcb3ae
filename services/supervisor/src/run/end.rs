//! Why a service's part in a run ended, as a type: the supervisor tells a hang from a death
//! by the variant, never by the text it prints.

use std::fmt;

/// How a service of a running rig ended (or was taken as ended).
#[derive(Debug, Clone, PartialEq)]
pub enum ServiceEnd {
    /// Its process exited: the exit code or the signal, as `children::describe_status`
    /// puts it.
    Exited(String),
    /// Its heartbeat was silent for longer than `host.supervisor.heartbeat_silent_after_s`.
    HeartbeatSilent {
        /// How long, s.
        for_s: f64,
    },
    /// Its heartbeat lives but its main loop made no iteration for that long.
    LoopStuck {
        /// How long, s.
        for_s: f64,
        /// The iteration count it stands at.
        iterations: u64,
    },
    /// It did not answer its lock-step phase (stopped, stuck in its loop, or its main thread
    /// hung: lock-step cannot tell them apart).
    NoLockstepAnswer {
        /// The step.
        step: u64,
        /// The phase timeout, s.
        timeout_s: f64,
    },
    /// The supervisor itself failed while the rig ran (the service is the supervisor).
    SupervisorFailed(String),
}

impl ServiceEnd {
    /// `true` for a service that hangs (its process is still there), `false` for one that
    /// exited (or a supervisor that failed).
    pub fn is_hang(&self) -> bool {
        matches!(
            self,
            ServiceEnd::HeartbeatSilent { .. }
                | ServiceEnd::LoopStuck { .. }
                | ServiceEnd::NoLockstepAnswer { .. }
        )
    }

    /// "hung" or "died".
    pub fn died_or_hung(&self) -> &'static str {
        if self.is_hang() { "hung" } else { "died" }
    }
}

impl fmt::Display for ServiceEnd {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ServiceEnd::Exited(s) | ServiceEnd::SupervisorFailed(s) => f.write_str(s),
            ServiceEnd::HeartbeatSilent { for_s } => write!(f, "heartbeat silent for {for_s:.1} s"),
            ServiceEnd::LoopStuck { for_s, iterations } => write!(
                f,
                "main loop stuck: no iteration for {for_s:.1} s (at {iterations} iterations) while its heartbeat lives"
            ),
            ServiceEnd::NoLockstepAnswer { step, timeout_s } => {
                write!(
                    f,
                    "no answer to lock-step step {step} within {timeout_s:.1} s"
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hangs_and_deaths_are_told_apart_by_the_variant_and_print_as_before() {
        let silent = ServiceEnd::HeartbeatSilent { for_s: 2.14 };
        let stuck = ServiceEnd::LoopStuck {
            for_s: 2.1,
            iterations: 7,
        };
        let no_answer = ServiceEnd::NoLockstepAnswer {
            step: 500,
            timeout_s: 2.0,
        };
        for h in [&silent, &stuck, &no_answer] {
            assert!(h.is_hang(), "{h}");
            assert_eq!(h.died_or_hung(), "hung");
        }
        // A status text that reads like a hang does not make an exit one.
        for d in [
            ServiceEnd::Exited("killed by signal 9 (SIGKILL)".into()),
            ServiceEnd::Exited("heartbeat silent (exit code 1)".into()),
            ServiceEnd::SupervisorFailed("main loop stuck".into()),
        ] {
            assert!(!d.is_hang(), "{d}");
            assert_eq!(d.died_or_hung(), "died");
        }
        assert_eq!(silent.to_string(), "heartbeat silent for 2.1 s");
        assert_eq!(
            stuck.to_string(),
            "main loop stuck: no iteration for 2.1 s (at 7 iterations) while its heartbeat lives"
        );
        assert_eq!(
            no_answer.to_string(),
            "no answer to lock-step step 500 within 2.0 s"
        );
    }
}
