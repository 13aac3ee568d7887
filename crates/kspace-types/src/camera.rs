//! [`CameraModel`]: a pinhole camera (OpenCV convention) and its pose.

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

/// A calibrated camera: intrinsics plus the rigid transform that maps world
/// points (metres) into the camera frame (x right, y down, z forward).
///
/// **Invariant:** `fx`, `fy` > 0, width and height > 0, and
/// `camera_from_world` is a proper rigid transform. Checked on construction
/// and deserialisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(try_from = "CameraModelRaw", into = "CameraModelRaw")]
pub struct CameraModel {
    intrinsics: Intrinsics,
    camera_from_world: Matrix4<f64>,
}

/// The serialised form: intrinsics flattened, pose as a row-major 4x4.
#[derive(Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct CameraModelRaw {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    camera_from_world: [[f64; 4]; 4],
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
        CameraModel::new(intrinsics, m)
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
        }
    }
}

impl CameraModel {
    /// Validates and builds a camera model.
    ///
    /// # Errors
    /// [`TypesError::InvalidCamera`] for non-positive sizes or focal lengths,
    /// non-finite values, or a pose that is not a proper rigid transform.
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
        })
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

    /// Projects a world point (metres) to pixels, or `None` when it lies
    /// behind (or on) the camera's image plane.
    pub fn project(&self, point_in_world: &Point3<f64>) -> Option<[f64; 2]> {
        let p = self.camera_from_world * point_in_world.to_homogeneous();
        if p.z <= 1e-9 {
            return None;
        }
        let i = &self.intrinsics;
        Some([i.fx * p.x / p.z + i.cx, i.fy * p.y / p.z + i.cy])
    }

    /// The world point that projects to `point_px` at depth `depth_m`
    /// along the optical axis (the camera frame's z): the inverse of
    /// [`Self::project`] for one depth.
    pub fn back_project(&self, point_px: [f64; 2], depth_m: f64) -> Point3<f64> {
        let i = &self.intrinsics;
        let in_camera = Point3::new(
            (point_px[0] - i.cx) / i.fx * depth_m,
            (point_px[1] - i.cy) / i.fy * depth_m,
            depth_m,
        );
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
