//! Sealing and opening datagrams: `header ‖ payload ‖ tag`.
//!
//! [`seal`] encodes the payload straight into a caller-owned buffer (no allocation for payloads
//! without strings), writes the header and appends the tag. [`open`] checks lengths, magic and
//! the tag and hands back the header and the still-encoded payload; [`decode`] turns the payload
//! into a message and refuses trailing bytes. Nothing here panics on any input.

use super::auth::{self, TAG_LEN};
use super::header::{Header, HeaderError, HEADER_LEN};
use super::key::Key;
use serde::de::DeserializeOwned;
use serde::Serialize;

/// Largest datagram sent or accepted, bytes (fits a 1280-byte IPv6 minimum MTU with headroom).
pub const MAX_DATAGRAM: usize = 1200;
/// Largest payload, bytes.
pub const MAX_PAYLOAD: usize = MAX_DATAGRAM - HEADER_LEN - TAG_LEN;
/// Smallest valid datagram (empty payload), bytes.
pub const MIN_DATAGRAM: usize = HEADER_LEN + TAG_LEN;

/// A datagram buffer.
pub type Datagram = [u8; MAX_DATAGRAM];

/// Why a datagram was not accepted by [`open`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OpenError {
    /// Shorter than header + tag.
    TooShort,
    /// Longer than [`MAX_DATAGRAM`].
    Oversize,
    /// Not our magic.
    BadMagic,
    /// Reserved header bytes not zero.
    Reserved,
    /// `payload_len` disagrees with the datagram's length.
    BadLength,
    /// The tag does not verify: wrong key or altered bytes.
    BadTag,
}

/// Why a payload could not be encoded.
#[derive(Debug, thiserror::Error)]
#[error("encoding a payload: {0}")]
pub struct EncodeError(#[from] bincode::error::EncodeError);

/// The bincode configuration of the wire: `standard()` with a size limit.
pub fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_DATAGRAM>()
}

/// Encode `payload` after `header`, authenticate, and return the datagram length. The header's
/// `payload_len` is set here.
pub fn seal<T: Serialize>(
    key: &Key,
    header: &mut Header,
    payload: &T,
    out: &mut Datagram,
) -> Result<usize, EncodeError> {
    let n = bincode::serde::encode_into_slice(
        payload,
        &mut out[HEADER_LEN..HEADER_LEN + MAX_PAYLOAD],
        config(),
    )?;
    // n <= MAX_PAYLOAD < u16::MAX.
    header.payload_len = u16::try_from(n).unwrap_or(u16::MAX);
    let mut h = [0u8; HEADER_LEN];
    header.write(&mut h);
    out[..HEADER_LEN].copy_from_slice(&h);
    let end = HEADER_LEN + n;
    let t = auth::tag(key, &out[..end]);
    out[end..end + TAG_LEN].copy_from_slice(&t);
    Ok(end + TAG_LEN)
}

/// Check a received datagram and return its header and (still encoded) payload.
pub fn open<'a>(key: &Key, datagram: &'a [u8]) -> Result<(Header, &'a [u8]), OpenError> {
    if datagram.len() < MIN_DATAGRAM {
        return Err(OpenError::TooShort);
    }
    if datagram.len() > MAX_DATAGRAM {
        return Err(OpenError::Oversize);
    }
    let header = Header::read(datagram).map_err(|e| match e {
        HeaderError::TooShort => OpenError::TooShort,
        HeaderError::BadMagic => OpenError::BadMagic,
        HeaderError::Reserved => OpenError::Reserved,
    })?;
    let end = HEADER_LEN + usize::from(header.payload_len);
    if end + TAG_LEN != datagram.len() {
        return Err(OpenError::BadLength);
    }
    let (authenticated, tag) = datagram.split_at(end);
    if !auth::verify(key, authenticated, tag) {
        return Err(OpenError::BadTag);
    }
    Ok((header, &authenticated[HEADER_LEN..]))
}

/// Decode a payload; trailing bytes make it malformed.
pub fn decode<T: DeserializeOwned>(payload: &[u8]) -> Option<T> {
    match bincode::serde::decode_from_slice::<T, _>(payload, config()) {
        Ok((v, used)) if used == payload.len() => Some(v),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::header::MessageKind;
    use crate::net::message::{CommandMsg, StateMsg};
    use crate::types::{MasterCommand, Vec3};

    #[test]
    fn sealed_datagram_opens_and_decodes_to_the_same_message() {
        let key = Key::from_bytes([9; 32]);
        let msg = CommandMsg {
            master: Some(MasterCommand {
                force_n: Vec3::new(0.1, -0.2, 0.3),
            }),
            slave: None,
        };
        let mut buf = [0u8; MAX_DATAGRAM];
        let mut h = Header::new(MessageKind::Command, 42, 7, 1000);
        let n = seal(&key, &mut h, &msg, &mut buf).unwrap();
        let (h2, p) = open(&key, &buf[..n]).unwrap();
        assert_eq!(h2, h);
        assert_eq!(decode::<CommandMsg>(p), Some(msg));
        // Wrong type or trailing garbage is malformed, not a panic.
        assert_eq!(decode::<StateMsg>(&[0xff; 3]), None);
    }

    #[test]
    fn payload_layout_is_the_one_docs_protocol_md_describes() {
        // Vec3: three little-endian f64, no length prefix.
        let mut buf = [0u8; 64];
        let n = bincode::serde::encode_into_slice(Vec3::new(1.0, 2.0, 3.0), &mut buf, config())
            .unwrap();
        let mut want = Vec::new();
        for x in [1.0f64, 2.0, 3.0] {
            want.extend_from_slice(&x.to_le_bytes());
        }
        assert_eq!(&buf[..n], &want[..]);
        // Option + enum variant index + varint: Some(SlaveCommand::Idle) in a CommandMsg.
        let m = CommandMsg {
            master: None,
            slave: Some(crate::types::SlaveCommand::Idle),
        };
        let n = bincode::serde::encode_into_slice(m, &mut buf, config()).unwrap();
        assert_eq!(&buf[..n], &[0, 1, 0]);
        // u64 varint: < 251 one byte, else 251 + u16, 252 + u32, 253 + u64.
        let n = bincode::serde::encode_into_slice(300u64, &mut buf, config()).unwrap();
        assert_eq!(&buf[..n], &[251, 0x2c, 0x01]);
    }

    #[test]
    fn any_flipped_bit_or_cut_fails_to_open() {
        let key = Key::from_bytes([9; 32]);
        let mut buf = [0u8; MAX_DATAGRAM];
        let mut h = Header::new(MessageKind::Heartbeat, 1, 1, 1);
        let n = seal(&key, &mut h, &crate::net::message::Heartbeat, &mut buf).unwrap();
        for i in 0..n * 8 {
            let mut b = buf;
            b[i / 8] ^= 1 << (i % 8);
            assert!(open(&key, &b[..n]).is_err(), "bit {i}");
        }
        for len in 0..n {
            assert!(open(&key, &buf[..len]).is_err());
        }
    }
}
