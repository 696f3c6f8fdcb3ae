//! The corruption sweep: every numeric key of every shipped preset and scenario is set to a
//! string, NaN, ±1e308, a negative number and zero in turn, and loaded. No out-of-range value
//! may be accepted, every numeric key must have a finite range in the checks (so
//! `rig config reference` lists it), and every refusal names the file, the key, the value
//! and what is allowed.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::collections::BTreeMap;

use rig_config::reference::{config_keys, scenario_keys};
use rig_config::{Checked, ConfigError, RigConfig, Scenario, presets};

/// A numeric leaf of a TOML document: its path (`grip.levels[2].upper`) and how to reach it.
#[derive(Debug, Clone)]
struct Leaf {
    path: String,
    steps: Vec<Step>,
    integer: bool,
}

#[derive(Debug, Clone)]
enum Step {
    Key(String),
    Index(usize),
}

fn leaves(v: &toml::Value, path: &str, steps: &mut Vec<Step>, out: &mut Vec<Leaf>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                steps.push(Step::Key(k.clone()));
                leaves(v, &p, steps, out);
                steps.pop();
            }
        }
        toml::Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                steps.push(Step::Index(i));
                leaves(v, &format!("{path}[{i}]"), steps, out);
                steps.pop();
            }
        }
        toml::Value::Integer(_) | toml::Value::Float(_) => out.push(Leaf {
            path: path.to_string(),
            steps: steps.clone(),
            integer: matches!(v, toml::Value::Integer(_)),
        }),
        _ => {}
    }
}

fn set(root: &mut toml::Value, steps: &[Step], new: toml::Value) {
    let mut v = root;
    for s in steps {
        v = match s {
            Step::Key(k) => v.as_table_mut().unwrap().get_mut(k).unwrap(),
            Step::Index(i) => v.as_array_mut().unwrap().get_mut(*i).unwrap(),
        };
    }
    *v = new;
}

#[derive(Debug, Clone, Copy)]
enum Corruption {
    Text,
    NaN,
    Huge,
    NegHuge,
    Negative,
    Zero,
}

const ALL: [Corruption; 6] = [
    Corruption::Text,
    Corruption::NaN,
    Corruption::Huge,
    Corruption::NegHuge,
    Corruption::Negative,
    Corruption::Zero,
];

impl Corruption {
    fn value(self, integer: bool) -> toml::Value {
        match self {
            Corruption::Text => toml::Value::String("abc".into()),
            Corruption::NaN => toml::Value::Float(f64::NAN),
            Corruption::Huge => toml::Value::Float(1e308),
            Corruption::NegHuge => toml::Value::Float(-1e308),
            Corruption::Negative if integer => toml::Value::Integer(-1),
            Corruption::Negative => toml::Value::Float(-1.0),
            Corruption::Zero if integer => toml::Value::Integer(0),
            Corruption::Zero => toml::Value::Float(0.0),
        }
    }

    /// Never a value any key may take.
    fn always_refused(self) -> bool {
        !matches!(self, Corruption::Negative | Corruption::Zero)
    }

    fn number(self) -> f64 {
        match self {
            Corruption::Text | Corruption::NaN => f64::NAN,
            Corruption::Huge => 1e308,
            Corruption::NegHuge => -1e308,
            Corruption::Negative => -1.0,
            Corruption::Zero => 0.0,
        }
    }
}

/// `grip.levels[3].upper` → `grip.levels[i].upper` (the reference's rows); `a.points[2][0]`
/// → `a.points` (an array of numbers is checked as one key).
fn generic(key: &str) -> String {
    let mut out = rig_config::reference::generic(key);
    while let Some(s) = out.strip_suffix("[i]") {
        out = s.to_string();
    }
    out
}

fn leaf_name(path: &str) -> &str {
    let last = path.rsplit('.').next().unwrap_or(path);
    last.split('[').next().unwrap_or(last)
}

/// `in [lo, hi]` or `an integer in [lo, hi]` → (lo, hi).
fn bounds(allowed: &str) -> Option<(f64, f64)> {
    let inner = allowed.split_once('[')?.1.split_once(']')?.0;
    let (lo, hi) = inner.split_once(", ")?;
    Some((lo.parse().ok()?, hi.parse().ok()?))
}

fn registry(keys: &[Checked]) -> BTreeMap<String, Checked> {
    keys.iter().map(|k| (generic(&k.key), k.clone())).collect()
}

/// Checks one corrupted load's outcome; returns a description of what is wrong, if anything.
fn judge(
    origin: &str,
    key: &str,
    c: Corruption,
    result: Result<(), ConfigError>,
    reg: &BTreeMap<String, Checked>,
) -> Option<String> {
    let g = generic(key);
    match result {
        Ok(()) => {
            if c.always_refused() {
                return Some(format!("{origin}: {key} = {c:?} was accepted"));
            }
            let Some(entry) = reg.get(&g) else {
                return Some(format!("{origin}: {key} has no range in the checks"));
            };
            match bounds(&entry.allowed) {
                Some((lo, hi)) if (lo..=hi).contains(&c.number()) => None,
                Some((lo, hi)) => Some(format!(
                    "{origin}: {key} = {} was accepted outside [{lo}, {hi}]",
                    c.number()
                )),
                None => None, // a rule, not a range: it accepted the value
            }
        }
        Err(e) => {
            let msg = e.to_string();
            let mut missing = Vec::new();
            if !msg.contains(origin) {
                missing.push("the file");
            }
            match &e {
                ConfigError::Invalid { issues, .. } => {
                    let issue = issues.iter().find(|i| i.key == key || i.key.ends_with(key));
                    // A cross-key rule may report the other key, naming this one and its
                    // value in what it allows (`at most nodes.motor_duty_limit = 0`).
                    let named = issues.iter().any(|i| {
                        i.allowed
                            .contains(&format!("{key} = {}", rig_config::fmt_num(c.number())))
                    });
                    match issue {
                        None if named => {}
                        None => {
                            return Some(format!(
                                "{origin}: {key} = {c:?} refused, but no issue names the key: {msg}"
                            ));
                        }
                        Some(i) => {
                            let v: f64 = i.value.parse().unwrap_or(f64::NAN);
                            let same = (v.is_nan() && c.number().is_nan()) || v == c.number();
                            if !same {
                                missing.push("the value");
                            }
                            if i.allowed.is_empty() {
                                missing.push("what is allowed");
                            }
                        }
                    }
                }
                _ => {
                    if !msg.contains(leaf_name(key)) {
                        missing.push("the key");
                    }
                    if !(msg.contains("expected") || msg.contains("allowed")) {
                        missing.push("what is allowed");
                    }
                }
            }
            if missing.is_empty() {
                None
            } else {
                Some(format!(
                    "{origin}: {key} = {c:?}: the message does not name {}: {msg}",
                    missing.join(", ")
                ))
            }
        }
    }
}

/// Every corruption of every numeric leaf of `root` (a file named `sweep-NAME.toml`), loaded
/// by `load`; `checked` also reports a leaf the checks do not know. Returns the problems and
/// how many loads were tried.
fn sweep(
    name: &str,
    root: &toml::Value,
    reg: &BTreeMap<String, Checked>,
    load: impl Fn(&str, &str) -> Result<(), ConfigError>,
) -> (Vec<String>, usize) {
    let mut problems = Vec::new();
    let mut tried = 0usize;
    let mut found = Vec::new();
    leaves(root, "", &mut Vec::new(), &mut found);
    assert!(!found.is_empty(), "{name}: no numeric keys");
    for leaf in &found {
        match reg.get(&generic(&leaf.path)).map(|e| bounds(&e.allowed)) {
            None => problems.push(format!("{name}: {} has no check", leaf.path)),
            Some(Some((lo, hi))) if !(lo.is_finite() && hi.is_finite() && hi.abs() < 1e300) => {
                problems.push(format!("{name}: {} has an open range", leaf.path))
            }
            _ => {}
        }
        for c in ALL {
            let mut doc = root.clone();
            set(&mut doc, &leaf.steps, c.value(leaf.integer));
            let text = toml::to_string(&doc).unwrap();
            let origin = format!("sweep-{name}.toml");
            tried += 1;
            // A scenario's [config] keys are reported by the configuration's own check,
            // unprefixed.
            let key = leaf.path.strip_prefix("config.").unwrap_or(&leaf.path);
            if let Some(p) = judge(&origin, key, c, load(&text, &origin), reg) {
                problems.push(p);
            }
        }
    }
    (problems, tried)
}

fn assert_none(problems: &[String], tried: usize) {
    assert!(
        problems.is_empty(),
        "{} of {tried} corrupted loads went wrong:\n{}",
        problems.len(),
        problems.join("\n")
    );
}

#[test]
fn every_numeric_key_of_every_preset_refuses_corrupt_values() {
    let (mut problems, mut tried) = (Vec::new(), 0);
    for name in presets::names() {
        let cfg = RigConfig::preset(name).unwrap();
        let reg = registry(&config_keys(&cfg));
        let root = toml::Value::Table(cfg.to_toml_string().unwrap().parse().unwrap());
        let (p, n) = sweep(name, &root, &reg, |text, origin| {
            RigConfig::from_toml_str(text, origin).map(|_| ())
        });
        assert!(
            n > 600,
            "{name}: only {n} loads (every numeric key, six ways)"
        );
        problems.extend(p);
        tried += n;
    }
    assert_none(&problems, tried);
}

#[test]
fn every_numeric_key_of_every_shipped_scenario_refuses_corrupt_values() {
    let (mut problems, mut tried) = (Vec::new(), 0);
    for name in Scenario::shipped_names() {
        let s = Scenario::shipped(name).unwrap();
        let cfg = s.rig_config(name).unwrap();
        let mut reg = registry(&scenario_keys(&s));
        for (k, v) in registry(&config_keys(&cfg)) {
            reg.insert(format!("config.{k}"), v.clone());
            reg.insert(k, v);
        }
        let root = toml::Value::Table(toml::to_string(&s).unwrap().parse().unwrap());
        let (p, n) = sweep(name, &root, &reg, |text, origin| {
            Scenario::from_toml_str(text, origin).map(|_| ())
        });
        problems.extend(p);
        tried += n;
    }
    assert_none(&problems, tried);
}

#[test]
fn a_mistyped_bus_value_names_its_key() {
    let text = "preset = \"seed-ch2-assistive\"\n[bus]\nbackend = \"virtual\"\nname = \"vbus0\"\nreader_queue_frames = \"abc\"\n";
    let e = RigConfig::from_toml_str(text, "bus.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("bus.reader_queue_frames"), "{e}");
    assert!(e.contains("bus.toml"), "{e}");
    let text = "preset = \"seed-ch2-assistive\"\n[bus]\nbackend = \"virtual\"\nname = \"vbus0\"\nreader_queue_frames = 64\ncolour = 1\n";
    let e = RigConfig::from_toml_str(text, "bus.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("bus.colour"), "{e}");
}

#[test]
fn a_host_limit_looser_than_the_nodes_is_refused() {
    for (key, value, names) in [
        ("duty_limit", "0.95", "nodes.motor_duty_limit"),
        (
            "duty_rate_limit_per_s",
            "500.0",
            "nodes.motor_duty_rate_limit_per_s",
        ),
        ("command_period_s", "0.0015", "nodes.fast_cycle_s"),
    ] {
        let text =
            format!("preset = \"seed-ch2-assistive\"\n[host.motor_driver]\n{key} = {value}\n");
        let e = RigConfig::from_toml_str(&text, "x.toml").unwrap_err();
        let i = e
            .issues()
            .iter()
            .find(|i| i.key == format!("host.motor_driver.{key}"))
            .unwrap_or_else(|| panic!("{key} = {value}: {e}"));
        assert!(i.allowed.contains(names), "{key}: {}", i.allowed);
    }
    // Non-default: the rig-hardware preset with the node's limit lowered below the host's.
    let text = "preset = \"rig-hardware\"\n[nodes]\nmotor_duty_limit = 0.5\n";
    let e = RigConfig::from_toml_str(text, "hw.toml").unwrap_err();
    assert!(
        e.issues()
            .iter()
            .any(|i| i.key == "host.motor_driver.duty_limit"),
        "{e}"
    );
}

#[test]
fn the_reference_in_docs_is_what_the_checks_enforce() {
    let want = rig_config::reference::reference_markdown().unwrap();
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/parameters.md");
    let have = std::fs::read_to_string(path).unwrap_or_default();
    assert!(
        have == want,
        "docs/parameters.md is not the output of `rig config reference`; regenerate it with\n  cargo run -q --bin rig -- config reference > docs/parameters.md"
    );
}
