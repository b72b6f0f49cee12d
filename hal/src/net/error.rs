//! The network backend's error type. Every variant that the 1 kHz path can return is free of
//! allocation.

use super::codec::EncodeError;
use super::key::KeyError;
use super::message::{ByeReason, LifecycleOp, RefuseReason, Target};
use crate::error::{DeviceError, Error, ErrorKind};
use std::net::SocketAddr;

/// What went wrong on the network backend.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NetError {
    /// The socket could not be made or bound.
    #[error("binding a UDP socket to {addr}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The cause.
        source: std::io::Error,
    },
    /// A socket operation failed.
    #[error("socket {op}")]
    Io {
        /// The operation.
        op: &'static str,
        /// The cause.
        source: std::io::Error,
    },
    /// The key file is unusable.
    #[error(transparent)]
    Key(#[from] KeyError),
    /// A payload could not be encoded (a device description too large for a datagram).
    #[error(transparent)]
    Encode(#[from] EncodeError),
    /// No answer to the handshake.
    #[error("no answer from the device server at {server} within {waited_ms} ms: is `reprise serve` running there, with the same key file?")]
    ConnectTimeout {
        /// The server.
        server: SocketAddr,
        /// How long we waited, ms.
        waited_ms: u64,
    },
    /// The server refused the handshake.
    #[error("the device server refused the session: {0:?}")]
    Rejected(RefuseReason),
    /// The server speaks another protocol version.
    #[error("the device server speaks protocol version {server}, this build speaks {ours}")]
    VersionMismatch {
        /// Server's version.
        server: u8,
        /// Ours.
        ours: u8,
    },
    /// No answer to a lifecycle request.
    #[error(
        "no answer from the device server to {op:?} on the {target:?} within the request timeout"
    )]
    RequestTimeout {
        /// The step.
        op: LifecycleOp,
        /// The device.
        target: Target,
    },
    /// No state from the server for longer than the watchdog time (latched: re-engage with
    /// `enable`, or reconnect).
    #[error("link lost: no state from the device server for more than the watchdog time; re-engage with enable() or reconnect")]
    LinkLost,
    /// The server holds the device after its own watchdog tripped (latched until `enable`).
    #[error(
        "the device server holds the device after its watchdog tripped; re-engage with enable()"
    )]
    Held,
    /// The session is over.
    #[error("the session ended: {0:?}; reconnect")]
    SessionEnded(ByeReason),
    /// The session does not carry this device.
    #[error("the session does not carry the {0:?}")]
    RoleNotServed(Target),
    /// No state has been received yet.
    #[error("no state received from the device server yet")]
    NoState,
    /// The remote device returned an error of this kind.
    #[error("the remote device failed {op}: {kind}")]
    Remote {
        /// What was asked.
        op: &'static str,
        /// The remote error's kind.
        kind: ErrorKind,
    },
    /// The command was refused locally against the device description (nothing was sent).
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// The server thread could not be started or stopped.
    #[error("device server thread: {0}")]
    Thread(&'static str),
}

impl Error for NetError {
    fn kind(&self) -> ErrorKind {
        match self {
            NetError::Bind { .. }
            | NetError::Key(_)
            | NetError::Rejected(_)
            | NetError::VersionMismatch { .. } => ErrorKind::Unavailable,
            NetError::RoleNotServed(_) => ErrorKind::Unavailable,
            NetError::Io { .. }
            | NetError::ConnectTimeout { .. }
            | NetError::RequestTimeout { .. }
            | NetError::LinkLost
            | NetError::Held
            | NetError::SessionEnded(_)
            | NetError::NoState => ErrorKind::CommunicationLost,
            NetError::Remote { kind, .. } => *kind,
            NetError::Device(e) => e.kind,
            NetError::Encode(_) | NetError::Thread(_) => ErrorKind::Other,
        }
    }
}
