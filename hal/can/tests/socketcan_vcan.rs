//! The SocketCAN backend against a kernel vcan, only where one exists: set `RIG_VCAN` to its
//! name (`tests/vcan/run` does: on a host with vcan, or in its qemu VM on vcan0). Without it
//! every test prints that it skipped.
//!
//! Every test takes one lock first: they share the interface, and a test must see only its own
//! frames. Timeouts only bound a hang; nothing here asserts how fast anything is.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside #[test] fns

use rig_can::socketcan::{
    CAN_ERR_BUSOFF, CAN_ERR_MASK, CAN_ERR_RESTARTED, CanFilter, SocketCanBus, SocketCanOptions,
    probe_socketcan,
};
use rig_can::socketcand::{ServerConfig, SocketcandClient, SocketcandServer};
use rig_can::{BusErrorKind, CanBus, CanFrame, FrameKind};
use rig_core::monotonic_ns;
use std::io::{BufRead, BufReader};
use std::os::fd::AsRawFd;
use std::process::{Command, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Bounds a wait for a frame that must come; not a timing assertion.
const HANG: Duration = Duration::from_secs(5);

/// `CAN_ERR_CRTL` (linux/can/error.h): controller problems, details in data[1].
const CAN_ERR_CRTL: u32 = 0x0000_0004;
/// `CAN_ERR_CRTL_RX_WARNING`: data[1] of a controller problem.
const CAN_ERR_CRTL_RX_WARNING: u8 = 0x04;
/// `CAN_ERR_PROT` (protocol violations, details in data[2..4]).
const CAN_ERR_PROT: u32 = 0x0000_0008;

static VCAN: Mutex<()> = Mutex::new(());

/// The interface and the suite's lock, or `None` (and a SKIPPED line) without `RIG_VCAN`.
fn vcan(test: &str) -> Option<(String, MutexGuard<'static, ()>)> {
    let Ok(iface) = std::env::var("RIG_VCAN") else {
        println!(
            "SKIPPED {test}: RIG_VCAN is not set (needs a live vcan, e.g. RIG_VCAN=vcan0; tests/vcan/run)"
        );
        return None;
    };
    let guard = VCAN
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    Some((iface, guard))
}

fn open(iface: &str) -> SocketCanBus {
    SocketCanBus::open(iface).unwrap_or_else(|e| panic!("open {iface}: {e}"))
}

fn open_with(iface: &str, options: &SocketCanOptions) -> SocketCanBus {
    SocketCanBus::open_with(iface, options).unwrap_or_else(|e| panic!("open {iface}: {e}"))
}

/// The next frame, which must come.
fn recv(bus: &mut SocketCanBus, what: &str) -> CanFrame {
    bus.recv_timeout(HANG)
        .unwrap_or_else(|e| panic!("{what}: receive on {}: {e}", bus.interface()))
        .unwrap_or_else(|| panic!("{what}: no frame on {} within {HANG:?}", bus.interface()))
}

/// Nothing is queued on `bus` (a non-blocking read).
fn assert_empty(bus: &mut SocketCanBus, what: &str) {
    let got = bus.try_recv().unwrap();
    assert!(got.is_none(), "{what}: unexpected frame {}", got.unwrap());
}

fn same(a: &CanFrame, b: &CanFrame) -> bool {
    (a.raw_id(), a.is_extended(), a.kind(), a.data())
        == (b.raw_id(), b.is_extended(), b.kind(), b.data())
}

fn std_frame(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::standard(id, data).unwrap()
}

fn ext_frame(id: u32, data: &[u8]) -> CanFrame {
    CanFrame::data_frame(embedded_can::ExtendedId::new(id).unwrap(), data).unwrap()
}

/// Writes a raw `can_frame` (e.g. one with `CAN_ERR_FLAG`, which [`SocketCanBus`] refuses to
/// send) through a plain socketcan socket: how a controller's error frames are simulated on a
/// vcan.
fn inject_raw(iface: &str, can_id: u32, data: [u8; 8]) {
    use socketcan::Socket as _;
    let sock = socketcan::CanSocket::open(iface).unwrap();
    // SAFETY: can_frame is plain old data; all-zero is a valid value.
    let mut frame: libc::can_frame = unsafe { std::mem::zeroed() };
    frame.can_id = can_id;
    frame.can_dlc = 8;
    frame.data = data;
    // SAFETY: writes one can_frame from a live local to the socket's descriptor.
    let n = unsafe {
        libc::write(
            sock.as_raw_fd(),
            (&raw const frame).cast(),
            std::mem::size_of::<libc::can_frame>(),
        )
    };
    assert_eq!(
        n,
        std::mem::size_of::<libc::can_frame>() as isize,
        "writing raw frame {can_id:#010x} to {iface}: {}",
        std::io::Error::last_os_error()
    );
}

/// Sets `iface` up or down (SIOCSIFFLAGS); `Err` with the OS error (EPERM without
/// CAP_NET_ADMIN).
fn set_link(iface: &str, up: bool) -> std::io::Result<()> {
    // SAFETY: plain socket(2) call; the descriptor is closed below.
    let fd = unsafe { libc::socket(libc::AF_INET, libc::SOCK_DGRAM | libc::SOCK_CLOEXEC, 0) };
    if fd < 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: ifreq is plain old data; all-zero is a valid value.
    let mut req: libc::ifreq = unsafe { std::mem::zeroed() };
    for (d, s) in req.ifr_name.iter_mut().zip(iface.bytes()) {
        *d = s as libc::c_char;
    }
    // SAFETY: SIOCGIFFLAGS/SIOCSIFFLAGS read and write the flags member of a valid ifreq.
    let result = unsafe {
        if libc::ioctl(fd, libc::SIOCGIFFLAGS, &mut req) < 0 {
            Err(std::io::Error::last_os_error())
        } else {
            let flags = req.ifr_ifru.ifru_flags;
            let up_flag = libc::IFF_UP as libc::c_short;
            req.ifr_ifru.ifru_flags = if up {
                flags | up_flag
            } else {
                flags & !up_flag
            };
            if libc::ioctl(fd, libc::SIOCSIFFLAGS, &req) < 0 {
                Err(std::io::Error::last_os_error())
            } else {
                Ok(())
            }
        }
    };
    // SAFETY: `fd` is ours and still open.
    unsafe { libc::close(fd) };
    result
}

#[test]
fn open_tells_a_missing_interface_from_a_kernel_without_socketcan() {
    let Some((_iface, _lock)) =
        vcan("open_tells_a_missing_interface_from_a_kernel_without_socketcan")
    else {
        return;
    };
    probe_socketcan().expect("this kernel has SocketCAN (RIG_VCAN is set)");
    let missing = "rigvcan-none";
    let e = SocketCanBus::open(missing).expect_err("a missing interface must not open");
    assert_eq!(e.kind(), BusErrorKind::NotFound, "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains(missing) && msg.contains("ip link add"),
        "{msg}"
    );
}

#[test]
fn frames_go_between_sockets_with_their_ids_payloads_and_kernel_timestamps() {
    let Some((iface, _lock)) =
        vcan("frames_go_between_sockets_with_their_ids_payloads_and_kernel_timestamps")
    else {
        return;
    };
    let mut a = open(&iface);
    let mut b = open(&iface);
    let own = SocketCanOptions {
        receive_own: true,
        ..SocketCanOptions::default()
    };
    let mut c = open_with(&iface, &own);
    assert_eq!(a.interface(), iface);
    assert!(
        b.has_kernel_timestamps(),
        "SO_TIMESTAMPNS is available on {iface}"
    );
    let frames = [
        std_frame(0x123, &[1, 2, 3]),
        std_frame(0x000, &[]),
        std_frame(0x7FF, &[0xFF; 8]),
        ext_frame(0x1ABC_DEF0, &[9; 8]),
        ext_frame(0x0000_0001, &[0x5A]),
        CanFrame::from_raw_parts(0x321, false, FrameKind::Remote, 4, [0; 8], 0).unwrap(),
    ];
    let t0 = monotonic_ns();
    for f in &frames {
        a.send(f).unwrap_or_else(|e| panic!("send {f}: {e}"));
    }
    let t1 = monotonic_ns();
    for (bus, who) in [(&mut b, "b"), (&mut c, "c")] {
        for f in &frames {
            let g = recv(bus, &format!("{who} receiving {f}"));
            assert!(same(&g, f), "{who}: sent {f}, received {g}");
            // The kernel's receive time (CLOCK_REALTIME, mapped to CLOCK_MONOTONIC) lies
            // between the sends and now; the slack only absorbs the two clocks' reads.
            let slack = 50_000_000;
            assert!(
                g.timestamp_ns + slack >= t0 && g.timestamp_ns <= monotonic_ns() + slack,
                "{who}: timestamp {} of {g} outside [{t0}, {t1}..now]",
                g.timestamp_ns
            );
        }
    }
    assert_empty(&mut a, "a does not receive its own frames");
    c.send(&frames[0]).unwrap();
    assert!(
        same(&recv(&mut c, "receive_own"), &frames[0]),
        "receive_own gives c its own frame"
    );
    assert!(same(&recv(&mut b, "b receiving c's frame"), &frames[0]));
    assert_eq!(a.stats().tx_frames, frames.len() as u64);
    assert_eq!(b.stats().rx_frames, frames.len() as u64 + 1);
    assert_eq!(b.stats().rx_lost, 0);
    // An error frame comes from a controller: the backend refuses to send one.
    let e = a
        .send(&CanFrame::error_frame(0x40, [0; 8]))
        .expect_err("error frames are not sent");
    assert_eq!(e.kind(), BusErrorKind::InvalidFrame, "{e}");
    assert_eq!(a.stats().tx_errors, 1);
    // loopback = false: other sockets of this host do not see the frames.
    let quiet = SocketCanOptions {
        loopback: false,
        ..SocketCanOptions::default()
    };
    let mut q = open_with(&iface, &quiet);
    q.send(&std_frame(0x111, &[1])).unwrap();
    a.send(&std_frame(0x112, &[2])).unwrap();
    assert_eq!(
        recv(&mut b, "after a loopback-less send").raw_id(),
        0x112,
        "b never sees q's frame"
    );
}

#[test]
fn frames_reach_every_other_socket_within_the_send_call() {
    // What the lock-step run on vcan relies on: when a sender's send(2) returns, the frame is
    // already queued at every other socket of the interface, so a service that answers its
    // phase after sending has delivered its frames before the next phase starts.
    let Some((iface, _lock)) = vcan("frames_reach_every_other_socket_within_the_send_call") else {
        return;
    };
    let mut emu = open(&iface);
    let mut driver = open(&iface);
    let mut readers = [open(&iface), open(&iface)];
    for round in 0..2000u32 {
        let n = 1 + (round % 6) as usize;
        let mut sent = Vec::new();
        for i in 0..n {
            let f = std_frame(0x100 + i as u16, &round.to_le_bytes());
            emu.send(&f).unwrap();
            sent.push(f);
        }
        let g = std_frame(0x200, &round.to_le_bytes());
        driver.send(&g).unwrap();
        sent.push(g);
        for (r, reader) in readers.iter_mut().enumerate() {
            for (i, want) in sent.iter().enumerate() {
                let got = reader.try_recv().unwrap().unwrap_or_else(|| {
                    panic!("round {round}: reader {r} had only {i} of {} frames right after the sends returned", sent.len())
                });
                assert!(
                    same(&got, want),
                    "round {round}, reader {r}: frame {i} is {got}, sent {want}"
                );
            }
            assert_empty(
                reader,
                &format!("round {round}, reader {r}: after the frames sent"),
            );
        }
        // The senders see each other's frames the same way.
        for _ in 0..n {
            assert!(
                driver.try_recv().unwrap().is_some(),
                "round {round}: driver got emu's frames at once"
            );
        }
        assert!(
            emu.try_recv().unwrap().is_some(),
            "round {round}: emu got driver's frame at once"
        );
        assert_empty(&mut emu, &format!("round {round}: emu"));
        assert_empty(&mut driver, &format!("round {round}: driver"));
    }
}

#[test]
fn filters_select_standard_and_extended_ids() {
    let Some((iface, _lock)) = vcan("filters_select_standard_and_extended_ids") else {
        return;
    };
    let mut a = open(&iface);
    let mut b = open(&iface);
    // Exactly 0x200, and 0x180..=0x18F by mask. A mask without CAN_EFF_FLAG compares only
    // the id bits, so it lets an extended frame with the same low bits through (the
    // kernel's semantics, as in candump); with CAN_EFF_FLAG in the mask only standard ids
    // pass.
    let eff = libc::CAN_EFF_FLAG;
    let sends = |a: &mut SocketCanBus| {
        for (id, d) in [
            (0x100u16, 1u8),
            (0x200, 2),
            (0x183, 3),
            (0x190, 4),
            (0x18F, 5),
        ] {
            a.send(&std_frame(id, &[d])).unwrap();
        }
        a.send(&ext_frame(0x0000_0200, &[6])).unwrap();
        a.send(&std_frame(0x7FF, &[7])).unwrap();
    };
    b.set_filters(&[CanFilter::new(0x200, 0x7FF), CanFilter::new(0x180, 0x7F0)])
        .unwrap();
    sends(&mut a);
    for (want, ext) in [
        (0x200, false),
        (0x183, false),
        (0x18F, false),
        (0x200, true),
    ] {
        let g = recv(&mut b, "filtered frames");
        assert_eq!(
            (g.raw_id(), g.is_extended(), g.kind()),
            (want, ext, FrameKind::Data),
            "received {g}"
        );
    }
    assert_empty(&mut b, "only the filtered ids pass");
    b.set_filters(&[
        CanFilter::new(0x200, eff | 0x7FF),
        CanFilter::new(0x180, eff | 0x7F0),
    ])
    .unwrap();
    sends(&mut a);
    for want in [0x200, 0x183, 0x18F] {
        let g = recv(&mut b, "standard-only filtered frames");
        assert_eq!(
            (g.raw_id(), g.is_extended(), g.kind()),
            (want, false, FrameKind::Data),
            "received {g}"
        );
    }
    assert_empty(&mut b, "CAN_EFF_FLAG in the mask keeps extended frames out");
    // An extended-id filter (CAN_EFF_FLAG in id and mask).
    b.set_filters(&[CanFilter::new(eff | 0x1ABC_DE00, eff | 0x1FFF_FF00)])
        .unwrap();
    a.send(&ext_frame(0x1ABC_DE42, &[8])).unwrap();
    a.send(&ext_frame(0x1ABC_DF42, &[9])).unwrap();
    a.send(&std_frame(0x042, &[10])).unwrap();
    a.send(&ext_frame(0x1ABC_DEFF, &[11])).unwrap();
    for want in [0x1ABC_DE42, 0x1ABC_DEFF] {
        let g = recv(&mut b, "extended filter");
        assert_eq!((g.raw_id(), g.is_extended()), (want, true), "received {g}");
    }
    assert_empty(&mut b, "only the extended range passes");
    // No filter at all: no data frame passes.
    b.set_filters(&[]).unwrap();
    a.send(&std_frame(0x300, &[12])).unwrap();
    // Accept everything again.
    b.clear_filters().unwrap();
    a.send(&std_frame(0x301, &[13])).unwrap();
    assert_eq!(
        recv(&mut b, "after clear_filters").raw_id(),
        0x301,
        "0x300 was filtered, 0x301 passes"
    );
    // Filters given when opening.
    let opts = SocketCanOptions {
        filters: Some(vec![CanFilter::new(0x0AA, 0x7FF)]),
        ..SocketCanOptions::default()
    };
    let mut c = open_with(&iface, &opts);
    a.send(&std_frame(0x0AB, &[])).unwrap();
    a.send(&std_frame(0x0AA, &[])).unwrap();
    assert_eq!(recv(&mut c, "open-time filter").raw_id(), 0x0AA);
}

#[test]
fn receive_timeout_expires_on_a_quiet_bus_and_a_frame_ends_the_wait() {
    let Some((iface, _lock)) =
        vcan("receive_timeout_expires_on_a_quiet_bus_and_a_frame_ends_the_wait")
    else {
        return;
    };
    let mut b = open(&iface);
    assert_eq!(b.try_recv().unwrap(), None, "try_recv on a quiet bus");
    let timeout = Duration::from_millis(200);
    let start = Instant::now();
    assert_eq!(
        b.recv_timeout(timeout).unwrap(),
        None,
        "recv_timeout on a quiet bus"
    );
    assert!(
        start.elapsed() >= timeout,
        "recv_timeout returned None before its timeout"
    );
    let i2 = iface.clone();
    let sender = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(100));
        open(&i2).send(&std_frame(0x0CC, &[0xCC])).unwrap();
    });
    let g = b
        .recv_timeout(Duration::from_secs(60))
        .unwrap()
        .expect("the frame sent during the wait ends it");
    assert_eq!(g.raw_id(), 0x0CC);
    sender.join().unwrap();
}

#[test]
fn error_frames_arrive_decoded_by_class_and_the_error_mask_selects_them() {
    let Some((iface, _lock)) =
        vcan("error_frames_arrive_decoded_by_class_and_the_error_mask_selects_them")
    else {
        return;
    };
    let mut all = open(&iface);
    let mut none = open_with(
        &iface,
        &SocketCanOptions {
            error_mask: 0,
            ..SocketCanOptions::default()
        },
    );
    let mut busoff_only = open_with(
        &iface,
        &SocketCanOptions {
            error_mask: CAN_ERR_BUSOFF,
            ..SocketCanOptions::default()
        },
    );
    let err = libc::CAN_ERR_FLAG;
    let warning = [0, CAN_ERR_CRTL_RX_WARNING, 0, 0, 0, 0, 0, 0];
    inject_raw(&iface, err | CAN_ERR_CRTL, warning);
    inject_raw(&iface, err | CAN_ERR_PROT, [0, 0, 0x04, 0x08, 0, 0, 0, 0]);
    inject_raw(&iface, err | CAN_ERR_BUSOFF, [0; 8]);
    // A data frame whose id has every bit below the flags set is still a data frame.
    inject_raw(
        &iface,
        libc::CAN_EFF_FLAG | 0x1FFF_FFFF,
        [1, 2, 3, 4, 5, 6, 7, 8],
    );
    inject_raw(&iface, err | CAN_ERR_RESTARTED, [0; 8]);

    let g = recv(&mut all, "controller error frame");
    assert_eq!(g.kind(), FrameKind::Error(CAN_ERR_CRTL), "decoded {g}");
    assert!(g.is_error());
    assert_eq!(g.data(), &warning, "the details travel in the payload");
    assert_eq!(
        g.to_string(),
        "ERR#000000040004000000000000",
        "class, then the details"
    );
    let g = recv(&mut all, "protocol error frame");
    assert_eq!(
        (g.kind(), g.data()[2], g.data()[3]),
        (FrameKind::Error(CAN_ERR_PROT), 0x04, 0x08),
        "decoded {g}"
    );
    assert!(!all.is_bus_off());
    let g = recv(&mut all, "bus-off error frame");
    assert_eq!(g.kind(), FrameKind::Error(CAN_ERR_BUSOFF), "decoded {g}");
    assert!(
        all.is_bus_off(),
        "a bus-off error frame marks the endpoint bus-off"
    );
    let g = recv(&mut all, "data frame with a full extended id");
    assert_eq!(
        (g.kind(), g.is_extended(), g.raw_id()),
        (FrameKind::Data, true, 0x1FFF_FFFF),
        "decoded {g}"
    );
    let g = recv(&mut all, "restarted error frame");
    assert_eq!(g.kind(), FrameKind::Error(CAN_ERR_RESTARTED), "decoded {g}");
    assert!(!all.is_bus_off(), "the restart clears bus-off");
    assert_empty(&mut all, "all error classes");

    let g = recv(&mut none, "error mask 0");
    assert_eq!(
        (g.kind(), g.raw_id()),
        (FrameKind::Data, 0x1FFF_FFFF),
        "error mask 0 gets only data frames, got {g}"
    );
    assert_empty(&mut none, "error mask 0");

    let g = recv(&mut busoff_only, "bus-off mask");
    assert_eq!(g.kind(), FrameKind::Error(CAN_ERR_BUSOFF), "got {g}");
    assert_eq!(
        recv(&mut busoff_only, "bus-off mask").kind(),
        FrameKind::Data
    );
    assert_empty(&mut busoff_only, "bus-off mask: no other error class");
    // set_error_mask at run time.
    none.set_error_mask(CAN_ERR_MASK).unwrap();
    inject_raw(&iface, err | CAN_ERR_CRTL, warning);
    assert_eq!(
        recv(&mut none, "after set_error_mask").kind(),
        FrameKind::Error(CAN_ERR_CRTL)
    );
}

#[test]
fn interface_down_is_a_disconnect_and_the_same_sockets_work_after_up() {
    let Some((iface, _lock)) =
        vcan("interface_down_is_a_disconnect_and_the_same_sockets_work_after_up")
    else {
        return;
    };
    let mut a = open(&iface);
    let mut b = open(&iface);
    if let Err(e) = set_link(&iface, false) {
        if e.raw_os_error() == Some(libc::EPERM) {
            println!("SKIPPED interface_down_...: setting {iface} down needs CAP_NET_ADMIN ({e})");
            return;
        }
        panic!("setting {iface} down: {e}");
    }
    // Whatever happens below, the interface comes back up for the other tests.
    struct Up<'a>(&'a str);
    impl Drop for Up<'_> {
        fn drop(&mut self) {
            let _ = set_link(self.0, true);
        }
    }
    let up = Up(&iface);
    let e = a
        .send(&std_frame(0x0DD, &[1]))
        .expect_err("send on a down interface");
    assert_eq!(e.kind(), BusErrorKind::Disconnected, "{e}");
    assert!(
        e.to_string().contains(&iface) && e.to_string().contains("down"),
        "{e}"
    );
    // The kernel tells every bound socket once (ENETDOWN): the receiver hears of it too.
    let e = b
        .recv_timeout(HANG)
        .expect_err("a receiver hears that its interface went down");
    assert_eq!(e.kind(), BusErrorKind::Disconnected, "{e}");
    assert!(e.to_string().contains(&iface), "{e}");
    // Opening on a down interface works; the socket hears of the down state like the others.
    let mut c = open(&iface);
    assert_eq!(
        c.try_recv().map_err(|e| e.kind()),
        Err(BusErrorKind::Disconnected),
        "a socket opened on a down interface"
    );
    set_link(&iface, true).unwrap();
    drop(up);
    // The same sockets carry frames again.
    let f = std_frame(0x0DE, &[2]);
    a.send(&f).unwrap();
    assert!(same(&recv(&mut b, "after up"), &f));
    assert!(same(&recv(&mut c, "after up"), &f));
    b.send(&f).unwrap();
    assert!(same(&recv(&mut a, "after up, back"), &f));
}

#[test]
fn socketcand_server_exposes_vcan_to_clients() {
    let Some((iface, _lock)) = vcan("socketcand_server_exposes_vcan_to_clients") else {
        return;
    };
    let cfg = ServerConfig {
        port: 0,
        bus_name: iface.clone(),
        ..ServerConfig::default()
    };
    let i2 = iface.clone();
    let server = SocketcandServer::spawn(cfg, move || SocketCanBus::open(&i2)).unwrap();
    let mut peer = open(&iface);
    let mut one = SocketcandClient::connect(server.local_addr(), &iface).unwrap();
    let mut two = SocketcandClient::connect(server.local_addr(), &iface).unwrap();
    let frames = [
        std_frame(0x321, &[0xAA]),
        std_frame(0x000, &[]),
        std_frame(0x7FF, &[1, 2, 3, 4, 5, 6, 7, 8]),
        ext_frame(0x1234_5678, &[0xDE, 0xAD]),
    ];
    // Client to the kernel bus (and to the other client, not back to the sender).
    for f in &frames {
        one.send(f).unwrap();
        assert!(same(
            &recv(&mut peer, &format!("client frame {f} on {iface}")),
            f
        ));
        let g = two
            .recv_timeout(HANG)
            .unwrap()
            .unwrap_or_else(|| panic!("client two did not get {f}"));
        assert!(same(&g, f), "client two: sent {f}, got {g}");
    }
    // Kernel bus to the clients.
    for f in &frames {
        peer.send(f).unwrap();
        for (c, who) in [(&mut one, "one"), (&mut two, "two")] {
            let g = c
                .recv_timeout(HANG)
                .unwrap()
                .unwrap_or_else(|| panic!("client {who} did not get {f}"));
            assert!(same(&g, f), "client {who}: {iface} sent {f}, got {g}");
        }
    }
    assert_eq!(
        one.try_recv().unwrap(),
        None,
        "client one does not get its own frames back"
    );
    // A controller's error frame reaches the clients as `< error CLASS ... >`.
    inject_raw(&iface, libc::CAN_ERR_FLAG | CAN_ERR_BUSOFF, [0; 8]);
    let g = one.recv_timeout(HANG).unwrap().expect("the error frame");
    assert_eq!(g.kind(), FrameKind::Error(CAN_ERR_BUSOFF), "client got {g}");
    server.stop().unwrap();
}

/// The `rig-socketcand` binary: next to this test's directory in the target dir (cargo builds
/// it for this package's tests; the VM carries it there too).
fn rig_socketcand() -> std::path::PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent()
        .and_then(std::path::Path::parent)
        .unwrap()
        .join("rig-socketcand")
}

#[test]
fn rig_socketcand_binary_serves_vcan() {
    let Some((iface, _lock)) = vcan("rig_socketcand_binary_serves_vcan") else {
        return;
    };
    let bin = rig_socketcand();
    assert!(bin.exists(), "{} not found", bin.display());
    let mut child = Command::new(&bin)
        .args(["--bus", &format!("socketcan:{iface}"), "--port", "0"])
        .stdout(Stdio::piped())
        .stdin(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("starting {}: {e}", bin.display()));
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .trim()
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("first line {line:?}"))
        .to_string();
    let mut peer = open(&iface);
    let mut client = SocketcandClient::connect(addr.as_str(), &iface).unwrap();
    let f = std_frame(0x1A5, &[1, 2, 3]);
    client.send(&f).unwrap();
    assert!(same(&recv(&mut peer, "rig-socketcand client frame"), &f));
    peer.send(&f).unwrap();
    let g = client
        .recv_timeout(HANG)
        .unwrap()
        .expect("frame from the kernel bus");
    assert!(same(&g, &f), "got {g}");
    // SAFETY: kill(2) on our own, not yet reaped child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let status = child.wait().unwrap();
    assert!(
        status.success(),
        "rig-socketcand exited with {status} after SIGTERM"
    );
}
