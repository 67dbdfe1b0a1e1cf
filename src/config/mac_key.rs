//! The key file of the UDP link's optional MAC (`bridge.mac_key_file`; `docs/wire-udp.md`
//! §"Authentication"): read and checked here, where the config is validated, so that
//! `check-config` refuses what the bridge and the fake driver would refuse at start.
//!
//! The key is a file of at least [`MIN_KEY_BYTES`] = 32 bytes written as hex digits (64 or
//! more, optional surrounding whitespace), owned by the user running the process and neither
//! readable nor writable by group or others (mode `0600` or `0400`). [`read_key`] refuses
//! anything else, saying which rule broke. Not real-time.

use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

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

/// Read and check the key file `path`: owned by this process's effective user, no
/// group/other read or write bits, hex digits of at least [`MIN_KEY_BYTES`] bytes; the key's
/// bytes. Not real-time.
pub fn read_key(path: &Path) -> Result<Vec<u8>, MacKeyError> {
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
    Ok(key)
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
