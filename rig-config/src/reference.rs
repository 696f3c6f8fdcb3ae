//! The configuration reference (`rig config reference`, docs/parameters.md): every key the
//! checks know, with its value in the default preset, what is allowed and where the bound
//! comes from. It is made from the checks themselves ([`Checker::recording`]), so it cannot
//! drift from what a load enforces.

use crate::{Checked, Checker, ConfigError, DEFAULT_SCENARIO, RigConfig, Scenario, Validate};

/// Every key of `cfg` that the checks know, in the order they are checked.
pub fn config_keys(cfg: &RigConfig) -> Vec<Checked> {
    let mut c = Checker::recording();
    cfg.validate(&mut c);
    c.checked().to_vec()
}

/// Every key of the scenario file `s` that the checks know (its `[config]` table holds
/// configuration keys, listed by [`config_keys`]).
pub fn scenario_keys(s: &Scenario) -> Vec<Checked> {
    let mut c = Checker::recording();
    s.validate(&mut c);
    c.checked().to_vec()
}

/// `grip.levels[3].upper` → `grip.levels[i].upper`: one row per kind of key.
pub fn generic(key: &str) -> String {
    let mut out = String::with_capacity(key.len());
    let mut in_index = false;
    for ch in key.chars() {
        match ch {
            '[' => {
                in_index = true;
                out.push_str("[i");
            }
            ']' => {
                in_index = false;
                out.push(']');
            }
            _ if in_index => {}
            _ => out.push(ch),
        }
    }
    out
}

fn cell(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

/// One row of a reference table.
fn row(k: &Checked) -> String {
    format!(
        "| `{}` | {} | {} | {} |\n",
        generic(&k.key),
        cell(&k.value),
        cell(&k.allowed),
        cell(&k.source)
    )
}

/// The reference as Markdown, from the preset of the default scenario and every shipped
/// scenario.
pub fn reference_markdown() -> Result<String, ConfigError> {
    let default = Scenario::shipped(DEFAULT_SCENARIO)?;
    let cfg = RigConfig::preset(&default.preset)?;
    let mut out = String::new();
    out.push_str(&format!(
        "# Configuration reference\n\n\
         Every key of a configuration file and of a scenario file, what a load allows and where the bound\n\
         comes from (the seed's tables, data sheets, physics). A value outside its range is refused when the\n\
         file is loaded, with a message that names the file, the key, the value and the allowed range.\n\
         This file is generated from the checks themselves: `rig config reference > docs/parameters.md`\n\
         (a test fails when it differs). The value column is the preset `{}`; the presets and their\n\
         sources are in `rig-config/presets/`, and `rig config check FILE` checks a file without running it.\n",
        default.preset
    ));
    let mut section = String::new();
    let mut seen = std::collections::BTreeSet::new();
    for k in config_keys(&cfg) {
        if !seen.insert(generic(&k.key)) {
            continue;
        }
        let top = k.key.split('.').next().unwrap_or_default().to_string();
        let top = if top == "host" {
            k.key.split('.').take(2).collect::<Vec<_>>().join(".")
        } else {
            top
        };
        if top != section {
            out.push_str(&format!(
                "\n## [{top}]\n\n| key | value | allowed | why |\n|---|---|---|---|\n"
            ));
            section = top;
        }
        out.push_str(&row(&k));
    }
    out.push_str(
        "\n## Rules between keys\n\n\
         Checked at load as well, each naming both keys in its message:\n\n\
         - `host.plant.period_s` = `nodes.fast_cycle_s` (one lock-step step is one cycle of the fast frames).\n\
         - `host.motor_driver.duty_limit` ≤ `nodes.motor_duty_limit` and `host.motor_driver.duty_rate_limit_per_s` ≤\n  \
           `nodes.motor_duty_rate_limit_per_s`: the host's limit is never looser than the motor node's.\n\
         - `nodes.motor_duty_rate_limit_per_s` · `nodes.fast_cycle_s` ≤ 1: a slew limit that allows a full swing in one\n  \
           cycle limits nothing.\n\
         - Periods are whole multiples of their cycle: `host.modulator.period_s` and\n  \
           `host.motor_driver.safety_state_period_s` of `host.plant.period_s`; `host.motor_driver.command_period_s` and\n  \
           `nodes.heartbeat_cycle_s` of `nodes.fast_cycle_s`. With `host.modulator.policy = \"nmpc\"`,\n  \
           `host.modulator.period_s` = `nmpc.sample_time_s`.\n\
         - Stale bounds are at least one period of what they watch (`host.plant.impedance_stale_after_s` ≥\n  \
           `host.modulator.period_s`, `host.sensors.grip_stale_after_s` ≥ 1 / `sensors.grip_rate_hz`, ...), and each\n  \
           `host.safety.*_timeout_s` is at least the matching stale bound.\n\
         - Safety thresholds lie inside what can be seen: `host.safety.sensor_torque_limit_nm` < `sensors.torque_range_nm`,\n  \
           `host.plant.command_current_limit_a` < `host.safety.current_limit_a` < `motor.current_limit_a`,\n  \
           `host.safety.e2e_max_errors_per_window` below the\n  \
           frames in a window; `host.safety.bus_voltage_min_v` < `host.safety.bus_voltage_max_v`.\n\
         - `|driver.intent_amplitude_rad|` ≤ `mechanics.wheel_angle_limit_rad`; `grip.calibration_max_n` >\n  \
           `grip.calibration_min_n`; `grip.levels` ascend and the last ends at 1.\n\
         - `host.supervisor.topic_deadline_s` < `host.supervisor.heartbeat_silent_after_s` and > 2 ×\n  \
           `host.modulator.period_s`.\n\
         - Z_A's bounds: `automation.min_*` < `automation.max_*`; `max_stiffness_nm_per_rad` · `realisable_angle_error_rad` +\n  \
           `max_damping_nms_per_rad` · `realisable_rate_error_rad_per_s` ≤ `mechanics.belt_ratio` · `motor.torque_constant_nm_per_a` ·\n  \
           `host.plant.command_current_limit_a` (the highest impedance is not saturated inside the working\n  \
           range); `automation.initial_*`, `nmpc.fallback_*` and `host.plant.fallback_*` lie within the bounds;\n  \
           `nmpc.monitor_max_troubled` < `nmpc.monitor_window_updates`; `nmpc.schemes.adaptive.levels` has one set of\n  \
           weights per entry of `grip.levels`.\n\
         - The course ([docs/world.md](world.md)): `course.turn_radius_min_m` > `course.road_width_m` / 2 +\n  \
           `course.shoulder_width_m`; min ≤ max for the turn radii, turn angles and obstacle intervals; `course.length_m` holds\n  \
           the shortest turns and straights and the obstacles' longest stretch (`start_free_m` + spacing max − min +\n  \
           (count − 1) · spacing max + `end_free_m`).\n\
         - The pursuit's arcs: `pursuit.avoid_offset_m` ≥ `course.obstacle_diameter_m` / 2 + `pursuit.footprint_width_m` / 2 +\n  \
           `pursuit.clearance_margin_m`, and + `footprint_width_m` / 2 within the road and shoulder band;\n  \
           `pursuit.avoid_start_before_m` + `pursuit.avoid_end_after_m` ≤ `course.obstacle_spacing_min_m`;\n  \
           `avoid_start_before_m` ≤ `course.start_free_m`, `avoid_end_after_m` ≤ `course.end_free_m`.\n\
         - `protocol.cells`' counts add up to `course.obstacle_count`; no kind of cell is listed twice.\n",
    );
    out.push_str(
        "\n## Scenario files\n\n\
         The keys of a scenario besides its `[config]` table (which takes the keys above), from the shipped\n\
         scenarios; the value column is the first shipped scenario that has the key. `[[faults]]` entries\n\
         are described in docs/safety.md.\n\n\
         | key | value | allowed | why |\n|---|---|---|---|\n",
    );
    let mut seen = std::collections::BTreeSet::new();
    for name in Scenario::shipped_names() {
        let s = Scenario::shipped(name)?;
        for k in scenario_keys(&s) {
            if seen.insert(generic(&k.key)) {
                out.push_str(&row(&k));
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn indices_become_i() {
        assert_eq!(generic("grip.levels[12].upper"), "grip.levels[i].upper");
        assert_eq!(
            generic("driver.intent.segments[0].profile.delay_s"),
            "driver.intent.segments[i].profile.delay_s"
        );
    }
}
