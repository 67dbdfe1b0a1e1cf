//! The optional keyed MAC of the UDP datagrams (`docs/wire-udp.md` §"Authentication").
//!
//! HMAC-SHA256 over every byte of the datagram as layout version 1 defines it (CRC
//! included), truncated to its first [`TAG_LEN`] = 16 bytes, appended after the CRC. Both
//! directions, one shared key. With the MAC enabled a datagram whose tag is missing or wrong
//! is refused before anything else reads it; with it disabled the wire is layout version 1
//! unchanged.
//!
//! The key is a file of at least [`MIN_KEY_BYTES`] = 32 bytes written as hex digits (64 or
//! more, optional surrounding whitespace), owned by the user running the process and neither
//! readable nor writable by group or others (mode `0600` or `0400`). [`MacKey::load`] refuses
//! anything else, saying which rule broke.
//!
//! Computing or checking a tag allocates nothing: the keyed state is built once and cloned
//! (a fixed-size copy) per datagram.

use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

use hmac::{Hmac, Mac as _};
use sha2::Sha256;

/// Bytes of the tag appended to each datagram.
pub const TAG_LEN: usize = 16;
/// The shortest key accepted \[bytes\].
pub const MIN_KEY_BYTES: usize = 32;

/// Why a key file was refused.
#[derive(Debug, thiserror::Error)]
pub enum MacKeyError {
    /// It could not be read (or its metadata could not).
    #[error("MAC key file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// It belongs to another user.
    #[error(
        "MAC key file {path} is owned by uid {owner}, not by the user running this process (uid {uid})"
    )]
    NotOwner {
        /// The file.
        path: PathBuf,
        /// Its owner.
        owner: u32,
        /// This process's effective uid.
        uid: u32,
    },
    /// Group or others may read or write it.
    #[error(
        "MAC key file {path} has mode {mode:04o}: the bits {bad:03o} (read/write for group or others) must be clear (chmod 600)"
    )]
    Mode {
        /// The file.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
        /// The offending bits.
        bad: u32,
    },
    /// Its contents are not a key.
    #[error(
        "MAC key file {path}: {why} (expected at least {MIN_KEY_BYTES} bytes as hex digits, e.g. `openssl rand -hex 32`)"
    )]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
}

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

    /// Read and check the key file `path`: owned by this process's effective user, no
    /// group/other read or write bits, hex digits of at least [`MIN_KEY_BYTES`] bytes. Not
    /// real-time.
    pub fn load(path: &Path) -> Result<Self, MacKeyError> {
        let read = |source| MacKeyError::Read {
            path: path.to_path_buf(),
            source,
        };
        let meta = std::fs::metadata(path).map_err(read)?;
        // `/proc/self` belongs to the process's effective uid: no libc call needed.
        let uid = std::fs::metadata("/proc/self").map_err(read)?.uid();
        if meta.uid() != uid {
            return Err(MacKeyError::NotOwner {
                path: path.to_path_buf(),
                owner: meta.uid(),
                uid,
            });
        }
        let mode = meta.mode() & 0o7777;
        let bad = mode & 0o066;
        if bad != 0 {
            return Err(MacKeyError::Mode {
                path: path.to_path_buf(),
                mode,
                bad,
            });
        }
        let text = std::fs::read(path).map_err(read)?;
        let key = parse_hex(&text).map_err(|why| MacKeyError::Format {
            path: path.to_path_buf(),
            why,
        })?;
        Ok(Self::from_bytes(&key))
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

/// The key bytes of a key file's contents: hex digits (either case), surrounding whitespace
/// ignored, at least [`MIN_KEY_BYTES`] bytes.
fn parse_hex(text: &[u8]) -> Result<Vec<u8>, String> {
    let t = text.trim_ascii();
    if !t.len().is_multiple_of(2) {
        return Err(format!("an odd number of hex digits ({})", t.len()));
    }
    let digit = |c: u8| -> Result<u8, String> {
        match c {
            b'0'..=b'9' => Ok(c - b'0'),
            b'a'..=b'f' => Ok(c - b'a' + 10),
            b'A'..=b'F' => Ok(c - b'A' + 10),
            _ => Err(format!("not a hex digit: byte 0x{c:02x}")),
        }
    };
    let key = t
        .chunks(2)
        .map(|p| Ok(digit(p[0])? << 4 | digit(p[1])?))
        .collect::<Result<Vec<u8>, String>>()?;
    if key.len() < MIN_KEY_BYTES {
        return Err(format!("only {} bytes", key.len()));
    }
    Ok(key)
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

    #[test]
    fn key_files_are_hex_of_at_least_32_bytes() {
        assert_eq!(parse_hex(&[b'a'; 64]).unwrap(), vec![0xaa; 32]);
        let mixed = b"  000102030405060708090A0B0C0D0E0F101112131415161718191a1b1c1d1e1f\n";
        assert_eq!(parse_hex(mixed).unwrap(), (0..32).collect::<Vec<u8>>());
        assert!(parse_hex(&[b'a'; 62]).unwrap_err().contains("31 bytes"));
        assert!(parse_hex(&[b'a'; 63]).unwrap_err().contains("odd"));
        assert!(parse_hex(&[b'g'; 64]).unwrap_err().contains("hex digit"));
    }
}
