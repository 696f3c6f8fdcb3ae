//! Faults refused before the rig starts: unsupported in this run, or never taking effect.

use rig_config::faults::{FaultInjection, FaultKind};
use rig_config::{BusSection, RigConfig};
use rig_contract::ServiceId;

use super::InjectError;

/// The first fault of `faults` that cannot be applied to the rig of `cfg` on `domain`
/// (stall in lock-step; bus faults, babble and error frames off the virtual bus).
pub fn refuse_unsupported(
    domain: &str,
    cfg: &RigConfig,
    faults: &[FaultInjection],
    lockstep: bool,
) -> Result<(), InjectError> {
    let is_virtual = matches!(cfg.bus, BusSection::Virtual { .. });
    for f in faults {
        let unsupported = |reason: String| InjectError::Unsupported {
            fault: f.name.clone(),
            kind: f.kind.name(),
            reason,
        };
        if lockstep && f.kind == FaultKind::Stall {
            return Err(unsupported(
                "lock-step runs are immune to stalls by design (the plant never checks its timing on simulated time); run with --clock real-time".into(),
            ));
        }
        if !is_virtual && f.kind == FaultKind::ErrorFrame {
            return Err(unsupported(format!(
                "error frames on {} come from the kernel, not from a user: the CAN driver reports its own controller's state (bus-off, error-passive) to every socket, and nothing a user writes changes that report; inject error frames on the virtual bus (`[bus] backend = \"virtual\"`)",
                rig_service::describe_bus(domain, &cfg.bus)
            )));
        }
        if !is_virtual && (f.kind.is_bus_fault() || f.kind == FaultKind::Babble) {
            return Err(unsupported(
                "bus faults need the virtual bus (`[bus] backend = \"virtual\"`)".into(),
            ));
        }
    }
    Ok(())
}

/// What the run the faults go into is: `rig up` knows its duration and its services;
/// `rig inject` the services that run on the domain.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    /// The run's length, s (`None`: until stopped: real time with `--duration 0`, or
    /// `rig inject` on a running rig).
    pub duration_s: Option<f64>,
    /// The services that run (the recorder only with `rig up --record`, `rig-emu` not with
    /// `--hardware`).
    pub services: Vec<ServiceId>,
}

/// The first fault of `faults` that could never take effect in `run`: a window that starts
/// at or after the run's end (the run stops before its first instant), or a kill, pause,
/// hang or stall of a service that does not run (the run would stop mid-way on "no running
/// process").
pub fn refuse_ineffective(faults: &[FaultInjection], run: &RunInfo) -> Result<(), InjectError> {
    for f in faults {
        let never = |reason: String| InjectError::NeverTakesEffect {
            fault: f.name.clone(),
            kind: f.kind.name(),
            reason,
        };
        if let Some(d) = run.duration_s
            && f.from_s >= d
        {
            return Err(never(format!(
                "its window starts at from_s = {} s, at or after the end of the run (duration {d} s); start it before {d} s or make the run longer (--duration)",
                f.from_s
            )));
        }
        if let Some(name) = f.service.as_deref().filter(|_| f.kind.takes("service"))
            && !run.services.iter().any(|s| s.name() == name)
        {
            let why = match name {
                "recorder" => {
                    "the recorder runs only in a recorded run (`rig up --record DIR`)".to_string()
                }
                "rig-emu" => "rig-emu does not run with --hardware (the real nodes do)".into(),
                _ => format!("it does not run on this rig (running: {})", {
                    let names: Vec<&str> = run.services.iter().map(|s| s.name()).collect();
                    names.join(", ")
                }),
            };
            return Err(never(format!("service {name} does not run: {why}")));
        }
    }
    Ok(())
}
