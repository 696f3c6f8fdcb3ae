//! The lock-step client loop of a service ([`Shell::run_lockstep`], [`LockstepEvent`]).

use std::time::Duration;

use rig_contract::ipc::LockstepClient;
use rig_core::Clock;

use crate::{ServiceError, Shell};

/// How long a lock-step client sleeps for a request before it re-checks the stop flag.
const LOCKSTEP_POLL: Duration = Duration::from_millis(100);

/// What [`Shell::run_lockstep`] hands the service's phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LockstepEvent {
    /// Run the phase of step `step` at simulated time `t_ns` (the clock is already set).
    Step {
        /// Step index.
        step: u64,
        /// Simulated time, ns.
        t_ns: u64,
    },
    /// The run is over (a request with `last`): drive the safe state; do not step.
    Finish {
        /// Simulated time of the finish step, ns.
        t_ns: u64,
    },
    /// SIGINT/SIGTERM arrived: drive the safe state; the process exits afterwards.
    Stop {
        /// Simulated time of the last request seen, ns.
        t_ns: u64,
    },
}

impl Shell {
    /// The lock-step client loop of a service that runs in `phase`: for every request of
    /// its phase the simulated clock is set to the request's time, then `on_event` runs
    /// ([`LockstepEvent`]) and the request is answered. Returns after a finish request or a
    /// stop (after `on_event` drove the safe state), or with the first error.
    pub fn run_lockstep(
        &self,
        phase: u8,
        mut on_event: impl FnMut(LockstepEvent) -> Result<(), ServiceError>,
    ) -> Result<(), ServiceError> {
        let mut client = LockstepClient::new(&self.domain, self.service, phase)
            .map_err(|e| self.ipc_error(e))?;
        self.running();
        loop {
            if self.stop.is_set() {
                self.stopping_state();
                return on_event(LockstepEvent::Stop {
                    t_ns: self.sim.now_ns(),
                });
            }
            let Some(req) = client
                .next_request(LOCKSTEP_POLL)
                .map_err(|e| self.ipc_error(e))?
            else {
                continue;
            };
            let t_ns = req.stamp.t_ns;
            self.sim.set_ns(t_ns);
            if req.last {
                self.stopping_state();
                on_event(LockstepEvent::Finish { t_ns })?;
                client.done(&req).map_err(|e| self.ipc_error(e))?;
                return Ok(());
            }
            on_event(LockstepEvent::Step {
                step: req.stamp.seq,
                t_ns,
            })?;
            self.stats.iteration();
            client.done(&req).map_err(|e| self.ipc_error(e))?;
        }
    }
}
