//! [`CameraModel`]: a pinhole camera (OpenCV convention) with optional lens
//! distortion ([`LensDistortion`], OpenCV's Brown-Conrady model) and its
//! pose.

use nalgebra::{Matrix3, Matrix4, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::TypesError;

/// Pinhole intrinsics of an undistorted camera, in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
}

impl Intrinsics {
    /// Intrinsics like an Intel RealSense D435i colour stream at 640x480.
    pub fn realsense_d435i_640x480() -> Self {
        Self {
            width: 640,
            height: 480,
            fx: 615.0,
            fy: 615.0,
            cx: 320.0,
            cy: 240.0,
        }
    }
}

/// Lens distortion in OpenCV's model (Brown-Conrady: radial `k1`, `k2`,
/// `k3`, tangential `p1`, `p2`), acting on normalised image coordinates
/// `(x, y) = (X / Z, Y / Z)`:
/// `x' = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)`,
/// `y' = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y`.
/// The coefficients a calibration (OpenCV's `calibrateCamera`, or a
/// RealSense's Brown-Conrady report) gives, in that order. All zero: none.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct LensDistortion {
    /// Radial, r^2.
    pub k1: f64,
    /// Radial, r^4.
    pub k2: f64,
    /// Tangential.
    pub p1: f64,
    /// Tangential.
    pub p2: f64,
    /// Radial, r^6.
    #[serde(default)]
    pub k3: f64,
}

impl LensDistortion {
    /// Whether it is the identity (every coefficient zero).
    pub fn is_none(&self) -> bool {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
            .iter()
            .all(|&c| c == 0.0)
    }

    /// Distorts normalised coordinates.
    pub fn distort(&self, p: [f64; 2]) -> [f64; 2] {
        let [x, y] = p;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        [
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        ]
    }

    /// The Jacobian of [`Self::distort`] at `p`, row-major.
    fn jacobian(&self, p: [f64; 2]) -> [[f64; 2]; 2] {
        let [x, y] = p;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        // d(radial)/d(r2)
        let dr = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3);
        [
            [
                radial + 2.0 * x * x * dr + 2.0 * self.p1 * y + 6.0 * self.p2 * x,
                2.0 * x * y * dr + 2.0 * self.p1 * x + 2.0 * self.p2 * y,
            ],
            [
                2.0 * x * y * dr + 2.0 * self.p1 * x + 2.0 * self.p2 * y,
                radial + 2.0 * y * y * dr + 6.0 * self.p1 * y + 2.0 * self.p2 * x,
            ],
        ]
    }

    /// The normalised coordinates that distort to `q` (Newton's method from
    /// `q`), or `None` when it does not converge to within 1e-12.
    pub fn undistort(&self, q: [f64; 2]) -> Option<[f64; 2]> {
        if self.is_none() {
            return Some(q);
        }
        let mut p = q;
        for _ in 0..50 {
            let d = self.distort(p);
            let (ex, ey) = (d[0] - q[0], d[1] - q[1]);
            if ex.hypot(ey) < 1e-12 {
                return Some(p);
            }
            let j = self.jacobian(p);
            let det = det2(&j);
            if !(det.is_finite() && det.abs() > 1e-12) {
                return None;
            }
            p = [
                p[0] - (j[1][1] * ex - j[0][1] * ey) / det,
                p[1] - (-j[1][0] * ex + j[0][0] * ey) / det,
            ];
        }
        let d = self.distort(p);
        ((d[0] - q[0]).hypot(d[1] - q[1]) < 1e-12).then_some(p)
    }

    /// The Jacobian's determinant at `p`: positive where the map keeps
    /// orientation (does not fold).
    fn det(&self, p: [f64; 2]) -> f64 {
        det2(&self.jacobian(p))
    }
}

/// The determinant of a row-major 2x2 matrix.
fn det2(j: &[[f64; 2]; 2]) -> f64 {
    j[0][0] * j[1][1] - j[0][1] * j[1][0]
}

/// A calibrated camera: intrinsics, lens distortion, and the rigid
/// transform that maps world points (metres) into the camera frame (x
/// right, y down, z forward).
///
/// **Invariant:** `fx`, `fy` > 0, width and height > 0,
/// `camera_from_world` is a proper rigid transform, and the distortion is
/// one-to-one over the image (it does not fold). Checked on construction
/// and deserialisation.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    intrinsics: Intrinsics,
    camera_from_world: Matrix4<f64>,
    distortion: LensDistortion,
    /// Normalised radius (undistorted) within which the distortion is
    /// one-to-one and covers the image; points beyond it do not project.
    valid_radius: f64,
}

/// A calibrated camera: intrinsics (flattened), lens distortion (absent:
/// none) and the rigid transform that maps world points (metres) into the
/// camera frame (x right, y down, z forward), as a row-major 4x4.
///
/// **Invariant:** `fx`, `fy` > 0, width and height > 0,
/// `camera_from_world` is a proper rigid transform, and the distortion is
/// one-to-one over the image. Checked on deserialisation.
#[derive(Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(rename = "CameraModel")]
struct CameraModelRaw {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    camera_from_world: [[f64; 4]; 4],
    /// Lens distortion; absent: none.
    #[serde(default, skip_serializing_if = "LensDistortion::is_none")]
    distortion: LensDistortion,
}

/// The binary form (bincode): the fields of format versions before lens
/// distortion, in their order, so files of undistorted cameras keep their
/// bytes and checksums. A distorted camera's coefficients travel beside it
/// (the dataset's version 3).
#[derive(Serialize, Deserialize)]
struct CameraModelBin {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    camera_from_world: [[f64; 4]; 4],
}

impl Serialize for CameraModel {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let raw = CameraModelRaw::from(self.clone());
        if s.is_human_readable() {
            return raw.serialize(s);
        }
        if !self.distortion.is_none() {
            return Err(serde::ser::Error::custom(
                "a camera with lens distortion has no binary form of its own: write its coefficients beside it (CameraModel::without_distortion)",
            ));
        }
        CameraModelBin {
            width: raw.width,
            height: raw.height,
            fx: raw.fx,
            fy: raw.fy,
            cx: raw.cx,
            cy: raw.cy,
            camera_from_world: raw.camera_from_world,
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for CameraModel {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let raw = if d.is_human_readable() {
            CameraModelRaw::deserialize(d)?
        } else {
            let b = CameraModelBin::deserialize(d)?;
            CameraModelRaw {
                width: b.width,
                height: b.height,
                fx: b.fx,
                fy: b.fy,
                cx: b.cx,
                cy: b.cy,
                camera_from_world: b.camera_from_world,
                distortion: LensDistortion::default(),
            }
        };
        CameraModel::try_from(raw).map_err(serde::de::Error::custom)
    }
}

impl schemars::JsonSchema for CameraModel {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        CameraModelRaw::schema_name()
    }

    fn json_schema(generator: &mut schemars::SchemaGenerator) -> schemars::Schema {
        CameraModelRaw::json_schema(generator)
    }
}

impl TryFrom<CameraModelRaw> for CameraModel {
    type Error = TypesError;

    fn try_from(raw: CameraModelRaw) -> Result<Self, Self::Error> {
        let intrinsics = Intrinsics {
            width: raw.width,
            height: raw.height,
            fx: raw.fx,
            fy: raw.fy,
            cx: raw.cx,
            cy: raw.cy,
        };
        let m = Matrix4::from_fn(|r, c| raw.camera_from_world[r][c]);
        CameraModel::new(intrinsics, m)?.with_distortion(raw.distortion)
    }
}

impl From<CameraModel> for CameraModelRaw {
    fn from(cam: CameraModel) -> Self {
        let i = cam.intrinsics;
        Self {
            width: i.width,
            height: i.height,
            fx: i.fx,
            fy: i.fy,
            cx: i.cx,
            cy: i.cy,
            camera_from_world: cam.camera_from_world_rows(),
            distortion: cam.distortion,
        }
    }
}

/// The largest image side a camera model may have, pixels (the renderer
/// draws a distorted camera's field of view on a canvas wider than the
/// image).
pub const MAX_IMAGE_SIDE_PX: u32 = 32_768;

/// The focal lengths a camera model may have, pixels: from a fisheye's
/// (a 640-px image at 1 px is wider than 170 degrees) to a telescope's.
pub const FOCAL_PX: std::ops::RangeInclusive<f64> = 1.0..=1e6;

impl CameraModel {
    /// Validates and builds a camera model.
    ///
    /// # Errors
    /// [`TypesError::InvalidCamera`] for non-positive sizes or focal lengths,
    /// non-finite values, a size beyond [`MAX_IMAGE_SIDE_PX`], focal
    /// lengths outside [`FOCAL_PX`], a principal point more than ten image
    /// sides off the image, or a pose that is not a proper rigid transform.
    pub fn new(
        intrinsics: Intrinsics,
        camera_from_world: Matrix4<f64>,
    ) -> Result<Self, TypesError> {
        let bad = |reason: String| TypesError::InvalidCamera { reason };
        let i = intrinsics;
        if i.width == 0 || i.height == 0 {
            return Err(bad(format!("image size {}x{} is empty", i.width, i.height)));
        }
        for (name, v) in [("fx", i.fx), ("fy", i.fy), ("cx", i.cx), ("cy", i.cy)] {
            if !v.is_finite() {
                return Err(bad(format!("{name} = {v} is not finite")));
            }
        }
        if i.fx <= 0.0 || i.fy <= 0.0 {
            return Err(bad(format!(
                "focal lengths fx = {}, fy = {} must be positive",
                i.fx, i.fy
            )));
        }
        if i.width > MAX_IMAGE_SIDE_PX || i.height > MAX_IMAGE_SIDE_PX {
            return Err(bad(format!(
                "image size {}x{} exceeds {MAX_IMAGE_SIDE_PX} px a side",
                i.width, i.height
            )));
        }
        let side = f64::from(i.width.max(i.height));
        if !(FOCAL_PX.contains(&i.fx) && FOCAL_PX.contains(&i.fy)) {
            return Err(bad(format!(
                "focal lengths fx = {}, fy = {} px are not a camera's: {} to {} px",
                i.fx,
                i.fy,
                FOCAL_PX.start(),
                FOCAL_PX.end()
            )));
        }
        if i.cx.abs() > 10.0 * side || i.cy.abs() > 10.0 * side {
            return Err(bad(format!(
                "principal point ({}, {}) lies more than ten image sides off a {}x{} image",
                i.cx, i.cy, i.width, i.height
            )));
        }
        if camera_from_world.iter().any(|v| !v.is_finite()) {
            return Err(bad("camera_from_world has a non-finite entry".into()));
        }
        let last_row = camera_from_world.row(3);
        if (last_row[0].abs() + last_row[1].abs() + last_row[2].abs() + (last_row[3] - 1.0).abs())
            > 1e-9
        {
            return Err(bad(format!(
                "camera_from_world's last row is {last_row:?}, expected [0, 0, 0, 1]"
            )));
        }
        let r: Matrix3<f64> = camera_from_world.fixed_view::<3, 3>(0, 0).into_owned();
        let ortho_err = (r.transpose() * r - Matrix3::identity()).abs().max();
        if ortho_err > 1e-6 || r.determinant() < 0.0 {
            return Err(bad(format!(
                "camera_from_world's rotation is not a proper rotation (orthonormality error {ortho_err:.2e}, det {:.3})",
                r.determinant()
            )));
        }
        Ok(Self {
            intrinsics,
            camera_from_world,
            distortion: LensDistortion::default(),
            valid_radius: f64::INFINITY,
        })
    }

    /// The same camera with lens distortion `d`.
    ///
    /// # Errors
    /// [`TypesError::InvalidCamera`] for a non-finite coefficient, or a
    /// distortion that is not one-to-one over the image (it folds: some
    /// pixel has no undistorted point, or its map turns over on the way
    /// out from the centre).
    pub fn with_distortion(mut self, d: LensDistortion) -> Result<Self, TypesError> {
        let bad = |reason: String| TypesError::InvalidCamera { reason };
        let c = [d.k1, d.k2, d.p1, d.p2, d.k3];
        if c.iter().any(|v| !v.is_finite()) {
            return Err(bad(format!(
                "distortion coefficients {c:?} are not all finite"
            )));
        }
        self.distortion = d;
        if d.is_none() {
            self.valid_radius = f64::INFINITY;
            return Ok(self);
        }
        // Every border pixel (every 4 px) must undistort, and the map must
        // keep its orientation along the straight line from the centre out
        // to that undistorted point.
        let i = self.intrinsics;
        let (w, h) = (f64::from(i.width), f64::from(i.height));
        let mut border = Vec::new();
        let mut t = 0.0;
        while t <= w {
            border.push([t, 0.0]);
            border.push([t, h]);
            t += 4.0;
        }
        let mut t = 0.0;
        while t <= h {
            border.push([0.0, t]);
            border.push([w, t]);
            t += 4.0;
        }
        let mut radius: f64 = 0.0;
        for px in border {
            let p = d.undistort(self.normalised(px)).ok_or_else(|| {
                bad(format!(
                    "distortion {c:?} has no undistorted point for pixel {px:?}: it folds within the image"
                ))
            })?;
            for k in 0..=64 {
                let s = f64::from(k) / 64.0 * 1.1;
                if d.det([p[0] * s, p[1] * s]) <= 0.0 {
                    return Err(bad(format!(
                        "distortion {c:?} folds within the image (towards pixel {px:?})"
                    )));
                }
            }
            radius = radius.max(p[0].hypot(p[1]));
        }
        self.valid_radius = 1.1 * radius;
        Ok(self)
    }

    /// The lens distortion (all zero: none).
    pub fn distortion(&self) -> &LensDistortion {
        &self.distortion
    }

    /// The same camera without lens distortion (a pinhole).
    pub fn without_distortion(&self) -> Self {
        Self {
            distortion: LensDistortion::default(),
            valid_radius: f64::INFINITY,
            ..self.clone()
        }
    }

    /// A camera at `eye_in_world` looking at `target_in_world`, with image
    /// "up" (-y) as close as possible to `up_in_world`.
    ///
    /// # Errors
    /// [`TypesError::InvalidCamera`] when eye and target coincide or `up`
    /// is parallel to the viewing direction.
    pub fn look_at(
        intrinsics: Intrinsics,
        eye_in_world: Point3<f64>,
        target_in_world: Point3<f64>,
        up_in_world: Vector3<f64>,
    ) -> Result<Self, TypesError> {
        let forward = target_in_world - eye_in_world;
        if forward.norm() < 1e-9 {
            return Err(TypesError::InvalidCamera {
                reason: "eye and target coincide".into(),
            });
        }
        let z = forward.normalize();
        let x = z.cross(&up_in_world);
        // Image y points down, so x = y × z with y = -up gives x = z × up.
        if x.norm() < 1e-9 {
            return Err(TypesError::InvalidCamera {
                reason: "up is parallel to the viewing direction".into(),
            });
        }
        let x = x.normalize();
        let y = z.cross(&x);
        // Rows of world_from_camera's rotation transposed = camera_from_world.
        let r = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
        let t = -(r * eye_in_world.coords);
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
        Self::new(intrinsics, m)
    }

    /// The intrinsics.
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intrinsics
    }

    /// The 4x4 transform from world to camera coordinates.
    pub fn camera_from_world(&self) -> &Matrix4<f64> {
        &self.camera_from_world
    }

    /// `camera_from_world` as row-major nested arrays.
    pub fn camera_from_world_rows(&self) -> [[f64; 4]; 4] {
        let m = &self.camera_from_world;
        std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
    }

    /// Projects a world point (metres) to pixels, distortion included, or
    /// `None` when it lies behind (or on) the camera's image plane, or (with
    /// distortion) so far outside the field of view that the lens model no
    /// longer holds.
    pub fn project(&self, point_in_world: &Point3<f64>) -> Option<[f64; 2]> {
        let p = self.camera_from_world * point_in_world.to_homogeneous();
        if p.z <= 1e-9 {
            return None;
        }
        let i = &self.intrinsics;
        if self.distortion.is_none() {
            // The pinhole, in the operation order of the builds before
            // lens distortion: the same bits, so datasets, labels and the
            // renderer's fingerprint stay as they were.
            return Some([i.fx * p.x / p.z + i.cx, i.fy * p.y / p.z + i.cy]);
        }
        let n = [p.x / p.z, p.y / p.z];
        if n[0].hypot(n[1]) > self.valid_radius {
            return None;
        }
        let [x, y] = self.distortion.distort(n);
        Some([i.fx * x + i.cx, i.fy * y + i.cy])
    }

    /// The normalised, undistorted image coordinates `(X / Z, Y / Z)` of a
    /// pixel, or `None` where the lens model does not invert.
    pub fn undistort_px(&self, point_px: [f64; 2]) -> Option<[f64; 2]> {
        self.distortion.undistort(self.normalised(point_px))
    }

    /// A pixel's normalised coordinates through the pinhole alone (still
    /// distorted, for a camera with a lens).
    fn normalised(&self, point_px: [f64; 2]) -> [f64; 2] {
        let i = &self.intrinsics;
        [(point_px[0] - i.cx) / i.fx, (point_px[1] - i.cy) / i.fy]
    }

    /// The world point that projects to `point_px` at depth `depth_m`
    /// along the optical axis (the camera frame's z): the inverse of
    /// [`Self::project`] for one depth. (A pixel the lens model cannot
    /// invert, far outside the image, is taken undistorted.)
    pub fn back_project(&self, point_px: [f64; 2], depth_m: f64) -> Point3<f64> {
        let n = self
            .undistort_px(point_px)
            .unwrap_or_else(|| self.normalised(point_px));
        let in_camera = Point3::new(n[0] * depth_m, n[1] * depth_m, depth_m);
        // A rigid transform: its inverse is the transposed rotation.
        let r = self.camera_from_world.fixed_view::<3, 3>(0, 0).transpose();
        let t = self.camera_from_world.fixed_view::<3, 1>(0, 3);
        Point3::from(r * (in_camera.coords - t))
    }

    /// The camera's optical centre in the world, metres.
    pub fn center_in_world(&self) -> Point3<f64> {
        let r = self.camera_from_world.fixed_view::<3, 3>(0, 0).transpose();
        let t = self.camera_from_world.fixed_view::<3, 1>(0, 3);
        Point3::from(-(r * t))
    }

    /// The depth (camera z) of a world point.
    pub fn depth_of(&self, point_in_world: &Point3<f64>) -> f64 {
        (self.camera_from_world * point_in_world.to_homogeneous()).z
    }

    /// True when the pixel lies inside the image.
    pub fn in_image(&self, point_px: [f64; 2]) -> bool {
        let i = &self.intrinsics;
        point_px[0] >= 0.0
            && point_px[1] >= 0.0
            && point_px[0] < f64::from(i.width)
            && point_px[1] < f64::from(i.height)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn side_camera() -> CameraModel {
        // 2 m in front of the x-z plane, looking along +y.
        CameraModel::look_at(
            Intrinsics::realsense_d435i_640x480(),
            Point3::new(0.0, -2.0, 0.5),
            Point3::new(0.0, 0.0, 0.5),
            Vector3::z(),
        )
        .expect("valid camera")
    }

    #[test]
    fn principal_point_projects_to_centre() {
        let cam = side_camera();
        let px = cam.project(&Point3::new(0.0, 0.0, 0.5)).expect("in front");
        assert!((px[0] - 320.0).abs() < 1e-9 && (px[1] - 240.0).abs() < 1e-9);
    }

    #[test]
    fn axes_follow_opencv_convention() {
        let cam = side_camera();
        // +x world is image right, +z world is image up (smaller v).
        let right = cam.project(&Point3::new(0.2, 0.0, 0.5)).expect("in front");
        let up = cam.project(&Point3::new(0.0, 0.0, 0.7)).expect("in front");
        assert!((right[0] - (320.0 + 615.0 * 0.2 / 2.0)).abs() < 1e-9);
        assert!((up[1] - (240.0 - 615.0 * 0.2 / 2.0)).abs() < 1e-9);
    }

    #[test]
    fn back_projection_inverts_projection() {
        let cam = side_camera();
        for p in [[0.3, 0.1, 0.9], [-0.5, 0.4, 0.0], [0.0, -0.2, 0.5]] {
            let world = Point3::from(p);
            let px = cam.project(&world).expect("in front");
            let depth = cam.depth_of(&world);
            let back = cam.back_project(px, depth);
            assert!((back - world).norm() < 1e-9, "{back} vs {world}");
        }
        assert!((cam.center_in_world() - Point3::new(0.0, -2.0, 0.5)).norm() < 1e-12);
        // The camera is 2 m in front of the x-z plane.
        assert!((cam.depth_of(&Point3::new(0.1, 0.0, 0.2)) - 2.0).abs() < 1e-12);
    }

    fn distorted() -> CameraModel {
        CameraModel::new(Intrinsics::realsense_d435i_640x480(), Matrix4::identity())
            .expect("valid")
            .with_distortion(LensDistortion {
                k1: -0.12,
                k2: 0.05,
                p1: 0.001,
                p2: -0.0015,
                k3: -0.01,
            })
            .expect("one-to-one over the image")
    }

    #[test]
    fn distortion_projects_as_opencv_does() {
        // cv2.projectPoints (OpenCV 4.12) of the same camera-frame points
        // with K = [615 0 320; 0 615 240] and these coefficients.
        let cam = distorted();
        for (p, want) in [
            ([0.3, 0.1, 2.0], [411.9207683984375, 270.6633186328125]),
            ([-0.5, 0.4, 1.5], [118.67228660521266, 401.0397573824966]),
            ([0.0, -0.2, 1.0], [319.9631, 117.65443872]),
            ([0.45, -0.35, 1.2], [544.3375837401402, 65.49207896600208]),
        ] {
            let world = Point3::from(p);
            let px = cam.project(&world).expect("in view");
            assert!(
                (px[0] - want[0]).abs() < 1e-9 && (px[1] - want[1]).abs() < 1e-9,
                "{px:?} vs {want:?}"
            );
            // And back: the pixel at the point's depth is the point.
            let back = cam.back_project(px, p[2]);
            assert!((back - world).norm() < 1e-9, "{back} vs {world}");
        }
        // No distortion: the pinhole projection, bit for bit in the order
        // earlier builds computed it (datasets' checksums depend on it),
        // and it reads back as none.
        let plain = CameraModel::new(Intrinsics::realsense_d435i_640x480(), Matrix4::identity())
            .expect("valid");
        let (x, y, z) = (0.3_f64, -0.7_f64, 1.9_f64);
        let px = plain.project(&Point3::new(x, y, z)).expect("in front");
        assert_eq!(px[0].to_bits(), (615.0 * x / z + 320.0).to_bits());
        assert_eq!(px[1].to_bits(), (615.0 * y / z + 240.0).to_bits());
        let plain = side_camera();
        assert!(plain.distortion().is_none());
        let text = serde_json::to_string(&plain).expect("serialise");
        assert!(!text.contains("distortion"), "{text}");
    }

    #[test]
    fn distortion_round_trips_and_folding_lenses_are_refused() {
        let cam = distorted();
        let text = serde_json::to_string(&cam).expect("serialise");
        assert!(text.contains("\"distortion\":{\"k1\":-0.12"), "{text}");
        let back: CameraModel = serde_json::from_str(&text).expect("parse");
        assert_eq!(back, cam);
        // A strong barrel term folds the map inside the 640x480 image.
        let folds = LensDistortion {
            k1: -0.9,
            ..LensDistortion::default()
        };
        let err = side_camera().with_distortion(folds).expect_err("folds");
        assert!(err.to_string().contains("folds"), "{err}");
        let bad = text.replace("-0.12", "-0.9");
        assert!(serde_json::from_str::<CameraModel>(&bad).is_err());
        let nan = LensDistortion {
            p1: f64::NAN,
            ..LensDistortion::default()
        };
        assert!(side_camera().with_distortion(nan).is_err());
        // Far outside the field of view a point does not project (the
        // polynomial would fold it back into the image).
        assert!(cam.project(&Point3::new(5.0, 0.0, 1.0)).is_none());
    }

    #[test]
    fn the_binary_form_keeps_its_layout_and_refuses_a_lens() {
        let cfg = bincode::config::standard();
        let cam = side_camera();
        let bytes = bincode::serde::encode_to_vec(&cam, cfg).expect("encodes");
        // The layout of the versions before lens distortion.
        let old = CameraModelBin {
            width: 640,
            height: 480,
            fx: 615.0,
            fy: 615.0,
            cx: 320.0,
            cy: 240.0,
            camera_from_world: cam.camera_from_world_rows(),
        };
        assert_eq!(
            bytes,
            bincode::serde::encode_to_vec(&old, cfg).expect("encodes")
        );
        let (back, _): (CameraModel, usize) =
            bincode::serde::decode_from_slice(&bytes, cfg).expect("decodes");
        assert_eq!(back, cam);
        let err = bincode::serde::encode_to_vec(distorted(), cfg).expect_err("no room for a lens");
        assert!(err.to_string().contains("lens distortion"), "{err}");
        let plain = distorted().without_distortion();
        assert!(bincode::serde::encode_to_vec(&plain, cfg).is_ok());
    }

    #[test]
    fn points_behind_are_none() {
        assert!(
            side_camera()
                .project(&Point3::new(0.0, -3.0, 0.5))
                .is_none()
        );
    }

    #[test]
    fn rejects_non_rigid_pose_and_bad_focal() {
        let mut m = Matrix4::identity();
        m[(0, 0)] = 2.0;
        assert!(CameraModel::new(Intrinsics::realsense_d435i_640x480(), m).is_err());
        let mut i = Intrinsics::realsense_d435i_640x480();
        i.fx = 0.0;
        assert!(CameraModel::new(i, Matrix4::identity()).is_err());
    }

    #[test]
    fn json_round_trip() {
        let cam = side_camera();
        let text = serde_json::to_string(&cam).expect("serialise");
        assert!(text.contains("\"camera_from_world\":[["));
        let back: CameraModel = serde_json::from_str(&text).expect("parse");
        assert_eq!(back, cam);
    }
}
