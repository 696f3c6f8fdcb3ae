//! `topic-value`: a rogue writer on the registry's topic whose role names the fault's topic
//! ([`rig_contract::TopicRole::inject`]): the newest valid message of the real writer, with
//! one field set by its schema name ([`Fields::set_value`]).

use rig_config::faults::FaultTopic;
use rig_contract::fields::{Fields, Value};
use rig_contract::ipc::{Domain, IpcError, Reader, Writer};
use rig_contract::{Recorded, StreamVisitor, for_each_stream};

/// A rogue writer of one topic, whatever its type.
pub(super) trait Rogue: Send {
    /// The topic's name.
    fn topic(&self) -> &'static str;
    /// Takes the newest valid message of the topic as the template (the rogue's own are
    /// skipped), then publishes `n` copies of it with `field = v`, stamped `t_ns`.
    fn inject(&mut self, field: &str, v: f64, n: u64, t_ns: u64) -> Result<(), IpcError>;
}

struct RogueWriter<T: Recorded> {
    reader: Reader<T>,
    writer: Writer<T>,
    template: T,
}

impl<T: Recorded> Rogue for RogueWriter<T> {
    fn topic(&self) -> &'static str {
        T::TOPIC.spec.name
    }

    fn inject(&mut self, field: &str, v: f64, n: u64, t_ns: u64) -> Result<(), IpcError> {
        let template = &mut self.template;
        self.reader.drain(|m| {
            if m.check().is_ok() {
                *template = m;
            }
        })?;
        for _ in 0..n {
            let mut m = self.template;
            set_field(&mut m, field, v);
            m.stamp_mut().t_ns = t_ns;
            self.writer.publish(m)?;
        }
        Ok(())
    }
}

/// Sets the `f64` field `field` of `m` to `v` (bit for bit), in place; `false`: `m` has no
/// such `f64` field (the fault check refuses a field its topic does not list).
pub(super) fn set_field<T: Fields>(m: &mut T, field: &str, v: f64) -> bool {
    m.set_value(field, Value::F64(v.to_bits()))
}

/// A rogue writer, or the topic that did not open and why.
type Opened = Result<Box<dyn Rogue>, (&'static str, IpcError)>;

/// Opens the rogue writer of the registry's topic whose role names `topic`.
struct Open<'a> {
    domain: &'a Domain,
    topic: &'static str,
    opened: Option<Opened>,
}

impl StreamVisitor for Open<'_> {
    fn visit<T: Recorded>(&mut self) {
        if self.opened.is_none() && T::ROLE.inject == Some(self.topic) {
            let name = T::TOPIC.spec.name;
            // The reader first: it sees the real writer's next message.
            let rogue = self.domain.reader(T::TOPIC).and_then(|reader| {
                let writer = self.domain.writer(T::TOPIC)?;
                Ok(Box::new(RogueWriter {
                    reader,
                    writer,
                    template: T::default(),
                }) as Box<dyn Rogue>)
            });
            self.opened = Some(rogue.map_err(|e| (name, e)));
        }
    }
}

/// The rogue writer of `topic` (`None`: no topic of the registry is injectable as it; an
/// error names the topic that did not open).
pub(super) fn open(domain: &Domain, topic: FaultTopic) -> Option<Opened> {
    let mut o = Open {
        domain,
        topic: topic.name(),
        opened: None,
    };
    for_each_stream(&mut o);
    o.opened
}

#[cfg(test)]
mod tests {
    use super::*;
    use rig_contract::{ImpedanceCommand, SensorSample};

    // What `topic-value` set before the registry, by hand: the generic setter must set the
    // same bytes for every field a fault may name.
    fn set_field_sample(s: &mut SensorSample, field: &str, v: f64) {
        match field {
            "column_angle_rad" => s.column_angle_rad = v,
            "sensor_torque_nm" => s.sensor_torque_nm = v,
            _ => s.grip_force_n = v,
        }
    }

    fn set_field_impedance(c: &mut ImpedanceCommand, field: &str, v: f64) {
        match field {
            "damping_nms_per_rad" => c.damping_nms_per_rad = v,
            "stiffness_nm_per_rad" => c.stiffness_nm_per_rad = v,
            _ => c.intent_rad = v,
        }
    }

    fn values<T: Fields>(m: &T) -> Vec<Value> {
        let mut v = Vec::new();
        m.values(&mut v);
        v
    }

    #[test]
    fn every_injectable_field_is_set_as_the_hand_written_setters_did() {
        let sample = SensorSample {
            column_angle_rad: 0.25,
            sensor_torque_nm: -1.0,
            grip_force_n: 40.0,
            reserved: [1, 2, 3, 4],
            ..SensorSample::default()
        };
        let command = ImpedanceCommand {
            damping_nms_per_rad: 2.0,
            stiffness_nm_per_rad: 30.0,
            intent_rad: 0.1,
            reserved: [5],
            ..ImpedanceCommand::default()
        };
        let nan = f64::from_bits(0x7ff8_0000_dead_beef);
        for v in [nan, 1.5, -0.0, f64::NEG_INFINITY] {
            for field in FaultTopic::SensorSample.fields() {
                let (mut a, mut b) = (sample, sample);
                set_field_sample(&mut a, field, v);
                assert!(set_field(&mut b, field, v), "{field}");
                assert_eq!(values(&a), values(&b), "{field} = {v}");
                assert_eq!(a.reserved, b.reserved);
            }
            for field in FaultTopic::Impedance.fields() {
                let (mut a, mut b) = (command, command);
                set_field_impedance(&mut a, field, v);
                assert!(set_field(&mut b, field, v), "{field}");
                assert_eq!(values(&a), values(&b), "{field} = {v}");
                assert_eq!(a.reserved, b.reserved);
            }
        }
        let mut s = sample;
        assert!(!set_field(&mut s, "no_such_field", 1.0));
        assert!(!set_field(&mut s, "encoder_count", 1.0));
        assert_eq!(values(&s), values(&sample));
    }
}
