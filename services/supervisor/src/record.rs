//! The rig's data streams as CSV: one row per [`RigState`] or [`MotorStatus`], every field,
//! floats in Rust's shortest round-trip form (so two files are equal exactly when the
//! streams are bit-identical). `rig up --record DIR` and `rig sim --out DIR` write the same
//! format: `DIR/rig_state.csv` and `DIR/motor_status.csv` have the columns of the recording's
//! CSV export (the field names of `rig_recorder`'s schema: `motor_state.ok`, ...). `rig sim`
//! writes one motor status per step; a lock-step recording has one more, the finish step's.

use rig_contract::fields::{Fields, Value};
use rig_contract::{MotorStatus, Recorded, RigState};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The CSV file name of `T`'s stream in a record directory (`rig_state.csv`): as the
/// recording's CSV export names it.
pub fn csv_file<T: Recorded>() -> String {
    format!("{}.csv", T::STREAM.short_name())
}

/// The CSV header of `T`: its field names ([`Fields::schema`]), as the recording's CSV
/// export writes it.
pub fn csv_header<T: Fields>() -> String {
    T::schema()
        .iter()
        .map(|(n, _)| *n)
        .collect::<Vec<_>>()
        .join(",")
}

/// One CSV row of `m`: every field ([`Fields::values`]) as the recording's CSV export writes
/// it ([`Value::write_csv`]).
pub fn csv_row<T: Fields>(m: &T) -> String {
    let mut row = String::new();
    write_row(m, &mut Vec::new(), &mut row);
    row
}

fn write_row<T: Fields>(m: &T, values: &mut Vec<Value>, row: &mut String) {
    values.clear();
    m.values(values);
    row.clear();
    for (i, v) in values.iter().enumerate() {
        if i > 0 {
            row.push(',');
        }
        v.write_csv(row);
    }
}

/// Why a record could not be written.
#[derive(Debug, thiserror::Error)]
#[error("rig sim --out: {path}: {source}")]
pub struct RecordError {
    /// The file.
    pub path: PathBuf,
    /// The cause.
    #[source]
    pub source: std::io::Error,
}

struct CsvFile {
    path: PathBuf,
    out: BufWriter<File>,
    values: Vec<Value>,
    row: String,
}

impl CsvFile {
    /// `dir/<T's file>` with `T`'s header.
    fn create<T: Recorded>(dir: &Path) -> Result<Self, RecordError> {
        let path = dir.join(csv_file::<T>());
        let err = |source| RecordError {
            path: path.clone(),
            source,
        };
        let mut out = BufWriter::new(File::create(&path).map_err(err)?);
        writeln!(out, "{}", csv_header::<T>()).map_err(err)?;
        Ok(Self {
            path,
            out,
            values: Vec::new(),
            row: String::new(),
        })
    }
    fn row<T: Fields>(&mut self, m: &T) -> Result<(), RecordError> {
        write_row(m, &mut self.values, &mut self.row);
        writeln!(self.out, "{}", self.row).map_err(|source| RecordError {
            path: self.path.clone(),
            source,
        })
    }
    fn flush(&mut self) -> Result<(), RecordError> {
        self.out.flush().map_err(|source| RecordError {
            path: self.path.clone(),
            source,
        })
    }
}

/// A record directory being written.
pub struct Recorder {
    states: CsvFile,
    motor: CsvFile,
    impedance: CsvFile,
    /// A study run's world (created with the first world state).
    world: Option<CsvFile>,
    dir: PathBuf,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("states", &self.states.path)
            .finish_non_exhaustive()
    }
}

impl Recorder {
    /// Creates `dir` (if needed) and its two files.
    pub fn create(dir: &Path) -> Result<Self, RecordError> {
        if std::fs::metadata(dir).is_ok_and(|m| !m.is_dir()) {
            return Err(RecordError {
                path: dir.to_path_buf(),
                source: std::io::Error::new(
                    std::io::ErrorKind::NotADirectory,
                    "is not a directory (--out takes the folder to write the CSV files into)",
                ),
            });
        }
        std::fs::create_dir_all(dir).map_err(|source| RecordError {
            path: dir.to_path_buf(),
            source,
        })?;
        Ok(Self {
            states: CsvFile::create::<RigState>(dir)?,
            motor: CsvFile::create::<MotorStatus>(dir)?,
            impedance: CsvFile::create::<rig_contract::ImpedanceCommand>(dir)?,
            world: None,
            dir: dir.to_path_buf(),
        })
    }
    /// Appends an impedance command.
    pub fn impedance(&mut self, c: &rig_contract::ImpedanceCommand) -> Result<(), RecordError> {
        self.impedance.row(c)
    }
    /// Appends a study run's world state (the file is created with the first).
    pub fn world(&mut self, w: &rig_contract::WorldState) -> Result<(), RecordError> {
        if self.world.is_none() {
            self.world = Some(CsvFile::create::<rig_contract::WorldState>(&self.dir)?);
        }
        match &mut self.world {
            Some(f) => f.row(w),
            None => Ok(()),
        }
    }
    /// Appends a rig state.
    pub fn state(&mut self, s: &RigState) -> Result<(), RecordError> {
        self.states.row(s)
    }
    /// Appends a motor status.
    pub fn motor(&mut self, m: &MotorStatus) -> Result<(), RecordError> {
        self.motor.row(m)
    }
    /// Flushes every file.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.states.flush()?;
        self.impedance.flush()?;
        if let Some(w) = &mut self.world {
            w.flush()?;
        }
        self.motor.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rig_contract::Stamp;
    use std::fmt::Write as _;

    // The hand-written rows and headers `rig sim --out` wrote before the registry: the
    // generic ones must give the same bytes.
    /// The header before the registry (written by hand).
    const RIG_STATE_HEADER: &str = "seq,t_ns,column_angle_rad,column_rate_rad_per_s,column_accel_rad_per_s2,sensor_torque_nm,grip_normalised,driver_damping_nms_per_rad,driver_stiffness_nm_per_rad,automation_damping_nms_per_rad,automation_stiffness_nm_per_rad,automation_intent_rad,automation_intent_rate_rad_per_s,automation_torque_nm,duty,vehicle_lateral_velocity_m_per_s,vehicle_yaw_rate_rad_per_s,vehicle_lateral_position_m,vehicle_yaw_rad,vehicle_distance_m,grip_level,sensors_stale,impedance_stale,motor_stale,sensor_seq,impedance_seq";

    /// The header before the registry (written by hand).
    const MOTOR_STATUS_HEADER: &str = "seq,t_ns,motor_rx_ns,applied_duty,current_a,bus_voltage_v,commanded_duty,node_fault_bits,node_mode,request_stale,motor_state_stale,limited,motor_state.ok,motor_state.lost,motor_state.repeated,motor_state.corrupt,motor_state.wrong_sequence,motor_state.undecodable,commands_sent";

    /// One CSV row of a rig state.
    fn rig_state_row(s: &RigState) -> String {
        let mut r = format!("{},{}", s.stamp.seq, s.stamp.t_ns);
        for v in [
            s.column_angle_rad,
            s.column_rate_rad_per_s,
            s.column_accel_rad_per_s2,
            s.sensor_torque_nm,
            s.grip_normalised,
            s.driver_damping_nms_per_rad,
            s.driver_stiffness_nm_per_rad,
            s.automation_damping_nms_per_rad,
            s.automation_stiffness_nm_per_rad,
            s.automation_intent_rad,
            s.automation_intent_rate_rad_per_s,
            s.automation_torque_nm,
            s.duty,
            s.vehicle_lateral_velocity_m_per_s,
            s.vehicle_yaw_rate_rad_per_s,
            s.vehicle_lateral_position_m,
            s.vehicle_yaw_rad,
            s.vehicle_distance_m,
        ] {
            let _ = write!(r, ",{v}");
        }
        let _ = write!(
            r,
            ",{},{},{},{},{},{}",
            s.grip_level,
            u8::from(s.sensors_stale),
            u8::from(s.impedance_stale),
            u8::from(s.motor_stale),
            s.sensor_seq,
            s.impedance_seq
        );
        r
    }

    /// One CSV row of a motor status.
    fn motor_status_row(m: &MotorStatus) -> String {
        let c = &m.motor_state;
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            m.stamp.seq,
            m.stamp.t_ns,
            m.motor_rx_ns,
            m.applied_duty,
            m.current_a,
            m.bus_voltage_v,
            m.commanded_duty,
            m.node_fault_bits,
            m.node_mode,
            u8::from(m.request_stale),
            u8::from(m.motor_state_stale),
            u8::from(m.limited),
            c.ok,
            c.lost,
            c.repeated,
            c.corrupt,
            c.wrong_sequence,
            c.undecodable,
            m.commands_sent
        )
    }

    #[test]
    fn sim_csv_files_headers_and_rows_are_the_hand_written_ones() {
        assert_eq!(csv_file::<RigState>(), "rig_state.csv");
        assert_eq!(csv_file::<MotorStatus>(), "motor_status.csv");
        assert_eq!(csv_header::<RigState>(), RIG_STATE_HEADER);
        assert_eq!(csv_header::<MotorStatus>(), MOTOR_STATUS_HEADER);
        let mut m = MotorStatus {
            stamp: Stamp { seq: 3, t_ns: 4 },
            motor_rx_ns: 5,
            applied_duty: -0.25,
            current_a: 1.5,
            bus_voltage_v: 24.0,
            commanded_duty: 0.1,
            node_fault_bits: 6,
            node_mode: 2,
            request_stale: true,
            limited: true,
            commands_sent: 9,
            ..MotorStatus::default()
        };
        m.motor_state.ok = 11;
        m.motor_state.lost = 12;
        m.motor_state.undecodable = 13;
        assert_eq!(csv_row(&m), motor_status_row(&m));
        m.current_a = f64::NAN;
        m.bus_voltage_v = f64::NEG_INFINITY;
        assert_eq!(csv_row(&m), motor_status_row(&m));
        let s = RigState {
            stamp: Stamp { seq: 7, t_ns: 8 },
            column_angle_rad: 0.1,
            duty: -0.0,
            grip_level: 2,
            motor_stale: true,
            sensor_seq: 5,
            impedance_seq: 6,
            vehicle_distance_m: 1e-7,
            vehicle_yaw_rad: f64::from_bits(1),
            automation_torque_nm: f64::NAN,
            ..RigState::default()
        };
        assert_eq!(csv_row(&s), rig_state_row(&s));
    }

    #[test]
    fn rows_written_to_the_files_are_the_generic_rows() {
        let dir = std::env::temp_dir().join(format!("rig-record-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut r = Recorder::create(&dir).unwrap_or_else(|e| panic!("{e}"));
        let s = RigState {
            duty: 0.5,
            ..RigState::default()
        };
        let m = MotorStatus {
            limited: true,
            ..MotorStatus::default()
        };
        for _ in 0..2 {
            r.state(&s).unwrap_or_else(|e| panic!("{e}"));
            r.motor(&m).unwrap_or_else(|e| panic!("{e}"));
        }
        r.flush().unwrap_or_else(|e| panic!("{e}"));
        let read = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap_or_default();
        assert_eq!(
            read("rig_state.csv"),
            format!("{RIG_STATE_HEADER}\n{0}\n{0}\n", rig_state_row(&s))
        );
        assert_eq!(
            read("motor_status.csv"),
            format!("{MOTOR_STATUS_HEADER}\n{0}\n{0}\n", motor_status_row(&m))
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
