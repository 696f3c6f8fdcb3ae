//! A socketcand client: one [`CanBus`] endpoint on a bus a socketcand server exposes.

use super::protocol::{Decoder, Element};
use crate::socketcan::wait_readable;
use crate::{BusError, BusErrorKind, BusStats, CanBus, CanFrame, FrameKind};
use rig_core::monotonic_ns;
use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::os::fd::AsRawFd;
use std::time::{Duration, Instant};

/// Error of the socketcand client.
#[derive(Debug, thiserror::Error)]
pub enum SocketcandError {
    /// No server answered at the address (connection refused, name does not resolve).
    #[error("no socketcand server at {addr}: {source}")]
    NoServer {
        /// The address tried.
        addr: String,
        /// Why connecting failed.
        source: io::Error,
    },
    /// The server refused to open the bus.
    #[error("socketcand server refused bus '{bus}': {reply}")]
    BusRefused {
        /// The bus asked for.
        bus: String,
        /// The server's reply.
        reply: String,
    },
    /// The server closed the connection or it broke.
    #[error("socketcand connection closed: {0}")]
    Disconnected(String),
    /// The server spoke the protocol wrongly.
    #[error("socketcand protocol error ({context}): '{text}'")]
    Protocol {
        /// What was expected or wrong.
        context: String,
        /// The offending text.
        text: String,
    },
    /// The frame cannot be carried by socketcand (remote and error frames).
    #[error("cannot send {frame} over socketcand: {reason}")]
    InvalidFrame {
        /// The frame, candump style.
        frame: String,
        /// Why.
        reason: &'static str,
    },
    /// The send did not complete within the write timeout (server not reading).
    #[error("socketcand server did not take the frame within {0:?}")]
    WouldBlock(Duration),
    /// Any other I/O failure.
    #[error("socketcand {op}: {source}")]
    Io {
        /// What was being done.
        op: &'static str,
        /// The OS error.
        source: io::Error,
    },
}

impl SocketcandError {
    /// The backend-independent kind of this error (also [`BusError::kind`]).
    pub fn kind(&self) -> BusErrorKind {
        match self {
            Self::NoServer { .. } | Self::BusRefused { .. } => BusErrorKind::NotFound,
            Self::Disconnected(_) => BusErrorKind::Disconnected,
            Self::Protocol { .. } => BusErrorKind::Protocol,
            Self::InvalidFrame { .. } => BusErrorKind::InvalidFrame,
            Self::WouldBlock(_) => BusErrorKind::WouldBlock,
            Self::Io { .. } => BusErrorKind::Io,
        }
    }
}

impl BusError for SocketcandError {
    fn kind(&self) -> BusErrorKind {
        SocketcandError::kind(self)
    }
}

/// How to connect.
#[derive(Debug, Clone)]
pub struct ClientOptions {
    /// Connect timeout per address.
    pub connect_timeout: Duration,
    /// Time the server gets for each handshake reply.
    pub handshake_timeout: Duration,
    /// A send that cannot be written within this time fails with
    /// [`BusErrorKind::WouldBlock`].
    pub write_timeout: Duration,
    /// Keep the server's `SECS.USECS` as the frame timestamp instead of stamping frames with
    /// this host's CLOCK_MONOTONIC on receipt (useful when the server forwards simulated time).
    pub server_timestamps: bool,
}

impl Default for ClientOptions {
    fn default() -> Self {
        Self {
            connect_timeout: Duration::from_secs(2),
            handshake_timeout: Duration::from_secs(2),
            write_timeout: Duration::from_secs(1),
            server_timestamps: false,
        }
    }
}

/// A [`CanBus`] endpoint on a socketcand server, in raw mode.
#[derive(Debug)]
pub struct SocketcandClient {
    stream: TcpStream,
    decoder: Decoder,
    peer: SocketAddr,
    bus: String,
    options: ClientOptions,
    stats: BusStats,
    echoes: u64,
    out: String,
}

fn disconnected(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::ConnectionReset
            | io::ErrorKind::ConnectionAborted
            | io::ErrorKind::BrokenPipe
            | io::ErrorKind::UnexpectedEof
            | io::ErrorKind::NotConnected
    )
}

impl SocketcandClient {
    /// Connects to `addr` (e.g. `"127.0.0.1:29536"`), opens `bus` and enters raw mode.
    pub fn connect(addr: impl ToSocketAddrs, bus: &str) -> Result<Self, SocketcandError> {
        Self::connect_with(addr, bus, ClientOptions::default())
    }

    /// [`connect`](Self::connect) with options.
    pub fn connect_with(
        addr: impl ToSocketAddrs,
        bus: &str,
        options: ClientOptions,
    ) -> Result<Self, SocketcandError> {
        let addrs: Vec<SocketAddr> = addr
            .to_socket_addrs()
            .map_err(|source| SocketcandError::NoServer {
                addr: "(unresolved)".into(),
                source,
            })?
            .collect();
        let mut last = io::Error::new(io::ErrorKind::InvalidInput, "no address to connect to");
        let mut stream = None;
        for a in &addrs {
            match TcpStream::connect_timeout(a, options.connect_timeout) {
                Ok(s) => {
                    stream = Some(s);
                    break;
                }
                Err(e) => last = e,
            }
        }
        let Some(stream) = stream else {
            let addr = addrs
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ");
            return Err(SocketcandError::NoServer { addr, source: last });
        };
        let io_err = |op| move |source| SocketcandError::Io { op, source };
        stream
            .set_nodelay(true)
            .map_err(io_err("set TCP_NODELAY"))?;
        stream
            .set_write_timeout(Some(options.write_timeout))
            .map_err(io_err("set write timeout"))?;
        let peer = stream.peer_addr().map_err(io_err("peer address"))?;
        let mut client = Self {
            stream,
            decoder: Decoder::new(),
            peer,
            bus: bus.to_string(),
            options,
            stats: BusStats::default(),
            echoes: 0,
            out: String::with_capacity(64),
        };
        client.handshake()?;
        Ok(client)
    }

    fn handshake(&mut self) -> Result<(), SocketcandError> {
        let t = self.options.handshake_timeout;
        self.expect(Element::Hi, t, "greeting")?;
        if self.bus.is_empty()
            || self
                .bus
                .contains(|c: char| c.is_whitespace() || c == '<' || c == '>')
        {
            return Err(SocketcandError::BusRefused {
                bus: self.bus.clone(),
                reply: "(not sent: a bus name is one word without '<' or '>')".into(),
            });
        }
        self.write_text(&Element::Open(self.bus.clone()).to_string())?;
        match self.next_handshake_element(t, "reply to open")? {
            Element::Ok => {}
            Element::Error(reply) => {
                return Err(SocketcandError::BusRefused {
                    bus: self.bus.clone(),
                    reply,
                });
            }
            other => {
                return Err(SocketcandError::Protocol {
                    context: "expected '< ok >' after open".into(),
                    text: other.to_string(),
                });
            }
        }
        self.write_text(&Element::RawMode.to_string())?;
        self.expect(Element::Ok, t, "reply to rawmode")
    }

    fn expect(
        &mut self,
        want: Element,
        timeout: Duration,
        what: &str,
    ) -> Result<(), SocketcandError> {
        let got = self.next_handshake_element(timeout, what)?;
        if got == want {
            Ok(())
        } else {
            Err(SocketcandError::Protocol {
                context: format!("expected '{want}' as {what}"),
                text: got.to_string(),
            })
        }
    }

    fn next_handshake_element(
        &mut self,
        timeout: Duration,
        what: &str,
    ) -> Result<Element, SocketcandError> {
        match self.next_element(timeout)? {
            Some(e) => Ok(e),
            None => Err(SocketcandError::Protocol {
                context: format!("no {what} within {timeout:?}"),
                text: String::new(),
            }),
        }
    }

    /// The next element within `timeout`.
    fn next_element(&mut self, timeout: Duration) -> Result<Option<Element>, SocketcandError> {
        let deadline = Instant::now() + timeout;
        let mut buf = [0u8; 16 * 1024];
        loop {
            match self.decoder.next_element() {
                Some(Ok(e)) => return Ok(Some(e)),
                Some(Err(e)) => {
                    return Err(SocketcandError::Protocol {
                        context: e.reason.to_string(),
                        text: e.text,
                    });
                }
                None => {}
            }
            let left = deadline.saturating_duration_since(Instant::now());
            let readable = wait_readable(self.stream.as_raw_fd(), left)
                .map_err(|source| SocketcandError::Io { op: "poll", source })?;
            if !readable {
                return Ok(None);
            }
            match self.stream.read(&mut buf) {
                Ok(0) => {
                    return Err(SocketcandError::Disconnected(format!(
                        "server {} closed the connection",
                        self.peer
                    )));
                }
                Ok(n) => self.decoder.push(&buf[..n]),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                Err(e) if disconnected(&e) => {
                    return Err(SocketcandError::Disconnected(e.to_string()));
                }
                Err(source) => return Err(SocketcandError::Io { op: "read", source }),
            }
        }
    }

    fn write_text(&mut self, text: &str) -> Result<(), SocketcandError> {
        match self.stream.write_all(text.as_bytes()) {
            Ok(()) => Ok(()),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                Err(SocketcandError::WouldBlock(self.options.write_timeout))
            }
            Err(e) if disconnected(&e) => Err(SocketcandError::Disconnected(e.to_string())),
            Err(source) => Err(SocketcandError::Io {
                op: "write",
                source,
            }),
        }
    }

    /// Sends `< echo >`; the server's echo is counted in [`echoes`](Self::echoes) when frames
    /// are received.
    pub fn send_echo(&mut self) -> Result<(), SocketcandError> {
        self.write_text(&Element::Echo.to_string())
    }

    /// How many `< echo >` replies have been received.
    pub fn echoes(&self) -> u64 {
        self.echoes
    }

    /// The server's address.
    pub fn peer_addr(&self) -> SocketAddr {
        self.peer
    }

    /// The bus name opened.
    pub fn bus_name(&self) -> &str {
        &self.bus
    }
}

impl CanBus for SocketcandClient {
    type Error = SocketcandError;

    fn send(&mut self, frame: &CanFrame) -> Result<(), SocketcandError> {
        if frame.kind() != FrameKind::Data {
            self.stats.tx_errors += 1;
            return Err(SocketcandError::InvalidFrame {
                frame: frame.to_string(),
                reason: "socketcand raw mode carries data frames only",
            });
        }
        let mut out = std::mem::take(&mut self.out);
        out.clear();
        {
            use std::fmt::Write as _;
            let _ = write!(out, "{}", Element::Send(*frame));
        }
        let r = self.write_text(&out);
        self.out = out;
        match r {
            Ok(()) => {
                self.stats.tx_frames += 1;
                Ok(())
            }
            Err(e) => {
                self.stats.tx_errors += 1;
                Err(e)
            }
        }
    }

    fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<CanFrame>, SocketcandError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(element) = self.next_element(left)? else {
                return Ok(None);
            };
            let frame = match element {
                Element::Frame(f) | Element::ErrorFrame(f) => f,
                Element::Echo => {
                    self.echoes += 1;
                    continue;
                }
                Element::Error(text) => {
                    tracing::warn!(server = %self.peer, "socketcand server reports: {text}");
                    continue;
                }
                other => {
                    return Err(SocketcandError::Protocol {
                        context: "unexpected element in raw mode".into(),
                        text: other.to_string(),
                    });
                }
            };
            self.stats.rx_frames += 1;
            if self.options.server_timestamps {
                return Ok(Some(frame));
            }
            return Ok(Some(frame.with_timestamp(monotonic_ns())));
        }
    }

    fn stats(&self) -> BusStats {
        self.stats
    }
}
