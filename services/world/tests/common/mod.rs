//! Shared helpers of the rig-world tests.

#![allow(dead_code, clippy::unwrap_used)]

use rig_config::RigConfig;

/// The default preset (chapter 3's course, pursuit and protocol live in it).
pub fn cfg() -> RigConfig {
    RigConfig::preset(rig_config::presets::DEFAULT).unwrap()
}

/// A fresh directory under the system's temp dir.
pub fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("rig-world-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// FNV-1a of some bytes (a stable fingerprint for the pins).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}
