//! Reading input files without being led astray: only a regular file is
//! read (a pipe, a device, a socket or a folder is refused before a byte
//! is taken, so `/dev/zero` or a FIFO cannot hang or exhaust a command),
//! and never more than a size stated for that kind of file.
//!
//! The file is opened without blocking (opening a FIFO with no writer
//! would otherwise wait forever), then checked by its open descriptor, so
//! nothing can be swapped in between the check and the read.

use std::io::Read;
use std::path::Path;

/// Kinds of input and the most bytes each may hold.
///
/// The limits are far above what the project writes (a 295,000-node
/// roadmap with 12.7 million edges is about 0.4 GB; a scene at the
/// collision crate's limits about 20 MB) and far below what the machine
/// it runs on can hold.
pub mod limits {
    /// Binary containers: datasets and roadmaps.
    pub const BINARY_BYTES: u64 = 8 << 30;
    /// TorchScript models and their folded weights.
    pub const MODEL_BYTES: u64 = 2 << 30;
    /// A dataset's JSON export.
    pub const DATASET_JSON_BYTES: u64 = 2 << 30;
    /// A scene, a world of boxes, a path file.
    pub const SCENE_BYTES: u64 = 64 << 20;
    /// A plan's path file.
    pub const PATH_BYTES: u64 = 256 << 20;
    /// Small JSON side files: an image state, a model card, a detector's
    /// chain, recipe or report, one KPDataGenerator label file.
    pub const SMALL_JSON_BYTES: u64 = 16 << 20;
    /// An encoded image (PNG, JPEG, ...), before decoding.
    pub const IMAGE_BYTES: u64 = 256 << 20;
    /// A recording's `timestamps.csv`.
    pub const TIMESTAMPS_BYTES: u64 = 64 << 20;
}

/// An error unless `meta` describes a regular file.
fn regular(meta: &std::fs::Metadata) -> std::io::Result<()> {
    let t = meta.file_type();
    if t.is_file() {
        return Ok(());
    }
    let what = if t.is_dir() {
        "a folder"
    } else {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            "a named pipe (FIFO)"
        } else if t.is_char_device() || t.is_block_device() {
            "a device"
        } else if t.is_socket() {
            "a socket"
        } else {
            "not a regular file"
        }
    };
    Err(std::io::Error::new(
        std::io::ErrorKind::InvalidInput,
        format!("is {what}, not a regular file; refusing to read it"),
    ))
}

/// Opens `path` for reading when it is (or links to) a regular file of at
/// most `max_bytes`, without blocking on a pipe.
///
/// # Errors
/// [`std::io::ErrorKind::InvalidInput`] for anything but a regular file,
/// or one larger than `max_bytes` (the messages do not repeat the path:
/// callers name it); other I/O errors as they come.
pub fn open_regular(path: &Path, max_bytes: u64) -> std::io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt;
    // A quick look first: a folder cannot be opened this way everywhere.
    regular(&std::fs::metadata(path)?)?;
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)?;
    // The descriptor's own verdict: what was opened is what is read.
    let meta = file.metadata()?;
    regular(&meta)?;
    if meta.len() > max_bytes {
        return Err(too_large(meta.len(), max_bytes));
    }
    Ok(file)
}

fn too_large(len: u64, max_bytes: u64) -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::InvalidInput,
        format!("is {len} bytes, more than the {max_bytes} this kind of file may hold"),
    )
}

/// Reads the whole of a regular file of at most `max_bytes`.
///
/// # Errors
/// As [`open_regular`]; also when the file grows past `max_bytes` while
/// it is read.
pub fn read_bounded(path: &Path, max_bytes: u64) -> std::io::Result<Vec<u8>> {
    let file = open_regular(path, max_bytes)?;
    let hint = file.metadata().map_or(0, |m| m.len());
    let mut bytes = Vec::with_capacity(usize::try_from(hint).unwrap_or(0));
    file.take(max_bytes.saturating_add(1))
        .read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max_bytes {
        return Err(too_large(bytes.len() as u64, max_bytes));
    }
    Ok(bytes)
}

/// As [`read_bounded`], as UTF-8 text.
///
/// # Errors
/// As [`read_bounded`]; [`std::io::ErrorKind::InvalidData`] for text that
/// is not UTF-8.
pub fn read_text_bounded(path: &Path, max_bytes: u64) -> std::io::Result<String> {
    let bytes = read_bounded(path, max_bytes)?;
    String::from_utf8(bytes).map_err(|e| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("is not UTF-8 text ({e})"),
        )
    })
}

/// The largest image side the project decodes, pixels: a frame of that
/// size is 200 MB of RGB; a header that claims more is refused before any
/// decoder allocates for it.
pub const MAX_IMAGE_SIDE_PX: u32 = 8_192;

/// The width and height an encoded image declares in its header, read
/// without decoding it: PNG, JPEG, BMP and the portable any-maps (PBM,
/// PGM, PPM).
///
/// # Errors
/// Another format, or a header that is cut short or gives no size, in
/// words.
pub fn image_size_from_header(bytes: &[u8]) -> Result<[u32; 2], String> {
    let be32 = |b: &[u8], i: usize| {
        b.get(i..i + 4)
            .map(|s| u32::from_be_bytes([s[0], s[1], s[2], s[3]]))
    };
    let le32 = |b: &[u8], i: usize| {
        b.get(i..i + 4)
            .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
    };
    let cut = || "the image's header is cut short".to_owned();
    if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        if bytes.get(12..16) != Some(b"IHDR") {
            return Err("a PNG whose first chunk is not its header (IHDR)".into());
        }
        return Ok([
            be32(bytes, 16).ok_or_else(cut)?,
            be32(bytes, 20).ok_or_else(cut)?,
        ]);
    }
    if bytes.starts_with(&[0xFF, 0xD8]) {
        return jpeg_size(bytes);
    }
    if bytes.starts_with(b"BM") {
        let header = le32(bytes, 14).ok_or_else(cut)?;
        if header == 12 {
            let le16 = |i: usize| {
                bytes
                    .get(i..i + 2)
                    .map(|s| u16::from_le_bytes([s[0], s[1]]))
            };
            return Ok([
                u32::from(le16(18).ok_or_else(cut)?),
                u32::from(le16(20).ok_or_else(cut)?),
            ]);
        }
        // Signed: a negative height is a top-down bitmap.
        let w = le32(bytes, 18).ok_or_else(cut)? as i32;
        let h = le32(bytes, 22).ok_or_else(cut)? as i32;
        return Ok([w.unsigned_abs(), h.unsigned_abs()]);
    }
    if bytes.len() >= 2 && bytes[0] == b'P' && (b'1'..=b'6').contains(&bytes[1]) {
        return pnm_size(&bytes[2..]);
    }
    Err("not a PNG, JPEG, BMP or PBM/PGM/PPM image".into())
}

/// A JPEG's size from its first frame header (SOF0-SOF15, less DHT, JPG
/// and DAC), walking the markers before it.
fn jpeg_size(bytes: &[u8]) -> Result<[u32; 2], String> {
    let mut i = 2;
    loop {
        // Fill bytes: any number of 0xFF before a marker.
        while bytes.get(i) == Some(&0xFF) && bytes.get(i + 1) == Some(&0xFF) {
            i += 1;
        }
        match (bytes.get(i), bytes.get(i + 1)) {
            (Some(0xFF), Some(&marker)) => {
                if marker == 0x01 || (0xD0..=0xD7).contains(&marker) {
                    i += 2;
                    continue;
                }
                if marker == 0xD9 || marker == 0xDA {
                    return Err("a JPEG with no frame header before its image data".into());
                }
                let len = bytes
                    .get(i + 2..i + 4)
                    .map(|s| usize::from(u16::from_be_bytes([s[0], s[1]])))
                    .ok_or("the JPEG's header is cut short")?;
                let is_sof =
                    (0xC0..=0xCF).contains(&marker) && ![0xC4, 0xC8, 0xCC].contains(&marker);
                if is_sof {
                    let s = bytes
                        .get(i + 5..i + 9)
                        .ok_or("the JPEG's frame header is cut short")?;
                    let h = u16::from_be_bytes([s[0], s[1]]);
                    let w = u16::from_be_bytes([s[2], s[3]]);
                    return Ok([u32::from(w), u32::from(h)]);
                }
                if len < 2 {
                    return Err(format!("a JPEG segment of length {len}"));
                }
                i += 2 + len;
            }
            _ => return Err("a JPEG whose markers break off before its frame header".into()),
        }
    }
}

/// A portable any-map's size: the two numbers after its magic, past
/// whitespace and `#` comments.
fn pnm_size(rest: &[u8]) -> Result<[u32; 2], String> {
    let mut numbers = [0u32; 2];
    let mut i = 0;
    for n in &mut numbers {
        loop {
            match rest.get(i) {
                Some(b'#') => {
                    while rest.get(i).is_some_and(|&c| c != b'\n') {
                        i += 1;
                    }
                }
                Some(c) if c.is_ascii_whitespace() => i += 1,
                _ => break,
            }
        }
        let start = i;
        while rest.get(i).is_some_and(u8::is_ascii_digit) {
            i += 1;
        }
        let digits = std::str::from_utf8(&rest[start..i]).unwrap_or("");
        *n = digits
            .parse()
            .map_err(|_| "a PBM/PGM/PPM header without a usable size".to_owned())?;
    }
    Ok(numbers)
}

/// Checks the size an encoded image declares before it is decoded: both
/// sides in 1..=[`MAX_IMAGE_SIDE_PX`].
///
/// # Errors
/// As [`image_size_from_header`], or a size out of range, in words.
pub fn check_image_header(bytes: &[u8]) -> Result<[u32; 2], String> {
    let [w, h] = image_size_from_header(bytes)?;
    if w == 0 || h == 0 || w > MAX_IMAGE_SIDE_PX || h > MAX_IMAGE_SIDE_PX {
        return Err(format!(
            "the image declares {w}x{h} pixels; at most {MAX_IMAGE_SIDE_PX} a side, at least 1, are read"
        ));
    }
    Ok([w, h])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_regular_file_within_its_limit_is_read() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("a.json");
        std::fs::write(&p, b"[1, 2]").expect("write");
        assert_eq!(read_bounded(&p, 6).expect("reads"), b"[1, 2]");
        assert_eq!(read_text_bounded(&p, 100).expect("reads"), "[1, 2]");
    }

    #[test]
    fn a_file_over_its_limit_is_refused_naming_both_sizes() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("a.json");
        std::fs::write(&p, b"[1, 2]").expect("write");
        let e = read_bounded(&p, 5).expect_err("too large");
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidInput);
        assert!(e.to_string().contains("6 bytes, more than the 5"), "{e}");
    }

    #[test]
    fn devices_and_folders_are_refused_before_reading() {
        for dev in ["/dev/zero", "/dev/urandom", "/dev/null"] {
            let e = read_bounded(Path::new(dev), 1 << 20).expect_err(dev);
            assert!(e.to_string().contains("a device"), "{dev}: {e}");
        }
        let dir = tempfile::tempdir().expect("tempdir");
        let e = read_bounded(dir.path(), 1 << 20).expect_err("a folder");
        assert!(e.to_string().contains("a folder"), "{e}");
    }

    #[test]
    fn a_fifo_without_a_writer_is_refused_at_once() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("fifo");
        // mkfifo(1), not libc's: the crate has no unsafe code.
        let made = std::process::Command::new("mkfifo")
            .arg(&p)
            .status()
            .expect("mkfifo runs");
        assert!(made.success(), "mkfifo {}", p.display());
        let t0 = std::time::Instant::now();
        let e = read_bounded(&p, 1 << 20).expect_err("a pipe");
        assert!(e.to_string().contains("named pipe"), "{e}");
        assert!(t0.elapsed() < std::time::Duration::from_secs(5));
    }

    #[test]
    fn a_link_to_a_regular_file_is_read() {
        let dir = tempfile::tempdir().expect("tempdir");
        let p = dir.path().join("a.json");
        std::fs::write(&p, b"{}").expect("write");
        let l = dir.path().join("link.json");
        std::os::unix::fs::symlink(&p, &l).expect("symlink");
        assert_eq!(read_bounded(&l, 10).expect("reads"), b"{}");
    }
    #[test]
    fn image_sizes_come_from_the_headers() {
        let mut png = b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR".to_vec();
        png.extend_from_slice(&30_000u32.to_be_bytes());
        png.extend_from_slice(&20u32.to_be_bytes());
        assert_eq!(image_size_from_header(&png), Ok([30_000, 20]));
        assert!(
            check_image_header(&png)
                .expect_err("too wide")
                .contains("30000x20")
        );
        // A JPEG: SOI, an APP0 segment, fill bytes, then SOF0.
        let mut jpeg = vec![0xFF, 0xD8, 0xFF, 0xE0, 0x00, 0x04, 0xAA, 0xBB, 0xFF, 0xFF];
        jpeg.extend_from_slice(&[0xC0, 0x00, 0x11, 0x08, 0x01, 0xE0, 0x02, 0x80]);
        assert_eq!(image_size_from_header(&jpeg), Ok([640, 480]));
        assert!(image_size_from_header(&[0xFF, 0xD8, 0xFF, 0xDA]).is_err());
        assert!(image_size_from_header(&jpeg[..12]).is_err());
        let mut bmp = b"BM".to_vec();
        bmp.resize(14, 0);
        bmp.extend_from_slice(&40u32.to_le_bytes());
        bmp.extend_from_slice(&640i32.to_le_bytes());
        bmp.extend_from_slice(&(-480i32).to_le_bytes());
        assert_eq!(image_size_from_header(&bmp), Ok([640, 480]));
        assert_eq!(
            image_size_from_header(b"P6\n# made here\n64 48\n255\n"),
            Ok([64, 48])
        );
        assert!(image_size_from_header(b"P6\n64").is_err());
        assert!(image_size_from_header(b"GIF89a").is_err());
        assert!(image_size_from_header(&png[..18]).is_err());
    }

    #[test]
    fn cut_or_hostile_headers_never_panic() {
        let seeds: [&[u8]; 4] = [b"\x89PNG\r\n\x1a\n", &[0xFF, 0xD8], b"BM", b"P5"];
        for seed in seeds {
            for extra in 0..40usize {
                let mut b = seed.to_vec();
                b.extend((0..extra).map(|i| (i * 37 % 256) as u8));
                let _ = image_size_from_header(&b);
                b.extend([0xFF; 8]);
                let _ = image_size_from_header(&b);
            }
        }
    }
}
