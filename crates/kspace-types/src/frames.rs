//! Cameras that give pictures, not keypoints: [`Frame`], [`FrameSource`]
//! (a RealSense camera, a recording), [`KeypointDetector`] (pixels to
//! keypoints) and [`DetectingCamera`], which joins the two into a
//! [`KeypointCamera`] and drops stale or out-of-order frames by their
//! timestamps.

use serde::{Deserialize, Serialize};

use crate::{DeviceError, Intrinsics, KeypointCamera, Observation, TypesError};

/// One colour picture: RGB, 8 bits a channel, rows top to bottom with no
/// padding, and the time the camera took it.
///
/// **Invariant:** `rgb.len() == width * height * 3`, both sides > 0,
/// `t_secs` finite. Checked by [`Frame::new`].
#[derive(Clone, PartialEq)]
pub struct Frame {
    seq: u64,
    t_secs: f64,
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

impl std::fmt::Debug for Frame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Frame")
            .field("seq", &self.seq)
            .field("t_secs", &self.t_secs)
            .field("width", &self.width)
            .field("height", &self.height)
            .finish_non_exhaustive()
    }
}

impl Frame {
    /// A frame from packed RGB bytes.
    ///
    /// # Errors
    /// [`TypesError::InvalidFrame`] for an empty size, a byte count that
    /// does not match it, or a non-finite time.
    pub fn new(
        seq: u64,
        t_secs: f64,
        width: u32,
        height: u32,
        rgb: Vec<u8>,
    ) -> Result<Self, TypesError> {
        let bad = |reason: String| Err(TypesError::InvalidFrame { reason });
        if width == 0 || height == 0 {
            return bad(format!("empty size {width}x{height}"));
        }
        let expected = u64::from(width) * u64::from(height) * 3;
        if rgb.len() as u64 != expected {
            return bad(format!(
                "{width}x{height} RGB needs {expected} bytes, got {}",
                rgb.len()
            ));
        }
        if !t_secs.is_finite() {
            return bad(format!("timestamp {t_secs} is not finite"));
        }
        Ok(Self {
            seq,
            t_secs,
            width,
            height,
            rgb,
        })
    }

    /// The source's frame counter (gaps mean dropped frames).
    pub fn seq(&self) -> u64 {
        self.seq
    }
    /// Capture time, seconds on the source's clock.
    pub fn t_secs(&self) -> f64 {
        self.t_secs
    }
    /// Width, pixels.
    pub fn width(&self) -> u32 {
        self.width
    }
    /// Height, pixels.
    pub fn height(&self) -> u32 {
        self.height
    }
    /// The packed RGB bytes.
    pub fn rgb(&self) -> &[u8] {
        &self.rgb
    }
    /// The pixel at column `x`, row `y`, or `None` outside the picture.
    pub fn pixel(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = (y as usize * self.width as usize + x as usize) * 3;
        Some([self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]])
    }
    /// Takes the bytes out.
    pub fn into_rgb(self) -> Vec<u8> {
        self.rgb
    }
}

/// Lens distortion as the camera reports it (RealSense: Brown-Conrady or
/// its inverse; OpenCV order k1, k2, p1, p2, k3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Distortion {
    /// The model's name as the device gives it.
    pub model: String,
    /// Its five coefficients.
    pub coeffs: [f64; 5],
}

/// What a picture source knows about its optics. Vision-only planning
/// needs none of it; it is printed, and recorded with datasets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameSourceInfo {
    /// Which source, in words (`"RealSense D435I serial 1234"`,
    /// `"video run.avi, 30 fps"`).
    pub description: String,
    /// Width and height of its pictures, pixels.
    pub image_size_px: [u32; 2],
    /// Pinhole intrinsics, when the source knows them.
    pub intrinsics: Option<Intrinsics>,
    /// Lens distortion, when the source knows it.
    pub distortion: Option<Distortion>,
}

/// A camera or recording that yields colour frames.
pub trait FrameSource {
    /// What the source is and what it knows of its optics.
    fn info(&self) -> FrameSourceInfo;

    /// Waits for the next frame. `Ok(None)` when a recording has ended.
    ///
    /// # Errors
    /// A device fault, no frame within the source's timeout, an unreadable
    /// file.
    fn next_frame(&mut self) -> Result<Option<Frame>, DeviceError>;
}

impl<F: FrameSource + ?Sized> FrameSource for Box<F> {
    fn info(&self) -> FrameSourceInfo {
        (**self).info()
    }
    fn next_frame(&mut self) -> Result<Option<Frame>, DeviceError> {
        (**self).next_frame()
    }
}

/// The latest frame a [`TeeFrames`] passed on, for whoever wants to show
/// it while the controller owns the camera. Cheap to clone (shared).
#[derive(Debug, Clone, Default)]
pub struct LatestFrame(std::sync::Arc<std::sync::Mutex<Option<(u64, Frame)>>>);

impl LatestFrame {
    /// Nothing seen yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// The latest frame and how many frames had passed when it did (1 for
    /// the first), if any has.
    pub fn get(&self) -> Option<(u64, Frame)> {
        self.0
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }

    fn put(&self, frame: &Frame) {
        let mut slot = self
            .0
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let n = slot.as_ref().map_or(0, |(n, _)| *n) + 1;
        *slot = Some((n, frame.clone()));
    }
}

/// A frame source that passes every frame on unchanged and keeps a copy
/// of the latest in a [`LatestFrame`]: a page or a recorder sees what the
/// controller sees without taking frames from it.
pub struct TeeFrames<F> {
    source: F,
    latest: LatestFrame,
}

impl<F: FrameSource> TeeFrames<F> {
    /// Tees `source` into `latest`.
    pub fn new(source: F, latest: LatestFrame) -> Self {
        Self { source, latest }
    }
}

impl<F: FrameSource> FrameSource for TeeFrames<F> {
    fn info(&self) -> FrameSourceInfo {
        self.source.info()
    }
    fn next_frame(&mut self) -> Result<Option<Frame>, DeviceError> {
        let f = self.source.next_frame()?;
        if let Some(frame) = &f {
            self.latest.put(frame);
        }
        Ok(f)
    }
}

/// One keypoint found in a frame (serialised as `{"px": [x, y],
/// "confidence": c}`).
#[derive(
    Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
pub struct Detection {
    /// Position, pixels.
    pub px: [f64; 2],
    /// The detector's confidence, 0..1.
    pub confidence: f64,
}

/// Finds the robot's keypoints in a frame: the seam where a trained model
/// (or anything else that looks at pixels) plugs in.
pub trait KeypointDetector {
    /// Number of keypoints it reports, in order along the arm.
    fn n_keypoints(&self) -> usize;

    /// Each keypoint's position and confidence in `frame`, or `None` where
    /// it was not found.
    ///
    /// # Errors
    /// The model failed, or the frame is not a size it takes.
    fn detect(&mut self, frame: &Frame) -> Result<Vec<Option<Detection>>, crate::BoxError>;
}

impl<D: KeypointDetector + ?Sized> KeypointDetector for Box<D> {
    fn n_keypoints(&self) -> usize {
        (**self).n_keypoints()
    }
    fn detect(&mut self, frame: &Frame) -> Result<Vec<Option<Detection>>, crate::BoxError> {
        (**self).detect(frame)
    }
}

/// Counts of what a [`DetectingCamera`] threw away.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameDrops {
    /// Frames whose time was not after the previous frame's.
    pub out_of_order: u64,
    /// Detections under the confidence threshold, or non-finite.
    pub weak_detections: u64,
    /// Frames the source's counter says it skipped.
    pub skipped_by_source: u64,
}

/// A [`FrameSource`] and a [`KeypointDetector`] seen as a
/// [`KeypointCamera`]: each capture takes the next frame that is newer than
/// the last one (stale and out-of-order frames are dropped and counted),
/// runs the detector, and reports keypoints under `min_confidence` or with
/// a non-finite position as missing.
pub struct DetectingCamera<F, D> {
    source: F,
    detector: D,
    min_confidence: f64,
    max_stale: usize,
    last: Option<(u64, f64)>,
    last_seq_seen: Option<u64>,
    first_t: Option<f64>,
    drops: FrameDrops,
}

impl<F: FrameSource, D: KeypointDetector> DetectingCamera<F, D> {
    /// Joins `source` and `detector`; keypoints under `min_confidence`
    /// count as missing. At most 30 stale frames in a row are dropped
    /// before a capture fails.
    pub fn new(source: F, detector: D, min_confidence: f64) -> Self {
        Self {
            source,
            detector,
            min_confidence,
            max_stale: 30,
            last: None,
            last_seq_seen: None,
            first_t: None,
            drops: FrameDrops::default(),
        }
    }

    /// What was dropped so far.
    pub fn drops(&self) -> FrameDrops {
        self.drops
    }

    /// The frame source.
    pub fn source(&self) -> &F {
        &self.source
    }

    /// The frame source, mutably.
    pub fn source_mut(&mut self) -> &mut F {
        &mut self.source
    }

    /// The next frame newer than the previous one.
    fn next_fresh(&mut self) -> Result<Frame, DeviceError> {
        for _ in 0..=self.max_stale {
            let Some(frame) = self.source.next_frame()? else {
                return Err(DeviceError::Ended);
            };
            if let Some(seen) = self.last_seq_seen.replace(frame.seq()) {
                self.drops.skipped_by_source += frame.seq().saturating_sub(seen + 1);
            }
            if let Some((seq, t)) = self.last
                && frame.t_secs() <= t
            {
                self.drops.out_of_order += 1;
                tracing::debug!(
                    "dropped frame {} at {:.4} s: not after frame {seq} at {t:.4} s",
                    frame.seq(),
                    frame.t_secs()
                );
                continue;
            }
            self.last = Some((frame.seq(), frame.t_secs()));
            return Ok(frame);
        }
        Err(DeviceError::Fault(format!(
            "{} frames in a row were not newer than frame at {:.4} s: the camera's clock is stuck",
            self.max_stale + 1,
            self.last.map_or(f64::NAN, |l| l.1)
        )))
    }
}

impl<F: FrameSource, D: KeypointDetector> KeypointCamera for DetectingCamera<F, D> {
    fn n_keypoints(&self) -> usize {
        self.detector.n_keypoints()
    }

    fn image_size_px(&self) -> [u32; 2] {
        self.source.info().image_size_px
    }

    fn capture(&mut self) -> Result<Observation, DeviceError> {
        let frame = self.next_fresh()?;
        let n = self.detector.n_keypoints();
        let found = self
            .detector
            .detect(&frame)
            .map_err(|e| DeviceError::Fault(format!("keypoint detector: {e}")))?;
        if found.len() != n {
            return Err(DeviceError::Fault(format!(
                "keypoint detector promised {n} keypoints and returned {}",
                found.len()
            )));
        }
        let keypoints_px = found
            .into_iter()
            .map(|d| {
                let d = d?;
                let ok = d.px.iter().all(|v| v.is_finite())
                    && d.confidence.is_finite()
                    && d.confidence >= self.min_confidence;
                if !ok {
                    self.drops.weak_detections += 1;
                }
                ok.then_some(d.px)
            })
            .collect();
        let t0 = *self.first_t.get_or_insert(frame.t_secs());
        Ok(Observation {
            t_secs: frame.t_secs() - t0,
            keypoints_px,
        })
    }
}

/// A source that is also the robot (a simulator that renders itself) makes
/// its `DetectingCamera` the robot too.
impl<F: FrameSource + crate::VelocityRobot, D: KeypointDetector> crate::VelocityRobot
    for DetectingCamera<F, D>
{
    fn n_joints(&self) -> usize {
        self.source.n_joints()
    }
    fn joint_ids(&self) -> Vec<usize> {
        self.source.joint_ids()
    }
    fn limits(&self) -> crate::JointLimits {
        self.source.limits()
    }
    fn set_velocity_target(&mut self, qdot_rad_s: &[f64]) -> Result<(), DeviceError> {
        self.source.set_velocity_target(qdot_rad_s)
    }
    fn advance(&mut self, duration_secs: f64) -> Result<(), DeviceError> {
        self.source.advance(duration_secs)
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        self.source.stop()
    }
}

impl<F: FrameSource + crate::JointReadout, D: KeypointDetector> crate::JointReadout
    for DetectingCamera<F, D>
{
    fn read_joints_rad(&mut self) -> Result<Vec<f64>, DeviceError> {
        self.source.read_joints_rad()
    }
}

/// A picture and its keypoints' labels (`None` where a keypoint is out of
/// view or hidden): what a keypoint detector learns from and is measured
/// on.
#[derive(Debug, Clone)]
pub struct Labelled {
    /// The picture.
    pub frame: Frame,
    /// Each keypoint's pixel position where it can be seen.
    pub keypoints: Vec<Option<[f64; 2]>>,
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Script(Vec<(u64, f64)>);
    impl FrameSource for Script {
        fn info(&self) -> FrameSourceInfo {
            FrameSourceInfo {
                description: "script".into(),
                image_size_px: [2, 1],
                intrinsics: None,
                distortion: None,
            }
        }
        fn next_frame(&mut self) -> Result<Option<Frame>, DeviceError> {
            if self.0.is_empty() {
                return Ok(None);
            }
            let (seq, t) = self.0.remove(0);
            Ok(Some(
                Frame::new(seq, t, 2, 1, vec![0; 6]).map_err(|e| DeviceError::Other(e.into()))?,
            ))
        }
    }

    /// Reports keypoint 0 at (t, 0) with confidence 0.9 and keypoint 1
    /// with confidence 0.1.
    struct Clock;
    impl KeypointDetector for Clock {
        fn n_keypoints(&self) -> usize {
            2
        }
        fn detect(&mut self, f: &Frame) -> Result<Vec<Option<Detection>>, crate::BoxError> {
            Ok(vec![
                Some(Detection {
                    px: [f.t_secs(), 0.0],
                    confidence: 0.9,
                }),
                Some(Detection {
                    px: [0.0, 0.0],
                    confidence: 0.1,
                }),
            ])
        }
    }

    #[test]
    fn frame_checks_its_byte_count_and_time() {
        assert!(Frame::new(0, 0.0, 2, 2, vec![0; 12]).is_ok());
        assert!(Frame::new(0, 0.0, 2, 2, vec![0; 11]).is_err());
        assert!(Frame::new(0, 0.0, 0, 2, vec![]).is_err());
        assert!(Frame::new(0, f64::NAN, 2, 2, vec![0; 12]).is_err());
        let f = Frame::new(0, 0.0, 2, 1, vec![1, 2, 3, 4, 5, 6]).unwrap();
        assert_eq!(f.pixel(1, 0), Some([4, 5, 6]));
        assert_eq!(f.pixel(2, 0), None);
    }

    #[test]
    fn stale_and_out_of_order_frames_are_dropped() {
        let src = Script(vec![(0, 1.0), (1, 1.1), (2, 1.05), (3, 1.1), (5, 1.2)]);
        let mut cam = DetectingCamera::new(src, Clock, 0.5);
        let ts: Vec<f64> = (0..3)
            .map(|_| cam.capture().unwrap().keypoints_px[0].unwrap()[0])
            .collect();
        assert_eq!(ts, vec![1.0, 1.1, 1.2]);
        let d = cam.drops();
        assert_eq!(d.out_of_order, 2);
        assert_eq!(d.skipped_by_source, 1);
        // Then the recording ends: an error saying so, not a hang.
        assert!(matches!(cam.capture(), Err(DeviceError::Ended)));
    }

    #[test]
    fn weak_detections_are_missing_and_time_starts_at_zero() {
        let mut cam = DetectingCamera::new(Script(vec![(0, 5.0), (1, 5.5)]), Clock, 0.5);
        let a = cam.capture().unwrap();
        let b = cam.capture().unwrap();
        assert_eq!(a.t_secs, 0.0);
        assert!((b.t_secs - 0.5).abs() < 1e-12);
        assert_eq!(b.missing(), vec![1]);
        assert_eq!(cam.drops().weak_detections, 2);
    }

    #[test]
    fn a_stuck_clock_fails_the_capture() {
        let frames: Vec<(u64, f64)> = (0..40).map(|i| (i, 1.0)).collect();
        let mut cam = DetectingCamera::new(Script(frames), Clock, 0.5);
        cam.capture().unwrap();
        let e = cam.capture().unwrap_err().to_string();
        assert!(e.contains("stuck"), "{e}");
    }
}
