//! [`CameraSpec`]: which camera a command watches the arm with (`sim`,
//! `realsense[:SERIAL]`, `video:FILE`, `frames:DIR`), and
//! [`CameraSpec::open_frames`] for the ones that give pictures.

use std::path::PathBuf;

use kspace_types::{DeviceError, FrameSource};

/// A camera named on the command line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CameraSpec {
    /// The simulator's own camera (keypoints straight from the simulated
    /// arm).
    Sim,
    /// The simulator's rendered camera: pictures of the simulated arm
    /// (needs a keypoint detector).
    SimRgb,
    /// An Intel RealSense camera, optionally by serial number (feature
    /// `realsense`).
    RealSense(Option<String>),
    /// A video file, replayed.
    Video(PathBuf),
    /// A folder of images, replayed in name order.
    Frames(PathBuf),
}

impl std::str::FromStr for CameraSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.split_once(':') {
            None if s == "sim" => Ok(Self::Sim),
            None if s == "sim-rgb" => Ok(Self::SimRgb),
            None if s == "realsense" => Ok(Self::RealSense(None)),
            Some(("realsense", serial)) if !serial.is_empty() => {
                Ok(Self::RealSense(Some(serial.to_owned())))
            }
            Some(("video", file)) if !file.is_empty() => Ok(Self::Video(file.into())),
            Some(("frames", dir)) if !dir.is_empty() => Ok(Self::Frames(dir.into())),
            _ => Err(format!(
                "unknown camera {s:?}: use `sim`, `sim-rgb`, `realsense`, `realsense:SERIAL`, `video:FILE` or `frames:DIR`"
            )),
        }
    }
}

impl std::fmt::Display for CameraSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Sim => f.write_str("sim"),
            Self::SimRgb => f.write_str("sim-rgb"),
            Self::RealSense(None) => f.write_str("realsense"),
            Self::RealSense(Some(s)) => write!(f, "realsense:{s}"),
            Self::Video(p) => write!(f, "video:{}", p.display()),
            Self::Frames(p) => write!(f, "frames:{}", p.display()),
        }
    }
}

impl CameraSpec {
    /// Whether the camera gives pictures (so keypoints need a detector).
    pub fn gives_frames(&self) -> bool {
        !matches!(self, Self::Sim)
    }

    /// Opens a camera that gives pictures.
    ///
    /// # Errors
    /// [`DeviceError::Unavailable`] for `sim` (it gives keypoints, not
    /// pictures), for `realsense` in a build without feature `realsense`,
    /// and when the camera or recording cannot be opened.
    pub fn open_frames(&self) -> Result<Box<dyn FrameSource>, DeviceError> {
        match self {
            Self::Sim => Err(DeviceError::Unavailable(
                "the simulated camera gives keypoints, not pictures".into(),
            )),
            Self::SimRgb => Err(DeviceError::Unavailable(
                "the rendered camera belongs to a simulator: open it with render::RenderedSim"
                    .into(),
            )),
            Self::Video(p) => open_recording(p, true),
            Self::Frames(p) => open_recording(p, false),
            Self::RealSense(serial) => open_realsense(serial.as_deref()),
        }
    }
}

#[cfg(feature = "recorded")]
fn open_recording(
    path: &std::path::Path,
    video: bool,
) -> Result<Box<dyn FrameSource>, DeviceError> {
    Ok(Box::new(if video {
        crate::RecordedCamera::open_video(path)?
    } else {
        crate::RecordedCamera::open_frames(path)?
    }))
}

#[cfg(not(feature = "recorded"))]
fn open_recording(path: &std::path::Path, _: bool) -> Result<Box<dyn FrameSource>, DeviceError> {
    Err(DeviceError::Unavailable(format!(
        "{}: this build reads no recordings; enable hal-panda's feature `recorded` (OpenCV)",
        path.display()
    )))
}

#[cfg(feature = "realsense")]
fn open_realsense(serial: Option<&str>) -> Result<Box<dyn FrameSource>, DeviceError> {
    let cfg = crate::RealSenseConfig {
        serial: serial.map(str::to_owned),
        ..crate::RealSenseConfig::default()
    };
    Ok(Box::new(crate::RealSenseCamera::open(&cfg)?))
}

#[cfg(not(feature = "realsense"))]
fn open_realsense(_: Option<&str>) -> Result<Box<dyn FrameSource>, DeviceError> {
    Err(DeviceError::Unavailable(
        "this build has no RealSense backend; rebuild with `--features realsense` (librealsense2: `cargo xtask setup --realsense`)".into(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_and_print_back() {
        for s in [
            "sim",
            "realsense",
            "realsense:0123",
            "video:a/b.avi",
            "frames:dir",
        ] {
            let spec: CameraSpec = s.parse().unwrap();
            assert_eq!(spec.to_string(), s);
        }
        for bad in ["", "video:", "webcam", "realsense:", "frames"] {
            assert!(bad.parse::<CameraSpec>().is_err(), "{bad}");
        }
    }
}
