//! The socketcand server over loopback with an in-memory test bus, driven by
//! [`SocketcandClient`], by raw TCP, and (if `RIG_PYTHON` names a python with python-can) by
//! python-can.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside #[test] fns

use rig_can::socketcand::{
    ClientOptions, ServerConfig, SocketcandClient, SocketcandError, SocketcandServer,
};
use rig_can::{BusError, BusErrorKind, BusStats, CanBus, CanFrame, FrameKind};
use std::io::{Read, Write};
use std::marker::PhantomData;
use std::net::{SocketAddr, TcpStream, UdpSocket};
use std::rc::Rc;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
#[error("test bus: {0:?}")]
struct TestBusError(BusErrorKind);

impl BusError for TestBusError {
    fn kind(&self) -> BusErrorKind {
        self.0
    }
}

/// An in-memory bus endpoint: frames injected by the test arrive at `recv`; frames `send`
/// are reported to the test (and, with `echo`, come back as received, like a bus with a
/// responder). `!Send`, like an iceoryx2 port.
struct TestBus {
    rx: Receiver<CanFrame>,
    sent: Sender<CanFrame>,
    echo: Option<Sender<CanFrame>>,
    stats: BusStats,
    _not_send: PhantomData<Rc<()>>,
}

/// The test's side of a [`TestBus`].
struct TestBusCtl {
    inject: Sender<CanFrame>,
    sent: Receiver<CanFrame>,
}

/// The parts of a bus, sendable to the server thread that builds the `!Send` endpoint.
struct TestBusParts {
    rx: Receiver<CanFrame>,
    sent: Sender<CanFrame>,
    echo: Option<Sender<CanFrame>>,
}

fn test_bus(echo: bool) -> (TestBusParts, TestBusCtl) {
    let (inject, rx) = mpsc::channel();
    let (sent_tx, sent) = mpsc::channel();
    let echo = echo.then(|| inject.clone());
    (
        TestBusParts {
            rx,
            sent: sent_tx,
            echo,
        },
        TestBusCtl { inject, sent },
    )
}

impl TestBusParts {
    fn build(self) -> TestBus {
        TestBus {
            rx: self.rx,
            sent: self.sent,
            echo: self.echo,
            stats: BusStats::default(),
            _not_send: PhantomData,
        }
    }
}

impl CanBus for TestBus {
    type Error = TestBusError;
    fn send(&mut self, frame: &CanFrame) -> Result<(), TestBusError> {
        self.stats.tx_frames += 1;
        let _ = self.sent.send(*frame);
        if let Some(e) = &self.echo {
            let _ = e.send(*frame);
        }
        Ok(())
    }
    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TestBusError> {
        match self.rx.recv_timeout(timeout) {
            Ok(f) => {
                self.stats.rx_frames += 1;
                Ok(Some(f.with_timestamp(rig_core::monotonic_ns())))
            }
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(TestBusError(BusErrorKind::Disconnected)),
        }
    }
    fn stats(&self) -> BusStats {
        self.stats
    }
}

fn config(bus_name: &str) -> ServerConfig {
    ServerConfig {
        port: 0,
        bus_name: bus_name.into(),
        ..ServerConfig::default()
    }
}

fn std_frame(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::standard(id, data).unwrap()
}

fn recv(c: &mut SocketcandClient) -> CanFrame {
    c.recv_timeout(Duration::from_secs(2))
        .unwrap()
        .expect("a frame within 2 s")
}

fn same(a: &CanFrame, b: &CanFrame) -> bool {
    a.id() == b.id() && a.data() == b.data() && a.kind() == b.kind()
}

/// Reads from a raw connection until `want` has been seen or 2 s passed.
fn read_until(s: &mut TcpStream, want: &str) -> String {
    s.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(2);
    let mut got = String::new();
    let mut buf = [0u8; 4096];
    while !got.contains(want) && Instant::now() < deadline {
        if let Ok(n) = s.read(&mut buf) {
            if n == 0 {
                break;
            }
            got.push_str(&String::from_utf8_lossy(&buf[..n]));
        }
    }
    got
}

#[test]
fn round_trip_through_server_and_not_send_bus() {
    let (parts, ctl) = test_bus(false);
    let server = SocketcandServer::spawn(config("vcan0"), move || {
        Ok::<_, TestBusError>(parts.build())
    })
    .unwrap();
    let addr = server.local_addr();
    assert!(addr.ip().is_loopback() && addr.port() != 0);

    let mut c = SocketcandClient::connect(addr, "vcan0").unwrap();
    // Client -> bus.
    let f = std_frame(0x123, &[0xDE, 0xAD]);
    c.send(&f).unwrap();
    let on_bus = ctl.sent.recv_timeout(Duration::from_secs(2)).unwrap();
    assert!(same(&on_bus, &f));
    // Bus -> client, standard, extended, empty, error frame.
    let ext =
        CanFrame::data_frame(embedded_can::ExtendedId::new(0x1ABC_DEF0).unwrap(), &[1; 8]).unwrap();
    let empty = std_frame(0x7FF, &[]);
    let err = CanFrame::error_frame(0x40, [0; 8]);
    for f in [f, ext, empty, err] {
        ctl.inject.send(f).unwrap();
        let got = recv(&mut c);
        assert!(same(&got, &f), "sent {f}, got {got}");
        assert!(got.timestamp_ns > 0);
    }
    // Remote frames are not forwarded (the protocol cannot carry them).
    let rtr = <CanFrame as embedded_can::Frame>::new_remote(
        embedded_can::StandardId::new(0x10).unwrap(),
        2,
    )
    .unwrap();
    ctl.inject.send(rtr).unwrap();
    assert_eq!(c.recv_timeout(Duration::from_millis(200)).unwrap(), None);
    assert!(
        c.send(&rtr)
            .is_err_and(|e| e.kind() == BusErrorKind::InvalidFrame)
    );
    assert_eq!(c.stats().rx_frames, 4);
    assert_eq!(c.stats().tx_frames, 1);
    // Zero timeout polls.
    assert_eq!(c.try_recv().unwrap(), None);

    let stats = server.stop().unwrap();
    assert_eq!(stats.frames_from_clients, 1);
    assert_eq!(stats.frames_from_bus, 5);
    assert_eq!(stats.clients_accepted, 1);
    // After shutdown the client sees the disconnect.
    let e = c.recv_timeout(Duration::from_secs(2)).unwrap_err();
    assert_eq!(e.kind(), BusErrorKind::Disconnected, "{e}");
}

#[test]
fn two_clients_see_each_others_frames_but_not_their_own() {
    let (parts, ctl) = test_bus(false);
    let server =
        SocketcandServer::spawn(config("rig"), move || Ok::<_, TestBusError>(parts.build()))
            .unwrap();
    let addr = server.local_addr();
    let mut a = SocketcandClient::connect(addr, "rig").unwrap();
    let mut b = SocketcandClient::connect(addr, "rig").unwrap();

    let fa = std_frame(0x100, &[0xA]);
    let fb = std_frame(0x200, &[0xB]);
    a.send(&fa).unwrap();
    assert!(same(&recv(&mut b), &fa));
    b.send(&fb).unwrap();
    assert!(
        same(&recv(&mut a), &fb),
        "a gets b's frame, and not its own first"
    );
    assert_eq!(a.recv_timeout(Duration::from_millis(200)).unwrap(), None);
    assert_eq!(b.recv_timeout(Duration::from_millis(200)).unwrap(), None);
    // Both went onto the bus, in order.
    assert!(same(
        &ctl.sent.recv_timeout(Duration::from_secs(1)).unwrap(),
        &fa
    ));
    assert!(same(
        &ctl.sent.recv_timeout(Duration::from_secs(1)).unwrap(),
        &fb
    ));
    // Every client gets every bus frame, in order.
    for i in 0..100u8 {
        ctl.inject.send(std_frame(0x300, &[i])).unwrap();
    }
    for c in [&mut a, &mut b] {
        for i in 0..100u8 {
            assert_eq!(recv(c).data(), &[i]);
        }
    }
    drop(a);
    // The remaining client keeps working after the other left.
    ctl.inject.send(std_frame(0x301, &[])).unwrap();
    assert_eq!(recv(&mut b).raw_id(), 0x301);
    server.stop().unwrap();
}

#[test]
fn handshake_bytes_echo_and_unknown_command_over_raw_tcp() {
    let (parts, ctl) = test_bus(false);
    let server = SocketcandServer::spawn(config("vcan0"), move || {
        Ok::<_, TestBusError>(parts.build())
    })
    .unwrap();
    let mut s = TcpStream::connect(server.local_addr()).unwrap();
    let mut buf = [0u8; 256];
    // python-can reads each reply with one recv and compares the whole string.
    let n = s.read(&mut buf).unwrap();
    assert_eq!(&buf[..n], b"< hi >");
    s.write_all(b"< echo >").unwrap();
    assert_eq!(read_until(&mut s, "< echo >"), "< echo >");
    s.write_all(b"< open other >").unwrap();
    assert!(read_until(&mut s, ">").starts_with("< error "));
    s.write_all(b"< open vcan0 >").unwrap();
    s.set_read_timeout(None).unwrap();
    let n = s.read(&mut buf).unwrap();
    assert_eq!(&buf[..n], b"< ok >");
    // Frames are already waiting on the bus while we switch to raw mode.
    for i in 0..5u8 {
        ctl.inject.send(std_frame(0x42, &[i])).unwrap();
    }
    std::thread::sleep(Duration::from_millis(20));
    s.write_all(b"< rawmode >").unwrap();
    let n = s.read(&mut buf).unwrap();
    assert_eq!(&buf[..n], b"< ok >", "the last ok must arrive alone");
    // The frames queued before rawmode are not replayed; new ones arrive.
    ctl.inject.send(std_frame(0x43, &[0xAB])).unwrap();
    let got = read_until(&mut s, "< frame 043 ");
    assert!(
        got.contains("< frame 043 ") && got.contains(" AB >"),
        "got {got:?}"
    );
    assert!(!got.contains("< frame 042"), "{got}");
    // echo and unknown commands in raw mode.
    s.write_all(b"< echo >< bogus 1 2 >< send 1 >").unwrap();
    let got = read_until(&mut s, "< error unknown command >< error unknown command >");
    assert_eq!(
        got,
        "< echo >< error unknown command >< error unknown command >"
    );
    // python-can's send spelling goes onto the bus; junk between elements is ignored.
    s.write_all(b"xx\n< send 00000005 3 a 0 ff >").unwrap();
    let f = ctl.sent.recv_timeout(Duration::from_secs(2)).unwrap();
    assert!(f.is_extended() && f.raw_id() == 5 && f.data() == [0xA, 0, 0xFF]);
    server.stop().unwrap();
}

#[test]
fn echo_through_client() {
    let (parts, _ctl) = test_bus(false);
    let server = SocketcandServer::spawn(config("vcan0"), move || {
        Ok::<_, TestBusError>(parts.build())
    })
    .unwrap();
    let mut c = SocketcandClient::connect(server.local_addr(), "vcan0").unwrap();
    c.send_echo().unwrap();
    assert_eq!(c.recv_timeout(Duration::from_millis(300)).unwrap(), None);
    assert_eq!(c.echoes(), 1);
}

#[test]
fn refused_bus_and_missing_server_are_not_found() {
    let (parts, _ctl) = test_bus(false);
    let server = SocketcandServer::spawn(config("vcan0"), move || {
        Ok::<_, TestBusError>(parts.build())
    })
    .unwrap();
    let addr = server.local_addr();
    let e = SocketcandClient::connect(addr, "can7").unwrap_err();
    assert_eq!(e.kind(), BusErrorKind::NotFound);
    assert!(
        matches!(&e, SocketcandError::BusRefused { bus, .. } if bus == "can7"),
        "{e}"
    );
    server.stop().unwrap();
    // Nothing listens there any more.
    let e = SocketcandClient::connect(addr, "vcan0").unwrap_err();
    assert_eq!(e.kind(), BusErrorKind::NotFound, "{e}");
}

#[test]
fn client_reports_protocol_errors_with_the_text() {
    // A fake server that greets wrongly.
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap();
    let t = std::thread::spawn(move || {
        let (mut s, _) = l.accept().unwrap();
        s.write_all(b"< hello there >").unwrap();
        std::thread::sleep(Duration::from_millis(200));
    });
    let e = SocketcandClient::connect(addr, "vcan0").unwrap_err();
    assert_eq!(e.kind(), BusErrorKind::Protocol);
    assert!(e.to_string().contains("hello there"), "{e}");
    t.join().unwrap();

    // A fake server that speaks garbage in raw mode, then hangs up.
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap();
    let t = std::thread::spawn(move || {
        let (mut s, _) = l.accept().unwrap();
        let mut buf = [0u8; 64];
        s.write_all(b"< hi >").unwrap();
        let _ = s.read(&mut buf).unwrap();
        s.write_all(b"< ok >").unwrap();
        let _ = s.read(&mut buf).unwrap();
        s.write_all(b"< ok >").unwrap();
        std::thread::sleep(Duration::from_millis(50));
        s.write_all(b"< frame 123 notatime 00 >").unwrap();
        std::thread::sleep(Duration::from_millis(50));
    });
    let opts = ClientOptions::default();
    let mut c = SocketcandClient::connect_with(addr, "vcan0", opts).unwrap();
    let e = c.recv_timeout(Duration::from_secs(2)).unwrap_err();
    assert_eq!(e.kind(), BusErrorKind::Protocol);
    assert!(e.to_string().contains("notatime"), "{e}");
    let e = c.recv_timeout(Duration::from_secs(2)).unwrap_err();
    assert_eq!(e.kind(), BusErrorKind::Disconnected, "{e}");
    t.join().unwrap();
}

#[test]
fn server_timestamps_option_keeps_the_bus_clock() {
    let (parts, ctl) = test_bus(false);
    let server = SocketcandServer::spawn(config("vcan0"), move || {
        Ok::<_, TestBusError>(parts.build())
    })
    .unwrap();
    let opts = ClientOptions {
        server_timestamps: true,
        ..ClientOptions::default()
    };
    let mut c = SocketcandClient::connect_with(server.local_addr(), "vcan0", opts).unwrap();
    let before = rig_core::monotonic_ns();
    ctl.inject.send(std_frame(1, &[])).unwrap();
    let f = recv(&mut c);
    // Test bus stamps with CLOCK_MONOTONIC; microsecond resolution on the wire.
    assert!(f.timestamp_ns + 1_000 >= before && f.timestamp_ns <= rig_core::monotonic_ns());
}

#[test]
fn beacon_goes_to_localhost() {
    let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
    sink.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let (parts, _ctl) = test_bus(false);
    let cfg = ServerConfig {
        beacon: true,
        beacon_port: sink.local_addr().unwrap().port(),
        ..config("vcan0")
    };
    let server =
        SocketcandServer::spawn(cfg, move || Ok::<_, TestBusError>(parts.build())).unwrap();
    let mut buf = [0u8; 1024];
    let (n, from) = sink.recv_from(&mut buf).unwrap();
    assert!(from.ip().is_loopback());
    let xml = String::from_utf8_lossy(&buf[..n]);
    assert!(xml.starts_with("<CANBeacon "), "{xml}");
    assert!(
        xml.contains(&format!("<URL>can://{}</URL>", server.local_addr())),
        "{xml}"
    );
    assert!(xml.contains("<Bus name=\"vcan0\"/>"), "{xml}");
    assert!(server.stop().unwrap().beacons_sent >= 1);
}

#[test]
fn bus_failure_stops_the_server_and_construction_errors_surface() {
    let (parts, ctl) = test_bus(false);
    let server = SocketcandServer::spawn(config("vcan0"), move || {
        Ok::<_, TestBusError>(parts.build())
    })
    .unwrap();
    let mut c = SocketcandClient::connect(server.local_addr(), "vcan0").unwrap();
    drop(ctl); // the bus disconnects
    let e = server.join().unwrap_err();
    assert_eq!(e.kind(), BusErrorKind::Disconnected, "{e}");
    assert_eq!(
        c.recv_timeout(Duration::from_secs(2)).unwrap_err().kind(),
        BusErrorKind::Disconnected
    );

    let server = SocketcandServer::spawn(config("vcan0"), || {
        Err::<TestBus, _>(TestBusError(BusErrorKind::Unsupported))
    })
    .unwrap();
    assert_eq!(server.join().unwrap_err().kind(), BusErrorKind::Unsupported);
}

#[test]
fn run_on_the_calling_thread_and_shut_down_from_another() {
    let (parts, _ctl) = test_bus(false);
    let server = SocketcandServer::bind(config("vcan0"), parts.build()).unwrap();
    let addr: SocketAddr = server.local_addr();
    let stop = server.shutdown_handle();
    let t = std::thread::spawn(move || {
        let mut c = SocketcandClient::connect(addr, "vcan0").unwrap();
        c.send(&std_frame(5, &[5])).unwrap();
        std::thread::sleep(Duration::from_millis(100));
        stop.shutdown();
    });
    let t0 = Instant::now();
    let stats = server.run().unwrap();
    assert!(t0.elapsed() < Duration::from_secs(3));
    assert_eq!(stats.frames_from_clients, 1);
    t.join().unwrap();
}

#[test]
fn python_can_socketcand_check() {
    let Some(python) = std::env::var_os("RIG_PYTHON") else {
        println!(
            "SKIPPED python_can_socketcand_check: RIG_PYTHON is not set (set it to a python \
             with python-can 4.6.1 and cantools 45.1.0, e.g. RIG_PYTHON=/tmp/pcv/bin/python)"
        );
        return;
    };
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let script = root.join("tests/python/socketcand_check.py");
    let dbc = std::env::var_os("RIG_DBC")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| root.join("rig-config/dbc/rig.dbc"));
    let (parts, _ctl) = test_bus(true);
    let server = SocketcandServer::spawn(config("vcan0"), move || {
        Ok::<_, TestBusError>(parts.build())
    })
    .unwrap();
    let out = std::process::Command::new(&python)
        .arg(&script)
        .args(["--host", "127.0.0.1", "--channel", "vcan0"])
        .arg("--port")
        .arg(server.local_addr().port().to_string())
        .arg("--dbc")
        .arg(&dbc)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}");
    eprintln!("{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "python-can check failed: {stdout}");
    assert!(stdout.contains("OK python-can socketcand check passed"));
    let stats = server.stop().unwrap();
    assert!(stats.frames_from_clients >= 505, "{stats:?}");
    let _ = FrameKind::Data;
}

#[test]
fn virtual_bus_through_server() {
    use rig_can::vbus::{VbusOptions, VirtualBus, remove_domain_files};
    let domain = format!("scdtest{}", std::process::id());
    let d = domain.clone();
    // The endpoint is !Send: the server thread opens it.
    let server = SocketcandServer::spawn(config("steer"), move || {
        VirtualBus::open(
            &d,
            "steer",
            VbusOptions::default().node_name("socketcand-test"),
        )
    })
    .unwrap();
    let mut peer = VirtualBus::open(&domain, "steer", VbusOptions::default()).unwrap();
    let mut c = SocketcandClient::connect(server.local_addr(), "steer").unwrap();
    // Client -> virtual bus peer.
    let f = std_frame(0x321, &[1, 2, 3]);
    c.send(&f).unwrap();
    let got = peer
        .recv_timeout(Duration::from_secs(2))
        .unwrap()
        .expect("peer gets the client's frame");
    assert!(same(&got, &f));
    // Virtual bus peer -> client, a few hundred in order.
    for i in 0..300u16 {
        peer.send(&std_frame(0x100, &i.to_le_bytes())).unwrap();
    }
    for i in 0..300u16 {
        assert_eq!(recv(&mut c).data(), &i.to_le_bytes());
    }
    // The server's endpoint does not hand the client's frame back to it.
    assert_eq!(c.recv_timeout(Duration::from_millis(100)).unwrap(), None);
    drop(c);
    server.stop().unwrap();
    drop(peer);
    let _ = remove_domain_files(&domain);
}

/// Reads a raw connection until it ends (EOF or a reset) or 20 s passed (a hang bound);
/// returns what arrived and whether it ended.
fn read_to_end(s: &mut TcpStream) -> (String, bool) {
    s.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut got = Vec::new();
    let mut buf = [0u8; 16 * 1024];
    while Instant::now() < deadline {
        match s.read(&mut buf) {
            Ok(0) => return (String::from_utf8_lossy(&got).into_owned(), true),
            Ok(n) => got.extend_from_slice(&buf[..n]),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => return (String::from_utf8_lossy(&got).into_owned(), true),
        }
    }
    (String::from_utf8_lossy(&got).into_owned(), false)
}

#[test]
fn a_megabyte_of_garbage_gets_a_bounded_number_of_error_replies_and_a_closed_connection() {
    use rig_can::socketcand::DEFAULT_MAX_PROTOCOL_ERRORS;
    let (parts, ctl) = test_bus(false);
    let server = SocketcandServer::spawn(config("vcan0"), move || {
        Ok::<_, TestBusError>(parts.build())
    })
    .unwrap();
    let addr = server.local_addr();
    // A well-behaved client, connected before and served after.
    let mut good = SocketcandClient::connect(addr, "vcan0").unwrap();

    for (what, garbage) in [
        ("1 MB of '<'", vec![b'<'; 1 << 20]),
        ("unknown commands", b"< bogus >".repeat(100_000)),
    ] {
        let mut s = TcpStream::connect(addr).unwrap();
        let mut w = s.try_clone().unwrap();
        // Write from another thread: the server stops reading at some point.
        let writer = std::thread::spawn(move || {
            let _ = w.write_all(&garbage);
        });
        let (got, ended) = read_to_end(&mut s);
        writer.join().unwrap();
        assert!(ended, "{what}: the server did not close the connection");
        let replies = got.matches("< error ").count();
        println!(
            "{what}: {replies} error replies, then closed; last line: {}",
            got.rsplit("< error ").next().unwrap_or("")
        );
        assert!(
            replies <= DEFAULT_MAX_PROTOCOL_ERRORS as usize + 1,
            "{what}: {replies} error replies"
        );
        assert!(got.starts_with("< hi >"), "{what}: {got:.200}");
        assert!(
            got.ends_with(": closing the connection >")
                && got.contains("< error too many protocol errors (16 in a row"),
            "{what}: the last line says why: {got}"
        );
        // The other client is still served.
        ctl.inject.send(std_frame(0x55, &[1])).unwrap();
        assert_eq!(recv(&mut good).raw_id(), 0x55, "{what}");
    }
    // A new client too.
    let mut late = SocketcandClient::connect(addr, "vcan0").unwrap();
    ctl.inject.send(std_frame(0x56, &[2])).unwrap();
    assert_eq!(recv(&mut late).raw_id(), 0x56);
    assert_eq!(recv(&mut good).raw_id(), 0x56);
    let stats = server.stop().unwrap();
    assert_eq!(stats.clients_closed_for_errors, 2, "{stats:?}");
    assert_eq!(stats.clients_accepted, 4, "{stats:?}");
}

#[test]
fn valid_commands_between_errors_keep_the_connection() {
    // Errors in a row are limited; a valid command in between resets the count.
    let (parts, _ctl) = test_bus(false);
    let server = SocketcandServer::spawn(config("vcan0"), move || {
        Ok::<_, TestBusError>(parts.build())
    })
    .unwrap();
    let mut s = TcpStream::connect(server.local_addr()).unwrap();
    assert_eq!(read_until(&mut s, "< hi >"), "< hi >");
    let limit = rig_can::socketcand::DEFAULT_MAX_PROTOCOL_ERRORS as usize;
    let mut want = String::new();
    for _ in 0..3 {
        for _ in 0..limit - 1 {
            s.write_all(b"< bogus >").unwrap();
            want.push_str("< error unknown command >");
        }
        s.write_all(b"< echo >").unwrap();
        want.push_str("< echo >");
    }
    assert_eq!(read_until(&mut s, &want), want);
    let stats = server.stop().unwrap();
    assert_eq!(stats.clients_closed_for_errors, 0);
}
