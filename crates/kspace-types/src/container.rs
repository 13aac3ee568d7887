//! The framing shared by the project's binary files (datasets, roadmaps):
//! a fixed header naming the format, its version, the payload's length and
//! checksum, then the payload.
//!
//! ```text
//! magic: 8 bytes | version: u32 LE | payload_len: u64 LE | fnv1a64(payload): u64 LE | payload
//! ```

use crate::fnv1a64;

/// Length of the header in bytes.
pub const HEADER_LEN: usize = 8 + 4 + 8 + 8;

/// Why a file is not a valid container.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ContainerError {
    /// Shorter than the header.
    #[error(
        "file is {len} bytes, shorter than the {HEADER_LEN}-byte header (truncated or not a {expected} file)"
    )]
    TooShort {
        /// Bytes present.
        len: usize,
        /// The expected format's name.
        expected: String,
    },
    /// Magic bytes of another format.
    #[error("not a {expected} file (magic bytes {found:?})")]
    WrongMagic {
        /// The expected format's name.
        expected: String,
        /// The magic found, lossily decoded.
        found: String,
    },
    /// A version this build does not read.
    #[error(
        "{format} format version {found} is not supported (this build reads version {supported})"
    )]
    UnsupportedVersion {
        /// The format's name.
        format: String,
        /// Version in the file.
        found: u32,
        /// Version this build reads.
        supported: u32,
    },
    /// Payload shorter or longer than the header says.
    #[error("payload is {found} bytes but the header says {expected} (truncated or appended to)")]
    LengthMismatch {
        /// Length in the header.
        expected: u64,
        /// Length present.
        found: u64,
    },
    /// Checksum mismatch.
    #[error(
        "checksum mismatch (header {expected:#018x}, payload {found:#018x}): the file is corrupt"
    )]
    ChecksumMismatch {
        /// Checksum in the header.
        expected: u64,
        /// Checksum of the payload.
        found: u64,
    },
}

/// Decodes a whole bincode payload (standard configuration), refusing
/// trailing bytes, with its allocations bounded by the payload's size: no
/// valid payload needs more than [`MEMORY_PER_BYTE`] bytes of memory per
/// byte (plus 64 MB), so a length field that claims more (a huge vector or
/// string in a small file, checksum valid or not) is an error, not an
/// allocation that aborts the process.
///
/// # Errors
/// What is wrong, in words.
pub fn decode_bincode<T: serde::de::DeserializeOwned>(payload: &[u8]) -> Result<T, String> {
    let need = (payload.len() as u64)
        .saturating_mul(MEMORY_PER_BYTE)
        .saturating_add(64 << 20);
    macro_rules! with_limit {
        ($($limit:expr),*) => {
            $(
                if need <= $limit {
                    let cfg = bincode::config::standard().with_limit::<{ $limit as usize }>();
                    return finish(bincode::serde::decode_from_slice(payload, cfg), payload.len());
                }
            )*
        };
    }
    with_limit!(1u64 << 27, 1u64 << 30, 1u64 << 33, 1u64 << 36, 1u64 << 40);
    Err(format!(
        "a {} byte payload is beyond what this build decodes",
        payload.len()
    ))
}

/// Memory a valid payload may need per byte of it, at most (an `Option`
/// of a vector: 1 byte encoded, 24 in memory).
pub const MEMORY_PER_BYTE: u64 = 32;

fn finish<T>(r: Result<(T, usize), bincode::error::DecodeError>, len: usize) -> Result<T, String> {
    match r {
        Ok((value, used)) if used == len => Ok(value),
        Ok((_, used)) => Err(format!("{} trailing bytes", len - used)),
        Err(bincode::error::DecodeError::LimitExceeded) => Err(format!(
            "a length field claims more memory than a {len} byte payload can hold"
        )),
        Err(e) => Err(e.to_string()),
    }
}

/// Frames `payload` with the header.
pub fn encode(magic: &[u8; 8], version: u32, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_LEN + payload.len());
    out.extend_from_slice(magic);
    out.extend_from_slice(&version.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&fnv1a64(payload).to_le_bytes());
    out.extend_from_slice(payload);
    out
}

/// Checks the header and returns the payload.
///
/// # Errors
/// Every [`ContainerError`] case: short file, wrong magic, unsupported
/// version, length or checksum mismatch.
pub fn decode<'a>(
    bytes: &'a [u8],
    magic: &[u8; 8],
    version: u32,
) -> Result<&'a [u8], ContainerError> {
    let name = String::from_utf8_lossy(magic)
        .trim_end_matches('\0')
        .to_owned();
    if bytes.len() < HEADER_LEN {
        return Err(ContainerError::TooShort {
            len: bytes.len(),
            expected: name,
        });
    }
    let (header, payload) = bytes.split_at(HEADER_LEN);
    if &header[..8] != magic {
        return Err(ContainerError::WrongMagic {
            expected: name,
            found: String::from_utf8_lossy(&header[..8]).into_owned(),
        });
    }
    let word = |range: std::ops::Range<usize>| -> [u8; 8] {
        let mut w = [0u8; 8];
        w.copy_from_slice(&header[range]);
        w
    };
    let mut v = [0u8; 4];
    v.copy_from_slice(&header[8..12]);
    let found_version = u32::from_le_bytes(v);
    if found_version != version {
        return Err(ContainerError::UnsupportedVersion {
            format: name,
            found: found_version,
            supported: version,
        });
    }
    let len = u64::from_le_bytes(word(12..20));
    if len != payload.len() as u64 {
        return Err(ContainerError::LengthMismatch {
            expected: len,
            found: payload.len() as u64,
        });
    }
    let sum = u64::from_le_bytes(word(20..28));
    let actual = fnv1a64(payload);
    if sum != actual {
        return Err(ContainerError::ChecksumMismatch {
            expected: sum,
            found: actual,
        });
    }
    Ok(payload)
}

/// Writes `bytes` to `path` through a temporary file and a rename, creating
/// parent folders, so a crash never leaves a half-written file.
///
/// # Errors
/// The underlying I/O error.
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)?;
    }
    let tmp = path.with_extension("tmp-write");
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MAGIC: &[u8; 8] = b"TESTFMT\0";

    #[test]
    fn round_trip() {
        let bytes = encode(MAGIC, 3, b"hello");
        assert_eq!(decode(&bytes, MAGIC, 3), Ok(&b"hello"[..]));
    }

    #[test]
    fn every_corruption_is_named() {
        let bytes = encode(MAGIC, 3, b"hello");
        assert!(matches!(
            decode(&bytes[..10], MAGIC, 3),
            Err(ContainerError::TooShort { .. })
        ));
        assert!(matches!(
            decode(&bytes, b"OTHERFMT", 3),
            Err(ContainerError::WrongMagic { .. })
        ));
        assert!(matches!(
            decode(&bytes, MAGIC, 4),
            Err(ContainerError::UnsupportedVersion {
                found: 3,
                supported: 4,
                ..
            })
        ));
        assert!(matches!(
            decode(&bytes[..bytes.len() - 1], MAGIC, 3),
            Err(ContainerError::LengthMismatch { .. })
        ));
        let mut flipped = bytes.clone();
        let last = flipped.len() - 1;
        flipped[last] ^= 1;
        assert!(matches!(
            decode(&flipped, MAGIC, 3),
            Err(ContainerError::ChecksumMismatch { .. })
        ));
    }
}
