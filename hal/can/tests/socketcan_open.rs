//! Opening SocketCAN: on a kernel without it (CONFIG_CAN off) the error says so; on a kernel
//! with it, a missing interface is reported as such.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside #[test] fns

use rig_can::BusErrorKind;
use rig_can::socketcan::{SocketCanBus, SocketCanError, probe_socketcan};

const NO_SOCKETCAN: &str = "this kernel has no SocketCAN (socket(AF_CAN) failed: EAFNOSUPPORT); load the can/can-raw modules or use a kernel with CONFIG_CAN, or use the virtual bus (bus.backend = \"virtual\")";

#[test]
fn open_reports_missing_socketcan_or_missing_interface() {
    let err = SocketCanBus::open("vcan0").err();
    match probe_socketcan() {
        Err(SocketCanError::NoSocketCan) => {
            let err = err.expect("open must fail without SocketCAN");
            assert_eq!(err.kind(), BusErrorKind::Unsupported);
            assert_eq!(err.to_string(), NO_SOCKETCAN);
        }
        Err(other) => {
            // e.g. can present but can-raw missing: still Unsupported.
            assert_eq!(other.kind(), BusErrorKind::Unsupported, "{other}");
        }
        Ok(()) => {
            // This kernel has SocketCAN: a surely-missing interface is NotFound.
            let err = SocketCanBus::open("rigmissing7").expect_err("no such interface");
            assert_eq!(err.kind(), BusErrorKind::NotFound);
            assert_eq!(
                err.to_string(),
                "no CAN interface 'rigmissing7' (ENODEV): create it with `ip link add dev rigmissing7 type vcan && ip link set up rigmissing7`, or check the name"
            );
            eprintln!("SocketCAN present; vcan0 open gave: {err:?}");
        }
    }
}

#[test]
fn missing_interface_message_names_interface_and_fix() {
    let e = SocketCanError::NoInterface {
        iface: "vcan0".into(),
    };
    assert_eq!(e.kind(), BusErrorKind::NotFound);
    assert_eq!(
        e.to_string(),
        "no CAN interface 'vcan0' (ENODEV): create it with `ip link add dev vcan0 type vcan && ip link set up vcan0`, or check the name"
    );
}
