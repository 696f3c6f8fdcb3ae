//! The rig's processes, by id: the code they carry in every stamp and heartbeat.

/// The rig's services.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum ServiceId {
    /// The emulated hardware (`rig-emu`).
    Emulator = 0,
    /// `sensors`.
    Sensors = 1,
    /// `motor-driver`.
    MotorDriver = 2,
    /// `plant`, the 1 kHz loop.
    Plant = 3,
    /// `modulator`.
    Modulator = 4,
    /// The supervisor (`rig`).
    Supervisor = 5,
    /// The recorder (`recorder`, rig-recorder): every topic and the CAN traffic to a file.
    Recorder = 6,
}

impl ServiceId {
    /// All services, in lock-step phase order.
    pub const ALL: [ServiceId; 7] = [
        ServiceId::Emulator,
        ServiceId::Sensors,
        ServiceId::Plant,
        ServiceId::MotorDriver,
        ServiceId::Modulator,
        ServiceId::Supervisor,
        ServiceId::Recorder,
    ];

    /// From a code.
    pub fn from_code(c: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|s| *s as u8 == c)
    }

    /// The binary's name.
    pub fn name(self) -> &'static str {
        match self {
            ServiceId::Emulator => "rig-emu",
            ServiceId::Sensors => "sensors",
            ServiceId::MotorDriver => "motor-driver",
            ServiceId::Plant => "plant",
            ServiceId::Modulator => "modulator",
            ServiceId::Supervisor => "rig",
            ServiceId::Recorder => "recorder",
        }
    }
}
