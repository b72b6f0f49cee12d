//! The pre-shared 32-byte key and its file.
//!
//! File format: 64 hexadecimal digits (the 32 key bytes), optionally followed by whitespace
//! (`reprise keygen` writes them and a newline), or exactly 32 raw bytes. The file must be
//! readable by its owner only: on Unix a key file whose mode grants any right to group or others
//! is **refused** (like ssh private keys), with a message that says to `chmod 600` it. A path that
//! is not a regular file (a FIFO, which would block the reader forever, a device, a directory)
//! is refused before it is opened, and so is a file larger than [`MAX_KEY_FILE_BYTES`] or a
//! degenerate key: fewer than [`MIN_DISTINCT_BYTES`] distinct byte values among the 32 (all
//! zero, a repeated pattern, a typed phrase), which 32 random bytes miss with a probability
//! below 10⁻¹⁹. Hex digits are `0-9a-fA-F` only (no signs).

use std::fmt;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// Key length, bytes.
pub const KEY_LEN: usize = 32;
/// Largest key file read, bytes (64 hex digits and generous whitespace).
pub const MAX_KEY_FILE_BYTES: u64 = 1024;
/// Fewest distinct byte values a key loaded from a file must have.
pub const MIN_DISTINCT_BYTES: usize = 12;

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
    /// The path is not a regular file, is too large, or holds a degenerate key.
    #[error("key file {path}: {reason}")]
    Refused {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The OS random source failed.
    #[error("reading the OS random source {OS_RANDOM_SOURCE}")]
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

    /// How many distinct byte values the key has (1 for all-zero; about 30 for random bytes).
    pub fn distinct_bytes(&self) -> usize {
        let mut seen = [false; 256];
        for b in self.0 {
            seen[usize::from(b)] = true;
        }
        seen.iter().filter(|s| **s).count()
    }

    /// A fresh random key from the OS ([`OS_RANDOM_SOURCE`]).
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
        if s.len() != 2 * KEY_LEN || !s.bytes().all(|b| b.is_ascii_hexdigit()) {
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
        let refused = |reason: String| KeyError::Refused {
            path: path.to_owned(),
            reason,
        };
        // Before opening: opening a FIFO blocks until someone writes to it.
        let meta = std::fs::metadata(path).map_err(io)?;
        if !meta.is_file() {
            return Err(refused(
                "not a regular file (a FIFO, device or directory)".into(),
            ));
        }
        if meta.len() > MAX_KEY_FILE_BYTES {
            return Err(refused(format!(
                "{} bytes, more than the {MAX_KEY_FILE_BYTES} a key file may have",
                meta.len()
            )));
        }
        let mut f = std::fs::File::open(path).map_err(io)?;
        if !f.metadata().map_err(io)?.is_file() {
            return Err(refused("not a regular file".into()));
        }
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
        let key = match std::str::from_utf8(&bytes).ok().and_then(Self::from_hex) {
            Some(k) => k,
            None => match <[u8; KEY_LEN]>::try_from(bytes.as_slice()) {
                Ok(b) => Self(b),
                Err(_) => {
                    return Err(KeyError::Format {
                        path: path.to_owned(),
                        len: bytes.len(),
                    })
                }
            },
        };
        let distinct = key.distinct_bytes();
        if distinct < MIN_DISTINCT_BYTES {
            return Err(refused(format!(
                "a degenerate key: {distinct} distinct byte values of 32 (at least \
                 {MIN_DISTINCT_BYTES} expected from random bytes); make one with `reprise keygen`"
            )));
        }
        Ok(key)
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

/// The OS random source [`os_random`] reads.
#[cfg(unix)]
pub const OS_RANDOM_SOURCE: &str = "/dev/urandom";
/// The OS random source [`os_random`] reads.
#[cfg(not(unix))]
pub const OS_RANDOM_SOURCE: &str = "getrandom (ProcessPrng on Windows)";

/// The operation named in a network error when [`os_random`] fails.
#[cfg(unix)]
pub(crate) const OS_RANDOM_OP: &str = "read /dev/urandom";
/// The operation named in a network error when [`os_random`] fails.
#[cfg(not(unix))]
pub(crate) const OS_RANDOM_OP: &str = "read the OS random source";

/// Fill `buf` from the OS random source.
#[cfg(unix)]
pub(crate) fn os_random(buf: &mut [u8]) -> std::io::Result<()> {
    std::fs::File::open("/dev/urandom")?.read_exact(buf)
}

/// Fill `buf` from the OS random source.
#[cfg(not(unix))]
pub(crate) fn os_random(buf: &mut [u8]) -> std::io::Result<()> {
    use rand::TryRngCore;
    rand::rngs::OsRng
        .try_fill_bytes(buf)
        .map_err(std::io::Error::other)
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

    #[test]
    fn wrong_length_key_file_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("k");
        write_0600(&p, b"abcd");
        assert!(matches!(
            Key::from_file(&p),
            Err(KeyError::Format { len: 4, .. })
        ));
    }

    /// A new file of mode 0600 (on Unix; elsewhere with its directory's permissions).
    fn write_0600(path: &Path, bytes: &[u8]) {
        let mut opts = std::fs::OpenOptions::new();
        opts.write(true).create_new(true);
        #[cfg(unix)]
        {
            use std::os::unix::fs::OpenOptionsExt;
            opts.mode(0o600);
        }
        let mut f = opts.open(path).unwrap();
        f.write_all(bytes).unwrap();
    }

    /// Before: `open` on a FIFO blocked until a writer came (forever).
    #[cfg(unix)]
    #[test]
    fn a_fifo_as_key_file_is_refused_without_blocking() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("fifo");
        let status = std::process::Command::new("mkfifo")
            .arg("-m")
            .arg("600")
            .arg(&p)
            .status()
            .unwrap();
        assert!(status.success());
        let e = Key::from_file(&p).unwrap_err();
        assert!(e.to_string().contains("not a regular file"), "{e}");
        assert!(Key::from_file(dir.path()).is_err());
    }

    #[test]
    fn degenerate_keys_and_signed_hex_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let zero = dir.path().join("zero");
        write_0600(&zero, format!("{}\n", "0".repeat(64)).as_bytes());
        let e = Key::from_file(&zero).unwrap_err();
        assert!(e.to_string().contains("degenerate"), "{e}");
        let pattern = dir.path().join("pattern");
        write_0600(&pattern, "0123456789abcdef".repeat(4).as_bytes());
        assert!(Key::from_file(&pattern).is_err(), "8 distinct bytes");
        // `+a` is a valid u8 for `from_str_radix`: a key "written with + signs" was accepted.
        let signed = dir.path().join("signed");
        write_0600(
            &signed,
            "+a+b+c+d+e+f+1+2+3+4+5+6+7+8+9+0".repeat(2).as_bytes(),
        );
        assert!(Key::from_file(&signed).is_err());
        assert!(Key::from_hex(&"+a".repeat(32)).is_none());
        let big = dir.path().join("big");
        write_0600(&big, &vec![b' '; 4096]);
        assert!(Key::from_file(&big)
            .unwrap_err()
            .to_string()
            .contains("more than"));
        // A random key passes.
        let good = dir.path().join("good");
        Key::generate().unwrap().write_new_file(&good).unwrap();
        assert!(Key::from_file(&good).is_ok());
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
