//! The one table of lock-step phases. One step of the rig is these phases, always in this
//! order, one service each (the phase number is the index); the multi-process run (`rig up
//! --clock lock-step`) and the in-process run (`rig-runner`'s `InProcessRig`) both follow it,
//! and each process takes its own phase from here ([`phase_of`]).

use crate::ServiceId;

/// When a phase's service takes part in a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Joins {
    /// In every run.
    Always,
    /// Unless the run is on the real hardware (`rig up --hardware`): the emulated nodes.
    WithoutHardware,
    /// Only when the run is recorded (`rig up --record`), and never in one process.
    WithRecord,
}

/// One lock-step phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Phase {
    /// The service that computes in this phase.
    pub service: ServiceId,
    /// When it takes part.
    pub joins: Joins,
}

/// The lock-step phases, in order; the phase number is the index.
pub const PHASES: [Phase; 6] = [
    Phase {
        service: ServiceId::Emulator,
        joins: Joins::WithoutHardware,
    },
    Phase {
        service: ServiceId::Sensors,
        joins: Joins::Always,
    },
    Phase {
        service: ServiceId::Plant,
        joins: Joins::Always,
    },
    Phase {
        service: ServiceId::MotorDriver,
        joins: Joins::Always,
    },
    Phase {
        service: ServiceId::Modulator,
        joins: Joins::Always,
    },
    Phase {
        service: ServiceId::Recorder,
        joins: Joins::WithRecord,
    },
];

/// The phase number of `service`, `None` for a service that takes no part in a step (the
/// supervisor, which drives them).
pub const fn phase_of(service: ServiceId) -> Option<u8> {
    let mut i = 0;
    while i < PHASES.len() {
        if PHASES[i].service as u8 == service as u8 {
            return Some(i as u8);
        }
        i += 1;
    }
    None
}

/// The phase number of a service that has one, for `const` items (each process's `PHASE`):
/// evaluated by the compiler, so a service without a phase is a compile error, never a panic
/// of a running process. At run time use [`phase_of`].
#[allow(clippy::panic)] // const evaluation only, see above
pub const fn phase_number(service: ServiceId) -> u8 {
    match phase_of(service) {
        Some(p) => p,
        None => panic!("this service has no lock-step phase"),
    }
}

/// The services of a run, with their phase, in phase order: on the real hardware without the
/// emulator, and the recorder only if the run is recorded.
pub fn participants(hardware: bool, recorded: bool) -> Vec<(ServiceId, u8)> {
    PHASES
        .iter()
        .enumerate()
        .filter(|(_, p)| match p.joins {
            Joins::Always => true,
            Joins::WithoutHardware => !hardware,
            Joins::WithRecord => recorded,
        })
        .map(|(i, p)| (p.service, i as u8))
        .collect()
}

/// The services that `InProcessRig` runs, in phase order (every phase but the recorder's).
pub fn in_process() -> impl Iterator<Item = ServiceId> {
    PHASES
        .iter()
        .filter(|p| p.joins != Joins::WithRecord)
        .map(|p| p.service)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_service_but_the_supervisor_has_one_phase_and_the_order_is_the_rigs() {
        for s in ServiceId::ALL {
            let n = PHASES.iter().filter(|p| p.service == s).count();
            assert_eq!(n, usize::from(s != ServiceId::Supervisor), "{s:?}");
        }
        assert_eq!(phase_of(ServiceId::Emulator), Some(0));
        assert_eq!(phase_of(ServiceId::Modulator), Some(4));
        assert_eq!(phase_of(ServiceId::Supervisor), None);
        assert_eq!(phase_number(ServiceId::Recorder), 5);
        let ids = |v: Vec<(ServiceId, u8)>| v.into_iter().map(|(_, p)| p).collect::<Vec<_>>();
        assert_eq!(ids(participants(false, false)), [0, 1, 2, 3, 4]);
        assert_eq!(ids(participants(true, false)), [1, 2, 3, 4]);
        assert_eq!(ids(participants(true, true)), [1, 2, 3, 4, 5]);
        assert_eq!(
            in_process().collect::<Vec<_>>(),
            [
                ServiceId::Emulator,
                ServiceId::Sensors,
                ServiceId::Plant,
                ServiceId::MotorDriver,
                ServiceId::Modulator
            ]
        );
    }
}
