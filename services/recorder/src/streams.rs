//! The recorded streams: every recorded topic of the message registry
//! (`rig_contract::topics`), with its fixed id ([`StreamId`]) and its schema in the header
//! ([`stream_info`]). The ids, names and types come from the registry; this module turns
//! them into the header's [`StreamInfo`].

pub use rig_contract::{Recorded, StreamId, StreamRole};

use crate::format::{FieldInfo, StreamInfo};

/// A stream's schema, as the header carries it.
pub fn stream_info(id: StreamId) -> StreamInfo {
    StreamInfo {
        id: id as u8,
        topic: id.topic().into(),
        type_name: id.type_name().into(),
        fields: id
            .schema()
            .into_iter()
            .map(|(name, kind)| FieldInfo {
                name: name.into(),
                kind,
            })
            .collect(),
    }
}

/// Every stream's schema, in id order.
pub fn all_streams() -> Vec<StreamInfo> {
    StreamId::ALL.iter().map(|s| stream_info(*s)).collect()
}
