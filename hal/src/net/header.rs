//! The fixed 48-byte datagram header (little-endian), see `docs/protocol.md`.
//!
//! ```text
//! offset size field
//!      0    4 magic          b"RPRS"
//!      4    1 version        PROTOCOL_VERSION
//!      5    1 kind           MessageKind as u8
//!      6    2 payload_len    u16, bytes of bincode payload after the header
//!      8    8 session        u64, 0 before the handshake
//!     16    8 seq            u64, per sender and session, starts at 1, +1 per datagram
//!     24    8 sent_ns        u64, sender clock when sealed
//!     32    8 echo_ns        u64, `sent_ns` of the newest datagram received from the peer (0: none)
//!     40    4 echo_hold_ns   u32, how long the sender held that echo before this datagram (saturating)
//!     44    4 reserved       must be 0
//! ```

/// The four bytes every datagram starts with.
pub const MAGIC: [u8; 4] = *b"RPRS";
/// The protocol version this build speaks.
pub const PROTOCOL_VERSION: u8 = 2;
/// Size of the fixed header, bytes.
pub const HEADER_LEN: usize = 48;

/// What a datagram carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum MessageKind {
    /// Client → server: open a session.
    Hello = 1,
    /// Server → client: session opened.
    Welcome = 2,
    /// Server → client: handshake refused.
    Reject = 3,
    /// Server → client: device states, every server tick.
    State = 4,
    /// Client → server: device commands, every client tick.
    Command = 5,
    /// Client → server: a lifecycle operation (open, calibrate, enable, disable, close).
    LifecycleRequest = 6,
    /// Server → client: the result of a lifecycle operation.
    LifecycleReply = 7,
    /// Either way: the session ends.
    Bye = 8,
    /// Client → server: keeps the session alive when no command is sent.
    Heartbeat = 9,
    /// Server → client: a cookie to echo in the Hello (the stateless handshake round trip).
    Challenge = 10,
}

impl MessageKind {
    /// Every kind, in wire order.
    pub const ALL: [MessageKind; 10] = [
        MessageKind::Hello,
        MessageKind::Welcome,
        MessageKind::Reject,
        MessageKind::State,
        MessageKind::Command,
        MessageKind::LifecycleRequest,
        MessageKind::LifecycleReply,
        MessageKind::Bye,
        MessageKind::Heartbeat,
        MessageKind::Challenge,
    ];

    /// The kind with wire value `v`, if any.
    pub fn from_u8(v: u8) -> Option<Self> {
        Self::ALL.iter().copied().find(|k| *k as u8 == v)
    }
}

/// A decoded header. `kind` is kept as the raw byte so a header with an unknown kind can still
/// be authenticated and counted; [`Header::message_kind`] interprets it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// Protocol version of the sender.
    pub version: u8,
    /// Raw message kind.
    pub kind: u8,
    /// Payload length, bytes.
    pub payload_len: u16,
    /// Session id (0 before the handshake).
    pub session: u64,
    /// Sequence number of this datagram.
    pub seq: u64,
    /// Sender clock when sealed, ns.
    pub sent_ns: u64,
    /// Echo of the newest peer `sent_ns` (0: none yet).
    pub echo_ns: u64,
    /// How long the sender held the echoed timestamp, ns.
    pub echo_hold_ns: u32,
}

/// Why a byte string is not a header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeaderError {
    /// Fewer than [`HEADER_LEN`] bytes.
    TooShort,
    /// The magic is wrong: not ours.
    BadMagic,
    /// The reserved field is not zero.
    Reserved,
}

impl Header {
    /// A header of `kind` for the current protocol version.
    pub fn new(kind: MessageKind, session: u64, seq: u64, sent_ns: u64) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            kind: kind as u8,
            payload_len: 0,
            session,
            seq,
            sent_ns,
            echo_ns: 0,
            echo_hold_ns: 0,
        }
    }

    /// The message kind, if known.
    pub fn message_kind(&self) -> Option<MessageKind> {
        MessageKind::from_u8(self.kind)
    }

    /// Write the header into the first [`HEADER_LEN`] bytes of `out`.
    pub fn write(&self, out: &mut [u8; HEADER_LEN]) {
        out[0..4].copy_from_slice(&MAGIC);
        out[4] = self.version;
        out[5] = self.kind;
        out[6..8].copy_from_slice(&self.payload_len.to_le_bytes());
        out[8..16].copy_from_slice(&self.session.to_le_bytes());
        out[16..24].copy_from_slice(&self.seq.to_le_bytes());
        out[24..32].copy_from_slice(&self.sent_ns.to_le_bytes());
        out[32..40].copy_from_slice(&self.echo_ns.to_le_bytes());
        out[40..44].copy_from_slice(&self.echo_hold_ns.to_le_bytes());
        out[44..48].copy_from_slice(&[0; 4]);
    }

    /// Parse the header at the start of `bytes`.
    pub fn read(bytes: &[u8]) -> Result<Self, HeaderError> {
        let h: &[u8; HEADER_LEN] = bytes
            .get(..HEADER_LEN)
            .and_then(|b| b.try_into().ok())
            .ok_or(HeaderError::TooShort)?;
        if h[0..4] != MAGIC {
            return Err(HeaderError::BadMagic);
        }
        if h[44..48] != [0; 4] {
            return Err(HeaderError::Reserved);
        }
        Ok(Self {
            version: h[4],
            kind: h[5],
            payload_len: u16::from_le_bytes([h[6], h[7]]),
            session: le_u64(h, 8),
            seq: le_u64(h, 16),
            sent_ns: le_u64(h, 24),
            echo_ns: le_u64(h, 32),
            echo_hold_ns: u32::from_le_bytes([h[40], h[41], h[42], h[43]]),
        })
    }
}

fn le_u64(h: &[u8; HEADER_LEN], at: usize) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&h[at..at + 8]);
    u64::from_le_bytes(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_round_trips_and_is_little_endian() {
        let mut h = Header::new(MessageKind::State, 0x0102_0304_0506_0708, 9, 10);
        h.payload_len = 0x1234;
        h.echo_ns = 11;
        h.echo_hold_ns = 12;
        let mut b = [0u8; HEADER_LEN];
        h.write(&mut b);
        assert_eq!(&b[0..4], b"RPRS");
        assert_eq!(b[5], 4);
        assert_eq!(&b[6..8], &[0x34, 0x12]);
        assert_eq!(b[8], 0x08);
        assert_eq!(Header::read(&b), Ok(h));
    }

    #[test]
    fn short_or_foreign_bytes_are_not_a_header() {
        assert_eq!(Header::read(&[0u8; 10]), Err(HeaderError::TooShort));
        assert_eq!(Header::read(&[0u8; HEADER_LEN]), Err(HeaderError::BadMagic));
        let mut b = [0u8; HEADER_LEN];
        Header::new(MessageKind::Bye, 1, 1, 1).write(&mut b);
        b[47] = 1;
        assert_eq!(Header::read(&b), Err(HeaderError::Reserved));
    }

    #[test]
    fn every_kind_maps_back_from_its_byte() {
        for k in MessageKind::ALL {
            assert_eq!(MessageKind::from_u8(k as u8), Some(k));
        }
        assert_eq!(MessageKind::from_u8(0), None);
        assert_eq!(MessageKind::from_u8(200), None);
    }
}
