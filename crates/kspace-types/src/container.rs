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
    let (payload, sum) = decode_unverified(bytes, magic, version)?;
    verify(payload, sum)?;
    Ok(payload)
}

/// [`decode`] but for the checksum: the payload and the checksum its
/// header records, for a reader that verifies it ([`verify`]) while it
/// decodes (a large file's checksum takes a quarter of a second). Nothing
/// decoded may be used before the checksum is verified.
///
/// # Errors
/// [`decode`]'s, but for the checksum mismatch.
pub fn decode_unverified<'a>(
    bytes: &'a [u8],
    magic: &[u8; 8],
    version: u32,
) -> Result<(&'a [u8], u64), ContainerError> {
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
    Ok((payload, u64::from_le_bytes(word(20..28))))
}

/// Checks a payload against the checksum its header records.
///
/// # Errors
/// [`ContainerError::ChecksumMismatch`].
pub fn verify(payload: &[u8], sum: u64) -> Result<(), ContainerError> {
    let actual = fnv1a64(payload);
    if sum == actual {
        Ok(())
    } else {
        Err(ContainerError::ChecksumMismatch {
            expected: sum,
            found: actual,
        })
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename, creating
/// parent folders, so a crash never leaves a half-written file.
///
/// The temporary file has a unique name beside `path` (two commands writing
/// next to each other cannot swap contents), and is synced before the
/// rename. Only a regular file is replaced: a folder, a device, a pipe, a
/// socket or a symbolic link at `path` is an error, and is left as it was.
///
/// # Errors
/// The underlying I/O error; [`std::io::ErrorKind::InvalidInput`] when
/// `path` holds something other than a regular file.
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, |tmp| std::fs::write(tmp, bytes))
}

/// As [`write_atomic`], for writers that want a path of their own (a
/// TorchScript save, an image encoder): `write` fills the temporary file
/// at the path it is given, which is then synced and renamed onto `path`.
/// On any error the temporary file is removed.
///
/// # Errors
/// As [`write_atomic`], and whatever `write` returns.
pub fn write_atomic_with(
    path: &std::path::Path,
    write: impl FnOnce(&std::path::Path) -> std::io::Result<()>,
) -> std::io::Result<()> {
    refuse_non_regular(path)?;
    let parent = match path.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(parent) => {
            std::fs::create_dir_all(parent)?;
            parent
        }
        None => std::path::Path::new("."),
    };
    let name = path
        .file_name()
        .map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
    // A replaced file keeps its permissions; a new one gets rw-r--r--
    // (a temporary file would otherwise leave it readable by its owner only).
    let mode = std::fs::metadata(path).map_or(0o644, |m| {
        use std::os::unix::fs::PermissionsExt;
        m.permissions().mode() & 0o7777
    });
    // The extension is kept (".name.XXXXXX.png"): image encoders choose
    // their format by it.
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    let tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}."))
        .suffix(&format!(".tmp{ext}"))
        .permissions(std::os::unix::fs::PermissionsExt::from_mode(mode))
        .tempfile_in(parent)?;
    write(tmp.path())?;
    std::fs::File::open(tmp.path())?.sync_all()?;
    // Checked again just before the rename: something may have appeared.
    refuse_non_regular(path)?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

/// An error unless `path` is absent or a regular file.
///
/// # Errors
/// [`std::io::ErrorKind::InvalidInput`] naming what is there; other I/O
/// errors as they come.
pub fn refuse_non_regular(path: &std::path::Path) -> std::io::Result<()> {
    let meta = match std::fs::symlink_metadata(path) {
        Ok(meta) => meta,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e),
    };
    let t = meta.file_type();
    if t.is_file() {
        return Ok(());
    }
    let what = if t.is_dir() {
        "a folder"
    } else if t.is_symlink() {
        "a symbolic link"
    } else {
        "not a regular file (a device, pipe or socket)"
    };
    Err(std::io::Error::new(
        std::io::ErrorKind::InvalidInput,
        format!("{} is {what}; refusing to replace it", path.display()),
    ))
}

/// An error when an output would replace one of the command's inputs
/// (the same file, by device and inode, whatever the path spelling).
/// Outputs that do not exist yet never clash.
///
/// # Errors
/// [`std::io::ErrorKind::InvalidInput`] naming both paths.
pub fn refuse_overwriting_inputs(
    inputs: &[impl AsRef<std::path::Path>],
    outputs: &[impl AsRef<std::path::Path>],
) -> std::io::Result<()> {
    use std::os::unix::fs::MetadataExt;
    let id = |p: &std::path::Path| std::fs::metadata(p).ok().map(|m| (m.dev(), m.ino()));
    for out in outputs.iter().map(AsRef::as_ref) {
        let Some(out_id) = id(out) else { continue };
        if let Some(input) = inputs
            .iter()
            .map(AsRef::as_ref)
            .find(|i| id(i) == Some(out_id))
        {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!(
                    "the output {} is the input {}; write it elsewhere",
                    out.display(),
                    input.display()
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_atomic_replaces_only_regular_files_and_leaves_no_temporary() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().expect("tempdir");
        let out = dir.path().join("sub/out.json");
        write_atomic(&out, b"one").expect("writes");
        assert_eq!(std::fs::read(&out).expect("read"), b"one");
        let mode = std::fs::metadata(&out).expect("meta").permissions().mode() & 0o777;
        assert_eq!(mode, 0o644);
        std::fs::set_permissions(&out, std::fs::Permissions::from_mode(0o600)).expect("chmod");
        write_atomic(&out, b"two").expect("replaces");
        assert_eq!(std::fs::read(&out).expect("read"), b"two");
        let mode = std::fs::metadata(&out).expect("meta").permissions().mode() & 0o777;
        assert_eq!(mode, 0o600, "a replaced file keeps its mode");
        let names: Vec<_> = std::fs::read_dir(dir.path().join("sub"))
            .expect("lists")
            .map(|e| e.expect("entry").file_name())
            .collect();
        assert_eq!(names, ["out.json"], "no temporary left behind");

        // A folder, a link and a device are left alone.
        let folder = dir.path().join("folder");
        std::fs::create_dir(&folder).expect("mkdir");
        let e = write_atomic(&folder, b"x").expect_err("must fail");
        assert!(e.to_string().contains("a folder"), "{e}");
        let link = dir.path().join("link");
        std::os::unix::fs::symlink(&out, &link).expect("symlink");
        let e = write_atomic(&link, b"x").expect_err("must fail");
        assert!(e.to_string().contains("symbolic link"), "{e}");
        assert_eq!(std::fs::read(&out).expect("read"), b"two");
        let e = write_atomic(std::path::Path::new("/dev/null"), b"x").expect_err("must fail");
        assert!(e.to_string().contains("not a regular file"), "{e}");
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput);
    }

    #[test]
    fn concurrent_writers_beside_each_other_keep_their_own_contents() {
        let dir = tempfile::tempdir().expect("tempdir");
        std::thread::scope(|s| {
            for i in 0..8 {
                let dir = dir.path();
                s.spawn(move || {
                    // Same stem, so the old fixed temporary name
                    // (`a.tmp-write`) was shared between them.
                    let path = dir.join(format!("a.{i}"));
                    for _ in 0..50 {
                        write_atomic(&path, format!("{i}").repeat(1000).as_bytes())
                            .expect("writes");
                    }
                });
            }
        });
        for i in 0..8 {
            let text = std::fs::read_to_string(dir.path().join(format!("a.{i}"))).expect("read");
            assert_eq!(text, format!("{i}").repeat(1000));
        }
    }

    #[test]
    fn an_output_that_is_an_input_is_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        let input = dir.path().join("in.json");
        std::fs::write(&input, b"{}").expect("write");
        let spelt_otherwise = dir.path().join(".").join("in.json");
        let e = refuse_overwriting_inputs(&[&input], &[&spelt_otherwise]).expect_err("must fail");
        assert!(e.to_string().contains("is the input"), "{e}");
        let hard = dir.path().join("hard.json");
        std::fs::hard_link(&input, &hard).expect("link");
        assert!(refuse_overwriting_inputs(&[&input], &[&hard]).is_err());
        let other = dir.path().join("out.json");
        refuse_overwriting_inputs(&[&input], &[&other]).expect("absent output");
        std::fs::write(&other, b"{}").expect("write");
        refuse_overwriting_inputs(&[&input], &[&other]).expect("a different file");
    }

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
