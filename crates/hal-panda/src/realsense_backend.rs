//! [`RealSenseCamera`] (feature `realsense`): an Intel RealSense colour
//! stream through `realsense-rust`: 640x480 RGB at 30 fps by default, the
//! device chosen by serial number, hardware timestamps, intrinsics and
//! distortion from the stream profile.
//!
//! With no camera attached, [`RealSenseCamera::open`] fails at once with
//! [`DeviceError::Unavailable`] naming what it looked for; a camera that
//! stops delivering fails [`FrameSource::next_frame`] after the frame
//! timeout instead of hanging.

use std::collections::HashSet;
use std::ffi::CString;
use std::time::Duration;

use realsense_rust::config::Config;
use realsense_rust::context::Context;
use realsense_rust::frame::{ColorFrame, FrameEx, PixelKind};
use realsense_rust::kind::{Rs2CameraInfo, Rs2Format, Rs2StreamKind, Rs2TimestampDomain};
use realsense_rust::pipeline::{ActivePipeline, FrameWaitError, InactivePipeline};

use kspace_types::{DeviceError, Distortion, Frame, FrameSource, FrameSourceInfo, Intrinsics};

/// Which RealSense stream to open.
#[derive(Debug, Clone, PartialEq)]
pub struct RealSenseConfig {
    /// The device's serial number; `None` takes the first camera found.
    pub serial: Option<String>,
    /// Colour stream width, pixels.
    pub width: u32,
    /// Colour stream height, pixels.
    pub height: u32,
    /// Frames per second.
    pub fps: u32,
    /// How long a capture waits for a frame before failing.
    pub frame_timeout: Duration,
}

impl Default for RealSenseConfig {
    fn default() -> Self {
        Self {
            serial: None,
            width: 640,
            height: 480,
            fps: 30,
            frame_timeout: Duration::from_millis(500),
        }
    }
}

/// A RealSense camera's colour stream. See the [module docs](self).
pub struct RealSenseCamera {
    pipeline: ActivePipeline,
    info: FrameSourceInfo,
    timeout: Duration,
    seq: u64,
}

fn unavailable(what: impl std::fmt::Display) -> DeviceError {
    DeviceError::Unavailable(format!("RealSense: {what}"))
}

impl RealSenseCamera {
    /// Every RealSense device attached: (name, serial number).
    ///
    /// # Errors
    /// When librealsense cannot make a context.
    pub fn list() -> Result<Vec<(String, String)>, DeviceError> {
        let ctx = Context::new().map_err(unavailable)?;
        Ok(devices(&ctx))
    }

    /// Opens the colour stream.
    ///
    /// # Errors
    /// [`DeviceError::Unavailable`] when no camera (or none with that
    /// serial) is attached or it cannot stream the size and rate asked for.
    pub fn open(cfg: &RealSenseConfig) -> Result<Self, DeviceError> {
        let ctx = Context::new().map_err(unavailable)?;
        let devices = devices(&ctx);
        let wanted = cfg
            .serial
            .as_deref()
            .map_or_else(|| "any camera".to_owned(), |s| format!("serial {s}"));
        let device = match &cfg.serial {
            None => devices.first(),
            Some(s) => devices.iter().find(|(_, serial)| serial == s),
        };
        let Some((name, serial)) = device.cloned() else {
            let seen = if devices.is_empty() {
                "no RealSense device is attached".to_owned()
            } else {
                format!(
                    "attached: {}",
                    devices
                        .iter()
                        .map(|(n, s)| format!("{n} serial {s}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            };
            return Err(unavailable(format!("looked for {wanted}; {seen}")));
        };
        let mut config = Config::new();
        let c_serial = CString::new(serial.clone()).map_err(unavailable)?;
        config
            .enable_device_from_serial(&c_serial)
            .map_err(unavailable)?
            .enable_stream(
                Rs2StreamKind::Color,
                None,
                cfg.width as usize,
                cfg.height as usize,
                Rs2Format::Rgb8,
                cfg.fps as usize,
            )
            .map_err(unavailable)?;
        let pipeline = InactivePipeline::try_from(&ctx)
            .map_err(unavailable)?
            .start(Some(config))
            .map_err(|e| {
                unavailable(format!(
                    "{name} serial {serial} cannot stream colour {}x{} RGB at {} fps: {e}",
                    cfg.width, cfg.height, cfg.fps
                ))
            })?;
        let mut cam = Self {
            pipeline,
            info: FrameSourceInfo {
                description: format!("{name} serial {serial}"),
                image_size_px: [cfg.width, cfg.height],
                intrinsics: None,
                distortion: None,
            },
            timeout: cfg.frame_timeout,
            seq: 0,
        };
        // Intrinsics come with the first frame's stream profile.
        if let Some(frame) = cam.wait_colour()? {
            if let Ok(i) = frame.stream_profile().intrinsics() {
                cam.info.intrinsics = Some(Intrinsics {
                    width: i.width() as u32,
                    height: i.height() as u32,
                    fx: f64::from(i.fx()),
                    fy: f64::from(i.fy()),
                    cx: f64::from(i.ppx()),
                    cy: f64::from(i.ppy()),
                });
                let d = i.distortion();
                cam.info.distortion = Some(Distortion {
                    model: format!("{:?}", d.model),
                    coeffs: d.coeffs.map(f64::from),
                });
            }
            if frame.timestamp_domain() != Rs2TimestampDomain::HardwareClock {
                tracing::warn!(
                    "RealSense frames carry {:?} timestamps, not the camera's hardware clock",
                    frame.timestamp_domain()
                );
            }
        }
        Ok(cam)
    }

    fn wait_colour(&mut self) -> Result<Option<ColorFrame>, DeviceError> {
        let frames = match self.pipeline.wait(Some(self.timeout)) {
            Ok(f) => f,
            Err(FrameWaitError::DidTimeoutBeforeFrameArrival) => {
                return Err(DeviceError::Fault(format!(
                    "RealSense: no frame within {} ms (camera stalled or unplugged)",
                    self.timeout.as_millis()
                )));
            }
            Err(e) => return Err(DeviceError::Fault(format!("RealSense: {e}"))),
        };
        Ok(frames.frames_of_type::<ColorFrame>().into_iter().next())
    }
}

/// Every device `ctx` sees: (name, serial number).
fn devices(ctx: &Context) -> Vec<(String, String)> {
    ctx.query_devices(HashSet::new())
        .iter()
        .map(|d| {
            let get = |i| {
                d.info(i)
                    .map_or_else(|| "?".to_owned(), |s| s.to_string_lossy().into_owned())
            };
            (get(Rs2CameraInfo::Name), get(Rs2CameraInfo::SerialNumber))
        })
        .collect()
}

impl FrameSource for RealSenseCamera {
    fn info(&self) -> FrameSourceInfo {
        self.info.clone()
    }

    fn next_frame(&mut self) -> Result<Option<Frame>, DeviceError> {
        let Some(f) = self.wait_colour()? else {
            return Err(DeviceError::Fault(
                "RealSense: a frame set without a colour frame".into(),
            ));
        };
        let (w, h) = (f.width(), f.height());
        let mut rgb = Vec::with_capacity(w * h * 3);
        for row in 0..h {
            for col in 0..w {
                // realsense-rust 1.3 reports an Rgb8 stream's pixels as the
                // Bgr8 variant, with r, g, b named right.
                match f.get(col, row) {
                    Some(PixelKind::Rgb8 { r, g, b } | PixelKind::Bgr8 { b, g, r }) => {
                        rgb.extend([*r, *g, *b]);
                    }
                    other => {
                        return Err(DeviceError::Fault(format!(
                            "RealSense: expected RGB8 pixels, got {other:?}"
                        )));
                    }
                }
            }
        }
        let t = f.timestamp() / 1000.0;
        let seq = f.frame_number();
        self.seq = seq;
        Frame::new(seq, t, w as u32, h as u32, rgb)
            .map(Some)
            .map_err(|e| DeviceError::Fault(format!("RealSense: {e}")))
    }
}
