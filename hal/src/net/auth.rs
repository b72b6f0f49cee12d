//! The authentication tag: keyed BLAKE3 over header and payload, truncated to 16 bytes.
//!
//! `tag = BLAKE3-keyed(key, header ‖ payload)[0..16]`, where `header ‖ payload` are exactly the
//! bytes of the datagram before the tag. Verification compares in constant time.

use super::key::Key;

/// Tag length, bytes.
pub const TAG_LEN: usize = 16;

/// The tag of `authenticated` (header and payload bytes) under `key`.
pub fn tag(key: &Key, authenticated: &[u8]) -> [u8; TAG_LEN] {
    let full = blake3::keyed_hash(key.as_bytes(), authenticated);
    let mut t = [0u8; TAG_LEN];
    t.copy_from_slice(&full.as_bytes()[..TAG_LEN]);
    t
}

/// Whether `claimed` is the tag of `authenticated` under `key` (constant-time comparison).
pub fn verify(key: &Key, authenticated: &[u8], claimed: &[u8]) -> bool {
    if claimed.len() != TAG_LEN {
        return false;
    }
    let expected = tag(key, authenticated);
    let diff = expected
        .iter()
        .zip(claimed)
        .fold(0u8, |acc, (a, b)| acc | (a ^ b));
    diff == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tag_depends_on_key_and_every_byte() {
        let k = Key::from_bytes([1; 32]);
        let msg = b"header and payload";
        let t = tag(&k, msg);
        assert!(verify(&k, msg, &t));
        assert!(!verify(&Key::from_bytes([2; 32]), msg, &t));
        let mut m2 = *msg;
        m2[3] ^= 1;
        assert!(!verify(&k, &m2, &t));
        assert!(!verify(&k, msg, &t[..15]));
    }
}
