//! The lock-step protocol: [`LockstepRunner`] (the supervisor's side) and [`LockstepClient`]
//! (a service's side) over [`STEP_REQUEST`], [`STEP_REQUEST_BY_PHASE`] and [`STEP_DONE`].

use std::fmt::Debug;
use std::time::{Duration, Instant};

#[cfg(doc)]
use super::wait_any;
use super::{Domain, IpcError, Reader, Waitable, Writer};
use crate::messages::*;
use crate::topics::*;

fn phase_topic(phase: u8, service: ServiceId) -> Result<Topic<StepRequest>, IpcError> {
    STEP_REQUEST_BY_PHASE
        .get(usize::from(phase))
        .copied()
        .ok_or(IpcError::InvalidPhase {
            phase,
            service: service.name(),
            max: STEP_REQUEST_BY_PHASE.len(),
        })
}

/// The service that answered with a [`StepDone`] (its `service` code), if known.
pub fn step_done_service(done: &StepDone) -> Option<ServiceId> {
    ServiceId::from_code(done.service)
}

/// What [`LockstepRunner::run_step_watched`] asks while a phase waits: `Err(reason)` ends
/// the step.
pub type LockstepWatch<'a> = dyn FnMut() -> Result<(), String> + 'a;

/// A lock-step participant: a service and the phase it runs in.
pub type Participant = (ServiceId, u8);

/// The runner side of the lock-step protocol (the supervisor, or a test): for each step and
/// phase it publishes a [`StepRequest`] on the phase's topic of [`STEP_REQUEST_BY_PHASE`]
/// (which wakes only that phase's services) and, unwoken, on the log topic
/// [`STEP_REQUEST`], and waits, event-woken, until every participant of that phase answered
/// with a [`StepDone`] on [`STEP_DONE`].
///
/// Requests carry the step index in `stamp.seq` (all phases of a step share it) and the
/// simulated time in `stamp.t_ns`. A request not answered within the resend interval
/// (default 200 ms) is sent again; clients run each (step, phase) once and answer repeats.
pub struct LockstepRunner {
    requests: Writer<StepRequest>,
    /// Per phase (index = phase), for the phases that have participants.
    phase_requests: Vec<Option<Writer<StepRequest>>>,
    done: Reader<StepDone>,
    participants: Vec<Participant>,
    /// The distinct phases, ascending ([`Self::phases`]).
    phases: Vec<u8>,
    /// Per phase (index = phase): its participants' services, in participant order.
    expected: Vec<Vec<ServiceId>>,
    /// Per participant of the phase being run: not answered yet (reused, no allocation per
    /// phase).
    pending: Vec<bool>,
    /// This thread may run on one CPU only (`host.supervisor.lockstep_one_cpu`): after a
    /// request it yields the CPU to the woken participant once.
    one_cpu: bool,
    resend_after: Duration,
    domain: String,
}

impl Debug for LockstepRunner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LockstepRunner")
            .field("domain", &self.domain)
            .field("participants", &self.participants)
            .finish_non_exhaustive()
    }
}

impl LockstepRunner {
    /// Opens the runner's writers of [`STEP_REQUEST`] and of each participating phase's
    /// request topic, and its reader of [`STEP_DONE`].
    pub fn new(domain: &Domain, participants: &[Participant]) -> Result<Self, IpcError> {
        let done = domain.reader(STEP_DONE)?;
        let requests = domain.writer(STEP_REQUEST)?;
        let mut phase_requests: Vec<Option<Writer<StepRequest>>> = Vec::new();
        let mut expected: Vec<Vec<ServiceId>> = Vec::new();
        for &(service, phase) in participants {
            let topic = phase_topic(phase, service)?;
            let i = usize::from(phase);
            if phase_requests.len() <= i {
                phase_requests.resize_with(i + 1, || None);
                expected.resize_with(i + 1, Vec::new);
            }
            if phase_requests[i].is_none() {
                phase_requests[i] = Some(domain.writer(topic)?);
            }
            expected[i].push(service);
        }
        let mut phases: Vec<u8> = participants.iter().map(|&(_, ph)| ph).collect();
        phases.sort_unstable();
        phases.dedup();
        Ok(Self {
            requests,
            phase_requests,
            done,
            participants: participants.to_vec(),
            phases,
            pending: Vec::with_capacity(expected.iter().map(Vec::len).max().unwrap_or(0)),
            expected,
            one_cpu: on_one_cpu(),
            resend_after: Duration::from_millis(200),
            domain: domain.name().into(),
        })
    }

    /// Sets after how long an unanswered request is sent again (`None`: never).
    pub fn set_resend_after(&mut self, after: Option<Duration>) {
        self.resend_after = after.unwrap_or(Duration::MAX);
    }

    /// The participants.
    pub fn participants(&self) -> &[Participant] {
        &self.participants
    }

    /// The distinct phases of the participants, ascending.
    pub fn phases(&self) -> Vec<u8> {
        self.phases.clone()
    }

    /// Waits (polling every ms: start-up only) until every phase's request topic has at
    /// least as many readers as the phase has participants, and [`STEP_DONE`] as many
    /// writers as there are participants, so no first request is missed.
    pub fn wait_connected(&self, timeout: Duration) -> Result<(), IpcError> {
        let n = self.participants.len();
        let start = Instant::now();
        loop {
            let readers: usize = self
                .phase_requests
                .iter()
                .enumerate()
                .map(|(phase, w)| {
                    let want = self
                        .participants
                        .iter()
                        .filter(|&&(_, p)| usize::from(p) == phase)
                        .count();
                    w.as_ref().map_or(0, |w| w.readers().min(want))
                })
                .sum();
            let writers = self.done.writers();
            if readers >= n && writers >= n {
                return Ok(());
            }
            if start.elapsed() >= timeout {
                return Err(IpcError::LockstepNotConnected {
                    domain: self.domain.clone(),
                    timeout,
                    readers,
                    writers,
                    participants: n,
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Runs phase `phase` of step `step` at simulated time `t_ns`: publishes the request and
    /// waits until every participant of the phase answered. A phase without participants
    /// returns at once (the request is still published).
    pub fn run_phase(
        &mut self,
        step: u64,
        t_ns: u64,
        phase: u8,
        timeout: Duration,
    ) -> Result<(), IpcError> {
        self.run(step, t_ns, phase, false, timeout)
    }

    /// [`Self::run_phase`] with the `last` flag: the participants finish after this phase.
    pub fn run_last_phase(
        &mut self,
        step: u64,
        t_ns: u64,
        phase: u8,
        timeout: Duration,
    ) -> Result<(), IpcError> {
        self.run(step, t_ns, phase, true, timeout)
    }

    /// Runs every phase of step `step` in ascending order ([`Self::phases`]), each with
    /// `timeout`; with `last`, every phase's request carries the `last` flag.
    pub fn run_step(
        &mut self,
        step: u64,
        t_ns: u64,
        last: bool,
        timeout: Duration,
    ) -> Result<(), IpcError> {
        for i in 0..self.phases.len() {
            self.run(step, t_ns, self.phases[i], last, timeout)?;
        }
        Ok(())
    }

    /// [`Self::run_step`], and while a phase waits longer than `every` for its answers,
    /// `watch` runs every `every`: an `Err(reason)` abandons the step
    /// ([`IpcError::LockstepAborted`]). The supervisor's watch looks for a participant that
    /// died, so a dead service ends the run within `every`, not after the phase timeout.
    pub fn run_step_watched(
        &mut self,
        step: u64,
        t_ns: u64,
        last: bool,
        timeout: Duration,
        every: Duration,
        watch: &mut LockstepWatch<'_>,
    ) -> Result<(), IpcError> {
        for i in 0..self.phases.len() {
            let phase = self.phases[i];
            self.run_watched(step, t_ns, phase, last, timeout, Some((every, &mut *watch)))?;
        }
        Ok(())
    }

    fn run(
        &mut self,
        step: u64,
        t_ns: u64,
        phase: u8,
        last: bool,
        timeout: Duration,
    ) -> Result<(), IpcError> {
        self.run_watched(step, t_ns, phase, last, timeout, None)
    }

    fn run_watched(
        &mut self,
        step: u64,
        t_ns: u64,
        phase: u8,
        last: bool,
        timeout: Duration,
        mut watch: Option<(Duration, &mut LockstepWatch<'_>)>,
    ) -> Result<(), IpcError> {
        let expected: &[ServiceId] = self
            .expected
            .get(usize::from(phase))
            .map_or(&[], Vec::as_slice);
        let pending = &mut self.pending;
        pending.clear();
        pending.resize(expected.len(), true);
        let mut left_to_answer = expected.len();
        let req = StepRequest {
            stamp: Stamp { seq: step, t_ns },
            phase,
            last,
            reserved: [0; 6],
        };
        self.requests.publish_quietly(req)?;
        publish_to_phase(&mut self.phase_requests, req)?;
        if self.one_cpu && !expected.is_empty() {
            // On one CPU the woken participant waits for this thread to sleep. Yielding
            // once lets it run now, so its answer does not wake (and preempt) this thread
            // only for the participant to be switched in again to go to sleep: two
            // context switches a phase instead of three. Not a spin: one yield, then the
            // event-woken wait below.
            // SAFETY: sched_yield has no preconditions.
            unsafe { libc::sched_yield() };
        }
        // The clock is read only once the answers are not there at the first look (on one
        // CPU the participant often answers before the runner looks).
        let mut times: Option<(Instant, Instant, Instant)> = None;
        loop {
            while let Some(d) = self.done.try_take()? {
                if d.step != step || d.phase != phase {
                    continue;
                }
                if let Some(i) =
                    step_done_service(&d).and_then(|s| expected.iter().position(|&e| e == s))
                    && pending[i]
                {
                    pending[i] = false;
                    left_to_answer -= 1;
                }
            }
            if left_to_answer == 0 {
                return Ok(());
            }
            let now = Instant::now();
            let (start, sent_at, watched_at) = times.get_or_insert((now, now, now));
            let elapsed = now - *start;
            if elapsed >= timeout {
                return Err(IpcError::LockstepTimeout {
                    domain: self.domain.clone(),
                    topic: STEP_DONE.spec.name,
                    step,
                    phase,
                    timeout,
                    missing: expected
                        .iter()
                        .zip(pending.iter())
                        .filter(|&(_, &p)| p)
                        .map(|(s, _)| s.name())
                        .collect(),
                });
            }
            let mut left = timeout - elapsed;
            if let Some((every, watch)) = watch.as_mut() {
                let since_watch = now - *watched_at;
                if since_watch >= *every {
                    *watched_at = now;
                    if let Err(reason) = watch() {
                        return Err(IpcError::LockstepAborted {
                            domain: self.domain.clone(),
                            step,
                            phase,
                            reason,
                        });
                    }
                    continue;
                }
                left = left.min(*every - since_watch);
            }
            let since_send = now - *sent_at;
            if since_send >= self.resend_after {
                publish_to_phase(&mut self.phase_requests, req)?;
                *sent_at = now;
                continue;
            }
            let left = left.min(self.resend_after - since_send);
            self.done.wait(left)?;
        }
    }

    /// Answers lost by the runner's reader (should stay 0).
    pub fn lost_answers(&self) -> u64 {
        self.done.lost()
    }
}

/// Whether the calling thread's CPU affinity is a single CPU.
fn on_one_cpu() -> bool {
    // SAFETY: a zeroed cpu_set_t is valid; sched_getaffinity writes at most its size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) == 0
            && libc::CPU_COUNT(&set) == 1
    }
}

/// Publishes `req` on its phase's topic of `phase_requests` (waking the phase's services); a
/// phase without participants has no topic open and is skipped.
fn publish_to_phase(
    phase_requests: &mut [Option<Writer<StepRequest>>],
    req: StepRequest,
) -> Result<(), IpcError> {
    match phase_requests
        .get_mut(usize::from(req.phase))
        .and_then(Option::as_mut)
    {
        Some(w) => w.publish_as_is(req),
        None => Ok(()),
    }
}

/// The service side of the lock-step protocol: receives the requests for its phase and
/// answers them.
pub struct LockstepClient {
    requests: Reader<StepRequest>,
    done: Writer<StepDone>,
    service: ServiceId,
    phase: u8,
    /// The last (step, phase) handed out, and whether it was answered.
    last: Option<(StepRequest, bool)>,
}

impl Debug for LockstepClient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LockstepClient")
            .field("service", &self.service)
            .field("phase", &self.phase)
            .finish_non_exhaustive()
    }
}

impl LockstepClient {
    /// Opens the client's reader of its phase's request topic ([`STEP_REQUEST_BY_PHASE`])
    /// and writer of [`STEP_DONE`] for `service`, which runs in `phase`.
    pub fn new(domain: &Domain, service: ServiceId, phase: u8) -> Result<Self, IpcError> {
        let requests = domain.reader(phase_topic(phase, service)?)?;
        let done = domain.writer(STEP_DONE)?;
        Ok(Self {
            requests,
            done,
            service,
            phase,
            last: None,
        })
    }

    /// The service.
    pub fn service(&self) -> ServiceId {
        self.service
    }

    /// The phase.
    pub fn phase(&self) -> u8 {
        self.phase
    }

    /// Waits at most `timeout` for the next request of this client's phase (event-woken);
    /// requests of other phases are skipped, and a repeat of the last request is answered
    /// again (if it was) but not handed out twice. The step index is `req.stamp.seq`.
    pub fn next_request(&mut self, timeout: Duration) -> Result<Option<StepRequest>, IpcError> {
        // The clock is read only when there is nothing at the first look.
        let mut start: Option<Instant> = None;
        loop {
            while let Some(r) = self.requests.try_take()? {
                if r.phase != self.phase {
                    continue;
                }
                if let Some((prev, answered)) = self.last
                    && prev.stamp == r.stamp
                    && prev.phase == r.phase
                {
                    if answered {
                        self.answer(&r)?;
                    }
                    continue;
                }
                self.last = Some((r, false));
                return Ok(Some(r));
            }
            let elapsed = start.get_or_insert_with(Instant::now).elapsed();
            if elapsed >= timeout {
                return Ok(None);
            }
            self.requests.wait(timeout - elapsed)?;
        }
    }

    /// Answers `req`: this service finished its phase of the step.
    pub fn done(&mut self, req: &StepRequest) -> Result<(), IpcError> {
        self.answer(req)?;
        if let Some((prev, answered)) = &mut self.last
            && prev.stamp == req.stamp
            && prev.phase == req.phase
        {
            *answered = true;
        }
        Ok(())
    }

    fn answer(&mut self, req: &StepRequest) -> Result<(), IpcError> {
        self.done
            .publish(StepDone {
                stamp: Stamp {
                    seq: 0,
                    t_ns: req.stamp.t_ns,
                },
                step: req.stamp.seq,
                phase: req.phase,
                service: self.service as u8,
                reserved: [0; 6],
            })
            .map(|_| ())
    }

    /// The reader of requests, for [`wait_any`] together with other inputs (then call
    /// [`Self::next_request`] with a zero timeout).
    pub fn waitable(&self) -> &dyn Waitable {
        &self.requests
    }
}
