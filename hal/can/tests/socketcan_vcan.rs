//! SocketCanBus on a live vcan, only where one exists: set `RIG_VCAN` to its name (e.g.
//! `RIG_VCAN=vcan0`, in the qemu VM). Without it every test prints that it skipped.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside #[test] fns

use rig_can::socketcan::{CanFilter, SocketCanBus, SocketCanOptions};
use rig_can::socketcand::{ServerConfig, SocketcandClient, SocketcandServer};
use rig_can::{BusErrorKind, CanBus, CanFrame, FrameKind, monotonic_ns};
use std::time::Duration;

fn vcan(test: &str) -> Option<String> {
    let iface = std::env::var("RIG_VCAN").ok();
    if iface.is_none() {
        println!("SKIPPED {test}: RIG_VCAN is not set (needs a live vcan, e.g. RIG_VCAN=vcan0)");
    }
    iface
}

fn recv(bus: &mut SocketCanBus) -> CanFrame {
    bus.recv_timeout(Duration::from_secs(2))
        .unwrap()
        .expect("a frame within 2 s")
}

#[test]
fn vcan_send_receive_own_and_timestamps() {
    let Some(iface) = vcan("vcan_send_receive_own_and_timestamps") else {
        return;
    };
    let mut a = SocketCanBus::open(&iface).unwrap();
    let mut b = SocketCanBus::open(&iface).unwrap();
    let own = SocketCanOptions {
        receive_own: true,
        ..SocketCanOptions::default()
    };
    let mut c = SocketCanBus::open_with(&iface, &own).unwrap();
    assert_eq!(a.interface(), iface);
    let t0 = monotonic_ns();
    let f = CanFrame::standard(0x123, &[1, 2, 3]).unwrap();
    a.send(&f).unwrap();
    for bus in [&mut b, &mut c] {
        let g = recv(bus);
        assert_eq!((g.id(), g.data()), (f.id(), f.data()));
        assert!(g.timestamp_ns + 1_000_000 >= t0 && g.timestamp_ns <= monotonic_ns() + 1_000_000);
    }
    assert_eq!(
        a.recv_timeout(Duration::from_millis(100)).unwrap(),
        None,
        "no own frames"
    );
    c.send(&f).unwrap();
    assert_eq!(recv(&mut c).data(), f.data(), "receive_own");
    let ext =
        CanFrame::data_frame(embedded_can::ExtendedId::new(0x1ABC_DEF0).unwrap(), &[9; 8]).unwrap();
    a.send(&ext).unwrap();
    let g = recv(&mut b);
    assert!(g.is_extended() && g.raw_id() == 0x1ABC_DEF0);
    assert_eq!(a.stats().tx_frames, 2);
    assert!(b.stats().rx_frames >= 2);
    assert!(
        a.send(&CanFrame::error_frame(0x40, [0; 8]))
            .is_err_and(|e| e.kind() == BusErrorKind::InvalidFrame)
    );
    assert!(b.has_kernel_timestamps());
}

#[test]
fn vcan_filters() {
    let Some(iface) = vcan("vcan_filters") else {
        return;
    };
    let mut a = SocketCanBus::open(&iface).unwrap();
    let mut b = SocketCanBus::open(&iface).unwrap();
    b.set_filters(&[CanFilter::new(0x200, 0x7FF)]).unwrap();
    a.send(&CanFrame::standard(0x100, &[1]).unwrap()).unwrap();
    a.send(&CanFrame::standard(0x200, &[2]).unwrap()).unwrap();
    let g = recv(&mut b);
    assert_eq!((g.raw_id(), g.kind()), (0x200, FrameKind::Data));
    assert_eq!(b.try_recv().unwrap(), None);
    b.clear_filters().unwrap();
    a.send(&CanFrame::standard(0x100, &[3]).unwrap()).unwrap();
    assert_eq!(recv(&mut b).raw_id(), 0x100);
}

#[test]
fn vcan_behind_socketcand_server() {
    let Some(iface) = vcan("vcan_behind_socketcand_server") else {
        return;
    };
    let cfg = ServerConfig {
        port: 0,
        bus_name: iface.clone(),
        ..ServerConfig::default()
    };
    let i2 = iface.clone();
    let server = SocketcandServer::spawn(cfg, move || SocketCanBus::open(&i2)).unwrap();
    let mut peer = SocketCanBus::open(&iface).unwrap();
    let mut client = SocketcandClient::connect(server.local_addr(), &iface).unwrap();
    let f = CanFrame::standard(0x321, &[0xAA]).unwrap();
    client.send(&f).unwrap();
    assert_eq!(recv(&mut peer).data(), f.data());
    peer.send(&f).unwrap();
    let g = client
        .recv_timeout(Duration::from_secs(2))
        .unwrap()
        .unwrap();
    assert_eq!(g.data(), f.data());
    server.stop().unwrap();
}
