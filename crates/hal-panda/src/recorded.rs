//! [`RecordedCamera`]: frames from a video file or a folder of images,
//! through OpenCV, with timestamps: the image path offline, on recordings
//! and in CI.
//!
//! * A video's frame times come from its container (OpenCV's
//!   `CAP_PROP_POS_MSEC`); where the container gives none that increase,
//!   from the frame number and its frame rate.
//! * A folder's images (`.png`, `.jpg`, `.jpeg`, `.bmp`) are read in name
//!   order. Their times come from `timestamps.csv` in the folder when it is
//!   there (lines `file,t_secs`; a header line is allowed), else from the
//!   frame number at [`RecordedCamera::DEFAULT_FPS`]. Every image must
//!   have the first one's size.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc, videoio};

use kspace_types::{DeviceError, Frame, FrameSource, FrameSourceInfo, input};

/// Frames from a recording: a video file or a folder of images, with
/// their times (from the container, `timestamps.csv`, or the frame rate).
pub struct RecordedCamera {
    input: Input,
    description: String,
    size: [u32; 2],
    fps: f64,
    seq: u64,
    last_t: f64,
}

enum Input {
    Video {
        cap: videoio::VideoCapture,
        /// The first frame, read at open to learn the size.
        first: Option<(Mat, f64)>,
    },
    Frames {
        files: Vec<PathBuf>,
        times: Option<Vec<f64>>,
    },
}

fn cv(what: &str, path: &Path) -> impl Fn(opencv::Error) -> DeviceError {
    let p = path.display().to_string();
    let what = what.to_owned();
    move |e| DeviceError::Fault(format!("{what} {p}: {e}"))
}

fn unavailable(path: &Path, why: impl std::fmt::Display) -> DeviceError {
    DeviceError::Unavailable(format!("{}: {why}", path.display()))
}

impl RecordedCamera {
    /// Frame rate assumed for an image folder with no `timestamps.csv`.
    pub const DEFAULT_FPS: f64 = 30.0;

    /// Opens a video file.
    ///
    /// # Errors
    /// [`DeviceError::Unavailable`] when the file is missing, OpenCV cannot
    /// decode it, or it holds no frame.
    pub fn open_video(path: &Path) -> Result<Self, DeviceError> {
        if !path.exists() {
            return Err(unavailable(path, "no such video file"));
        }
        // A pipe or a device would block OpenCV's reader: only a file.
        input::open_regular(path, u64::MAX).map_err(|e| unavailable(path, e))?;
        let name = path
            .to_str()
            .ok_or_else(|| unavailable(path, "the path is not UTF-8"))?;
        let mut cap = videoio::VideoCapture::from_file(name, videoio::CAP_ANY)
            .map_err(cv("opening video", path))?;
        if !cap.is_opened().map_err(cv("opening video", path))? {
            return Err(unavailable(
                path,
                "OpenCV cannot decode this video (unknown container or codec)",
            ));
        }
        let fps = cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
        let fps = if fps.is_finite() && fps > 0.0 {
            fps
        } else {
            Self::DEFAULT_FPS
        };
        let mut mat = Mat::default();
        if !cap.read(&mut mat).map_err(cv("reading video", path))? || mat.empty() {
            return Err(unavailable(path, "the video holds no frame"));
        }
        let t = cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(f64::NAN) / 1000.0;
        let size = mat_size(&mat);
        Ok(Self {
            description: format!(
                "video {} ({}x{}, {fps:.1} fps)",
                path.display(),
                size[0],
                size[1]
            ),
            input: Input::Video {
                cap,
                first: Some((mat, t)),
            },
            size,
            fps,
            seq: 0,
            last_t: f64::NEG_INFINITY,
        })
    }

    /// Opens a folder of images.
    ///
    /// # Errors
    /// [`DeviceError::Unavailable`] when the folder is missing or holds no
    /// image, or its `timestamps.csv` is malformed or misses an image;
    /// a fault when the first image cannot be read.
    pub fn open_frames(dir: &Path) -> Result<Self, DeviceError> {
        let files = image_files(dir)?;
        let csv = dir.join("timestamps.csv");
        // Present in any form, it must be a file that can be read: a pipe
        // there is an error, not a folder without times.
        let times = if csv.symlink_metadata().is_ok() {
            Some(read_times(&csv, &files)?)
        } else {
            None
        };
        let first = read_image(&files[0])?;
        let size = mat_size(&first);
        Ok(Self {
            description: format!(
                "{} images in {} ({}x{}, times {})",
                files.len(),
                dir.display(),
                size[0],
                size[1],
                if times.is_some() {
                    "from timestamps.csv".to_owned()
                } else {
                    format!("at {} fps", Self::DEFAULT_FPS)
                }
            ),
            input: Input::Frames { files, times },
            size,
            fps: Self::DEFAULT_FPS,
            seq: 0,
            last_t: f64::NEG_INFINITY,
        })
    }

    /// The time of the next video frame: the container's when it moves
    /// forward, else the frame number over the frame rate.
    fn video_time(&self, t_container: f64) -> f64 {
        if t_container.is_finite() && t_container > self.last_t {
            t_container
        } else {
            (self.seq as f64 / self.fps).max(self.last_t + 1.0 / self.fps)
        }
    }

    fn make_frame(&mut self, mat: &Mat, t: f64, what: &str) -> Result<Frame, DeviceError> {
        let size = mat_size(mat);
        if size != self.size {
            return Err(DeviceError::Fault(format!(
                "{what} is {}x{}, the recording started at {}x{}",
                size[0], size[1], self.size[0], self.size[1]
            )));
        }
        let rgb = bgr_to_rgb_bytes(mat).map_err(|e| DeviceError::Fault(format!("{what}: {e}")))?;
        let frame = Frame::new(self.seq, t, size[0], size[1], rgb)
            .map_err(|e| DeviceError::Fault(format!("{what}: {e}")))?;
        self.seq += 1;
        self.last_t = t;
        Ok(frame)
    }
}

impl FrameSource for RecordedCamera {
    fn info(&self) -> FrameSourceInfo {
        FrameSourceInfo {
            description: self.description.clone(),
            image_size_px: self.size,
            intrinsics: None,
            distortion: None,
        }
    }

    fn next_frame(&mut self) -> Result<Option<Frame>, DeviceError> {
        let what = format!("frame {}", self.seq);
        match &mut self.input {
            Input::Video { cap, first } => {
                let (mat, t) = match first.take() {
                    Some(f) => f,
                    None => {
                        let mut mat = Mat::default();
                        let ok = cap
                            .read(&mut mat)
                            .map_err(|e| DeviceError::Fault(format!("reading {what}: {e}")))?;
                        if !ok || mat.empty() {
                            return Ok(None);
                        }
                        let t = cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(f64::NAN) / 1000.0;
                        (mat, t)
                    }
                };
                let t = self.video_time(t);
                self.make_frame(&mat, t, &what).map(Some)
            }
            Input::Frames { files, times } => {
                let i = self.seq as usize;
                let Some(file) = files.get(i).cloned() else {
                    return Ok(None);
                };
                // A CSV's times are passed on as they are, out of order
                // or not: the consumer decides (a DetectingCamera drops
                // stale frames).
                let t = times.as_ref().map_or(i as f64 / self.fps, |t| t[i]);
                let mat = read_image(&file)?;
                let what = format!("image {}", file.display());
                self.make_frame(&mat, t, &what).map(Some)
            }
        }
    }
}

/// Reads one image file (anything OpenCV decodes) as a frame.
///
/// # Errors
/// A missing or undecodable file.
pub fn load_image(path: &Path) -> Result<Frame, DeviceError> {
    let mat = read_image(path)?;
    mat_to_frame(&mat, 0, 0.0).map_err(|e| DeviceError::Fault(format!("{}: {e}", path.display())))
}

/// A decoded OpenCV image (BGR, grey or BGRA) as a frame.
pub(crate) fn mat_to_frame(mat: &Mat, seq: u64, t_secs: f64) -> Result<Frame, String> {
    if mat.empty() {
        return Err("not an image OpenCV can read".into());
    }
    let s = mat_size(mat);
    let rgb = bgr_to_rgb_bytes(mat).map_err(|e| e.to_string())?;
    Frame::new(seq, t_secs, s[0], s[1], rgb).map_err(|e| e.to_string())
}

fn mat_size(m: &Mat) -> [u32; 2] {
    [m.cols().max(0) as u32, m.rows().max(0) as u32]
}

/// The images of a recording's folder, in name order: regular files, or
/// links to files inside the folder (a link that leads out of it is
/// refused, not followed).
fn image_files(dir: &Path) -> Result<Vec<PathBuf>, DeviceError> {
    let entries = std::fs::read_dir(dir).map_err(|e| unavailable(dir, e))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().and_then(|x| x.to_str()).is_some_and(|x| {
                ["png", "jpg", "jpeg", "bmp"].contains(&x.to_ascii_lowercase().as_str())
            })
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(unavailable(dir, "no .png, .jpg or .bmp images in it"));
    }
    let home = dir.canonicalize().map_err(|e| unavailable(dir, e))?;
    for f in &files {
        let is_link = f
            .symlink_metadata()
            .is_ok_and(|m| m.file_type().is_symlink());
        if is_link {
            let target = f.canonicalize().map_err(|e| unavailable(f, e))?;
            if !target.starts_with(&home) {
                return Err(unavailable(
                    f,
                    format!(
                        "a link to {}, outside the recording's folder; copy the image in instead",
                        target.display()
                    ),
                ));
            }
        }
    }
    Ok(files)
}

/// Reads and decodes one image file, its size checked from its header
/// before it is decoded.
fn read_image(path: &Path) -> Result<Mat, DeviceError> {
    decode_image_file(path).map_err(|e| DeviceError::Fault(format!("{}: {e}", path.display())))
}

/// [`read_image`]'s work, the reason in words without the path: a regular
/// file of at most [`input::limits::IMAGE_BYTES`], a PNG, JPEG, BMP or
/// PNM whose header declares at most [`input::MAX_IMAGE_SIDE_PX`] a side,
/// decoded as BGR.
pub(crate) fn decode_image_file(path: &Path) -> Result<Mat, String> {
    let bytes = input::read_bounded(path, input::limits::IMAGE_BYTES).map_err(|e| e.to_string())?;
    input::check_image_header(&bytes)?;
    let m = imgcodecs::imdecode(
        &opencv::core::Vector::<u8>::from_slice(&bytes),
        imgcodecs::IMREAD_COLOR,
    )
    .map_err(|e| format!("decoding the image: {e}"))?;
    if m.empty() {
        return Err("not an image OpenCV can read".into());
    }
    Ok(m)
}

fn bgr_to_rgb_bytes(bgr: &Mat) -> opencv::Result<Vec<u8>> {
    let mut rgb = Mat::default();
    let code = match bgr.channels() {
        1 => imgproc::COLOR_GRAY2RGB,
        4 => imgproc::COLOR_BGRA2RGB,
        _ => imgproc::COLOR_BGR2RGB,
    };
    imgproc::cvt_color_def(bgr, &mut rgb, code)?;
    let rgb = if rgb.is_continuous() {
        rgb
    } else {
        rgb.try_clone()?
    };
    Ok(rgb.data_bytes()?.to_vec())
}

/// Reads `file,t_secs` lines; every image needs a finite time.
fn read_times(csv: &Path, files: &[PathBuf]) -> Result<Vec<f64>, DeviceError> {
    let text = input::read_bounded(csv, input::limits::TIMESTAMPS_BYTES)
        .map_err(|e| unavailable(csv, e))?;
    let mut reader = ::csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(::csv::Trim::All)
        .from_reader(text.as_slice());
    let mut by_name = HashMap::new();
    for (n, record) in reader.records().enumerate() {
        let record = record.map_err(|e| unavailable(csv, e))?;
        let line = record
            .position()
            .map_or(n as u64 + 1, ::csv::Position::line);
        if record.iter().all(str::is_empty)
            || (n == 0
                && record
                    .get(0)
                    .is_some_and(|f| f.to_ascii_lowercase().starts_with("file")))
        {
            continue;
        }
        let (Some(name), Some(t), None) = (record.get(0), record.get(1), record.get(2)) else {
            return Err(unavailable(
                csv,
                format!("line {line}: expected `file,t_secs`"),
            ));
        };
        let t: f64 = t.parse().map_err(|_| {
            unavailable(csv, format!("line {line}: {t:?} is not a time in seconds"))
        })?;
        if !t.is_finite() {
            return Err(unavailable(
                csv,
                format!("line {line}: time {t} is not finite"),
            ));
        }
        by_name.insert(name.to_owned(), t);
    }
    files
        .iter()
        .map(|f| {
            let name = f.file_name().and_then(|n| n.to_str()).unwrap_or_default();
            by_name
                .get(name)
                .copied()
                .ok_or_else(|| unavailable(csv, format!("no time for {name}")))
        })
        .collect()
}

/// Writes an image through [`kspace_types::container::write_atomic`] (a
/// unique temporary, a rename, only over a regular file), in the format
/// its extension names (PNG without one).
///
/// # Errors
/// When OpenCV cannot encode it, and the write's I/O errors; neither names
/// the path (callers do).
pub fn write_image(path: &Path, img: &Mat) -> std::io::Result<()> {
    let ext = path.extension().map_or_else(
        || ".png".to_owned(),
        |e| format!(".{}", e.to_string_lossy()),
    );
    kspace_types::container::write_atomic(path, &encode_image(&ext, img)?)
}

/// An image encoded in memory in the format `ext` names (`".png"`,
/// `".jpg"`), for sending rather than saving.
///
/// # Errors
/// When OpenCV cannot encode it in that format.
pub fn encode_image(ext: &str, img: &Mat) -> std::io::Result<Vec<u8>> {
    let mut buf = opencv::core::Vector::<u8>::new();
    match imgcodecs::imencode_def(ext, img, &mut buf) {
        Ok(true) => Ok(buf.to_vec()),
        Ok(false) => Err(std::io::Error::other(format!(
            "OpenCV could not encode a {ext} image"
        ))),
        Err(e) => Err(std::io::Error::other(e.to_string())),
    }
}

/// Writes frames as an MJPEG AVI video (OpenCV's built-in writer, no codec
/// library needed): for recording runs and for tests.
///
/// # Errors
/// When OpenCV cannot open the file for writing or a frame has another size.
pub fn write_video(path: &Path, fps: f64, frames: &[Frame]) -> Result<(), DeviceError> {
    let Some(first) = frames.first() else {
        return Err(DeviceError::Fault("no frames to write".into()));
    };
    let name = path
        .to_str()
        .ok_or_else(|| DeviceError::Fault(format!("{}: the path is not UTF-8", path.display())))?;
    let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').map_err(cv("writing", path))?;
    let size = opencv::core::Size::new(first.width() as i32, first.height() as i32);
    let mut w = videoio::VideoWriter::new_with_backend(
        name,
        videoio::CAP_OPENCV_MJPEG,
        fourcc,
        fps,
        size,
        true,
    )
    .map_err(cv("writing", path))?;
    if !w.is_opened().map_err(cv("writing", path))? {
        return Err(DeviceError::Fault(format!(
            "{}: OpenCV cannot write an MJPEG video here",
            path.display()
        )));
    }
    for (i, f) in frames.iter().enumerate() {
        if [f.width(), f.height()] != [first.width(), first.height()] {
            return Err(DeviceError::Fault(format!("frame {i} has another size")));
        }
        let mat = frame_to_bgr(f).map_err(cv("converting frame for", path))?;
        w.write(&mat).map_err(cv("writing", path))?;
    }
    w.release().map_err(cv("closing", path))
}

/// A frame as an OpenCV BGR image.
///
/// # Errors
/// When OpenCV fails.
pub fn frame_to_bgr(f: &Frame) -> opencv::Result<Mat> {
    let flat = Mat::from_slice(f.rgb())?;
    let rgb = flat.reshape(3, f.height() as i32)?;
    let mut bgr = Mat::default();
    imgproc::cvt_color_def(&rgb, &mut bgr, imgproc::COLOR_RGB2BGR)?;
    Ok(bgr)
}
