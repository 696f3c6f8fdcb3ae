//! A socketcand server that exposes any [`CanBus`] endpoint to socketcand clients
//! (python-can's `socketcand` interface, cantools monitor, SavvyCAN, [`SocketcandClient`]).
//!
//! Threads: the thread that calls [`SocketcandServer::run`] owns the bus (endpoints may be
//! `!Send`), accepts connections and moves frames; each client has a reader thread (parses its
//! commands, answers the handshake) and a writer thread (batches frames into the socket).
//! They talk over channels. A client's outgoing queue is bounded: a client that does not keep
//! up loses frames (counted) and never blocks the bus or the other clients.
//!
//! Semantics: every client in raw mode receives every bus frame; a frame a client sends goes
//! onto the bus and to every other client, not back to itself. After `< rawmode >`'s `< ok >`
//! the server pauses ([`ServerConfig::rawmode_pause`], 50 ms) before forwarding frames, since
//! python-can reads each handshake reply with one `recv` and compares the whole string.
//! Remote frames from the bus are not forwarded (the protocol has no RTR receive); error
//! frames are, as `< error CLASS SECS.USECS >`.
//!
//! [`SocketcandClient`]: super::SocketcandClient

use super::protocol::{Decoder, Element, OUTSIDE_ELEMENT};
use crate::{BusError, BusErrorKind, CanBus, CanFrame, FrameKind};
use rig_core::monotonic_ns;
use std::io::{self, Read, Write};
use std::net::{IpAddr, Ipv4Addr, Shutdown, SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TryRecvError, TrySendError};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

/// The socketcand default TCP port.
pub const DEFAULT_PORT: u16 = 29536;
/// The UDP port socketcand discovery beacons go to.
pub const BEACON_PORT: u16 = 42000;
/// How often a beacon is sent.
pub const BEACON_INTERVAL: Duration = Duration::from_secs(3);
/// Default of [`ServerConfig::max_protocol_errors`].
pub const DEFAULT_MAX_PROTOCOL_ERRORS: u32 = 16;
/// After the last error reply to a client closed for protocol errors, how long the server
/// still reads (and discards) what the client sends, so that the client gets the final
/// error line and an orderly end of stream rather than a reset that may discard it.
const CLOSE_DRAIN: Duration = Duration::from_secs(1);

/// Server settings.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Address to listen on; default 127.0.0.1.
    pub bind: IpAddr,
    /// TCP port; default [`DEFAULT_PORT`]; 0 picks a free one (see
    /// [`SocketcandServer::local_addr`]).
    pub port: u16,
    /// The bus name clients `< open >`; any other name is refused.
    pub bus_name: String,
    /// Send a discovery beacon every [`BEACON_INTERVAL`], unicast to 127.0.0.1 only.
    pub beacon: bool,
    /// The UDP port on 127.0.0.1 the beacon goes to; default [`BEACON_PORT`].
    pub beacon_port: u16,
    /// Longest the bus thread waits on the bus before looking at client frames and new
    /// connections (bounds the added latency of client-to-bus frames). Default 1 ms.
    pub poll_interval: Duration,
    /// Frames queued per client before that client loses frames. Default 4096.
    pub client_queue: usize,
    /// Pause after `< rawmode >`'s `< ok >` before frames are forwarded. Default 50 ms.
    pub rawmode_pause: Duration,
    /// Send frame timestamps as wall-clock time (what socketcand sends) instead of the bus
    /// endpoint's clock (CLOCK_MONOTONIC or simulated time). Default off.
    pub wall_clock_timestamps: bool,
    /// Protocol errors in a row (each answered with `< error ... >`: unparseable elements,
    /// unknown commands, commands in the wrong state, a refused bus) after which the server
    /// sends a last `< error too many protocol errors ... >` and closes the connection. Any
    /// accepted command resets the count, so error replies never outnumber the client's
    /// valid commands by more than this. Default [`DEFAULT_MAX_PROTOCOL_ERRORS`]; 0 is taken
    /// as 1.
    pub max_protocol_errors: u32,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            bind: IpAddr::V4(Ipv4Addr::LOCALHOST),
            port: DEFAULT_PORT,
            bus_name: "can0".into(),
            beacon: false,
            beacon_port: BEACON_PORT,
            poll_interval: Duration::from_millis(1),
            client_queue: 4096,
            rawmode_pause: Duration::from_millis(50),
            wall_clock_timestamps: false,
            max_protocol_errors: DEFAULT_MAX_PROTOCOL_ERRORS,
        }
    }
}

/// Error of the server.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The listening socket could not be bound.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// Why.
        source: io::Error,
    },
    /// Another socket operation failed.
    #[error("socketcand server: {op}: {source}")]
    Io {
        /// What was being done.
        op: &'static str,
        /// The OS error.
        source: io::Error,
    },
    /// The bus could not be opened or failed for good.
    #[error("socketcand server: bus: {message}")]
    Bus {
        /// The bus error's kind.
        kind: BusErrorKind,
        /// The bus error's message.
        message: String,
    },
    /// The server thread panicked.
    #[error("socketcand server thread panicked")]
    Panicked,
}

impl BusError for ServerError {
    fn kind(&self) -> BusErrorKind {
        match self {
            Self::Bus { kind, .. } => *kind,
            _ => BusErrorKind::Io,
        }
    }
}

impl ServerError {
    fn bus(e: &impl BusError) -> Self {
        Self::Bus {
            kind: e.kind(),
            message: e.to_string(),
        }
    }
}

/// What a server did, returned when it stops.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServerStats {
    /// Connections accepted.
    pub clients_accepted: u64,
    /// Frames received from the bus.
    pub frames_from_bus: u64,
    /// Frames clients sent that went onto the bus.
    pub frames_from_clients: u64,
    /// Client frames the bus did not take.
    pub bus_send_errors: u64,
    /// Frames not delivered to a client because its queue was full.
    pub client_frames_dropped: u64,
    /// Beacons sent.
    pub beacons_sent: u64,
    /// Connections closed by the server after
    /// [`ServerConfig::max_protocol_errors`] protocol errors in a row.
    pub clients_closed_for_errors: u64,
}

/// Asks a running server to stop; cheap to clone, usable from any thread (and signal
/// handlers set up by the ctrlc crate).
#[derive(Debug, Clone, Default)]
pub struct ShutdownHandle(Arc<AtomicBool>);

impl ShutdownHandle {
    /// Asks the server to stop; it closes every connection and returns from `run`.
    pub fn shutdown(&self) {
        self.0.store(true, Ordering::Release);
    }

    /// `true` once [`shutdown`](Self::shutdown) was called.
    pub fn is_shutdown(&self) -> bool {
        self.0.load(Ordering::Acquire)
    }
}

/// A socketcand server for one bus endpoint `B`.
pub struct SocketcandServer<B: CanBus> {
    listener: TcpListener,
    addr: SocketAddr,
    config: ServerConfig,
    bus: B,
    shutdown: ShutdownHandle,
}

impl<B: CanBus> std::fmt::Debug for SocketcandServer<B> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SocketcandServer")
            .field("addr", &self.addr)
            .field("bus_name", &self.config.bus_name)
            .finish_non_exhaustive()
    }
}

fn bind_listener(config: &ServerConfig) -> Result<(TcpListener, SocketAddr), ServerError> {
    let addr = SocketAddr::new(config.bind, config.port);
    let listener = TcpListener::bind(addr).map_err(|source| ServerError::Bind { addr, source })?;
    let local = listener.local_addr().map_err(|source| ServerError::Io {
        op: "local address",
        source,
    })?;
    listener
        .set_nonblocking(true)
        .map_err(|source| ServerError::Io {
            op: "set listener non-blocking",
            source,
        })?;
    Ok((listener, local))
}

impl<B: CanBus> SocketcandServer<B> {
    /// Binds the listening socket for `bus`; [`run`](Self::run) serves it.
    pub fn bind(config: ServerConfig, bus: B) -> Result<Self, ServerError> {
        let (listener, addr) = bind_listener(&config)?;
        Ok(Self {
            listener,
            addr,
            config,
            bus,
            shutdown: ShutdownHandle::default(),
        })
    }

    /// Binds the listening socket on the calling thread, then starts a thread that builds the
    /// bus endpoint with `make_bus` (so `!Send` endpoints work) and serves it.
    pub fn spawn<F, E>(config: ServerConfig, make_bus: F) -> Result<ServerHandle, ServerError>
    where
        F: FnOnce() -> Result<B, E> + Send + 'static,
        E: BusError,
    {
        let (listener, addr) = bind_listener(&config)?;
        let shutdown = ShutdownHandle::default();
        let sd = shutdown.clone();
        let thread = thread::Builder::new()
            .name("socketcand-bus".into())
            .spawn(move || {
                let bus = make_bus().map_err(|e| ServerError::bus(&e))?;
                SocketcandServer {
                    listener,
                    addr,
                    config,
                    bus,
                    shutdown: sd,
                }
                .run()
            })
            .map_err(|source| ServerError::Io {
                op: "spawn server thread",
                source,
            })?;
        Ok(ServerHandle {
            addr,
            shutdown,
            thread: Some(thread),
        })
    }

    /// The address the server listens on (with the real port if 0 was asked for).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// A handle to stop [`run`](Self::run) from another thread.
    pub fn shutdown_handle(&self) -> ShutdownHandle {
        self.shutdown.clone()
    }

    /// Serves clients on the calling thread until shutdown is asked for or the bus fails for
    /// good (Disconnected, NotFound, Unsupported); closes every connection before returning.
    pub fn run(self) -> Result<ServerStats, ServerError> {
        let Self {
            listener,
            addr,
            config,
            mut bus,
            shutdown,
        } = self;
        tracing::info!(%addr, bus = %config.bus_name, "socketcand server listening");
        let (in_tx, in_rx) = mpsc::sync_channel::<Inbound>(8192);
        let mut core = Core {
            config,
            addr,
            clients: Vec::new(),
            next_id: 0,
            stats: ServerStats::default(),
            in_tx,
            shutdown: shutdown.clone(),
            wall_offset_ns: wall_minus_monotonic_ns(),
        };
        let beacon = if core.config.beacon {
            match UdpSocket::bind((Ipv4Addr::LOCALHOST, 0)) {
                Ok(s) => Some(s),
                Err(e) => {
                    tracing::warn!("no discovery beacon: cannot bind a UDP socket: {e}");
                    None
                }
            }
        } else {
            None
        };
        let mut next_beacon = Instant::now();
        let result = loop {
            if shutdown.is_shutdown() {
                break Ok(());
            }
            core.accept(&listener);
            let busy = match core.pump_clients(&in_rx, &mut bus) {
                Ok(b) => b,
                Err(e) => break Err(e),
            };
            if let Err(e) = core.pump_bus(&mut bus, busy) {
                break Err(e);
            }
            if let Some(sock) = &beacon
                && Instant::now() >= next_beacon
            {
                next_beacon = Instant::now() + BEACON_INTERVAL;
                core.send_beacon(sock);
            }
        };
        core.close_all();
        tracing::info!(stats = ?core.stats, "socketcand server stopped");
        result.map(|()| core.stats)
    }
}

/// A server running on its own thread ([`SocketcandServer::spawn`]). Dropping it stops the
/// server and waits for it.
#[derive(Debug)]
pub struct ServerHandle {
    addr: SocketAddr,
    shutdown: ShutdownHandle,
    thread: Option<JoinHandle<Result<ServerStats, ServerError>>>,
}

impl ServerHandle {
    /// The address the server listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// A handle to stop the server.
    pub fn shutdown_handle(&self) -> ShutdownHandle {
        self.shutdown.clone()
    }

    /// `true` if the server thread has ended (stopped or failed).
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(JoinHandle::is_finished)
    }

    /// Stops the server and waits for it; its stats, or why it failed.
    pub fn stop(mut self) -> Result<ServerStats, ServerError> {
        self.shutdown.shutdown();
        self.join_inner()
    }

    /// Waits for the server to end by itself (or by a [`ShutdownHandle`]).
    pub fn join(mut self) -> Result<ServerStats, ServerError> {
        self.join_inner()
    }

    fn join_inner(&mut self) -> Result<ServerStats, ServerError> {
        match self.thread.take() {
            Some(t) => t.join().unwrap_or(Err(ServerError::Panicked)),
            None => Ok(ServerStats::default()),
        }
    }
}

impl Drop for ServerHandle {
    fn drop(&mut self) {
        self.shutdown.shutdown();
        let _ = self.join_inner();
    }
}

/// Client to bus thread.
enum Inbound {
    Frame(u64, CanFrame),
    /// The client's reader ended; `true` if it closed the connection for protocol errors.
    Gone(u64, bool),
}

/// To a client's writer thread.
enum Outbound {
    /// A reply.
    Text(String),
    /// A bus frame (dropped by the writer before `RawOk`).
    Frame(CanFrame),
    /// `< ok >` to `< rawmode >`, then this pause, then frames.
    RawOk(Duration),
    /// A last reply, then the end of the stream (write side shut down); the writer says on
    /// the channel when it is written.
    Close(String, mpsc::Sender<()>),
}

struct ClientSlot {
    id: u64,
    peer: SocketAddr,
    raw: Arc<AtomicBool>,
    tx: SyncSender<Outbound>,
    stream: TcpStream,
    threads: Vec<JoinHandle<()>>,
    dropped: u64,
    dead: bool,
}

struct Core {
    config: ServerConfig,
    addr: SocketAddr,
    clients: Vec<ClientSlot>,
    next_id: u64,
    stats: ServerStats,
    in_tx: SyncSender<Inbound>,
    shutdown: ShutdownHandle,
    wall_offset_ns: i128,
}

fn wall_minus_monotonic_ns() -> i128 {
    let wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i128);
    wall - i128::from(monotonic_ns())
}

/// At most this many frames per direction per loop turn, so neither starves the other.
const BATCH: usize = 256;

impl Core {
    fn accept(&mut self, listener: &TcpListener) {
        loop {
            match listener.accept() {
                Ok((stream, peer)) => {
                    if let Err(e) = self.add_client(stream, peer) {
                        tracing::warn!(%peer, "cannot serve client: {e}");
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => {
                    // e.g. EMFILE: try again next turn.
                    tracing::warn!("accept failed: {e}");
                    return;
                }
            }
        }
    }

    fn add_client(&mut self, stream: TcpStream, peer: SocketAddr) -> io::Result<()> {
        stream.set_nonblocking(false)?;
        stream.set_nodelay(true)?;
        stream.set_read_timeout(Some(Duration::from_millis(200)))?;
        stream.set_write_timeout(Some(Duration::from_secs(5)))?;
        let id = self.next_id;
        self.next_id += 1;
        let (tx, rx) = mpsc::sync_channel::<Outbound>(self.config.client_queue.max(16));
        let raw = Arc::new(AtomicBool::new(false));
        let writer = {
            let stream = stream.try_clone()?;
            thread::Builder::new()
                .name(format!("socketcand-w{id}"))
                .spawn(move || writer_loop(stream, rx))?
        };
        let reader = {
            let ctx = ReaderCtx {
                id,
                peer,
                stream: stream.try_clone()?,
                out: tx.clone(),
                inbound: self.in_tx.clone(),
                raw: raw.clone(),
                bus_name: self.config.bus_name.clone(),
                pause: self.config.rawmode_pause,
                max_errors: self.config.max_protocol_errors.max(1),
                shutdown: self.shutdown.clone(),
            };
            thread::Builder::new()
                .name(format!("socketcand-r{id}"))
                .spawn(move || ctx.run())?
        };
        tracing::info!(%peer, id, "socketcand client connected");
        self.stats.clients_accepted += 1;
        self.clients.push(ClientSlot {
            id,
            peer,
            raw,
            tx,
            stream,
            threads: vec![reader, writer],
            dropped: 0,
            dead: false,
        });
        Ok(())
    }

    fn stamp(&self, mut frame: CanFrame) -> CanFrame {
        if self.config.wall_clock_timestamps {
            let t = i128::from(frame.timestamp_ns) + self.wall_offset_ns;
            frame.timestamp_ns = u64::try_from(t.max(0)).unwrap_or(u64::MAX);
        }
        frame
    }

    /// Forwards a frame to every raw-mode client except `except`.
    fn fanout(&mut self, frame: CanFrame, except: Option<u64>) {
        let frame = self.stamp(frame);
        let mut any_dead = false;
        for c in &mut self.clients {
            if c.dead || Some(c.id) == except || !c.raw.load(Ordering::Acquire) {
                continue;
            }
            match c.tx.try_send(Outbound::Frame(frame)) {
                Ok(()) => {}
                Err(TrySendError::Full(_)) => {
                    if c.dropped == 0 {
                        tracing::warn!(peer = %c.peer, "socketcand client too slow, losing frames");
                    }
                    c.dropped += 1;
                    self.stats.client_frames_dropped += 1;
                }
                Err(TrySendError::Disconnected(_)) => {
                    c.dead = true;
                    any_dead = true;
                }
            }
        }
        if any_dead {
            self.reap();
        }
    }

    /// Moves client frames onto the bus; `true` if there were any.
    fn pump_clients<B: CanBus>(
        &mut self,
        in_rx: &Receiver<Inbound>,
        bus: &mut B,
    ) -> Result<bool, ServerError> {
        let mut busy = false;
        for _ in 0..BATCH {
            let msg = match in_rx.try_recv() {
                Ok(m) => m,
                Err(TryRecvError::Empty | TryRecvError::Disconnected) => break,
            };
            busy = true;
            match msg {
                Inbound::Frame(from, frame) => match bus.send(&frame) {
                    Ok(()) => {
                        self.stats.frames_from_clients += 1;
                        self.fanout(frame.with_timestamp(monotonic_ns()), Some(from));
                    }
                    Err(e) => {
                        self.stats.bus_send_errors += 1;
                        match e.kind() {
                            BusErrorKind::Disconnected
                            | BusErrorKind::NotFound
                            | BusErrorKind::Unsupported => return Err(ServerError::bus(&e)),
                            _ => tracing::debug!("bus did not take {frame}: {e}"),
                        }
                    }
                },
                Inbound::Gone(id, for_errors) => {
                    if for_errors {
                        self.stats.clients_closed_for_errors += 1;
                    }
                    if let Some(c) = self.clients.iter_mut().find(|c| c.id == id) {
                        c.dead = true;
                    }
                    self.reap();
                }
            }
        }
        Ok(busy)
    }

    /// Forwards bus frames to the clients; waits up to the poll interval unless `busy`.
    fn pump_bus<B: CanBus>(&mut self, bus: &mut B, busy: bool) -> Result<(), ServerError> {
        let mut timeout = if busy {
            Duration::ZERO
        } else {
            self.config.poll_interval
        };
        for _ in 0..BATCH {
            match bus.recv_timeout(timeout) {
                Ok(Some(frame)) => {
                    self.stats.frames_from_bus += 1;
                    if frame.kind() != FrameKind::Remote {
                        self.fanout(frame, None);
                    }
                    timeout = Duration::ZERO;
                }
                Ok(None) => return Ok(()),
                Err(e) => match e.kind() {
                    BusErrorKind::Disconnected
                    | BusErrorKind::NotFound
                    | BusErrorKind::Unsupported => return Err(ServerError::bus(&e)),
                    _ => {
                        tracing::warn!("bus receive failed: {e}");
                        thread::sleep(self.config.poll_interval);
                        return Ok(());
                    }
                },
            }
        }
        Ok(())
    }

    fn send_beacon(&mut self, sock: &UdpSocket) {
        let ip = if self.addr.ip().is_unspecified() {
            IpAddr::V4(Ipv4Addr::LOCALHOST)
        } else {
            self.addr.ip()
        };
        let xml = beacon_xml(&self.config.bus_name, SocketAddr::new(ip, self.addr.port()));
        match sock.send_to(
            xml.as_bytes(),
            (Ipv4Addr::LOCALHOST, self.config.beacon_port),
        ) {
            Ok(_) => self.stats.beacons_sent += 1,
            Err(e) => tracing::debug!("beacon not sent: {e}"),
        }
    }

    /// Removes dead clients and waits for their threads.
    fn reap(&mut self) {
        let (dead, alive): (Vec<_>, Vec<_>) = std::mem::take(&mut self.clients)
            .into_iter()
            .partition(|c| c.dead);
        self.clients = alive;
        for c in dead {
            close_client(c);
        }
    }

    fn close_all(&mut self) {
        for c in std::mem::take(&mut self.clients) {
            close_client(c);
        }
    }
}

fn close_client(c: ClientSlot) {
    let _ = c.stream.shutdown(Shutdown::Both);
    drop(c.tx);
    for t in c.threads {
        let _ = t.join();
    }
    tracing::info!(peer = %c.peer, lost = c.dropped, "socketcand client disconnected");
}

/// The discovery beacon's XML, as socketcand sends it.
pub fn beacon_xml(bus_name: &str, url: SocketAddr) -> String {
    format!(
        "<CANBeacon name=\"rig-socketcand\" type=\"SocketCAN\" description=\"rig socketcand server\">\
         <URL>can://{url}</URL><Bus name=\"{bus_name}\"/></CANBeacon>"
    )
}

/// Writes a client's queue to its socket, batching frames. Frames are written only after
/// `RawOk` (earlier ones were queued before the client's raw mode began and are dropped);
/// `RawOk` writes `< ok >` on its own and pauses before anything else goes out.
fn writer_loop(mut stream: TcpStream, rx: Receiver<Outbound>) {
    let mut buf = String::with_capacity(16 * 1024);
    let mut raw = false;
    // Appends one message; returns the pause to take after writing, if any.
    let mut close: Option<mpsc::Sender<()>> = None;
    let push = |buf: &mut String,
                raw: &mut bool,
                close: &mut Option<mpsc::Sender<()>>,
                m: Outbound|
     -> Option<Duration> {
        match m {
            Outbound::Text(t) => buf.push_str(&t),
            Outbound::Frame(f) if *raw => {
                use std::fmt::Write as _;
                let e = if f.is_error() {
                    Element::ErrorFrame(f)
                } else {
                    Element::Frame(f)
                };
                let _ = write!(buf, "{e}");
            }
            Outbound::Frame(_) => {}
            Outbound::RawOk(pause) => {
                buf.push_str("< ok >");
                *raw = true;
                return Some(pause);
            }
            Outbound::Close(text, done) => {
                buf.push_str(&text);
                *close = Some(done);
                return Some(Duration::ZERO);
            }
        }
        None
    };
    while let Ok(first) = rx.recv() {
        buf.clear();
        let mut pause = push(&mut buf, &mut raw, &mut close, first);
        while pause.is_none() && buf.len() < 15 * 1024 {
            match rx.try_recv() {
                Ok(m) => pause = push(&mut buf, &mut raw, &mut close, m),
                Err(_) => break,
            }
        }
        let written = buf.is_empty() || stream.write_all(buf.as_bytes()).is_ok();
        if let Some(done) = close.take() {
            // An orderly end of stream after the last line; the reader drains the rest.
            let _ = stream.shutdown(Shutdown::Write);
            let _ = done.send(());
            return;
        }
        if !written {
            break;
        }
        if let Some(d) = pause.filter(|d| !d.is_zero()) {
            thread::sleep(d);
        }
    }
    let _ = stream.shutdown(Shutdown::Both);
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum State {
    NoBus,
    Bcm,
    Raw,
}

struct ReaderCtx {
    id: u64,
    peer: SocketAddr,
    stream: TcpStream,
    out: SyncSender<Outbound>,
    inbound: SyncSender<Inbound>,
    raw: Arc<AtomicBool>,
    bus_name: String,
    pause: Duration,
    max_errors: u32,
    shutdown: ShutdownHandle,
}

/// How a client's reader ended.
#[derive(Clone, Copy, PartialEq, Eq)]
enum End {
    /// The client left, the socket failed, or the server stops.
    Gone,
    /// Closed by the server after too many protocol errors in a row.
    TooManyErrors,
}

impl ReaderCtx {
    fn reply(&self, e: Element) -> bool {
        self.out.send(Outbound::Text(e.to_string())).is_ok()
    }

    fn run(mut self) {
        let end = if self.reply(Element::Hi) {
            self.serve()
        } else {
            End::Gone
        };
        let _ = self
            .inbound
            .send(Inbound::Gone(self.id, end == End::TooManyErrors));
    }

    /// Sends the last error line, lets the writer end the stream, and reads (discarding)
    /// what the client still sends for up to [`CLOSE_DRAIN`].
    fn close_for_errors(&mut self, errors: u32, last: &str) -> End {
        tracing::warn!(
            peer = %self.peer,
            errors,
            last,
            "closing socketcand connection: too many protocol errors in a row"
        );
        let text = Element::Error(format!(
            "too many protocol errors ({errors} in a row without a valid command, last: {}): closing the connection",
            last.replace(['<', '>'], " ")
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" ")
        ))
        .to_string();
        let (done_tx, done_rx) = mpsc::channel();
        if self.out.send(Outbound::Close(text, done_tx)).is_ok() {
            // Bounded by the socket's write timeout.
            let _ = done_rx.recv_timeout(Duration::from_secs(10));
        }
        let deadline = Instant::now() + CLOSE_DRAIN;
        let mut buf = [0u8; 16 * 1024];
        while Instant::now() < deadline && !self.shutdown.is_shutdown() {
            match self.stream.read(&mut buf) {
                Ok(0) => break,
                Ok(_) => {}
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock
                            | io::ErrorKind::TimedOut
                            | io::ErrorKind::Interrupted
                    ) => {}
                Err(_) => break,
            }
        }
        End::TooManyErrors
    }

    fn serve(&mut self) -> End {
        let mut state = State::NoBus;
        let mut errors: u32 = 0;
        let mut decoder = Decoder::new();
        let mut buf = [0u8; 16 * 1024];
        loop {
            if self.shutdown.is_shutdown() {
                return End::Gone;
            }
            match self.stream.read(&mut buf) {
                Ok(0) => return End::Gone,
                Ok(n) => decoder.push(&buf[..n]),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock
                            | io::ErrorKind::TimedOut
                            | io::ErrorKind::Interrupted
                    ) =>
                {
                    continue;
                }
                Err(e) => {
                    tracing::debug!(peer = %self.peer, "read failed: {e}");
                    return End::Gone;
                }
            }
            while let Some(item) = decoder.next_element() {
                let (ok, error) = match item {
                    Ok(element) => self.handle(element, &mut state),
                    Err(e) if e.reason == OUTSIDE_ELEMENT => {
                        tracing::debug!(peer = %self.peer, "ignored: {e}");
                        (true, None)
                    }
                    Err(e) => {
                        tracing::debug!(peer = %self.peer, "bad command: {e}");
                        (
                            self.reply(Element::Error("unknown command".into())),
                            Some(e.to_string()),
                        )
                    }
                };
                if !ok {
                    return End::Gone;
                }
                match error {
                    None => errors = 0,
                    Some(last) => {
                        errors += 1;
                        if errors >= self.max_errors {
                            return self.close_for_errors(errors, &last);
                        }
                    }
                }
            }
        }
    }

    /// Replies `< error TEXT >`; `(still connected, Some(TEXT))`, a protocol error.
    fn reply_error(&self, text: String) -> (bool, Option<String>) {
        let ok = self.reply(Element::Error(text.clone()));
        (ok, Some(text))
    }

    /// Handles one command: `false` when the connection should end, and the protocol error
    /// the command was, if any.
    fn handle(&mut self, element: Element, state: &mut State) -> (bool, Option<String>) {
        match (element, *state) {
            (Element::Echo, _) => (self.reply(Element::Echo), None),
            (Element::Open(name), State::NoBus) => {
                if name == self.bus_name {
                    *state = State::Bcm;
                    (self.reply(Element::Ok), None)
                } else {
                    tracing::info!(peer = %self.peer, "refused bus '{name}'");
                    self.reply_error(format!(
                        "could not open bus '{name}' (this server has '{}')",
                        self.bus_name
                    ))
                }
            }
            (Element::Open(_), _) => self.reply_error("bus already open".into()),
            (Element::RawMode, State::NoBus) | (Element::Send(_), State::NoBus) => {
                self.reply_error("no bus open".into())
            }
            (Element::RawMode, _) => {
                *state = State::Raw;
                // The bus thread queues frames from now on; the writer drops those queued
                // before this ok and sends the rest after the ok and the pause.
                self.raw.store(true, Ordering::Release);
                (self.out.send(Outbound::RawOk(self.pause)).is_ok(), None)
            }
            (Element::Send(frame), _) => (
                self.inbound.send(Inbound::Frame(self.id, frame)).is_ok(),
                None,
            ),
            (other, _) => {
                let ok = self.reply(Element::Error("unknown command".into()));
                (ok, Some(format!("unknown command: {other}")))
            }
        }
    }
}
