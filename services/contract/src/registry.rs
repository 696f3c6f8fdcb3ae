//! The message registry: one list (the `registry!` invocation in [`crate::topics`]) names
//! every topic with its message type, its QoS, what the rig does with it ([`TopicRole`]) and,
//! for a recorded topic, its stream in a recording ([`StreamRole`]). Everything that used to
//! be listed by hand per topic is generated from it or reads it:
//!
//! * the topic constants (`SENSOR_SAMPLE`, ...) and [`ALL_TOPICS`](crate::topics::ALL_TOPICS);
//! * [`Stamped`](crate::stamp::Stamped) (the IPC's access to the stamp) and
//!   [`Message`](crate::topics::Message) (the topic of a type, its
//!   role, its check on receipt) of every message type;
//! * [`StreamId`](crate::topics::StreamId), its ids, names and schemas, and
//!   [`Recorded`](crate::topics::Recorded) of
//!   every recorded type; [`for_each_stream`](crate::topics::for_each_stream) visits every
//!   recorded type in id order (the recorder's readers and counters, the header's schemas);
//! * a fault injector's rogue writers ([`TopicRole::inject`]) and the supervisor's topic
//!   deadlines ([`TopicRole::watched_owner`]).
//!
//! A message type's fields come from its own `fields!` list ([`crate::fields`]) next to its
//! struct. Adding a recorded topic therefore touches two files: the struct with its
//! `fields!` list (`messages.rs` or `safety.rs`) and one entry here (`topics.rs`); see
//! `docs/architecture.md`, "The message registry".

use rig_core::ServiceId;

/// What the rig does with a topic besides publishing and reading it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicRole {
    /// The service that must publish it while the rig runs: in real time the supervisor
    /// raises `topic-deadline` when it is silent ([`FaultCode::TopicDeadline`]).
    ///
    /// [`FaultCode::TopicDeadline`]: crate::safety::FaultCode::TopicDeadline
    pub watched_owner: Option<ServiceId>,
    /// A `topic-value` fault may publish on it (a rogue writer): the fault's `topic` in
    /// scenario files and on `rig inject --topic` (`rig_config::faults::FaultTopic::name`).
    /// The topic must allow a second publisher.
    pub inject: Option<&'static str>,
}

impl TopicRole {
    /// Nothing besides publishing and reading.
    pub const NONE: TopicRole = TopicRole {
        watched_owner: None,
        inject: None,
    };
}

/// A recorded topic's stream in a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamRole {
    /// The short name: CSV file stem (`rig_state` → `rig_state.csv`), MCAP channel, the
    /// report's stream table.
    pub short_name: &'static str,
    /// The field whose value tells one writer of the stream from another (topics with many
    /// writers: heartbeats, lock-step answers, faults), for the sequence-number check.
    pub publisher_field: Option<&'static str>,
    /// Whether `seq` numbers messages of the stream one by one (the lock-step requests
    /// carry the step index instead, the same for every phase of a step).
    pub seq_counts_messages: bool,
    /// A data topic of the rig's loop: in real time the recorder, once stopped, goes on
    /// draining until every writer of these is gone.
    pub stop_drain: bool,
}

impl StreamRole {
    /// A stream named `short_name`: one writer, `seq` counts messages, no stop drain.
    pub const fn named(short_name: &'static str) -> Self {
        Self {
            short_name,
            publisher_field: None,
            seq_counts_messages: true,
            stop_drain: false,
        }
    }
}

/// The registry: one entry per topic. See [`crate::topics`] for the entries and the
/// module documentation for what it generates. It is invoked once, in `topics.rs`, where the
/// traits it implements ([`Message`](crate::topics::Message),
/// [`Recorded`](crate::topics::Recorded)) and the types it names (`Topic`, `TopicSpec`) are in
/// scope: this module imports nothing of the topics.
///
/// ```ignore
/// /// Doc comment of the topic constant.
/// NAME: MessageType {
///     spec: TopicSpec { .. },              // name and QoS
///     role: TopicRole { .. },              // optional, default TopicRole::NONE
///     check: validate,                     // optional: the check on receipt
///     stream: StreamVariant = 12, StreamRole { .. },   // optional: recorded, with this id
/// }
/// ```
macro_rules! registry {
    (@role) => { $crate::registry::TopicRole::NONE };
    (@role $r:expr) => { $r };
    (@check $s:ident) => { Ok(()) };
    (@check $s:ident $c:ident) => { $s.$c() };

    ($(
        $(#[$doc:meta])*
        $name:ident : $ty:ident {
            spec: $spec:expr
            $(, role: $role:expr)?
            $(, check: $check:ident)?
            $(, stream: $sid:ident = $id:literal, $stream:expr)?
            $(,)?
        }
    )*) => {
        $(
            $(#[$doc])*
            pub const $name: Topic<$ty> = Topic::new($spec);

            impl $crate::stamp::Stamped for $ty {
                fn stamp_mut(&mut self) -> &mut $crate::stamp::Stamp {
                    &mut self.stamp
                }
                fn stamp(&self) -> $crate::stamp::Stamp {
                    self.stamp
                }
            }

            impl Message for $ty {
                const TOPIC: Topic<Self> = $name;
                const ROLE: $crate::registry::TopicRole = registry!(@role $($role)?);
                fn check(&self) -> Result<(), $crate::messages::InvalidMessage> {
                    registry!(@check self $($check)?)
                }
            }

            const _: () = assert!(
                <$ty as Message>::ROLE.inject.is_none()
                    || $name.spec.max_publishers >= 2,
                concat!(stringify!($name), ": an injectable topic needs a second publisher")
            );

            $(
                impl Recorded for $ty {
                    const STREAM: StreamId = StreamId::$sid;
                }
            )?
        )*

        /// Every topic's spec, in the registry's order (for `rig status`, the recorder,
        /// and the test that names are unique).
        pub const ALL_TOPICS: [TopicSpec; { [$(stringify!($name)),*].len() }] =
            [$($name.spec),*];

        /// Every topic's spec and role, in the registry's order.
        pub const TOPIC_ROLES: [(TopicSpec, $crate::registry::TopicRole); ALL_TOPICS.len()] =
            [$(($name.spec, <$ty as Message>::ROLE)),*];

        /// A stream's id in a recording: every recorded topic of the registry.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
        #[repr(u8)]
        pub enum StreamId {
            $($(
                #[doc = concat!("[`", stringify!($name), "`].")]
                $sid = $id,
            )?)*
        }

        impl StreamId {
            /// Every stream, in id order (the order the recorder drains them in each step).
            pub const ALL: [StreamId; { [$($(stringify!($sid),)?)*].len() }] =
                [$($(StreamId::$sid,)?)*];

            /// From an id.
            pub fn from_id(id: u8) -> Option<Self> {
                Self::ALL.get(usize::from(id)).copied()
            }

            /// The stream's role (its short name, publisher field, ...).
            pub const fn role(self) -> $crate::registry::StreamRole {
                match self {
                    $($(StreamId::$sid => $stream,)?)*
                }
            }

            /// The topic's name.
            pub fn topic(self) -> &'static str {
                match self {
                    $($(StreamId::$sid => $name.spec.name,)?)*
                }
            }

            /// The message type's name ([`Fields::TYPE_NAME`](crate::fields::Fields::TYPE_NAME)).
            pub fn type_name(self) -> &'static str {
                match self {
                    $($(StreamId::$sid => <$ty as $crate::fields::Fields>::TYPE_NAME,)?)*
                }
            }

            /// The message type's fields ([`Fields::schema`](crate::fields::Fields::schema)).
            pub fn schema(self) -> Vec<(&'static str, $crate::fields::Kind)> {
                match self {
                    $($(StreamId::$sid => <$ty as $crate::fields::Fields>::schema(),)?)*
                }
            }

            /// The short name: CSV file stem (`rig_state` → `rig_state.csv`) and MCAP
            /// channel.
            pub fn short_name(self) -> &'static str {
                self.role().short_name
            }

            /// The field whose value tells one writer of the stream from another (topics
            /// with many writers: heartbeats, lock-step answers), for the sequence-number
            /// check.
            pub fn publisher_field(self) -> Option<&'static str> {
                self.role().publisher_field
            }

            /// Whether `seq` numbers messages of the stream one by one (the lock-step
            /// requests carry the step index instead, the same for every phase of a step).
            pub fn seq_counts_messages(self) -> bool {
                self.role().seq_counts_messages
            }
        }

        // The ids are 0, 1, 2, .. in the registry's order: `ALL[id]` is the stream `id`.
        const _: () = {
            let mut i = 0;
            while i < StreamId::ALL.len() {
                assert!(
                    StreamId::ALL[i] as usize == i,
                    "stream ids must be 0, 1, 2, .. in the order of the registry"
                );
                i += 1;
            }
        };

        /// Calls `v` with every recorded type, in stream-id order.
        pub fn for_each_stream<V: StreamVisitor>(v: &mut V) {
            $($(
                let _ = StreamId::$sid;
                v.visit::<$ty>();
            )?)*
        }
    };
}
