//! Payloads: one type per [`MessageKind`], encoded with bincode 2 (serde, `config::standard()`:
//! variable-length little-endian integers, `f64` as 8 little-endian bytes, enums as a varint
//! variant index, `Option` as a 0/1 byte then the value, strings as varint length then UTF-8).
//!
//! [`MessageKind`]: super::MessageKind

use crate::error::ErrorKind;
use crate::types::{
    DeviceInfo, DeviceStatus, MasterCommand, MasterState, SlaveCommand, SlaveState,
};
use serde::{Deserialize, Serialize};

/// Which devices a session carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Roles {
    /// The master only.
    Master,
    /// The slave only.
    Slave,
    /// Master and slave.
    Both,
}

impl Roles {
    /// Whether the master is included.
    pub fn master(self) -> bool {
        matches!(self, Roles::Master | Roles::Both)
    }
    /// Whether the slave is included.
    pub fn slave(self) -> bool {
        matches!(self, Roles::Slave | Roles::Both)
    }
    /// The roles made of `master` and `slave`, if any.
    pub fn from_flags(master: bool, slave: bool) -> Option<Self> {
        match (master, slave) {
            (true, true) => Some(Roles::Both),
            (true, false) => Some(Roles::Master),
            (false, true) => Some(Roles::Slave),
            (false, false) => None,
        }
    }
}

impl std::str::FromStr for Roles {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "master" => Ok(Roles::Master),
            "slave" => Ok(Roles::Slave),
            "both" => Ok(Roles::Both),
            other => Err(format!(
                "unknown role `{other}`: expected master, slave or both"
            )),
        }
    }
}

/// Length of a handshake cookie, bytes.
pub const COOKIE_LEN: usize = 24;

/// An opaque handshake cookie: what a [`Challenge`] carries and the next [`Hello`] echoes. All
/// zero means "no cookie yet". The server alone interprets it (see `docs/protocol.md`).
pub type Cookie = [u8; COOKIE_LEN];

/// Client → server, session 0: open a session. Sent first without a cookie (all zero), answered
/// by a [`Challenge`]; sent again with the challenge's cookie, answered by a [`Welcome`] or a
/// [`Reject`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hello {
    /// Random per handshake attempt; echoed in the [`Challenge`]/[`Welcome`]/[`Reject`]. A nonce
    /// the server has already admitted (other than the current session's) is a replay.
    pub nonce: u64,
    /// The devices the client wants.
    pub roles: Roles,
    /// The client's watchdog, ns (informative: the server tells its own in the [`Welcome`]).
    pub watchdog_ns: u64,
    /// Free text naming the client (program and host), for logs.
    pub client_name: String,
    /// The cookie of the server's [`Challenge`] for this nonce, or all zero on the first Hello.
    /// Last, fixed size: a Hello is always longer than the Challenge that answers it.
    pub cookie: Cookie,
}

/// Server → client, session 0: the answer to a Hello without a valid cookie. Stateless: the
/// server keeps nothing; the cookie proves, when it comes back, that the client receives at its
/// source address, recently. Never longer than the Hello it answers (same nonce, fewer fields).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Challenge {
    /// The nonce of the Hello this answers.
    pub nonce: u64,
    /// To be echoed in the next Hello with this nonce.
    pub cookie: Cookie,
}

/// Server → client: the session is open.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Welcome {
    /// The nonce of the [`Hello`] this answers.
    pub nonce: u64,
    /// The session id (also in the header of this and every later datagram), never 0.
    pub session: u64,
    /// The devices granted.
    pub roles: Roles,
    /// The master's description, when granted.
    pub master: Option<DeviceInfo>,
    /// The slave's description, when granted.
    pub slave: Option<DeviceInfo>,
    /// The server's command watchdog, ns.
    pub watchdog_ns: u64,
    /// The period at which the server sends states, ns.
    pub state_period_ns: u64,
    /// Silence after which the server ends the session, ns.
    pub session_timeout_ns: u64,
}

/// Why the server refused a handshake.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RefuseReason {
    /// The client speaks another protocol version; the header carries the server's.
    VersionMismatch,
    /// A role the client asked for is not served here.
    RoleUnavailable,
}

/// Server → client, session 0: the handshake is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Reject {
    /// The nonce of the refused [`Hello`].
    pub nonce: u64,
    /// Why.
    pub reason: RefuseReason,
}

/// One device's part of a [`StateMsg`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DeviceReport<T> {
    /// The device's lifecycle status.
    pub status: DeviceStatus,
    /// The freshest state, or the kind of the error the device's `read` returned.
    pub state: Result<T, ErrorKind>,
    /// Whether the server's watchdog holds the device (slave in impedance hold, master force
    /// zero) until the client re-engages it with `enable`.
    pub held: bool,
    /// The kind of the error of the last command the device refused, if the last one failed.
    pub command_error: Option<ErrorKind>,
}

/// Server → client: the freshest states, every tick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StateMsg {
    /// The master's report, when the session carries the master.
    pub master: Option<DeviceReport<MasterState>>,
    /// The slave's report, when the session carries the slave.
    pub slave: Option<DeviceReport<SlaveState>>,
}

/// Client → server: commands, newest wins.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CommandMsg {
    /// Force for the master.
    pub master: Option<MasterCommand>,
    /// Command for the slave.
    pub slave: Option<SlaveCommand>,
}

/// A lifecycle step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum LifecycleOp {
    /// `Device::open`.
    Open,
    /// `Device::calibrate`.
    Calibrate,
    /// `Device::enable`; also re-engages a device held by the watchdog.
    Enable,
    /// `Device::disable`.
    Disable,
    /// `Device::close`.
    Close,
}

/// Which device a lifecycle request is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Target {
    /// The master.
    Master,
    /// The slave.
    Slave,
}

/// Client → server: perform a lifecycle step. Retransmitted with the same `id` until answered;
/// the server performs each `id` once and answers repeats from its memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LifecycleRequest {
    /// Request id, increasing per session.
    pub id: u64,
    /// The device.
    pub target: Target,
    /// The step.
    pub op: LifecycleOp,
}

/// Server → client: the outcome of a [`LifecycleRequest`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LifecycleReply {
    /// The request's id.
    pub id: u64,
    /// The device.
    pub target: Target,
    /// The step.
    pub op: LifecycleOp,
    /// `Ok` or the kind of the device's error.
    pub result: Result<(), ErrorKind>,
    /// The device's status after the step.
    pub status: DeviceStatus,
}

/// Why a session ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ByeReason {
    /// The client is done.
    ClientClosed,
    /// The server heard nothing valid from the client for the session timeout.
    SessionTimeout,
    /// The server is shutting down.
    ServerShutdown,
}

/// Either way: the session ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Bye {
    /// Why.
    pub reason: ByeReason,
}

/// Client → server: alive, nothing to command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Heartbeat;
