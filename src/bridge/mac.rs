//! The optional keyed MAC of the UDP datagrams (`docs/wire-udp.md` §"Authentication").
//!
//! HMAC-SHA256 over every byte of the datagram as layout version 1 defines it (CRC
//! included), truncated to its first [`TAG_LEN`] = 16 bytes, appended after the CRC. Both
//! directions, one shared key. With the MAC enabled a datagram whose tag is missing or wrong
//! is refused before anything else reads it; with it disabled the wire is layout version 1
//! unchanged.
//!
//! The key file and its rules (at least [`MIN_KEY_BYTES`] bytes as hex digits, owned by the
//! user running the process, no group/other read or write bits) are config's
//! ([`crate::config::mac_key`]), so `check-config` refuses what [`MacKey::load`] would.
//!
//! Computing or checking a tag allocates nothing: the keyed state is built once and cloned
//! (a fixed-size copy) per datagram.

use std::path::Path;

pub use crate::config::mac_key::{MIN_KEY_BYTES, MacKeyError, read_key};

use hmac::{Hmac, Mac as _};
use sha2::Sha256;

/// Bytes of the tag appended to each datagram.
pub const TAG_LEN: usize = 16;

/// A loaded key: the keyed HMAC state, ready to tag datagrams. Its `Debug` shows no key.
#[derive(Clone)]
pub struct MacKey {
    keyed: Hmac<Sha256>,
}

impl std::fmt::Debug for MacKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("MacKey(..)")
    }
}

impl MacKey {
    /// A key from its bytes (at least [`MIN_KEY_BYTES`]; the caller checks).
    pub fn from_bytes(key: &[u8]) -> Self {
        Self {
            // HMAC takes a key of any length.
            keyed: Hmac::<Sha256>::new_from_slice(key).expect("HMAC accepts any key length"),
        }
    }

    /// Read and check the key file `path` ([`read_key`]: owner, mode, format) and key the
    /// HMAC with it. Not real-time.
    pub fn load(path: &Path) -> Result<Self, MacKeyError> {
        read_key(path).map(|k| Self::from_bytes(&k))
    }

    /// The tag of `datagram` (the whole layout-version-1 datagram, CRC included). Real-time
    /// path: no allocation.
    pub fn tag(&self, datagram: &[u8]) -> [u8; TAG_LEN] {
        let mut m = self.keyed.clone();
        m.update(datagram);
        let full = m.finalize().into_bytes();
        let mut t = [0u8; TAG_LEN];
        t.copy_from_slice(&full[..TAG_LEN]);
        t
    }

    /// `bytes` is a datagram followed by its tag: the datagram if the tag is right (compared
    /// in constant time), `None` otherwise (too short to hold a tag, or a wrong tag).
    /// Real-time path: no allocation.
    pub fn verify<'a>(&self, bytes: &'a [u8]) -> Option<&'a [u8]> {
        let body_len = bytes.len().checked_sub(TAG_LEN)?;
        let (body, tag) = bytes.split_at(body_len);
        let mut m = self.keyed.clone();
        m.update(body);
        m.verify_truncated_left(tag).ok().map(|()| body)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// RFC 4231 test case 2 (key "Jefe"), truncated to 16 bytes.
    #[test]
    fn the_tag_is_truncated_hmac_sha256() {
        let k = MacKey::from_bytes(b"Jefe");
        let t = k.tag(b"what do ya want for nothing?");
        assert_eq!(
            t,
            [
                0x5b, 0xdc, 0xc1, 0x46, 0xbf, 0x60, 0x75, 0x4e, 0x6a, 0x04, 0x24, 0x26, 0x08, 0x95,
                0x75, 0xc7
            ]
        );
        let mut d = b"what do ya want for nothing?".to_vec();
        d.extend_from_slice(&t);
        assert_eq!(k.verify(&d), Some(&d[..d.len() - TAG_LEN]));
        let last = d.len() - 1;
        d[last] ^= 1;
        assert_eq!(k.verify(&d), None);
        assert_eq!(k.verify(&d[..3]), None);
    }
}
