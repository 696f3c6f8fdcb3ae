//! The `modulator` process: [`Modulator`] between the [`RIG_STATE`] and [`IMPEDANCE`] topics.
//!
//! * Real time: an absolute-deadline [`Ticker`] at `host.modulator.period_s`; each cycle
//!   takes the newest rig state and publishes the command when one is due (with the policy's
//!   solve time in `solve_ns`). The scenario's automation intent starts at the first cycle.
//! * Lock-step, phase 4: every rig state of this step, then the step at the step's time;
//!   the intent's time origin is simulated t = 0 (as `rig_runner`).
//! * Both are the modulator's [`Cycle`] (`crate::cycle`), which the in-process rig drives
//!   too.
//! * The modulator drives no actuator: on SIGINT/SIGTERM it just stops (the loop falls back
//!   to its safe impedance when the commands go stale).

use crate::Modulator;
use crate::cycle::{ModulatorCycle, ModulatorPorts};
use rig_contract::ipc::{Reader, Writer};
use rig_contract::{
    Fault, IMPEDANCE, ImpedanceCommand, RIG_STATE, RigState, ServiceId, WORLD_STATE, WorldState,
};
use rig_core::{Cycle, Ticker};
use rig_service::{LockstepEvent, ServiceCli, ServiceError, Shell, secs};

/// The lock-step phase of the modulator ([`rig_core::PHASES`]).
pub const PHASE: u8 = rig_core::phase::phase_number(rig_core::ServiceId::Modulator);

/// The `modulator` binary.
pub fn main() -> std::process::ExitCode {
    rig_service::main(|cli: ServiceCli| run(Shell::from_args(ServiceId::Modulator, &cli.common)?))
}

/// The modulator's ports on iceoryx2: every rig state since the last cycle (lock-step) or
/// only the newest (`newest`, real time).
struct Io<'a> {
    shell: &'a Shell,
    states: Reader<RigState>,
    /// A study run's world states (`None` in a chapter-2 run).
    worlds: Option<Reader<WorldState>>,
    commands: Writer<ImpedanceCommand>,
    faults: Writer<Fault>,
    newest: bool,
    published: u64,
}

impl ModulatorPorts for Io<'_> {
    type Error = ServiceError;
    fn states(&mut self, f: impl FnMut(&RigState)) -> Result<(), ServiceError> {
        rig_service::read_inputs(self.shell, &mut self.states, self.newest, f)
    }
    fn worlds(&mut self, f: impl FnMut(&WorldState)) -> Result<(), ServiceError> {
        match &mut self.worlds {
            Some(r) => rig_service::read_inputs(self.shell, r, self.newest, f),
            None => Ok(()),
        }
    }
    fn fault(&mut self, f: Fault) -> Result<(), ServiceError> {
        self.faults
            .publish(f)
            .map(|_| ())
            .map_err(|e| self.shell.ipc_error(e))
    }
    fn command(&mut self, c: ImpedanceCommand) -> Result<(), ServiceError> {
        self.commands
            .publish(c)
            .map_err(|e| self.shell.ipc_error(e))?;
        self.published += 1;
        self.shell.stats().published(1);
        Ok(())
    }
}

/// Runs the service until SIGINT/SIGTERM (real time) or the end of the lock-step run.
pub fn run(shell: Shell) -> Result<(), ServiceError> {
    let modulator = Modulator::for_scenario(shell.config(), shell.scenario()).map_err(|e| {
        ServiceError::Build {
            service: shell.name(),
            what: "the modulator",
            source: rig_core::cause(e),
        }
    })?;
    let mut io = Io {
        shell: &shell,
        states: shell.reader(RIG_STATE)?,
        worlds: if modulator.follows_world() {
            Some(shell.reader(WORLD_STATE)?)
        } else {
            None
        },
        commands: shell.writer(IMPEDANCE)?,
        faults: shell.writer(rig_contract::FAULT)?,
        newest: !shell.lockstep(),
        published: 0,
    };
    let mut node = ModulatorCycle::new(modulator);
    if shell.lockstep() {
        node.modulator.set_start_ns(0);
        shell.run_lockstep(PHASE, |ev| match ev {
            LockstepEvent::Step { t_ns, .. } => {
                node.cycle(t_ns, &mut io)?;
                shell.stats().set_rejected(node.modulator.rejected());
                Ok(())
            }
            LockstepEvent::Finish { .. } | LockstepEvent::Stop { .. } => Ok(()),
        })?;
    } else {
        let mut ticker = Ticker::new(secs(shell.config().host.modulator.period_s));
        shell.running();
        while !shell.stopping() {
            ticker.wait();
            // Late readers (`rig status`) get the fault topic's history at once.
            if let Err(e) = io.faults.update_connections() {
                tracing::debug!("modulator: {e}");
            }
            // The step measures the policy's solve time itself (`solve_ns`).
            node.cycle(shell.now_ns(), &mut io)?;
            shell.stats().set_rejected(node.modulator.rejected());
            shell.stats().iteration();
        }
        shell.stopping_state();
    }
    let published = io.published;
    let modulator = node.modulator;
    println!(
        "modulator: stopped; {published} impedance commands published, {} rig states rejected",
        modulator.rejected()
    );
    shell.finish();
    Ok(())
}
