//! The `modulator` process: [`Modulator`] between the [`RIG_STATE`] and [`IMPEDANCE`] topics.
//!
//! * Real time: an absolute-deadline [`Ticker`] at `host.modulator.period_s`; each cycle
//!   takes the newest rig state and publishes the command when one is due (with the policy's
//!   solve time in `solve_ns`). The scenario's automation intent starts at the first cycle.
//! * Lock-step, phase 4: every rig state of this step, then the step at the step's time;
//!   the intent's time origin is simulated t = 0 (as `rig_runner`).
//! * The modulator drives no actuator: on SIGINT/SIGTERM it just stops (the loop falls back
//!   to its safe impedance when the commands go stale).

use crate::Modulator;
use rig_contract::{IMPEDANCE, RIG_STATE, ServiceId};
use rig_core::Ticker;
use rig_service::{LockstepEvent, ServiceCli, ServiceError, Shell, secs};

/// The lock-step phase of the modulator ([`rig_core::PHASES`]).
pub const PHASE: u8 = rig_core::phase::phase_number(rig_core::ServiceId::Modulator);

/// The `modulator` binary.
pub fn main() -> std::process::ExitCode {
    rig_service::main(|cli: ServiceCli| run(Shell::from_args(ServiceId::Modulator, &cli.common)?))
}

/// Runs the service until SIGINT/SIGTERM (real time) or the end of the lock-step run.
pub fn run(shell: Shell) -> Result<(), ServiceError> {
    let mut modulator = Modulator::for_scenario(shell.config(), shell.scenario()).map_err(|e| {
        ServiceError::Build {
            service: shell.name(),
            what: "the modulator",
            reason: e.to_string(),
        }
    })?;
    let mut states = shell.reader(RIG_STATE)?;
    let mut commands = shell.writer(IMPEDANCE)?;
    let mut faults = shell.writer(rig_contract::FAULT)?;
    let mut tracker = rig_contract::safety::FaultTracker::new(ServiceId::Modulator);
    let mut published = 0u64;
    if shell.lockstep() {
        modulator.set_start_ns(0);
        shell.run_lockstep(PHASE, |ev| match ev {
            LockstepEvent::Step { t_ns, .. } => {
                states
                    .drain(|s| modulator.on_rig_state(&s, t_ns))
                    .map_err(|e| shell.ipc_error(e))?;
                if let Some(c) = modulator.step(t_ns) {
                    if let Some(f) = crate::fallback_fault(&mut tracker, &c, t_ns) {
                        faults.publish(f).map_err(|e| shell.ipc_error(e))?;
                    }
                    commands.publish(c).map_err(|e| shell.ipc_error(e))?;
                    published += 1;
                    shell.stats().published(1);
                }
                shell.stats().set_rejected(modulator.rejected());
                Ok(())
            }
            LockstepEvent::Finish { .. } | LockstepEvent::Stop { .. } => Ok(()),
        })?;
    } else {
        let mut ticker = Ticker::new(secs(shell.config().host.modulator.period_s));
        shell.running();
        while !shell.stopping() {
            ticker.wait();
            let now = shell.now_ns();
            if let Some(s) = states.latest().map_err(|e| shell.ipc_error(e))? {
                modulator.on_rig_state(&s, now);
            }
            // Late readers (`rig status`) get the fault topic's history at once.
            if let Err(e) = faults.update_connections() {
                tracing::debug!("modulator: {e}");
            }
            // The step measures the policy's solve time itself (`solve_ns`).
            if let Some(c) = modulator.step(now) {
                if let Some(f) = crate::fallback_fault(&mut tracker, &c, now) {
                    faults.publish(f).map_err(|e| shell.ipc_error(e))?;
                }
                commands.publish(c).map_err(|e| shell.ipc_error(e))?;
                published += 1;
                shell.stats().published(1);
            }
            shell.stats().set_rejected(modulator.rejected());
            shell.stats().iteration();
        }
        shell.stopping_state();
    }
    println!(
        "modulator: stopped; {published} impedance commands published, {} rig states rejected",
        modulator.rejected()
    );
    shell.finish();
    Ok(())
}
