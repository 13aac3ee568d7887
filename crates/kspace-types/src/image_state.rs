//! [`ImageState`]: the keypoints along the robot body in one camera frame.

use serde::{Deserialize, Serialize};

use crate::TypesError;

/// The largest magnitude a keypoint coordinate may have, pixels: a thousand
/// times any camera's image, so every real or simulated state fits, while
/// sums of squared differences over thousands of keypoints stay far from
/// overflow.
pub const MAX_ABS_PX: f64 = 1.0e6;

/// The most keypoints an image state may have: far above any arm's (the
/// paper's 9, the scale study's 20), low enough that a count read from a
/// file or an option cannot ask for gigabytes.
pub const MAX_KEYPOINTS: usize = 4_096;

/// The pixel positions of N keypoints along the robot body, ordered from the
/// base to the tip, in one image (OpenCV convention: x right, y down).
///
/// **Invariant:** 2 to [`MAX_KEYPOINTS`] keypoints, every coordinate finite and within
/// [`MAX_ABS_PX`] of the origin. Checked by every constructor,
/// deserialisation included.
///
/// Serialised as `[[x, y], ...]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(try_from = "Vec<[f64; 2]>", into = "Vec<[f64; 2]>")]
#[schemars(extend("minItems" = 2, "maxItems" = MAX_KEYPOINTS))]
pub struct ImageState {
    /// x0, y0, x1, y1, ... in pixels.
    coords_px: Vec<f64>,
}

impl ImageState {
    /// Builds an image state from points in pixels.
    ///
    /// # Errors
    /// [`TypesError::TooFewKeypoints`] below 2 points or above
    /// [`MAX_KEYPOINTS`],
    /// [`TypesError::NonFinite`] for NaN or infinite coordinates,
    /// [`TypesError::OutOfRange`] beyond [`MAX_ABS_PX`].
    pub fn new(points_px: &[[f64; 2]]) -> Result<Self, TypesError> {
        let coords: Vec<f64> = points_px.iter().flat_map(|p| [p[0], p[1]]).collect();
        Self::from_flat(coords)
    }

    /// Builds an image state from `[x0, y0, x1, y1, ...]` in pixels.
    ///
    /// # Errors
    /// As [`ImageState::new`], plus [`TypesError::OddCoordinateCount`].
    pub fn from_flat(coords_px: Vec<f64>) -> Result<Self, TypesError> {
        if !coords_px.len().is_multiple_of(2) {
            return Err(TypesError::OddCoordinateCount {
                found: coords_px.len(),
            });
        }
        if coords_px.len() < 4 || coords_px.len() > 2 * MAX_KEYPOINTS {
            return Err(TypesError::TooFewKeypoints {
                found: coords_px.len() / 2,
            });
        }
        if let Some((index, &value)) = coords_px.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(TypesError::NonFinite {
                what: "image state",
                index,
                value,
            });
        }
        if let Some((index, &value)) = coords_px
            .iter()
            .enumerate()
            .find(|(_, v)| v.abs() > MAX_ABS_PX)
        {
            return Err(TypesError::OutOfRange {
                what: "image state",
                index,
                value,
                limit: MAX_ABS_PX,
            });
        }
        Ok(Self { coords_px })
    }

    /// Parses an image-state file's text: `[[x, y], ...]`, or an object
    /// whose `keypoints` field is that (a path waypoint, a dataset frame);
    /// the object's other fields are ignored.
    ///
    /// # Errors
    /// The JSON error, which names what is wrong (a non-finite or far
    /// coordinate, too few or too many keypoints, not an array).
    pub fn from_json(text: &[u8]) -> Result<Self, serde_json::Error> {
        #[derive(Deserialize)]
        struct Wrapped {
            keypoints: ImageState,
        }
        if text.trim_ascii_start().starts_with(b"[") {
            serde_json::from_slice(text)
        } else {
            serde_json::from_slice::<Wrapped>(text).map(|w| w.keypoints)
        }
    }

    /// Like [`ImageState::new`], but also requires exactly `n_keypoints`.
    ///
    /// # Errors
    /// As [`ImageState::new`], plus [`TypesError::KeypointCountMismatch`].
    pub fn with_count(points_px: &[[f64; 2]], n_keypoints: usize) -> Result<Self, TypesError> {
        let state = Self::new(points_px)?;
        state.expect_keypoints(n_keypoints)?;
        Ok(state)
    }

    /// Checks the keypoint count.
    ///
    /// # Errors
    /// [`TypesError::KeypointCountMismatch`] when it is not `n_keypoints`.
    pub fn expect_keypoints(&self, n_keypoints: usize) -> Result<(), TypesError> {
        if self.n_keypoints() == n_keypoints {
            Ok(())
        } else {
            Err(TypesError::KeypointCountMismatch {
                expected: n_keypoints,
                found: self.n_keypoints(),
            })
        }
    }

    /// Number of keypoints N.
    pub fn n_keypoints(&self) -> usize {
        self.coords_px.len() / 2
    }

    /// Keypoint `idx` as `[x, y]` in pixels.
    ///
    /// # Panics
    /// When `idx >= n_keypoints()`.
    pub fn point(&self, idx: usize) -> [f64; 2] {
        [self.coords_px[2 * idx], self.coords_px[2 * idx + 1]]
    }

    /// All keypoints in order.
    pub fn points(&self) -> impl ExactSizeIterator<Item = [f64; 2]> + '_ {
        self.coords_px.chunks_exact(2).map(|c| [c[0], c[1]])
    }

    /// The flat coordinates `[x0, y0, x1, y1, ...]`.
    pub fn as_flat(&self) -> &[f64] {
        &self.coords_px
    }

    /// Euclidean distance in pixels between two states of the same length
    /// (the paper's eq. 5), or `None` when their keypoint counts differ.
    pub fn euclidean_px(&self, other: &ImageState) -> Option<f64> {
        if self.coords_px.len() != other.coords_px.len() {
            return None;
        }
        Some(squared_distance(&self.coords_px, &other.coords_px).sqrt())
    }

    /// The largest per-keypoint displacement in pixels, or `None` when the
    /// counts differ.
    pub fn max_keypoint_shift_px(&self, other: &ImageState) -> Option<f64> {
        if self.coords_px.len() != other.coords_px.len() {
            return None;
        }
        Some(
            self.points()
                .zip(other.points())
                .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt())
                .fold(0.0, f64::max),
        )
    }
}

impl TryFrom<Vec<[f64; 2]>> for ImageState {
    type Error = TypesError;

    fn try_from(points: Vec<[f64; 2]>) -> Result<Self, Self::Error> {
        Self::new(&points)
    }
}

impl From<ImageState> for Vec<[f64; 2]> {
    fn from(state: ImageState) -> Self {
        state.points().collect()
    }
}

/// Squared Euclidean distance of two equally long slices (the shorter
/// length is used otherwise).
///
/// Four independent accumulators keep the floating-point additions from
/// forming one long dependency chain; every distance in the project goes
/// through this function, so all of them agree to the last bit.
#[inline]
pub fn squared_distance(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let mut ca = a.chunks_exact(4);
    let mut cb = b.chunks_exact(4);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for l in 0..4 {
            let d = x[l] - y[l];
            acc[l] += d * d;
        }
    }
    let mut sum = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        sum += (x - y) * (x - y);
    }
    sum
}

/// Whether the squared distance of `a` and `b` exceeds `limit`, summed
/// four coordinates at a time so that most far rows stop early. Its
/// summation order is not [`squared_distance`]'s: a caller recomputes the
/// survivors with that, and gives `limit` a margin for rounding.
#[inline]
pub fn squared_distance_exceeds(a: &[f64], b: &[f64], limit: f64) -> bool {
    let mut sum = 0.0;
    for (ca, cb) in a.chunks(4).zip(b.chunks(4)) {
        for (x, y) in ca.iter().zip(cb) {
            sum += (x - y) * (x - y);
        }
        if sum > limit {
            return true;
        }
    }
    false
}

/// Anything that carries an image state: the state itself, or a roadmap
/// node that also knows (for benchmarks) its joint angles.
pub trait AsImageState {
    /// The image state.
    fn image_state(&self) -> &ImageState;
}

impl AsImageState for ImageState {
    fn image_state(&self) -> &ImageState {
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schema_is_the_pixel_list() {
        let schema = serde_json::to_value(schemars::schema_for!(ImageState)).expect("json");
        assert_eq!(schema["type"], "array", "{schema}");
        assert_eq!(schema["minItems"], 2, "{schema}");
    }

    #[test]
    fn parses_bare_and_wrapped_state_files() {
        let bare = ImageState::from_json(b"[[1, 2], [3, 4]]").expect("bare");
        let wrapped = ImageState::from_json(br#"{"node": 3, "keypoints": [[1, 2], [3, 4]]}"#)
            .expect("wrapped");
        assert_eq!(bare, wrapped);
        let e = ImageState::from_json(b"[[1, 2]]")
            .expect_err("short")
            .to_string();
        assert!(e.contains("got 1"), "{e}");
        let e = ImageState::from_json(br#"{"keypoints": [[1, 2], [3, 1e300]]}"#)
            .expect_err("far")
            .to_string();
        assert!(e.contains("beyond"), "{e}");
        let e = ImageState::from_json(br#"{"points": []}"#)
            .expect_err("no keypoints")
            .to_string();
        assert!(e.contains("keypoints"), "{e}");
    }

    #[test]
    fn rejects_coordinates_beyond_the_bound() {
        assert!(ImageState::new(&[[-MAX_ABS_PX, MAX_ABS_PX], [0.0, 0.0]]).is_ok());
        assert!(matches!(
            ImageState::new(&[[0.0, 0.0], [1.0, -1.5e6]]),
            Err(TypesError::OutOfRange { index: 3, .. })
        ));
        let err = serde_json::from_str::<ImageState>("[[1e300, 5], [3, 4]]").unwrap_err();
        assert!(err.to_string().contains("beyond"), "{err}");
    }

    #[test]
    fn rejects_nan_and_short_states() {
        assert!(matches!(
            ImageState::new(&[[0.0, 0.0], [f64::NAN, 1.0]]),
            Err(TypesError::NonFinite { index: 2, .. })
        ));
        assert!(matches!(
            ImageState::new(&[[0.0, 0.0]]),
            Err(TypesError::TooFewKeypoints { found: 1 })
        ));
        assert!(matches!(
            ImageState::from_flat(vec![1.0, 2.0, 3.0]),
            Err(TypesError::OddCoordinateCount { found: 3 })
        ));
    }

    #[test]
    fn count_is_checked() {
        let s = ImageState::new(&[[0.0, 0.0], [1.0, 1.0]]).expect("valid");
        assert!(s.expect_keypoints(2).is_ok());
        assert_eq!(
            s.expect_keypoints(9),
            Err(TypesError::KeypointCountMismatch {
                expected: 9,
                found: 2
            })
        );
    }

    #[test]
    fn euclidean_matches_hand_computation() {
        let a = ImageState::new(&[[0.0, 0.0], [0.0, 0.0]]).expect("valid");
        let b = ImageState::new(&[[3.0, 4.0], [0.0, 0.0]]).expect("valid");
        assert_eq!(a.euclidean_px(&b), Some(5.0));
        assert_eq!(a.max_keypoint_shift_px(&b), Some(5.0));
    }

    #[test]
    fn json_round_trip_and_validation() {
        let s = ImageState::new(&[[1.5, 2.0], [3.0, 4.25]]).expect("valid");
        let text = serde_json::to_string(&s).expect("serialise");
        assert_eq!(text, "[[1.5,2.0],[3.0,4.25]]");
        let back: ImageState = serde_json::from_str(&text).expect("parse");
        assert_eq!(back, s);
        assert!(serde_json::from_str::<ImageState>("[[1.0,2.0]]").is_err());
    }
}
