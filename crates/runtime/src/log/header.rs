//! The log header: what ran, on which devices, with which configuration, when.

use super::codec::{FORMAT_VERSION, HEADER_ENCODING_JSON, MAGIC, PREAMBLE_LEN};
use super::error::LogError;
use reprise_hal::DeviceInfo;
use serde::{Deserialize, Serialize};
use std::io::Read;

/// The header of a log file (stored as JSON after the preamble).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogHeader {
    /// Software that wrote the log, e.g. "reprise-runtime 0.1.0".
    pub software: String,
    /// Wall-clock start of the recording, ns since the Unix epoch; `None` when not recorded
    /// (deterministic simulated runs leave it out so two runs are byte-identical).
    pub start_time_unix_ns: Option<u64>,
    /// Nominal loop rate, Hz.
    pub rate_hz: f64,
    /// The clock that paced the loop ("virtual", "sleep", "spin", "device").
    pub clock: String,
    /// The master.
    pub master: DeviceInfo,
    /// The slave.
    pub slave: DeviceInfo,
    /// The full configuration the run used (the TOML configuration as JSON).
    pub config: serde_json::Value,
    /// Names of the four `aux` channels (empty when unused).
    pub aux_names: [String; 4],
    /// Free text.
    pub notes: String,
}

impl LogHeader {
    /// A header for a run on `master` and `slave` at `rate_hz`, with this crate's version,
    /// no start time, no configuration and no notes.
    pub fn new(master: DeviceInfo, slave: DeviceInfo, rate_hz: f64, clock: &str) -> Self {
        Self {
            software: software_version().to_owned(),
            start_time_unix_ns: None,
            rate_hz,
            clock: clock.to_owned(),
            master,
            slave,
            config: serde_json::Value::Null,
            aux_names: Default::default(),
            notes: String::new(),
        }
    }

    /// The wall-clock time now, for [`LogHeader::start_time_unix_ns`].
    pub fn now_unix_ns() -> Option<u64> {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .ok()
            .and_then(|d| u64::try_from(d.as_nanos()).ok())
    }

    /// The preamble and the JSON header, as written at the start of a file.
    pub fn to_bytes(&self) -> Result<Vec<u8>, LogError> {
        let json = serde_json::to_vec(self).map_err(|e| LogError::Header(e.to_string()))?;
        let len =
            u32::try_from(json.len()).map_err(|_| LogError::Header("header too long".into()))?;
        let mut out = Vec::with_capacity(PREAMBLE_LEN + json.len());
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&HEADER_ENCODING_JSON.to_le_bytes());
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(&crc32fast::hash(&json).to_le_bytes());
        out.extend_from_slice(&json);
        Ok(out)
    }

    /// Read the preamble and header from the start of `r`; returns the header and its byte count.
    pub fn read_from(r: &mut impl Read) -> Result<(Self, u64), LogError> {
        let mut pre = [0u8; PREAMBLE_LEN];
        r.read_exact(&mut pre).map_err(|e| match e.kind() {
            std::io::ErrorKind::UnexpectedEof => LogError::NotALog("shorter than the preamble"),
            _ => LogError::Io(e),
        })?;
        let field = |a: usize| [pre[a], pre[a + 1]];
        let word = |a: usize| [pre[a], pre[a + 1], pre[a + 2], pre[a + 3]];
        if pre[..8] != MAGIC {
            return Err(LogError::NotALog("bad magic"));
        }
        let version = u16::from_le_bytes(field(8));
        if version != FORMAT_VERSION {
            return Err(LogError::Version(version));
        }
        let encoding = u16::from_le_bytes(field(10));
        if encoding != HEADER_ENCODING_JSON {
            return Err(LogError::Header(format!(
                "unknown header encoding {encoding}"
            )));
        }
        let len = u32::from_le_bytes(word(12));
        if len > super::codec::MAX_PAYLOAD_LEN {
            return Err(LogError::Header(format!(
                "header length {len} is implausible"
            )));
        }
        let crc = u32::from_le_bytes(word(16));
        let mut json = vec![0u8; len as usize];
        r.read_exact(&mut json).map_err(|e| match e.kind() {
            std::io::ErrorKind::UnexpectedEof => LogError::Header("the header is cut off".into()),
            _ => LogError::Io(e),
        })?;
        if crc32fast::hash(&json) != crc {
            return Err(LogError::Header("header checksum mismatch".into()));
        }
        let h = serde_json::from_slice(&json).map_err(|e| LogError::Header(e.to_string()))?;
        Ok((h, (PREAMBLE_LEN + json.len()) as u64))
    }
}

/// "reprise-runtime <version>".
pub fn software_version() -> &'static str {
    concat!("reprise-runtime ", env!("CARGO_PKG_VERSION"))
}
