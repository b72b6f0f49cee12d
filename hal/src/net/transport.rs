//! One end of a link: a non-blocking UDP socket, the key, preallocated send and receive buffers,
//! the outgoing sequence counter, the receive window, the timestamp echo, the impairer and the
//! statistics. Shared by the server and the client; nothing here allocates after construction.

use super::codec::{self, Datagram, OpenError, MAX_DATAGRAM};
use super::error::NetError;
use super::header::{Header, MessageKind, HEADER_LEN};
use super::impair::{ImpairStats, Impairer, Impairment};
use super::key::Key;
use super::sequence::{SeqVerdict, SeqWindow};
use super::stats::{LinkStats, RejectReason};
use serde::de::DeserializeOwned;

/// How [`Link::admit_verdict`] admitted a datagram of the session.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    /// The newest datagram of the session so far.
    Newest,
    /// Not seen before and inside the window, but a newer one came first.
    Late,
}

use serde::Serialize;
use socket2::{Domain, Protocol, Socket, Type};
use std::io;
use std::net::{SocketAddr, UdpSocket};

/// Default socket send and receive buffer size, bytes.
pub const DEFAULT_SOCKET_BUFFER: usize = 1 << 18;

/// Make a non-blocking UDP socket bound to `addr` with `buffer` bytes of send and receive
/// buffer (the OS may round or cap it).
pub fn bind_udp(addr: SocketAddr, buffer: usize) -> Result<UdpSocket, NetError> {
    let err = |source| NetError::Bind { addr, source };
    let socket =
        Socket::new(Domain::for_address(addr), Type::DGRAM, Some(Protocol::UDP)).map_err(err)?;
    // Buffer sizes are a request; a capped value is not an error.
    let _ = socket.set_recv_buffer_size(buffer);
    let _ = socket.set_send_buffer_size(buffer);
    socket.set_nonblocking(true).map_err(err)?;
    socket.bind(&addr.into()).map_err(err)?;
    Ok(socket.into())
}

/// The result of one receive attempt.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Recv {
    /// Nothing waiting.
    Empty,
    /// A datagram was dropped (and counted).
    Dropped,
    /// An authenticated datagram of a known kind; its payload waits in the receive buffer for
    /// [`Link::decode`].
    Got {
        /// Where it came from.
        from: SocketAddr,
        /// Its header.
        header: Header,
        /// Its kind.
        kind: MessageKind,
    },
}

/// One end of a link.
pub struct Link {
    socket: UdpSocket,
    key: Key,
    tx: Box<Datagram>,
    rx: Box<[u8; MAX_DATAGRAM + 1]>,
    rx_payload: (usize, usize),
    next_seq: u64,
    window: SeqWindow,
    echo_ns: u64,
    echo_received_at_ns: u64,
    last_rtt_echo_ns: u64,
    last_rtt_ns: Option<u64>,
    last_send_ns: u64,
    impairer: Option<Impairer>,
    /// The counters.
    pub stats: LinkStats,
}

impl std::fmt::Debug for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link")
            .field("local", &self.socket.local_addr().ok())
            .field("next_seq", &self.next_seq)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

fn reason_of(e: OpenError) -> RejectReason {
    match e {
        OpenError::TooShort => RejectReason::TooShort,
        OpenError::Oversize => RejectReason::Oversize,
        OpenError::BadMagic => RejectReason::BadMagic,
        OpenError::Reserved => RejectReason::Reserved,
        OpenError::BadLength => RejectReason::BadLength,
        OpenError::BadTag => RejectReason::BadTag,
    }
}

impl Link {
    /// A link on `socket` with `key`, impairing what it sends with `impairment`.
    pub fn new(socket: UdpSocket, key: Key, impairment: Impairment) -> Self {
        Self {
            socket,
            key,
            tx: Box::new([0; MAX_DATAGRAM]),
            rx: Box::new([0; MAX_DATAGRAM + 1]),
            rx_payload: (0, 0),
            next_seq: 1,
            window: SeqWindow::new(),
            echo_ns: 0,
            echo_received_at_ns: 0,
            last_rtt_echo_ns: 0,
            last_rtt_ns: None,
            last_send_ns: 0,
            impairer: (!impairment.is_none()).then(|| Impairer::new(impairment)),
            stats: LinkStats::default(),
        }
    }

    /// The local address.
    pub fn local_addr(&self) -> Result<SocketAddr, NetError> {
        self.socket.local_addr().map_err(|source| NetError::Io {
            op: "local_addr",
            source,
        })
    }

    /// What the impairer did (zero without impairment).
    pub fn impair_stats(&self) -> ImpairStats {
        self.impairer
            .as_ref()
            .map(|i| *i.stats())
            .unwrap_or_default()
    }

    /// The newest round-trip time measured, ns.
    pub fn last_rtt_ns(&self) -> Option<u64> {
        self.last_rtt_ns
    }

    /// When something was last sent, ns.
    pub fn last_send_ns(&self) -> u64 {
        self.last_send_ns
    }

    /// Start a new session: sequence numbers from 1 and an empty receive window.
    pub fn reset_session(&mut self) {
        self.next_seq = 1;
        self.window = SeqWindow::new();
        self.echo_ns = 0;
        self.last_rtt_echo_ns = 0;
    }

    /// Whether a datagram of the current session has been admitted.
    pub fn session_started(&self) -> bool {
        self.window.highest() != 0
    }

    /// Clear the receive window only (the client after a Welcome, keeping its own sequence).
    pub fn reset_window(&mut self) {
        self.window = SeqWindow::new();
    }

    /// Seal and send `payload` as `kind` in `session` to `to` at `now_ns` (through the impairer).
    pub fn send<T: Serialize>(
        &mut self,
        now_ns: u64,
        to: SocketAddr,
        kind: MessageKind,
        session: u64,
        payload: &T,
    ) -> Result<(), NetError> {
        self.send_at_most(now_ns, to, kind, session, payload, MAX_DATAGRAM)
            .map(|_| ())
    }

    /// [`Self::send`] if the sealed datagram is at most `max_len` bytes; `Ok(false)` (nothing
    /// sent, no sequence number used) otherwise. Replies to unverified peers use it so that no
    /// reply is larger than what provoked it.
    pub fn send_at_most<T: Serialize>(
        &mut self,
        now_ns: u64,
        to: SocketAddr,
        kind: MessageKind,
        session: u64,
        payload: &T,
        max_len: usize,
    ) -> Result<bool, NetError> {
        let mut h = Header::new(kind, session, self.next_seq, now_ns);
        if self.echo_ns != 0 {
            h.echo_ns = self.echo_ns;
            h.echo_hold_ns =
                u32::try_from(now_ns.saturating_sub(self.echo_received_at_ns)).unwrap_or(u32::MAX);
        }
        let n = codec::seal(&self.key, &mut h, payload, &mut self.tx)?;
        if n > max_len {
            return Ok(false);
        }
        self.next_seq += 1;
        self.last_send_ns = now_ns;
        let Self {
            socket,
            tx,
            impairer,
            stats,
            ..
        } = self;
        let bytes = tx.get(..n).unwrap_or(&[]);
        let mut out = |b: &[u8]| match socket.send_to(b, to) {
            Ok(_) => stats.sent += 1,
            Err(_) => stats.send_errors += 1,
        };
        match impairer {
            Some(imp) => imp.submit(now_ns, bytes, &mut out),
            None => out(bytes),
        }
        Ok(true)
    }

    /// Length of the last datagram [`Link::recv`] handed out (header, payload and tag), bytes.
    pub fn last_datagram_len(&self) -> usize {
        self.rx_payload.1 + super::auth::TAG_LEN
    }

    /// Send whatever the impairer has due by `now_ns` to `to`.
    pub fn flush(&mut self, now_ns: u64, to: SocketAddr) {
        let Self {
            socket,
            impairer,
            stats,
            ..
        } = self;
        if let Some(imp) = impairer {
            imp.flush(now_ns, &mut |b: &[u8]| match socket.send_to(b, to) {
                Ok(_) => stats.sent += 1,
                Err(_) => stats.send_errors += 1,
            });
        }
    }

    /// Receive one datagram, if any: drop it (counted) if it is from someone other than `peer`
    /// (when given) or does not open under the key or has an unknown kind.
    pub fn recv(&mut self, peer: Option<SocketAddr>) -> Recv {
        let (n, from) = match self.socket.recv_from(&mut self.rx[..]) {
            Ok(x) => x,
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Recv::Empty,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => return Recv::Dropped,
            Err(_) => {
                // ICMP errors (connection refused) and the like: counted, nothing to act on.
                self.stats.recv_errors += 1;
                return Recv::Dropped;
            }
        };
        if peer.is_some_and(|p| p != from) {
            self.stats.reject(RejectReason::ForeignPeer);
            return Recv::Dropped;
        }
        let bytes = self.rx.get(..n).unwrap_or(&[]);
        let header = match codec::open(&self.key, bytes) {
            Ok((h, _)) => h,
            Err(e) => {
                self.stats.reject(reason_of(e));
                return Recv::Dropped;
            }
        };
        self.rx_payload = (HEADER_LEN, HEADER_LEN + usize::from(header.payload_len));
        let Some(kind) = header.message_kind() else {
            self.stats.reject(RejectReason::UnknownKind);
            return Recv::Dropped;
        };
        Recv::Got { from, header, kind }
    }

    /// Decode the payload of the last [`Link::recv`]; a payload that does not decode is counted
    /// as malformed.
    pub fn decode<T: DeserializeOwned>(&mut self) -> Option<T> {
        let (a, b) = self.rx_payload;
        let v = self.rx.get(a..b).and_then(codec::decode::<T>);
        if v.is_none() {
            self.stats.reject(RejectReason::Malformed);
        }
        v
    }

    /// Decode a value at the start of the payload of the last [`Link::recv`], ignoring what
    /// follows and counting nothing (the nonce of a Hello of another protocol version).
    pub fn decode_prefix<T: DeserializeOwned>(&self) -> Option<T> {
        let (a, b) = self.rx_payload;
        let p = self.rx.get(a..b)?;
        bincode::serde::decode_from_slice::<T, _>(p, codec::config())
            .ok()
            .map(|(v, _)| v)
    }

    /// Check a received header against `session` and the receive window: `true` if it is the
    /// newest datagram of the session (then it is counted as received and its timestamp is
    /// echoed from now on); otherwise it is counted by reason and must be dropped.
    pub fn admit(&mut self, now_ns: u64, header: &Header, session: u64) -> bool {
        self.admit_verdict(now_ns, header, session) == Some(Admission::Newest)
    }

    /// [`Self::admit`], telling a *late* datagram (authentic, in the window, not seen before,
    /// but after a newer one; counted `late`) apart from one to drop (`None`, counted by
    /// reason). The server acts on late Commands for a device whose own newest they are.
    pub fn admit_verdict(
        &mut self,
        now_ns: u64,
        header: &Header,
        session: u64,
    ) -> Option<Admission> {
        if session == 0 || header.session != session {
            self.stats.reject(RejectReason::WrongSession);
            return None;
        }
        match self.window.observe(header.seq) {
            SeqVerdict::Newer { gap } => {
                self.stats.lost += gap;
                self.stats.received += 1;
                self.note_echo(now_ns, header);
                Some(Admission::Newest)
            }
            SeqVerdict::Late => {
                self.stats.late += 1;
                self.stats.lost = self.stats.lost.saturating_sub(1);
                Some(Admission::Late)
            }
            SeqVerdict::Duplicate => {
                self.stats.duplicate += 1;
                None
            }
            SeqVerdict::Stale => {
                self.stats.reject(RejectReason::Stale);
                None
            }
        }
    }

    /// Count a datagram accepted outside a session's window (handshake), and echo it.
    pub fn admit_handshake(&mut self, now_ns: u64, header: &Header) {
        self.stats.received += 1;
        self.note_echo(now_ns, header);
    }

    fn note_echo(&mut self, now_ns: u64, header: &Header) {
        self.echo_ns = header.sent_ns;
        self.echo_received_at_ns = now_ns;
        // One RTT sample per echoed timestamp of ours.
        if header.echo_ns != 0
            && header.echo_ns != self.last_rtt_echo_ns
            && header.echo_ns <= now_ns
        {
            self.last_rtt_echo_ns = header.echo_ns;
            let rtt = (now_ns - header.echo_ns).saturating_sub(u64::from(header.echo_hold_ns));
            self.stats.rtt.record(rtt);
            self.last_rtt_ns = Some(rtt);
        }
    }
}
