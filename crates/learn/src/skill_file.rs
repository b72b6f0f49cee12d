//! Skill files: versioned, checksummed, size-capped, written atomically, and checked field by
//! field when read (docs/skill-format.md).
//!
//! Binary layout (little-endian):
//!
//! ```text
//! magic    8 bytes  "RPRSKILL"
//! version  u32      FORMAT_VERSION
//! length   u64      payload bytes
//! payload  bincode 2 (serde, standard config) of the version's record
//! checksum 32 bytes blake3(payload)
//! ```
//!
//! JSON form: `{"magic": "reprise-skill", "format_version": N, "skill": {...}}`. [`load`] tells
//! the two apart by the first byte. Writing goes to a temporary file in the same directory,
//! which is fsynced and renamed over the target, so a reader never sees half a file.
//!
//! The payload is a record of the file's own ([`v2`], the version written), not the in-memory
//! types: version 1 ([`v1`], frozen) is still read. Every loaded skill passes
//! [`Skill::validate`], so a damaged or hostile file is an error naming the field, never a
//! panic or a non-finite command.

mod v1;
mod v2;

use crate::error::{LearnError, Result};
use crate::gmm::Gmm;
use crate::skill::Skill;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// First bytes of a binary skill file.
pub const MAGIC: &[u8; 8] = b"RPRSKILL";
/// The `magic` field of a JSON skill file.
pub const JSON_MAGIC: &str = "reprise-skill";
/// Version written; files of a higher version are refused, version 1 is still read.
pub const FORMAT_VERSION: u32 = 2;
/// Largest payload accepted, bytes (a skill of 100 components over 7 dimensions is ~50 kB).
pub const MAX_PAYLOAD: u64 = 64 << 20;
/// Largest skill file accepted, bytes (JSON is about three times the binary size).
pub const MAX_FILE_BYTES: u64 = 4 * MAX_PAYLOAD;

/// Binary (default) or JSON.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Format {
    /// bincode with a header and checksum.
    Binary,
    /// Pretty JSON.
    Json,
}

#[derive(Serialize, Deserialize)]
struct JsonFile<T> {
    magic: String,
    format_version: u32,
    skill: T,
}

/// The magic and version of a JSON file, read before its body.
#[derive(Deserialize)]
struct JsonHeader {
    magic: String,
    format_version: u32,
}

/// An invalid field of a skill record.
pub(crate) fn field_err(name: &str, what: String) -> LearnError {
    LearnError::Usage(format!("invalid skill: `{name}` {what}"))
}

/// A GMM of group `i` from its arrays, shapes checked (with the field named) before the
/// checked constructor verifies weights, finiteness and positive-definite covariances.
pub(crate) fn gmm_from(
    i: usize,
    dim: usize,
    weights: Vec<f64>,
    means: Vec<f64>,
    covs: Vec<f64>,
    circular: Vec<bool>,
) -> Result<Gmm> {
    let at = |f: &str| format!("groups[{i}].{f}");
    let k = weights.len();
    if dim == 0 || dim > 64 {
        return Err(field_err(&at("dim"), format!("{dim} is not in 1..=64")));
    }
    if k == 0 || k > 10_000 {
        return Err(field_err(
            &at("weights"),
            format!("has {k} components, not 1..=10000"),
        ));
    }
    let shape = |f: &str, got: usize, want: usize| {
        if got == want {
            Ok(())
        } else {
            Err(field_err(
                &at(f),
                format!("has {got} values; K × … needs {want}"),
            ))
        }
    };
    shape("means", means.len(), k * dim)?;
    shape("covs", covs.len(), k * dim * dim)?;
    shape("circular", circular.len(), dim)?;
    Gmm::new(dim, weights, means, covs, circular).map_err(|e| field_err(&at("gmm"), e.to_string()))
}

fn bincode_config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<{ MAX_PAYLOAD as usize }>()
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
            let payload =
                bincode::serde::encode_to_vec(v2::SkillV2::of(skill), bincode_config())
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
                skill: v2::SkillV2::of(skill),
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
        let h: JsonHeader = serde_json::from_slice(bytes).map_err(|e| {
            err(
                path,
                format!(
                    "not a valid JSON skill file: {}",
                    crate::demo::truncated_to(&e.to_string(), 200)
                ),
            )
        })?;
        if h.magic != JSON_MAGIC {
            return Err(err(
                path,
                format!(
                    "JSON magic `{}` is not `{JSON_MAGIC}`",
                    crate::demo::truncated(&h.magic)
                ),
            ));
        }
        check_version(path, h.format_version)?;
        let bad = |e: serde_json::Error| {
            err(
                path,
                format!(
                    "not a valid JSON skill file: {}",
                    crate::demo::truncated_to(&e.to_string(), 200)
                ),
            )
        };
        match h.format_version {
            1 => serde_json::from_slice::<JsonFile<v1::SkillV1>>(bytes)
                .map_err(bad)?
                .skill
                .into_skill(),
            _ => serde_json::from_slice::<JsonFile<v2::SkillV2>>(bytes)
                .map_err(bad)?
                .skill
                .into_skill(),
        }
        .map_err(|e| err(path, e.to_string()))?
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
        let bad =
            |e: bincode::error::DecodeError| err(path, format!("payload does not decode: {e}"));
        let (skill, used) = match version {
            1 => {
                let (s, used): (v1::SkillV1, usize) =
                    bincode::serde::decode_from_slice(payload, bincode_config()).map_err(bad)?;
                (s.into_skill(), used)
            }
            _ => {
                let (s, used): (v2::SkillV2, usize) =
                    bincode::serde::decode_from_slice(payload, bincode_config()).map_err(bad)?;
                (s.into_skill(), used)
            }
        };
        if used != len {
            return Err(err(path, "payload has trailing bytes: corrupt file"));
        }
        skill.map_err(|e| err(path, e.to_string()))?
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

/// Loads a skill file (binary or JSON, format version 1 or 2): a regular file of at most
/// [`MAX_FILE_BYTES`], every field checked.
pub fn load(path: impl AsRef<Path>) -> Result<Skill> {
    let path = path.as_ref();
    let meta = std::fs::metadata(path).map_err(|e| err(path, format!("cannot read: {e}")))?;
    if let Some(why) = crate::demo::input_file_problem(&meta, MAX_FILE_BYTES, "a skill file") {
        return Err(err(path, why));
    }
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
