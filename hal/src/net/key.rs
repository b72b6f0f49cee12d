//! The pre-shared 32-byte key and its file.
//!
//! File format: 64 hexadecimal digits (the 32 key bytes), optionally followed by whitespace
//! (`reprise keygen` writes them and a newline), or exactly 32 raw bytes. The file must be
//! readable by its owner only: on Unix a key file whose mode grants any right to group or others
//! is **refused** (like ssh private keys), with a message that says to `chmod 600` it.

use std::fmt;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// Key length, bytes.
pub const KEY_LEN: usize = 32;

/// A pre-shared key. `Debug` never shows the bytes.
#[derive(Clone, PartialEq, Eq)]
pub struct Key([u8; KEY_LEN]);

impl fmt::Debug for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Key(..)")
    }
}

/// Why a key could not be made, read or written.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// The file could not be opened, read or written.
    #[error("key file {path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file does not hold a key.
    #[error("key file {path}: expected 64 hex digits or 32 raw bytes, found {len} bytes that are neither")]
    Format {
        /// The file.
        path: PathBuf,
        /// Its length.
        len: usize,
    },
    /// The file is readable or writable by group or others.
    #[error("key file {path} has mode {mode:03o}: group and others must have no rights; run `chmod 600 {path}`")]
    Permissions {
        /// The file.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
    },
    /// The OS random source failed.
    #[error("reading the OS random source /dev/urandom")]
    Random(#[source] std::io::Error),
}

impl Key {
    /// A key from its bytes.
    pub const fn from_bytes(bytes: [u8; KEY_LEN]) -> Self {
        Self(bytes)
    }

    /// The key bytes.
    pub fn as_bytes(&self) -> &[u8; KEY_LEN] {
        &self.0
    }

    /// A fresh random key from the OS (`/dev/urandom`).
    pub fn generate() -> Result<Self, KeyError> {
        let mut b = [0u8; KEY_LEN];
        os_random(&mut b).map_err(KeyError::Random)?;
        Ok(Self(b))
    }

    /// The key as 64 lower-case hex digits.
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// A short public name of the key (first 8 bytes of its BLAKE3 hash, hex), to check that two
    /// machines hold the same key without showing it.
    pub fn fingerprint(&self) -> String {
        blake3::hash(&self.0).as_bytes()[..8]
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }

    /// Parse 64 hex digits (surrounding whitespace ignored).
    pub fn from_hex(s: &str) -> Option<Self> {
        let s = s.trim();
        if s.len() != 2 * KEY_LEN || !s.is_ascii() {
            return None;
        }
        let mut b = [0u8; KEY_LEN];
        for (i, out) in b.iter_mut().enumerate() {
            let digits = s.get(2 * i..2 * i + 2)?;
            *out = u8::from_str_radix(digits, 16).ok()?;
        }
        Some(Self(b))
    }

    /// Read a key file, refusing one that group or others may access (see the module docs).
    pub fn from_file(path: &Path) -> Result<Self, KeyError> {
        let io = |source| KeyError::Io {
            path: path.to_owned(),
            source,
        };
        let mut f = std::fs::File::open(path).map_err(io)?;
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = f.metadata().map_err(io)?.permissions().mode() & 0o777;
            if mode & 0o077 != 0 {
                return Err(KeyError::Permissions {
                    path: path.to_owned(),
                    mode,
                });
            }
        }
        let mut bytes = Vec::with_capacity(80);
        // Read at most a little more than the longest valid file, so a huge file is no problem.
        (&mut f).take(1024).read_to_end(&mut bytes).map_err(io)?;
        if let Some(k) = std::str::from_utf8(&bytes).ok().and_then(Self::from_hex) {
            return Ok(k);
        }
        match <[u8; KEY_LEN]>::try_from(bytes.as_slice()) {
            Ok(b) => Ok(Self(b)),
            Err(_) => Err(KeyError::Format {
                path: path.to_owned(),
                len: bytes.len(),
            }),
        }
    }

    /// Write this key as hex to a **new** file created with mode 0600 (an existing file is an
    /// error: a key is never overwritten by accident).
    pub fn write_new_file(&self, path: &Path) -> Result<(), KeyError> {
        let io = |source| KeyError::Io {
            path: path.to_owned(),
            source,
        };
        let mut opts = std::fs::OpenOptions::new();
        opts.write(true).create_new(true);
        #[cfg(unix)]
        {
            use std::os::unix::fs::OpenOptionsExt;
            opts.mode(0o600);
        }
        let mut f = opts.open(path).map_err(io)?;
        writeln!(f, "{}", self.to_hex()).map_err(io)?;
        f.sync_all().map_err(io)
    }
}

/// Fill `buf` from the OS random source.
pub(crate) fn os_random(buf: &mut [u8]) -> std::io::Result<()> {
    std::fs::File::open("/dev/urandom")?.read_exact(buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generated_key_round_trips_through_a_0600_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("k");
        let k = Key::generate().unwrap();
        k.write_new_file(&p).unwrap();
        assert_eq!(Key::from_file(&p).unwrap(), k);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o600);
        }
        // Never overwritten.
        assert!(matches!(k.write_new_file(&p), Err(KeyError::Io { .. })));
    }

    #[cfg(unix)]
    #[test]
    fn world_readable_key_file_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("k");
        Key::from_bytes([7; 32]).write_new_file(&p).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
        assert!(matches!(
            Key::from_file(&p),
            Err(KeyError::Permissions { mode: 0o644, .. })
        ));
    }

    #[cfg(unix)]
    #[test]
    fn wrong_length_key_file_is_refused() {
        use std::os::unix::fs::OpenOptionsExt;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("k");
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&p)
            .unwrap();
        f.write_all(b"abcd").unwrap();
        assert!(matches!(
            Key::from_file(&p),
            Err(KeyError::Format { len: 4, .. })
        ));
    }

    #[test]
    fn debug_does_not_leak_the_key() {
        assert_eq!(format!("{:?}", Key::from_bytes([0xab; 32])), "Key(..)");
        assert_eq!(
            Key::from_hex(&Key::from_bytes([0xab; 32]).to_hex()),
            Some(Key::from_bytes([0xab; 32]))
        );
    }
}
