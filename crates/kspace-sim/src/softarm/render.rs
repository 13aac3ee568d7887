//! The soft arm as its camera sees it ([`SoftArmRenderer`]): the tapered
//! tube (its true axis from MuJoCo) in pale silicone, a coloured band
//! round it at each marker, the mount, the table, obstacle boxes,
//! flat shading with seeded lighting variation and sensor noise. The
//! pictures a marker detector or a trained heatmap detector reads;
//! [`RenderedSoftArm`] is the arm and this camera at once.
//!
//! A pixel shows what projects to its index (its centre in OpenCV's
//! convention, as the camera's intrinsics and the marker detector take
//! it). The bands' colours are [`marker_hues_deg`]: hues spread evenly round
//! the colour wheel from red, fully saturated, one a marker from the
//! mount to the tip; `fixtures/softarm/markers.json` is the marker
//! detector's settings for the default arm's seven.

use nalgebra::{Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use kspace_types::{CameraModel, DeviceError, Frame, FrameSource, FrameSourceInfo, VelocityRobot};

use super::{SoftArm, SoftArmError, SoftArmTruth};
use crate::panda::render::WorldBox;
use crate::raster::{Raster, add_noise, backdrop, lighting};

/// Sides of the polygon the tube and the bands are drawn with.
const SIDES: usize = 16;
/// The bands stand this much proud of the tube (a fraction of its radius).
const BAND_PROUD: f64 = 0.12;
/// The tube's colour: pale, unsaturated silicone.
const TUBE_RGB: [f64; 3] = [0.86, 0.86, 0.83];
/// The mount's colour: dark grey.
const MOUNT_RGB: [u8; 3] = [60, 62, 66];
/// The direction the light travels, before its per-frame variation: from
/// above and behind the camera.
const LIGHT: [f64; 3] = [0.1, 0.8, -0.6];

/// What a rendered soft-arm frame looks like besides the arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SoftArmLook {
    /// Standard deviation of per-pixel sensor noise, intensity levels.
    pub noise_levels: f64,
    /// Frame-to-frame lighting variation: brightness gain within 1 +- this
    /// (the light's direction varies too).
    pub lighting_jitter: f64,
    /// Draw the table (the plane z = 0).
    pub table: bool,
    /// Boxes in the world (obstacles, clutter), drawn and hiding what is
    /// behind them.
    pub boxes: Vec<WorldBox>,
    /// Length of each marker band along the tube, m.
    pub band_length_m: f64,
    /// Seed of the noise and lighting.
    pub seed: u64,
}

impl Default for SoftArmLook {
    fn default() -> Self {
        Self {
            noise_levels: 2.0,
            lighting_jitter: 0.1,
            table: true,
            boxes: Vec::new(),
            band_length_m: 0.016,
            seed: 0,
        }
    }
}

/// Each of `n` markers' hue, degrees: spread evenly from red (0) round the
/// colour wheel, from the mount to the tip.
pub fn marker_hues_deg(n: usize) -> Vec<f64> {
    (0..n).map(|k| 360.0 * k as f64 / n as f64).collect()
}

/// A fully saturated colour of hue `h` degrees at value 0.95, 0..1.
fn hue_rgb(h: f64) -> [f64; 3] {
    let v = 0.95;
    let h6 = (h.rem_euclid(360.0)) / 60.0;
    let x = v * (1.0 - (h6 % 2.0 - 1.0).abs());
    match h6 as u32 {
        0 => [v, x, 0.0],
        1 => [x, v, 0.0],
        2 => [0.0, v, x],
        3 => [0.0, x, v],
        4 => [x, 0.0, v],
        _ => [v, 0.0, x],
    }
}

/// Renders the soft arm. See the [module docs](self).
#[derive(Debug, Clone)]
pub struct SoftArmRenderer {
    camera: CameraModel,
    look: SoftArmLook,
    /// The tube's radius at the start of each piece of its axis, and at
    /// the tip, m.
    radii_m: Vec<f64>,
    marker_rgb: Vec<[f64; 3]>,
}

impl SoftArmRenderer {
    /// The arm of `arm` through its own camera.
    ///
    /// # Errors
    /// [`SoftArmError::InvalidConfig`] for a camera with lens distortion
    /// (the rasteriser draws a pinhole), a band length that is not positive
    /// and finite, or noise or lighting jitter that is negative or not
    /// finite.
    pub fn new(arm: &SoftArm, look: SoftArmLook) -> Result<Self, SoftArmError> {
        let bad = |m: String| Err(SoftArmError::InvalidConfig(m));
        let camera = arm.config().camera.clone();
        if !camera.distortion().is_none() {
            return bad("the soft arm's rendered camera draws a pinhole: give it a camera without lens distortion".into());
        }
        if !(look.band_length_m.is_finite() && look.band_length_m > 0.0) {
            return bad(format!(
                "band_length_m is {}; it must be positive",
                look.band_length_m
            ));
        }
        for (name, v) in [
            ("noise_levels", look.noise_levels),
            ("lighting_jitter", look.lighting_jitter),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} is {v}; it must be 0 or more"));
            }
        }
        let mut radii_m = arm.tube_radii_m().to_vec();
        radii_m.push(arm.config().arm.radius_m[1]);
        let n = arm.config().arm.n_markers();
        let marker_rgb = marker_hues_deg(n).into_iter().map(hue_rgb).collect();
        Ok(Self {
            camera,
            look,
            radii_m,
            marker_rgb,
        })
    }

    /// The camera.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// The look.
    pub fn look(&self) -> &SoftArmLook {
        &self.look
    }

    /// Frame `seq` of the arm in `truth`'s shape, and the depth (distance
    /// along the optical axis, m; +inf where nothing is drawn), row-major.
    ///
    /// # Panics
    /// Never for a `truth` of this renderer's arm; a `truth` of another
    /// arm (other counts of axis points) draws what it can.
    pub fn render(&self, seq: u64, truth: &SoftArmTruth) -> (Frame, Vec<f64>) {
        let intr = *self.camera.intrinsics();
        let (w, h) = (intr.width as usize, intr.height as usize);
        let mut rng =
            ChaCha8Rng::seed_from_u64(self.look.seed ^ seq.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        let (gain, light_world) = lighting(&mut rng, self.look.lighting_jitter, LIGHT);
        let mut img = vec![0u8; w * h * 3];
        backdrop(&mut img, w, h);
        let mut zbuf = vec![f64::INFINITY; w * h];
        let cam = *self.camera.camera_from_world();
        let light = (cam.fixed_view::<3, 3>(0, 0) * light_world).normalize();
        let mut raster = Raster {
            img: &mut img,
            zbuf: &mut zbuf,
            w,
            h,
            fx: intr.fx,
            fy: intr.fy,
            // The rasteriser samples pixel x at x + 0.5; shifted by half a
            // pixel, a pixel shows what projects to its index, the centre
            // in OpenCV's convention (and the marker detector's).
            cx: intr.cx + 0.5,
            cy: intr.cy + 0.5,
            light,
            gain,
        };
        if self.look.table {
            raster.table(&cam);
        }
        for b in &self.look.boxes {
            raster.world_box(&cam, b.center_m, b.half_extents_m, b.rgb);
        }
        let axis: Vec<Vector3<f64>> = truth.axis_m.iter().map(|p| Vector3::from(*p)).collect();
        if let Some(top) = axis.first() {
            let r = self.radii_m.first().copied().unwrap_or(0.02);
            raster.world_box(
                &cam,
                [top.x, top.y, top.z + 2.0 * r + 0.01],
                [2.0 * r, 2.0 * r, 0.01],
                MOUNT_RGB,
            );
        }
        // The tube: rings at each axis point, square to the mean of the
        // pieces either side, joined by quads.
        let dir = |i: usize| -> Vector3<f64> {
            let before = (i > 0).then(|| axis[i] - axis[i - 1]);
            let after = (i + 1 < axis.len()).then(|| axis[i + 1] - axis[i]);
            let d = match (before, after) {
                (Some(a), Some(b)) => a.normalize() + b.normalize(),
                (Some(a), None) | (None, Some(a)) => a,
                (None, None) => -Vector3::z(),
            };
            d.try_normalize(1e-12).unwrap_or(-Vector3::z())
        };
        let rings: Vec<Vec<Point3<f64>>> = (0..axis.len())
            .map(|i| {
                let r = self.radii_m.get(i).or(self.radii_m.last()).copied();
                ring(axis[i], dir(i), r.unwrap_or(0.01))
            })
            .collect();
        for pair in rings.windows(2) {
            tube_band(&mut raster, &cam, &pair[0], &pair[1], TUBE_RGB);
        }
        if let Some(last) = rings.last() {
            cap(&mut raster, &cam, axis[axis.len() - 1], last, TUBE_RGB);
        }
        // The bands: a short proud cylinder centred on each marker.
        for (k, m) in truth.markers_m.iter().enumerate() {
            let c = Vector3::from(*m);
            let (d, r) = self.along(&axis, c);
            let half = d * (self.look.band_length_m / 2.0);
            let r = r * (1.0 + BAND_PROUD);
            let (a, b) = (ring(c - half, d, r), ring(c + half, d, r));
            let colour = self.marker_rgb.get(k).copied().unwrap_or(TUBE_RGB);
            tube_band(&mut raster, &cam, &a, &b, colour);
            cap(&mut raster, &cam, c - half, &a, colour);
            cap(&mut raster, &cam, c + half, &b, colour);
        }
        add_noise(&mut img, self.look.noise_levels, &mut rng);
        let frame = Frame::new(seq, truth.t_secs, w as u32, h as u32, img)
            .expect("the buffer matches the camera");
        (frame, zbuf)
    }

    /// The tube's direction and radius at the axis point nearest `c`.
    fn along(&self, axis: &[Vector3<f64>], c: Vector3<f64>) -> (Vector3<f64>, f64) {
        let i = (0..axis.len())
            .min_by(|&a, &b| (axis[a] - c).norm().total_cmp(&(axis[b] - c).norm()))
            .unwrap_or(0);
        let d = if i + 1 < axis.len() {
            axis[i + 1] - axis[i]
        } else if i > 0 {
            axis[i] - axis[i - 1]
        } else {
            -Vector3::z()
        };
        let r = self.radii_m.get(i).or(self.radii_m.last()).copied();
        (
            d.try_normalize(1e-12).unwrap_or(-Vector3::z()),
            r.unwrap_or(0.01),
        )
    }

    /// Where each marker of `truth` is seen in the image: its projection,
    /// `None` where it falls outside the image or something drawn in
    /// `depth` (from [`SoftArmRenderer::render`]) is nearer than its band's
    /// front by more than 5 mm (a box in front of it). The ground truth
    /// that scores a detector.
    pub fn visible_markers(&self, depth: &[f64], truth: &SoftArmTruth) -> Vec<Option<[f64; 2]>> {
        let intr = self.camera.intrinsics();
        let axis: Vec<Vector3<f64>> = truth.axis_m.iter().map(|p| Vector3::from(*p)).collect();
        truth
            .markers_m
            .iter()
            .map(|m| {
                let p = Point3::new(m[0], m[1], m[2]);
                let px = self
                    .camera
                    .project(&p)
                    .filter(|px| self.camera.in_image(*px))?;
                let (x, y) = ((px[0] + 0.5).floor(), (px[1] + 0.5).floor());
                if x >= f64::from(intr.width) || y >= f64::from(intr.height) {
                    return None;
                }
                let (x, y) = (x as usize, y as usize);
                let d = *depth.get(y * intr.width as usize + x)?;
                let (_, r) = self.along(&axis, Vector3::from(*m));
                let z = self.camera.camera_from_world().transform_point(&p).z;
                (z - r * (1.0 + BAND_PROUD) <= d + 0.005).then_some(px)
            })
            .collect()
    }
}

/// `SIDES` points round `c` at radius `r`, square to the unit `d`.
fn ring(c: Vector3<f64>, d: Vector3<f64>, r: f64) -> Vec<Point3<f64>> {
    let seed = if d.y.abs() < 0.9 {
        Vector3::y()
    } else {
        Vector3::x()
    };
    let u = d.cross(&seed).normalize();
    let v = d.cross(&u);
    (0..SIDES)
        .map(|s| {
            let a = std::f64::consts::TAU * s as f64 / SIDES as f64;
            Point3::from(c + r * (a.cos() * u + a.sin() * v))
        })
        .collect()
}

/// The side of a tube between two rings.
fn tube_band(
    raster: &mut Raster<'_>,
    cam: &nalgebra::Matrix4<f64>,
    a: &[Point3<f64>],
    b: &[Point3<f64>],
    colour: [f64; 3],
) {
    let n = a.len().min(b.len());
    for s in 0..n {
        let t = (s + 1) % n;
        raster.tri(cam, &[a[s], a[t], b[t]], colour);
        raster.tri(cam, &[a[s], b[t], b[s]], colour);
    }
}

/// A disc closing a ring round `c`.
fn cap(
    raster: &mut Raster<'_>,
    cam: &nalgebra::Matrix4<f64>,
    c: Vector3<f64>,
    ring: &[Point3<f64>],
    colour: [f64; 3],
) {
    let c = Point3::from(c);
    for s in 0..ring.len() {
        raster.tri(cam, &[c, ring[s], ring[(s + 1) % ring.len()]], colour);
    }
}

/// The simulated soft arm seen through its rendered camera: the robot is
/// the arm, and each frame is the renderer's picture of its shape at that
/// moment. Join it to a keypoint detector (the marker detector, or a
/// heatmap detector trained on these pictures) with
/// [`kspace_types::DetectingCamera`], which then is robot and camera at
/// once.
#[derive(Debug)]
pub struct RenderedSoftArm {
    arm: SoftArm,
    renderer: SoftArmRenderer,
    seq: u64,
}

impl RenderedSoftArm {
    /// Renders `arm` through its own camera.
    ///
    /// # Errors
    /// As [`SoftArmRenderer::new`].
    pub fn new(arm: SoftArm, look: SoftArmLook) -> Result<Self, SoftArmError> {
        let renderer = SoftArmRenderer::new(&arm, look)?;
        Ok(Self {
            arm,
            renderer,
            seq: 0,
        })
    }

    /// The arm (ground truth for judging).
    pub fn arm(&self) -> &SoftArm {
        &self.arm
    }

    /// The arm, mutably (to place it, to watch it).
    pub fn arm_mut(&mut self) -> &mut SoftArm {
        &mut self.arm
    }

    /// The renderer.
    pub fn renderer(&self) -> &SoftArmRenderer {
        &self.renderer
    }

    /// The picture of the arm now, and where its markers are seen (the
    /// ground truth [`SoftArmRenderer::visible_markers`] gives).
    pub fn render_now(&mut self) -> (Frame, Vec<Option<[f64; 2]>>) {
        let truth = self.arm.ground_truth();
        let (frame, depth) = self.render(&truth);
        let seen = self.renderer.visible_markers(&depth, &truth);
        (frame, seen)
    }

    /// The next picture of `truth`, and its depth.
    fn render(&mut self, truth: &SoftArmTruth) -> (Frame, Vec<f64>) {
        let out = self.renderer.render(self.seq, truth);
        self.seq += 1;
        out
    }
}

impl FrameSource for RenderedSoftArm {
    fn info(&self) -> FrameSourceInfo {
        let i = *self.renderer.camera().intrinsics();
        FrameSourceInfo {
            description: format!(
                "simulated soft arm, rendered ({} marker bands, noise {} levels)",
                self.renderer.marker_rgb.len(),
                self.renderer.look().noise_levels
            ),
            image_size_px: [i.width, i.height],
            intrinsics: Some(i),
            distortion: None,
        }
    }

    fn next_frame(&mut self) -> Result<Option<Frame>, DeviceError> {
        // The camera's picture alone: which markers show is the
        // detector's to find.
        let truth = self.arm.ground_truth();
        Ok(Some(self.render(&truth).0))
    }
}

impl VelocityRobot for RenderedSoftArm {
    fn n_joints(&self) -> usize {
        self.arm.n_joints()
    }
    fn joint_ids(&self) -> Vec<usize> {
        self.arm.joint_ids()
    }
    fn limits(&self) -> kspace_types::JointLimits {
        self.arm.limits()
    }
    fn set_velocity_target(&mut self, qdot: &[f64]) -> Result<(), DeviceError> {
        self.arm.set_velocity_target(qdot)
    }
    fn advance(&mut self, duration_secs: f64) -> Result<(), DeviceError> {
        self.arm.advance(duration_secs)
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        self.arm.stop()
    }
}
