//! (e) The agent refuses an invalid configuration, naming the key.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_ddpg::{Agent, DdpgConfig, DdpgError};

fn refused(cfg: DdpgConfig) -> String {
    match Agent::new(&cfg, 2, 1, 0) {
        Err(e @ DdpgError::Config(_)) => e.to_string(),
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("accepted"),
    }
}

#[test]
fn invalid_configs_are_refused_naming_the_key() {
    let d = DdpgConfig::default;
    let msg = refused(DdpgConfig {
        discount: 1.5,
        ..d()
    });
    assert!(msg.contains("discount") && msg.contains("1.5"), "{msg}");
    let msg = refused(DdpgConfig {
        minibatch_size: 0,
        ..d()
    });
    assert!(msg.contains("minibatch_size"), "{msg}");
    let msg = refused(DdpgConfig {
        replay_start_size: 200_000,
        ..d()
    });
    assert!(msg.contains("replay_start_size"), "{msg}");
    let msg = refused(DdpgConfig {
        target_smoothing: 0.0,
        ..d()
    });
    assert!(msg.contains("target_smoothing"), "{msg}");
    assert!(Agent::new(&d(), 2, 1, 0).is_ok());
    assert!(matches!(
        Agent::new(&d(), 0, 1, 0),
        Err(DdpgError::Invalid(_))
    ));
}

#[test]
fn config_reads_from_toml_and_refuses_unknown_keys() {
    let text = toml::to_string(&DdpgConfig::default()).unwrap();
    let back: DdpgConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, DdpgConfig::default());
    assert!(toml::from_str::<DdpgConfig>(&format!("{text}\ngamma = 0.5\n")).is_err());
}
