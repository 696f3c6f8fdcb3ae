//! Fixtures shared by the recorder's test files (each includes this with `mod common;`).

#![allow(dead_code, clippy::unwrap_used)]

use std::path::PathBuf;

use rig_recorder::{Header, all_streams};

/// A fresh, empty directory under the temp dir for test `name` of this process.
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rig-recorder-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A lock-step recording's header with every stream, on domain `test`.
pub fn header() -> Header {
    Header {
        format_version: rig_recorder::format::FORMAT_VERSION,
        versions: rig_recorder::versions(),
        created_unix_ns: 1,
        domain: "test".into(),
        clock: "lock-step".into(),
        bus: "virtual:test/vbus0".into(),
        bus_name: "vbus0".into(),
        step_ns: 1_000_000,
        scenario_name: "unit".into(),
        scenario_toml: "name = \"unit\"\n".into(),
        config_toml: "[rig]\nname = \"x\"\n".into(),
        streams: all_streams(),
    }
}
