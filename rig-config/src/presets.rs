//! The seed's parameter tables as shipped, named presets.
//!
//! | name | source |
//! |---|---|
//! | `seed-ch2-assistive` | Table 2.1, assistive column; §2.4 with Z̄_H = [0.5, 1] |
//! | `seed-ch2-active-safety` | Table 2.1, active-safety column; §2.4 with Z̄_H = [0.1, 0.1] |
//! | `seed-ch4-assistive` | Table 4.1, assistive column |
//! | `seed-ch4-active-safety` | Table 4.1, active-safety column |
//! | `rig-hardware` | Table 3.1: the real rig (72:15 belt) on SocketCAN `can0` |
//!
//! A preset may itself start from another (`preset = "..."` at its top).

use crate::ConfigError;

const PRESETS: &[(&str, &str)] = &[
    (
        "seed-ch2-assistive",
        include_str!("../presets/seed-ch2-assistive.toml"),
    ),
    (
        "seed-ch2-active-safety",
        include_str!("../presets/seed-ch2-active-safety.toml"),
    ),
    (
        "seed-ch4-assistive",
        include_str!("../presets/seed-ch4-assistive.toml"),
    ),
    (
        "seed-ch4-active-safety",
        include_str!("../presets/seed-ch4-active-safety.toml"),
    ),
    ("rig-hardware", include_str!("../presets/rig-hardware.toml")),
];

/// The preset used when nothing else is said.
pub const DEFAULT: &str = "seed-ch2-assistive";

/// Names of all shipped presets.
pub fn names() -> Vec<&'static str> {
    PRESETS.iter().map(|(n, _)| *n).collect()
}

/// The TOML text of a preset as shipped (it may refer to a base preset).
pub fn preset_text(name: &str) -> Option<&'static str> {
    PRESETS.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// A preset with its base presets resolved, as a TOML table; `None` if unknown.
pub(crate) fn preset_table(name: &str) -> Option<Result<toml::Table, ConfigError>> {
    preset_table_depth(name, 0)
}

fn preset_table_depth(name: &str, depth: usize) -> Option<Result<toml::Table, ConfigError>> {
    let text = preset_text(name)?;
    let origin = format!("preset:{name}");
    Some((|| {
        let mut table: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| ConfigError::Parse {
                    file: origin.clone(),
                    message: e.to_string(),
                })?;
        match table.remove("preset") {
            None => Ok(table),
            Some(toml::Value::String(base)) if depth < 8 => {
                let mut b = preset_table_depth(&base, depth + 1).ok_or_else(|| {
                    ConfigError::UnknownPreset {
                        file: origin.clone(),
                        name: base.clone(),
                        known: names().join(", "),
                    }
                })??;
                crate::merge(&mut b, table);
                Ok(b)
            }
            Some(other) => Err(ConfigError::Parse {
                file: origin.clone(),
                message: format!(
                    "preset = {other}: not a preset name, or presets nest deeper than 8"
                ),
            }),
        }
    })())
}
