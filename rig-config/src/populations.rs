//! Shipped populations of simulated participants (seed chapter 3, docs/participants.md).
//!
//! A population file describes how the parameters of the simulated participants are
//! distributed; `rig-emu`'s `participant::Population` reads, validates and draws from it.
//! The files live in `rig-config/populations/` next to the presets, so that one place holds
//! every shipped parameter set; this module only ships their text.
//!
//! | name | source |
//! |---|---|
//! | `seed-ch3` | §3.2.1 (27 participants), §3.2.3's grip-level impedance pairs; the rest not in seed |

const POPULATIONS: &[(&str, &str)] = &[("seed-ch3", include_str!("../populations/seed-ch3.toml"))];

/// The population used when nothing else is said.
pub const DEFAULT: &str = "seed-ch3";

/// Names of all shipped populations.
pub fn names() -> Vec<&'static str> {
    POPULATIONS.iter().map(|(n, _)| *n).collect()
}

/// The TOML text of a shipped population.
pub fn population_text(name: &str) -> Option<&'static str> {
    POPULATIONS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_population_is_shipped() {
        assert!(names().contains(&DEFAULT));
        let text = population_text(DEFAULT).unwrap_or_default();
        assert!(text.contains("format_version = 1"), "{text}");
        assert!(population_text("nobody").is_none());
    }
}
