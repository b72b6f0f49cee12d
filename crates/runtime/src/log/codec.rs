//! The byte layout of the log (documented in `docs/log-format.md`): the file preamble, the record
//! envelope (length, CRC-32, payload) and the frame payload. All integers and floats are
//! little-endian; floats are IEEE-754 binary64 bit patterns, so a frame round-trips exactly.

use super::frame::Frame;
use crate::tick::{Cause, Event, Events, Mode, TripReason};
use reprise_hal::{
    Buttons, DeviceRole, ErrorKind, ImpedanceCommand, MasterCommand, MasterState, SlaveCommand,
    SlaveState, Stamp, Vec3,
};

/// The first 8 bytes of every log file.
pub const MAGIC: [u8; 8] = *b"RPRSLOG\n";
/// The format version this code writes and reads.
pub const FORMAT_VERSION: u16 = 1;
/// Header encoding: JSON (UTF-8).
pub const HEADER_ENCODING_JSON: u16 = 1;
/// Bytes before the header JSON: magic, version, encoding, length, CRC.
pub const PREAMBLE_LEN: usize = 20;
/// Bytes of a record envelope before its payload: length and CRC.
pub const ENVELOPE_LEN: usize = 8;
/// Largest payload a reader accepts; anything longer is corruption.
pub const MAX_PAYLOAD_LEN: u32 = 16 << 20;

/// Record kind byte (first payload byte): one tick.
pub const KIND_FRAME: u8 = 1;
/// Record kind byte: the end-of-run trailer (JSON).
pub const KIND_TRAILER: u8 = 2;

/// Bytes of a frame payload without its events.
pub const FRAME_FIXED_LEN: usize = 484;
/// Bytes per encoded event.
pub const EVENT_LEN: usize = 8;
/// Largest frame payload.
pub const FRAME_MAX_LEN: usize = FRAME_FIXED_LEN + EVENT_LEN * Events::CAPACITY;

/// What can be wrong with a payload whose checksum was right.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The payload ended early.
    #[error("frame payload too short")]
    Short,
    /// A code (mode, event, cause...) this version does not know.
    #[error("unknown {what} code {code}")]
    UnknownCode {
        /// Which field.
        what: &'static str,
        /// The value found.
        code: u8,
    },
    /// The payload length disagrees with its event count.
    #[error("frame payload length {0} does not match its event count")]
    Length(usize),
}

/// Writes into a fixed buffer; never allocates. Writes past the end are ignored and flagged.
struct Enc<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl Enc<'_> {
    fn bytes(&mut self, b: &[u8]) {
        if let Some(dst) = self.buf.get_mut(self.pos..self.pos + b.len()) {
            dst.copy_from_slice(b);
        }
        self.pos += b.len();
    }
    fn u8(&mut self, v: u8) {
        self.bytes(&[v]);
    }
    fn u32(&mut self, v: u32) {
        self.bytes(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.bytes(&v.to_le_bytes());
    }
    fn vec3(&mut self, v: &Vec3) {
        for x in v.iter() {
            self.f64(*x);
        }
    }
    fn arr3(&mut self, v: &[f64; 3]) {
        for x in v {
            self.f64(*x);
        }
    }
}

struct Dec<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl Dec<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N], DecodeError> {
        let s = self
            .buf
            .get(self.pos..self.pos + N)
            .ok_or(DecodeError::Short)?;
        self.pos += N;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }
    fn u8(&mut self) -> Result<u8, DecodeError> {
        Ok(self.take::<1>()?[0])
    }
    fn u32(&mut self) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.take()?))
    }
    fn u64(&mut self) -> Result<u64, DecodeError> {
        Ok(u64::from_le_bytes(self.take()?))
    }
    fn f64(&mut self) -> Result<f64, DecodeError> {
        Ok(f64::from_le_bytes(self.take()?))
    }
    fn vec3(&mut self) -> Result<Vec3, DecodeError> {
        Ok(Vec3::new(self.f64()?, self.f64()?, self.f64()?))
    }
    fn arr3(&mut self) -> Result<[f64; 3], DecodeError> {
        Ok([self.f64()?, self.f64()?, self.f64()?])
    }
}

/// Mode code (declaration order of [`Mode`]).
pub fn mode_code(m: Mode) -> u8 {
    match m {
        Mode::Disabled => 0,
        Mode::TeleopAligning => 1,
        Mode::TeleopEngaged => 2,
        Mode::TeleopClutched => 3,
        Mode::AutoStarting => 4,
        Mode::AutoRunning => 5,
        Mode::AutoFinishing => 6,
        Mode::Replay => 7,
        Mode::Hold => 8,
    }
}

fn mode_of(c: u8) -> Result<Mode, DecodeError> {
    Ok(match c {
        0 => Mode::Disabled,
        1 => Mode::TeleopAligning,
        2 => Mode::TeleopEngaged,
        3 => Mode::TeleopClutched,
        4 => Mode::AutoStarting,
        5 => Mode::AutoRunning,
        6 => Mode::AutoFinishing,
        7 => Mode::Replay,
        8 => Mode::Hold,
        code => return Err(DecodeError::UnknownCode { what: "mode", code }),
    })
}

fn trip_code(r: TripReason) -> u8 {
    r.code()
}

fn trip_of(c: u8) -> Result<TripReason, DecodeError> {
    TripReason::from_code(c).ok_or(DecodeError::UnknownCode {
        what: "trip reason",
        code: c,
    })
}

/// (cause code, trip reason code or 0).
fn cause_code(c: Cause) -> (u8, u8) {
    match c {
        Cause::Startup => (0, 0),
        Cause::Button => (1, 0),
        Cause::Command => (2, 0),
        Cause::Takeover => (3, 0),
        Cause::Aligned => (4, 0),
        Cause::Finished => (5, 0),
        Cause::Trip(r) => (6, trip_code(r)),
    }
}

fn cause_of(c: u8, r: u8) -> Result<Cause, DecodeError> {
    Ok(match c {
        0 => Cause::Startup,
        1 => Cause::Button,
        2 => Cause::Command,
        3 => Cause::Takeover,
        4 => Cause::Aligned,
        5 => Cause::Finished,
        6 => Cause::Trip(trip_of(r)?),
        code => {
            return Err(DecodeError::UnknownCode {
                what: "cause",
                code,
            })
        }
    })
}

/// Error-kind code; kinds added to the HAL after this version are written as `other` (9).
fn kind_code(k: ErrorKind) -> u8 {
    match k {
        ErrorKind::CommunicationLost => 0,
        ErrorKind::DeviceFault => 1,
        ErrorKind::NotCalibrated => 2,
        ErrorKind::NotEnabled => 3,
        ErrorKind::LimitExceeded => 4,
        ErrorKind::InvalidCommand => 5,
        ErrorKind::InvalidState => 6,
        ErrorKind::Unavailable => 7,
        ErrorKind::Timing => 8,
        _ => 9,
    }
}

fn kind_of(c: u8) -> Result<ErrorKind, DecodeError> {
    Ok(match c {
        0 => ErrorKind::CommunicationLost,
        1 => ErrorKind::DeviceFault,
        2 => ErrorKind::NotCalibrated,
        3 => ErrorKind::NotEnabled,
        4 => ErrorKind::LimitExceeded,
        5 => ErrorKind::InvalidCommand,
        6 => ErrorKind::InvalidState,
        7 => ErrorKind::Unavailable,
        8 => ErrorKind::Timing,
        9 => ErrorKind::Other,
        code => {
            return Err(DecodeError::UnknownCode {
                what: "error kind",
                code,
            })
        }
    })
}

/// The 8 bytes of one event: tag, then up to 4 argument bytes, zero-padded.
pub fn encode_event(e: &Event) -> [u8; EVENT_LEN] {
    let mut b = [0u8; EVENT_LEN];
    match *e {
        Event::ModeChanged { from, to, cause } => {
            let (c, r) = cause_code(cause);
            b[..5].copy_from_slice(&[1, mode_code(from), mode_code(to), c, r]);
        }
        Event::TakeStarted => b[0] = 2,
        Event::TakeStopped => b[0] = 3,
        Event::Clamped { limit } => b[..2].copy_from_slice(&[4, limit]),
        Event::Tripped(r) => b[..2].copy_from_slice(&[5, trip_code(r)]),
        Event::DeviceError { role, kind } => {
            let role = match role {
                DeviceRole::Master => 0,
                DeviceRole::Slave => 1,
            };
            b[..3].copy_from_slice(&[6, role, kind_code(kind)]);
        }
        Event::SkillSwapped { version, method } => {
            b[0] = 7;
            b[1..5].copy_from_slice(&version.to_le_bytes());
            b[5] = method.code();
        }
        Event::Adapted {
            verdict,
            version,
            method,
        } => {
            b[0] = 8;
            b[1] = verdict.code();
            b[2..6].copy_from_slice(&version.to_le_bytes());
            b[6] = method.code();
        }
    }
    b
}

/// The event of 8 encoded bytes.
pub fn decode_event(b: [u8; EVENT_LEN]) -> Result<Event, DecodeError> {
    Ok(match b[0] {
        1 => Event::ModeChanged {
            from: mode_of(b[1])?,
            to: mode_of(b[2])?,
            cause: cause_of(b[3], b[4])?,
        },
        2 => Event::TakeStarted,
        3 => Event::TakeStopped,
        4 => Event::Clamped { limit: b[1] },
        5 => Event::Tripped(trip_of(b[1])?),
        6 => Event::DeviceError {
            role: match b[1] {
                0 => DeviceRole::Master,
                1 => DeviceRole::Slave,
                code => {
                    return Err(DecodeError::UnknownCode {
                        what: "device role",
                        code,
                    })
                }
            },
            kind: kind_of(b[2])?,
        },
        7 => Event::SkillSwapped {
            version: u32::from_le_bytes([b[1], b[2], b[3], b[4]]),
            // Older logs leave this byte 0: unrecorded.
            method: crate::tick::SkillMethod::of_code(b[5]).ok_or(DecodeError::UnknownCode {
                what: "skill method",
                code: b[5],
            })?,
        },
        8 => Event::Adapted {
            verdict: crate::tick::AdaptVerdict::of_code(b[1]).ok_or(DecodeError::UnknownCode {
                what: "adaptation verdict",
                code: b[1],
            })?,
            version: u32::from_le_bytes([b[2], b[3], b[4], b[5]]),
            method: crate::tick::SkillMethod::of_code(b[6]).ok_or(DecodeError::UnknownCode {
                what: "skill method",
                code: b[6],
            })?,
        },
        code => {
            return Err(DecodeError::UnknownCode {
                what: "event",
                code,
            })
        }
    })
}

const FLAG_MASTER_FRESH: u8 = 1;
const FLAG_SLAVE_FRESH: u8 = 2;
const FLAG_MASTER_CMD_OK: u8 = 4;
const FLAG_SLAVE_CMD_OK: u8 = 8;
const FLAG_IN_TAKE: u8 = 16;

/// Encode `f` as a frame payload into `out`; returns the payload length. Never allocates.
pub fn encode_frame(f: &Frame, out: &mut [u8; FRAME_MAX_LEN]) -> usize {
    let mut e = Enc { buf: out, pos: 0 };
    let mut flags = 0u8;
    for (on, bit) in [
        (f.master_fresh, FLAG_MASTER_FRESH),
        (f.slave_fresh, FLAG_SLAVE_FRESH),
        (f.master_cmd_ok, FLAG_MASTER_CMD_OK),
        (f.slave_cmd_ok, FLAG_SLAVE_CMD_OK),
        (f.in_take, FLAG_IN_TAKE),
    ] {
        if on {
            flags |= bit;
        }
    }
    e.u8(KIND_FRAME);
    e.u8(flags);
    e.u8(mode_code(f.mode));
    e.u8(f.events.len().min(Events::CAPACITY) as u8);
    e.u32(f.events_dropped);
    e.u64(f.tick);
    e.u64(f.time_ns);
    let m = &f.master;
    e.u64(m.stamp.seq);
    e.u64(m.stamp.device_time_ns);
    e.vec3(&m.position_m);
    e.vec3(&m.velocity_mps);
    let q = m.orientation.quaternion();
    e.f64(q.w);
    e.f64(q.i);
    e.f64(q.j);
    e.f64(q.k);
    e.vec3(&m.force_n);
    e.u8(m.buttons.0);
    e.u8(u8::from(m.in_inkwell));
    let s = &f.slave;
    e.u64(s.stamp.seq);
    e.u64(s.stamp.device_time_ns);
    e.vec3(&s.position_m);
    e.vec3(&s.velocity_mps);
    e.arr3(&s.joint_rad);
    e.arr3(&s.joint_velocity_radps);
    e.vec3(&s.contact_force_n);
    e.vec3(&s.applied_force_n);
    e.u8(u8::from(s.saturated));
    e.vec3(&f.master_cmd.force_n);
    match &f.slave_cmd {
        SlaveCommand::Idle => {
            e.u8(0);
            for _ in 0..15 {
                e.f64(0.0);
            }
        }
        SlaveCommand::Impedance(c) => {
            e.u8(1);
            e.vec3(&c.position_m);
            e.vec3(&c.velocity_mps);
            e.vec3(&c.stiffness_n_per_m);
            e.vec3(&c.damping_ns_per_m);
            e.vec3(&c.feedforward_n);
        }
    }
    for a in &f.aux {
        e.f64(*a);
    }
    debug_assert_eq!(e.pos, FRAME_FIXED_LEN);
    for ev in f.events.iter().take(Events::CAPACITY) {
        e.bytes(&encode_event(ev));
    }
    e.pos.min(FRAME_MAX_LEN)
}

/// Decode a frame payload (starting with its kind byte).
pub fn decode_frame(p: &[u8]) -> Result<Frame, DecodeError> {
    let mut d = Dec { buf: p, pos: 0 };
    let kind = d.u8()?;
    if kind != KIND_FRAME {
        return Err(DecodeError::UnknownCode {
            what: "record kind",
            code: kind,
        });
    }
    let flags = d.u8()?;
    let mode = mode_of(d.u8()?)?;
    let n_events = usize::from(d.u8()?);
    if n_events > Events::CAPACITY || p.len() != FRAME_FIXED_LEN + EVENT_LEN * n_events {
        return Err(DecodeError::Length(p.len()));
    }
    let events_dropped = d.u32()?;
    let tick = d.u64()?;
    let time_ns = d.u64()?;
    let master = MasterState {
        stamp: Stamp {
            seq: d.u64()?,
            device_time_ns: d.u64()?,
        },
        position_m: d.vec3()?,
        velocity_mps: d.vec3()?,
        orientation: {
            let (w, i, j, k) = (d.f64()?, d.f64()?, d.f64()?, d.f64()?);
            nalgebra::UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(w, i, j, k))
        },
        force_n: d.vec3()?,
        buttons: Buttons(d.u8()?),
        in_inkwell: d.u8()? != 0,
    };
    let slave = SlaveState {
        stamp: Stamp {
            seq: d.u64()?,
            device_time_ns: d.u64()?,
        },
        position_m: d.vec3()?,
        velocity_mps: d.vec3()?,
        joint_rad: d.arr3()?,
        joint_velocity_radps: d.arr3()?,
        contact_force_n: d.vec3()?,
        applied_force_n: d.vec3()?,
        saturated: d.u8()? != 0,
    };
    let master_cmd = MasterCommand { force_n: d.vec3()? };
    let cmd_kind = d.u8()?;
    let c = ImpedanceCommand {
        position_m: d.vec3()?,
        velocity_mps: d.vec3()?,
        stiffness_n_per_m: d.vec3()?,
        damping_ns_per_m: d.vec3()?,
        feedforward_n: d.vec3()?,
    };
    let slave_cmd = match cmd_kind {
        0 => SlaveCommand::Idle,
        1 => SlaveCommand::Impedance(c),
        code => {
            return Err(DecodeError::UnknownCode {
                what: "slave command",
                code,
            })
        }
    };
    let aux = [d.f64()?, d.f64()?, d.f64()?, d.f64()?];
    let mut events = Events::default();
    for _ in 0..n_events {
        events.push(decode_event(d.take::<EVENT_LEN>()?)?);
    }
    Ok(Frame {
        tick,
        time_ns,
        master,
        slave,
        master_fresh: flags & FLAG_MASTER_FRESH != 0,
        slave_fresh: flags & FLAG_SLAVE_FRESH != 0,
        master_cmd,
        slave_cmd,
        master_cmd_ok: flags & FLAG_MASTER_CMD_OK != 0,
        slave_cmd_ok: flags & FLAG_SLAVE_CMD_OK != 0,
        in_take: flags & FLAG_IN_TAKE != 0,
        mode,
        events,
        events_dropped,
        aux,
    })
}

/// The record envelope for `payload`: its length and CRC-32 (IEEE), little-endian.
pub fn envelope(payload: &[u8]) -> [u8; ENVELOPE_LEN] {
    let mut b = [0u8; ENVELOPE_LEN];
    let len = u32::try_from(payload.len()).unwrap_or(u32::MAX);
    b[..4].copy_from_slice(&len.to_le_bytes());
    b[4..].copy_from_slice(&crc32fast::hash(payload).to_le_bytes());
    b
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn sample_frame() -> Frame {
        let mut f = Frame {
            tick: 42,
            time_ns: 42_000_000,
            master_fresh: true,
            slave_fresh: false,
            master_cmd_ok: true,
            slave_cmd_ok: true,
            in_take: true,
            mode: Mode::TeleopEngaged,
            events_dropped: 3,
            aux: [0.25, -1.0, f64::NAN, 7.0],
            ..Frame::default()
        };
        f.master.position_m = Vec3::new(0.01, -0.02, 0.03);
        f.master.orientation = nalgebra::UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        f.master.buttons = Buttons(3);
        f.slave.joint_rad = [0.1, 0.2, 0.3];
        f.slave.saturated = true;
        f.slave.stamp = Stamp {
            seq: 9,
            device_time_ns: 123,
        };
        f.slave_cmd = SlaveCommand::Impedance(ImpedanceCommand::hold(
            Vec3::new(0.1, 0.0, -0.05),
            Vec3::repeat(300.0),
            Vec3::repeat(5.0),
        ));
        f.events.push(Event::TakeStarted);
        f.events.push(Event::ModeChanged {
            from: Mode::TeleopAligning,
            to: Mode::Hold,
            cause: Cause::Trip(TripReason::Watchdog),
        });
        f.events.push(Event::DeviceError {
            role: DeviceRole::Slave,
            kind: ErrorKind::Timing,
        });
        f
    }

    #[test]
    fn a_frame_round_trips_bit_for_bit() {
        let f = sample_frame();
        let mut buf = [0u8; FRAME_MAX_LEN];
        let n = encode_frame(&f, &mut buf);
        assert_eq!(n, FRAME_FIXED_LEN + 3 * EVENT_LEN);
        let g = decode_frame(&buf[..n]).unwrap();
        assert_eq!(f, g);
    }

    #[test]
    fn the_fixed_part_of_a_frame_is_484_bytes_as_documented() {
        let mut buf = [0u8; FRAME_MAX_LEN];
        assert_eq!(encode_frame(&Frame::default(), &mut buf), 484);
    }

    #[test]
    fn every_event_round_trips() {
        let evs = [
            Event::TakeStopped,
            Event::Clamped { limit: 2 },
            Event::Tripped(TripReason::TrackingError),
            Event::SkillSwapped {
                version: 70_000,
                method: crate::tick::SkillMethod::ReRegister,
            },
            Event::Adapted {
                verdict: crate::tick::AdaptVerdict::RefusedTooFar,
                version: 70_001,
                method: crate::tick::SkillMethod::ReLearn,
            },
            Event::ModeChanged {
                from: Mode::Replay,
                to: Mode::AutoFinishing,
                cause: Cause::Finished,
            },
            Event::DeviceError {
                role: DeviceRole::Master,
                kind: ErrorKind::CommunicationLost,
            },
        ];
        for e in evs {
            assert_eq!(decode_event(encode_event(&e)).unwrap(), e);
        }
    }

    #[test]
    fn truncated_or_padded_payloads_are_errors_not_panics() {
        let f = sample_frame();
        let mut buf = [0u8; FRAME_MAX_LEN];
        let n = encode_frame(&f, &mut buf);
        for cut in 0..n {
            assert!(decode_frame(&buf[..cut]).is_err());
        }
    }
}
