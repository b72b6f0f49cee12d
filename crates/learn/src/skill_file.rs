//! Skill files: versioned, checksummed, written atomically.
//!
//! Binary layout (little-endian):
//!
//! ```text
//! magic    8 bytes  "RPRSKILL"
//! version  u32      FORMAT_VERSION
//! length   u64      payload bytes
//! payload  bincode 2 (serde, standard config) of the Skill
//! checksum 32 bytes blake3(payload)
//! ```
//!
//! JSON form: `{"magic": "reprise-skill", "format_version": N, "skill": {...}}`. [`load`] tells
//! the two apart by the first byte. Writing goes to a temporary file in the same directory,
//! which is fsynced and renamed over the target, so a reader never sees half a file.

use crate::error::{LearnError, Result};
use crate::skill::Skill;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// First bytes of a binary skill file.
pub const MAGIC: &[u8; 8] = b"RPRSKILL";
/// The `magic` field of a JSON skill file.
pub const JSON_MAGIC: &str = "reprise-skill";
/// Version written; files of a higher version are refused.
pub const FORMAT_VERSION: u32 = 1;
/// Largest payload accepted, bytes.
pub const MAX_PAYLOAD: u64 = 1 << 30;

/// Binary (default) or JSON.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Format {
    /// bincode with a header and checksum.
    Binary,
    /// Pretty JSON.
    Json,
}

#[derive(Serialize, Deserialize)]
struct JsonFile {
    magic: String,
    format_version: u32,
    skill: Skill,
}

fn err(path: &Path, reason: impl Into<String>) -> LearnError {
    LearnError::SkillFile {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Encodes a skill in `format`.
pub fn encode(skill: &Skill, format: Format) -> Result<Vec<u8>> {
    match format {
        Format::Binary => {
            let payload = bincode::serde::encode_to_vec(skill, bincode::config::standard())
                .map_err(|e| LearnError::Numerical(format!("cannot encode skill: {e}")))?;
            let mut out = Vec::with_capacity(payload.len() + 52);
            out.extend_from_slice(MAGIC);
            out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
            out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
            out.extend_from_slice(&payload);
            out.extend_from_slice(blake3::hash(&payload).as_bytes());
            Ok(out)
        }
        Format::Json => {
            let f = JsonFile {
                magic: JSON_MAGIC.into(),
                format_version: FORMAT_VERSION,
                skill: skill.clone(),
            };
            let mut s = serde_json::to_vec_pretty(&f)
                .map_err(|e| LearnError::Numerical(format!("cannot encode skill: {e}")))?;
            s.push(b'\n');
            Ok(s)
        }
    }
}

/// Decodes a skill from bytes; `path` names the source in errors.
pub fn decode(path: &Path, bytes: &[u8]) -> Result<Skill> {
    let first = bytes.iter().find(|b| !b.is_ascii_whitespace()).copied();
    let skill = if first == Some(b'{') {
        let f: JsonFile = serde_json::from_slice(bytes)
            .map_err(|e| err(path, format!("not a valid JSON skill file: {e}")))?;
        if f.magic != JSON_MAGIC {
            return Err(err(
                path,
                format!("JSON magic `{}` is not `{JSON_MAGIC}`", f.magic),
            ));
        }
        check_version(path, f.format_version)?;
        f.skill
    } else {
        if bytes.len() < 20 || &bytes[..8] != MAGIC {
            return Err(err(
                path,
                "not a skill file (bad magic); expected one written by `reprise learn`",
            ));
        }
        let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
        check_version(path, version)?;
        let mut lb = [0u8; 8];
        lb.copy_from_slice(&bytes[12..20]);
        let len = u64::from_le_bytes(lb);
        if len > MAX_PAYLOAD {
            return Err(err(
                path,
                format!("payload length {len} is implausible: corrupt file"),
            ));
        }
        let len = len as usize;
        let need = 20 + len + 32;
        if bytes.len() < need {
            return Err(err(
                path,
                format!("truncated: {} bytes, header says {need}", bytes.len()),
            ));
        }
        if bytes.len() > need {
            return Err(err(
                path,
                format!(
                    "{} trailing bytes after the checksum: corrupt file",
                    bytes.len() - need
                ),
            ));
        }
        let payload = &bytes[20..20 + len];
        if blake3::hash(payload).as_bytes() != &bytes[20 + len..need] {
            return Err(err(path, "checksum mismatch: the file is corrupt"));
        }
        let (skill, used): (Skill, usize) =
            bincode::serde::decode_from_slice(payload, bincode::config::standard())
                .map_err(|e| err(path, format!("payload does not decode: {e}")))?;
        if used != len {
            return Err(err(path, "payload has trailing bytes: corrupt file"));
        }
        skill
    };
    skill.validate().map_err(|e| err(path, e.to_string()))?;
    Ok(skill)
}

fn check_version(path: &Path, v: u32) -> Result<()> {
    if v > FORMAT_VERSION {
        return Err(err(
            path,
            format!("format version {v} is newer than this software reads ({FORMAT_VERSION}): upgrade reprise"),
        ));
    }
    if v == 0 {
        return Err(err(path, "format version 0 is invalid"));
    }
    Ok(())
}

/// Loads a skill file (binary or JSON).
pub fn load(path: impl AsRef<Path>) -> Result<Skill> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|e| err(path, format!("cannot read: {e}")))?;
    decode(path, &bytes)
}

/// Saves atomically: temporary file beside the target, fsync, rename, fsync of the directory.
pub fn save(skill: &Skill, path: impl AsRef<Path>, format: Format) -> Result<()> {
    let path = path.as_ref();
    let bytes = encode(skill, format)?;
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| err(path, "not a file path"))?
        .to_string_lossy()
        .to_string();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let io = |e: std::io::Error| err(path, format!("cannot write: {e}"));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(&bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        if let Ok(d) = std::fs::File::open(&dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io)
}

impl Skill {
    /// [`save`].
    pub fn save(&self, path: impl AsRef<Path>, format: Format) -> Result<()> {
        save(self, path, format)
    }
    /// [`load`].
    pub fn load(path: impl AsRef<Path>) -> Result<Skill> {
        load(path)
    }
}
