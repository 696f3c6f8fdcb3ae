//! The layering check: every crate of the workspace stands in one layer of
//! docs/architecture.md's table ("Layers and folders"), and a crate's `[dependencies]` (normal
//! and build) reach only crates of its own or lower layers. `[dev-dependencies]` may reach any
//! layer (a test of a low crate may use the test kit). The table is read from the docs, the
//! dependencies from `cargo metadata`, so the docs cannot drift from the code.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns unwrap too

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The workspace's root: the parent of this package's directory (`tests/`).
fn root() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().unwrap_or(manifest).to_path_buf()
}

/// Crate name → layer, from the table under `## Layers and folders`: rows
/// `| <layer> | <folders> | <crates in backticks> | ... |`.
fn layers_of(doc: &str) -> Result<BTreeMap<String, u32>, String> {
    let start = doc
        .find("## Layers and folders")
        .ok_or("docs/architecture.md has no \"## Layers and folders\" section")?;
    let section = &doc[start + 3..];
    let section = &section[..section.find("\n## ").unwrap_or(section.len())];
    let mut layers = BTreeMap::new();
    for line in section.lines().filter(|l| l.starts_with('|')) {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        let Some(Ok(layer)) = cells.get(1).map(|c| c.parse::<u32>()) else {
            continue; // the header and its rule
        };
        let crates: Vec<String> = cells
            .get(3)
            .unwrap_or(&"")
            .split('`')
            .skip(1)
            .step_by(2)
            .map(str::to_owned)
            .collect();
        if crates.is_empty() {
            return Err(format!("layer row names no crate: {line}"));
        }
        for c in crates {
            if let Some(old) = layers.insert(c.clone(), layer) {
                return Err(format!("{c} stands in two layers, {old} and {layer}"));
            }
        }
    }
    if layers.is_empty() {
        return Err("the layer table has no rows".into());
    }
    Ok(layers)
}

/// A workspace crate and its normal and build dependencies on other workspace crates.
#[derive(Debug)]
struct Member {
    name: String,
    deps: Vec<String>,
}

fn members(metadata: &serde_json::Value) -> Vec<Member> {
    let packages = metadata["packages"].as_array().cloned().unwrap_or_default();
    let names: Vec<String> = packages
        .iter()
        .filter_map(|p| p["name"].as_str().map(str::to_owned))
        .collect();
    packages
        .iter()
        .map(|p| Member {
            name: p["name"].as_str().unwrap_or_default().to_owned(),
            deps: p["dependencies"]
                .as_array()
                .into_iter()
                .flatten()
                .filter(|d| d["kind"].is_null() || d["kind"] == "build")
                .filter_map(|d| d["name"].as_str())
                .filter(|d| names.iter().any(|n| n == d))
                .map(str::to_owned)
                .collect(),
        })
        .collect()
}

/// Every way the workspace breaks the table: a crate not in it, a row naming no workspace
/// crate, a dependency on a higher layer.
fn violations(layers: &BTreeMap<String, u32>, members: &[Member]) -> Vec<String> {
    let mut v = Vec::new();
    for m in members {
        let Some(&own) = layers.get(&m.name) else {
            v.push(format!("{} is in no layer of docs/architecture.md", m.name));
            continue;
        };
        for d in &m.deps {
            match layers.get(d) {
                Some(&l) if l > own => v.push(format!(
                    "{} (layer {own}) depends on {d} (layer {l}): a dependency runs up",
                    m.name
                )),
                _ => {}
            }
        }
    }
    for c in layers.keys() {
        if !members.iter().any(|m| &m.name == c) {
            v.push(format!(
                "docs/architecture.md lists {c}, which is no workspace crate"
            ));
        }
    }
    v
}

/// The workspace's `cargo metadata` (its own packages only).
fn metadata() -> serde_json::Value {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(root())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "cargo metadata: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn every_crate_depends_only_on_its_own_or_lower_layers_as_docs_architecture_lists_them() {
    let doc = std::fs::read_to_string(root().join("docs/architecture.md")).unwrap();
    let layers = layers_of(&doc).unwrap();
    let members = members(&metadata());
    assert!(members.len() >= 20, "{} workspace crates?", members.len());
    let v = violations(&layers, &members);
    assert!(v.is_empty(), "the layering is broken:\n{}", v.join("\n"));
}

#[test]
fn the_check_finds_an_upward_dependency_an_unlisted_crate_and_a_stale_row() {
    let doc = "## Layers and folders\n\n| layer | folder | crate | what |\n|---|---|---|---|\n\
               | 0 | `a/` | `rig-a` | ground |\n| 1 | `b/` | `rig-b`, `rig-c` | above |\n\
               | 2 | `z/` | `rig-gone` | removed |\n\n## Next\n| 9 | x | `rig-x` | not read |\n";
    let layers = layers_of(doc).unwrap();
    assert_eq!(layers.len(), 4);
    assert_eq!(layers["rig-c"], 1);
    let m = |name: &str, deps: &[&str]| Member {
        name: name.into(),
        deps: deps.iter().map(|d| d.to_string()).collect(),
    };
    let ok = [
        m("rig-a", &[]),
        m("rig-b", &["rig-a", "rig-c"]),
        m("rig-c", &[]),
        m("rig-gone", &["rig-b"]),
    ];
    assert!(
        violations(&layers, &ok).is_empty(),
        "{:?}",
        violations(&layers, &ok)
    );
    let bad = [
        m("rig-a", &["rig-b"]),
        m("rig-b", &[]),
        m("rig-c", &[]),
        m("rig-new", &[]),
    ];
    let v = violations(&layers, &bad);
    assert!(
        v.iter()
            .any(|e| e.contains("rig-a (layer 0) depends on rig-b (layer 1)")),
        "{v:?}"
    );
    assert!(
        v.iter().any(|e| e.contains("rig-new is in no layer")),
        "{v:?}"
    );
    assert!(
        v.iter()
            .any(|e| e.contains("lists rig-gone, which is no workspace crate")),
        "{v:?}"
    );
    assert_eq!(v.len(), 3, "{v:?}");
    assert!(layers_of("## Layers and folders\n| 1 | `x/` | no crate | y |\n").is_err());
    assert!(layers_of("# nothing\n").is_err());
}

#[test]
fn every_service_binary_is_built_by_the_package_rig_up_names_for_it() {
    // `rig up` tells a user with a missing binary `cargo build -p PACKAGE --bin NAME`.
    let metadata = metadata();
    let packages = metadata["packages"].as_array().cloned().unwrap_or_default();
    for service in rig_core::ServiceId::ALL {
        let package = rig_supervisor::run::children::package_of(service);
        let p = packages
            .iter()
            .find(|p| p["name"] == package)
            .unwrap_or_else(|| panic!("{service:?}: no package {package}"));
        let has_bin = p["targets"].as_array().into_iter().flatten().any(|t| {
            t["name"] == service.name()
                && t["kind"]
                    .as_array()
                    .is_some_and(|k| k.iter().any(|k| k == "bin"))
        });
        assert!(
            has_bin,
            "{service:?}: package {package} builds no binary {}",
            service.name()
        );
    }
}
