//! (d) Policy files: save → load gives the same actions bit for bit; damaged, mismatched or
//! NaN-holding files are refused with a typed error naming the file.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use candle_core::{Device, Tensor};
use common::Walk;
use rig_ddpg::{DdpgConfig, Policy, PolicyError, TrainOptions, Trained, sidecar_path, train};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

fn trained() -> Trained {
    let mut env = Walk::new(10);
    let cfg = DdpgConfig {
        hidden_units: 16,
        replay_start_size: 20,
        minibatch_size: 16,
        ..DdpgConfig::default()
    };
    let opts = TrainOptions {
        episodes: 5,
        max_steps_per_episode: 10,
        seed: u64::MAX - 3,
    };
    train(&mut env, &cfg, &opts, |_| {}).unwrap()
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rig-ddpg-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn observations() -> Vec<[f32; 2]> {
    (0..50)
        .map(|i| {
            let x = -1.0 + i as f32 / 25.0;
            [x, -x * 0.7]
        })
        .collect()
}

fn saved(name: &str) -> (Trained, PathBuf) {
    let t = trained();
    let path = dir(name).join("policy.safetensors");
    t.policy().unwrap().save(&path).unwrap();
    (t, path)
}

#[test]
fn round_trip_gives_the_same_actions_bit_for_bit() {
    let (t, path) = saved("roundtrip");
    let loaded = Policy::load(&path).unwrap();
    for s in observations() {
        let a = t.agent.act(&s).unwrap();
        let b = loaded.act(&s).unwrap();
        assert_eq!(
            a.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            b.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
    }
    let m = loaded.meta();
    assert_eq!((m.observation_dim, m.action_dim), (2, 1));
    assert_eq!(m.seed, u64::MAX - 3);
    assert_eq!(m.training_curve, t.report.episode_returns);
    assert_eq!(&m.config, t.agent.config());
    assert_eq!(m.candle_version, rig_ddpg::CANDLE_VERSION);
    assert!(Policy::load_for(&path, 2, 1).is_ok());
    let sidecar = std::fs::read_to_string(sidecar_path(&path)).unwrap();
    assert!(sidecar.contains("observation_dim = 2"), "{sidecar}");
}

fn expect_err(path: &Path) -> PolicyError {
    let e = Policy::load(path).expect_err("must be refused");
    let msg = e.to_string();
    assert!(
        msg.contains(&path.display().to_string())
            || msg.contains(&sidecar_path(path).display().to_string()),
        "{msg} names the file"
    );
    e
}

#[test]
fn truncated_and_garbage_files_are_refused() {
    let (_, path) = saved("truncated");
    let bytes = std::fs::read(&path).unwrap();
    for len in [0, 7, 8, 40, bytes.len() / 2, bytes.len() - 1] {
        std::fs::write(&path, &bytes[..len]).unwrap();
        assert!(
            matches!(expect_err(&path), PolicyError::Corrupt { .. }),
            "{len} bytes"
        );
    }
    let mut garbage = bytes.clone();
    garbage[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    std::fs::write(&path, &garbage).unwrap();
    assert!(matches!(expect_err(&path), PolicyError::Corrupt { .. }));
    std::fs::remove_file(&path).unwrap();
    assert!(matches!(expect_err(&path), PolicyError::Io { .. }));
}

#[test]
fn wrong_dims_are_refused() {
    let (_, path) = saved("dims");
    let side = sidecar_path(&path);
    let text = std::fs::read_to_string(&side).unwrap();
    std::fs::write(
        &side,
        text.replace("observation_dim = 2", "observation_dim = 3"),
    )
    .unwrap();
    match expect_err(&path) {
        PolicyError::Shape {
            tensor,
            expected,
            found,
            ..
        } => {
            assert_eq!(tensor, "layer0.weight");
            assert_eq!((expected, found), (vec![3, 16], vec![2, 16]));
        }
        e => panic!("{e}"),
    }
    std::fs::write(&side, &text).unwrap();
    assert!(matches!(
        Policy::load_for(&path, 4, 1),
        Err(PolicyError::Dims {
            found_obs: 2,
            expected_obs: 4,
            ..
        })
    ));
    std::fs::write(
        &side,
        text.replace("hidden_units = 16", "hidden_units = 17"),
    )
    .unwrap();
    assert!(matches!(expect_err(&path), PolicyError::Shape { .. }));
    std::fs::write(&side, text.replace("discount = 0.9", "discount = 1.5")).unwrap();
    match expect_err(&path) {
        PolicyError::Sidecar { reason, .. } => assert!(reason.contains("discount"), "{reason}"),
        e => panic!("{e}"),
    }
    std::fs::write(&side, format!("{text}\nextra = 1\n")).unwrap();
    assert!(matches!(expect_err(&path), PolicyError::Sidecar { .. }));
    std::fs::write(&side, "garbage = [").unwrap();
    assert!(matches!(expect_err(&path), PolicyError::Sidecar { .. }));
    std::fs::remove_file(&side).unwrap();
    assert!(matches!(expect_err(&path), PolicyError::Io { .. }));
}

/// Rewrites the weights file with `edit` applied to its tensors.
fn rewrite(path: &Path, edit: impl FnOnce(&mut HashMap<String, Tensor>)) {
    let mut tensors = candle_core::safetensors::load(path, &Device::Cpu).unwrap();
    edit(&mut tensors);
    candle_core::safetensors::save(&tensors, path).unwrap();
}

#[test]
fn nan_missing_extra_and_wrong_dtype_tensors_are_refused() {
    let (_, path) = saved("nan");
    let good = std::fs::read(&path).unwrap();
    rewrite(&path, |t| {
        let b = t["layer2.bias"].to_vec1::<f32>().unwrap();
        let mut b2 = b.clone();
        b2[5] = f32::NAN;
        t.insert(
            "layer2.bias".into(),
            Tensor::new(b2.as_slice(), &Device::Cpu).unwrap(),
        );
    });
    match expect_err(&path) {
        PolicyError::NonFinite { tensor, index, .. } => {
            assert_eq!((tensor.as_str(), index), ("layer2.bias", 5));
        }
        e => panic!("{e}"),
    }
    std::fs::write(&path, &good).unwrap();
    rewrite(&path, |t| {
        t.remove("layer3.weight");
    });
    assert!(matches!(
        expect_err(&path),
        PolicyError::MissingTensor { tensor, .. } if tensor == "layer3.weight"
    ));
    std::fs::write(&path, &good).unwrap();
    rewrite(&path, |t| {
        t.insert(
            "layer9.bias".into(),
            Tensor::zeros(3, candle_core::DType::F32, &Device::Cpu).unwrap(),
        );
    });
    assert!(matches!(
        expect_err(&path),
        PolicyError::UnexpectedTensor { .. }
    ));
    std::fs::write(&path, &good).unwrap();
    rewrite(&path, |t| {
        let w = t["layer0.weight"]
            .to_dtype(candle_core::DType::F64)
            .unwrap();
        t.insert("layer0.weight".into(), w);
    });
    assert!(matches!(expect_err(&path), PolicyError::DType { .. }));
    std::fs::write(&path, &good).unwrap();
    assert!(Policy::load(&path).is_ok());
}

#[test]
fn bad_observations_and_toml_names_are_refused() {
    let (_, path) = saved("obs");
    let p = Policy::load(&path).unwrap();
    assert!(matches!(
        p.act(&[0.0]),
        Err(PolicyError::Observation {
            expected: 2,
            found: 1
        })
    ));
    assert!(matches!(
        p.act(&[0.0, f32::NAN]),
        Err(PolicyError::NonFiniteObservation { index: 1 })
    ));
    let toml = path.with_extension("toml");
    assert!(matches!(
        p.save(&toml),
        Err(PolicyError::WeightsNamedToml { .. })
    ));
    assert!(matches!(
        Policy::load(&toml),
        Err(PolicyError::WeightsNamedToml { .. })
    ));
}

#[test]
fn candle_version_constant_matches_the_pin() {
    let manifest = include_str!("../../../Cargo.toml");
    let pin = format!(
        "candle-core = {{ version = \"={}\"",
        rig_ddpg::CANDLE_VERSION
    );
    assert!(manifest.contains(&pin), "workspace Cargo.toml pins {pin}");
}

#[test]
fn policy_and_agent_can_move_to_another_thread() {
    fn send_sync<T: Send + Sync>() {}
    fn send<T: Send>() {}
    send_sync::<Policy>();
    send::<rig_ddpg::Agent>();
}
