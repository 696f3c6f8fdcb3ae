//! The sensors' cycle ([`rig_core::Cycle`]) in lock-step: every frame of the step, the
//! sample, its checks. The `sensors` process drives it in its lock-step phase; the in-process
//! rig (`rig_runner`) on the frames of the same step. (In real time the sensors are woken by
//! frames, not by a cycle: [`crate::process::RealTimeLoop`].)

use rig_can::CanFrame;
use rig_contract::SensorSample;
use rig_core::Cycle;

use crate::Sensors;
use crate::safety::SensorsSafety;

/// The decoder and its safety checks, as one cycle.
#[derive(Debug, Clone)]
pub struct SensorsCycle {
    /// The frame decoder and its counters.
    pub sensors: Sensors,
    /// The bus checks (babble, heartbeats, bus-off, sample plausibility).
    pub safety: SensorsSafety,
}

/// What the sensors read and publish in one cycle.
pub trait SensorsPorts {
    /// What a port may fail with.
    type Error;
    /// Every CAN frame received since the last cycle.
    fn frames(&mut self, f: impl FnMut(&CanFrame)) -> Result<(), Self::Error>;
    /// Publishes the cycle's sample; returns the message as the checks see it.
    fn sample(&mut self, s: SensorSample) -> Result<SensorSample, Self::Error>;
}

impl<P: SensorsPorts> Cycle<P> for SensorsCycle {
    type Error = P::Error;

    /// Every frame to the decoder and to the checks, the sample at `t_ns`, then the checks of
    /// the sample. The faults are drained by the caller afterwards (`safety.drain`).
    fn cycle(&mut self, t_ns: u64, ports: &mut P) -> Result<(), P::Error> {
        let (sensors, safety) = (&mut self.sensors, &mut self.safety);
        ports.frames(|f| {
            sensors.on_frame(f);
            safety.on_frame(f);
        })?;
        let published = ports.sample(self.sensors.sample(t_ns))?;
        self.safety.check(&published);
        Ok(())
    }
}
