//! `kspace.Detector`: keypoints from a picture, for a camera that gives
//! images (a marker detector from its colour settings, or a trained
//! TorchScript heatmap model).

use std::path::PathBuf;
use std::sync::Mutex;

use numpy::{PyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;

use kspace_types::{Frame, KeypointDetector};

use crate::array::rows_to_py;
use crate::errors::{err, value_error};

/// A keypoint detector: `detect(image)` gives the keypoints it finds in an
/// RGB picture. Wrap it in a camera callable: `lambda:
/// detector.detect(grab())`.
#[pyclass(module = "kspace", frozen)]
pub struct Detector {
    inner: Mutex<Box<dyn KeypointDetector + Send>>,
    n_keypoints: usize,
    image_size: (u32, u32),
    min_confidence: f64,
    frames: std::sync::atomic::AtomicU64,
}

#[pymethods]
impl Detector {
    /// Opens the detector `path` names: marker settings (`.json`, one
    /// colour a keypoint, in order from the base; `docs/your-arm.md`) or a
    /// TorchScript heatmap model (`.pt`), for `n_keypoints` keypoints on
    /// pictures of `image_size` (width, height) pixels. Detections below
    /// `min_confidence` count as not seen.
    #[new]
    #[pyo3(signature = (path, n_keypoints, *, image_size = (640, 480), min_confidence = 0.25))]
    fn new(
        py: Python<'_>,
        path: PathBuf,
        n_keypoints: usize,
        image_size: (u32, u32),
        min_confidence: f64,
    ) -> PyResult<Self> {
        if !(0.0..=1.0).contains(&min_confidence) {
            return Err(value_error(format!(
                "min_confidence must lie in 0..1, got {min_confidence}"
            )));
        }
        let detector = py
            .detach(|| {
                kspace_vision::open_detector(&path, n_keypoints, [image_size.0, image_size.1])
            })
            .map_err(err)?;
        Ok(Self {
            inner: Mutex::new(detector),
            n_keypoints,
            image_size,
            min_confidence,
            frames: std::sync::atomic::AtomicU64::new(0),
        })
    }

    /// Keypoints it reports.
    #[getter]
    fn n_keypoints(&self) -> usize {
        self.n_keypoints
    }

    /// The keypoints found in `image` (an `(height, width, 3)` uint8 RGB
    /// array of the detector's size): `(n_keypoints, 2)` pixels, NaN rows
    /// for those not found.
    fn detect<'py>(
        &self,
        py: Python<'py>,
        image: PyReadonlyArray3<'py, u8>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let shape = image.shape().to_vec();
        let (w, h) = self.image_size;
        if shape != [h as usize, w as usize, 3] {
            return Err(value_error(format!(
                "image: expected shape ({h}, {w}, 3) RGB, got {shape:?}"
            )));
        }
        let rgb = image.as_array().iter().copied().collect::<Vec<u8>>();
        let seq = self
            .frames
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let frame = Frame::new(seq, seq as f64, w, h, rgb).map_err(err)?;
        let found = py.detach(|| -> PyResult<_> {
            let mut d = self
                .inner
                .lock()
                .map_err(|_| err("the detector's lock is poisoned"))?;
            d.detect(&frame).map_err(err)
        })?;
        let rows: Vec<Vec<f64>> = found
            .iter()
            .map(|d| match d {
                Some(d) if d.confidence >= self.min_confidence => d.px.to_vec(),
                _ => vec![f64::NAN, f64::NAN],
            })
            .collect();
        Ok(rows_to_py(py, &rows, 2))
    }

    fn __repr__(&self) -> String {
        format!(
            "Detector({} keypoints, {}x{} pictures, min confidence {})",
            self.n_keypoints, self.image_size.0, self.image_size.1, self.min_confidence
        )
    }
}
