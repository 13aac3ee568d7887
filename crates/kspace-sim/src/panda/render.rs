//! [`Renderer`]: RGB frames of the simulated Panda as its camera sees it:
//! the arm's real link meshes (the crate `franka-description`, the FER's
//! visual meshes, in their colours) posed by the kinematics, the Franka
//! Hand and its fingers, a table and a background, obstacles as boxes in
//! the world (which hide what is behind them), flat Lambert shading,
//! seeded lighting variation and sensor noise, optional motion blur.
//!
//! A software z-buffer rasteriser, one thread: 23,340 triangles a frame,
//! about 13 ms a 640x480 frame with noise (8 ms without) on one core of
//! the 2-core machine (`cargo run --release -p kspace-sim --example
//! render_speed`). Deterministic for a given seed and frame number.

use nalgebra::{Matrix4, Point3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use kspace_types::{CameraModel, Frame};

use hal_panda::kinematics::{N_JOINTS, frames_in_world};

/// A box in the world, drawn (and hiding what is behind it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldBox {
    /// Centre, metres, world frame.
    pub center_m: [f64; 3],
    /// Half the side lengths along world x, y, z, metres.
    pub half_extents_m: [f64; 3],
    /// Colour, 0..255.
    pub rgb: [u8; 3],
}

/// What a rendered frame looks like besides the arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RenderConfig {
    /// Standard deviation of per-pixel sensor noise, intensity levels.
    pub noise_levels: f64,
    /// Frame-to-frame lighting variation: brightness gain within 1 +- this.
    pub lighting_jitter: f64,
    /// Motion blur: sub-frames averaged over the exposure (1 = none).
    pub blur_samples: usize,
    /// Exposure time for motion blur, seconds.
    pub exposure_secs: f64,
    /// Draw the table (the plane z = 0 in front of the robot).
    pub table: bool,
    /// Boxes in the world.
    pub boxes: Vec<WorldBox>,
    /// Seed of the noise and lighting.
    pub seed: u64,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            noise_levels: 2.0,
            lighting_jitter: 0.1,
            blur_samples: 1,
            exposure_secs: 0.01,
            table: true,
            boxes: Vec::new(),
            seed: 0,
        }
    }
}

/// A triangle mesh in one frame of the arm, with one colour per triangle.
#[derive(Debug, Clone)]
pub(crate) struct Mesh {
    /// Its name ("link3", "hand").
    pub name: String,
    /// Index into [`frames_in_world`]'s frames (0 = base .. 8 = flange).
    pub frame: usize,
    /// Fixed transform from that frame to the mesh's own frame.
    pub offset: Matrix4<f64>,
    pub tris: Vec<[Point3<f64>; 3]>,
    colours: Vec<[f64; 3]>,
}

/// Renders the simulated Panda. See the [module docs](self).
#[derive(Debug, Clone)]
pub struct Renderer {
    camera: CameraModel,
    meshes: std::sync::Arc<Vec<Mesh>>,
    config: RenderConfig,
    /// For a camera with lens distortion: where each image pixel looks in
    /// the undistorted picture drawn first.
    lens: Option<std::sync::Arc<LensMap>>,
}

/// A distorted camera's picture is drawn undistorted (straight lines stay
/// straight for the rasteriser) on a canvas wide enough for the whole
/// field of view, then resampled: each image pixel takes the canvas
/// point its undistorted ray meets.
#[derive(Debug)]
struct LensMap {
    w: usize,
    h: usize,
    cx: f64,
    cy: f64,
    /// Per image pixel (row-major), the four canvas pixels it blends and
    /// their weights, and the nearest canvas pixel (for the depth).
    taps: Vec<([u32; 4], [f32; 4], u32)>,
}

impl LensMap {
    fn of(camera: &CameraModel) -> Option<Self> {
        if camera.distortion().is_none() {
            return None;
        }
        let i = *camera.intrinsics();
        let (w, h) = (i.width as usize, i.height as usize);
        let mut at = Vec::with_capacity(w * h);
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for y in 0..h {
            for x in 0..w {
                // The camera's validation undistorts every border pixel,
                // so every pixel inside does too; the centre otherwise.
                let n = camera
                    .undistort_px([x as f64 + 0.5, y as f64 + 0.5])
                    .unwrap_or([0.0, 0.0]);
                let c = [i.fx * n[0] + i.cx, i.fy * n[1] + i.cy];
                for k in 0..2 {
                    lo[k] = lo[k].min(c[k]);
                    hi[k] = hi[k].max(c[k]);
                }
                at.push(c);
            }
        }
        let off = [2.0 - lo[0].floor(), 2.0 - lo[1].floor()];
        let (cw, ch) = (
            (hi[0].ceil() + off[0] + 2.0) as usize,
            (hi[1].ceil() + off[1] + 2.0) as usize,
        );
        let index = |x: f64, y: f64| {
            let (x, y) = (x.clamp(0.0, (cw - 1) as f64), y.clamp(0.0, (ch - 1) as f64));
            (y as usize * cw + x as usize) as u32
        };
        let taps = at
            .into_iter()
            .map(|c| {
                // Canvas pixel centres sit at +0.5.
                let (fx, fy) = (c[0] + off[0] - 0.5, c[1] + off[1] - 0.5);
                let (x0, y0) = (fx.floor(), fy.floor());
                let (tx, ty) = (fx - x0, fy - y0);
                (
                    [
                        index(x0, y0),
                        index(x0 + 1.0, y0),
                        index(x0, y0 + 1.0),
                        index(x0 + 1.0, y0 + 1.0),
                    ],
                    [
                        ((1.0 - tx) * (1.0 - ty)) as f32,
                        (tx * (1.0 - ty)) as f32,
                        ((1.0 - tx) * ty) as f32,
                        (tx * ty) as f32,
                    ],
                    index(fx.round(), fy.round()),
                )
            })
            .collect();
        Some(Self {
            w: cw,
            h: ch,
            cx: i.cx + off[0],
            cy: i.cy + off[1],
            taps,
        })
    }

    /// The image and depth from the canvas's: colours bilinear, depth
    /// from the nearest canvas pixel.
    fn resample(&self, canvas: &[u8], zbuf: &[f64], w: usize, h: usize) -> (Vec<u8>, Vec<f64>) {
        let mut img = vec![0u8; w * h * 3];
        let mut depth = vec![f64::INFINITY; w * h];
        for ((px, z), (idx, wt, nearest)) in img
            .chunks_exact_mut(3)
            .zip(depth.iter_mut())
            .zip(&self.taps)
        {
            let mut v = [0.0_f32; 3];
            for (&j, &wj) in idx.iter().zip(wt) {
                let j = 3 * j as usize;
                for (c, vc) in v.iter_mut().enumerate() {
                    *vc += wj * f32::from(canvas[j + c]);
                }
            }
            for (c, vc) in v.iter().enumerate() {
                px[c] = vc.round().clamp(0.0, 255.0) as u8;
            }
            *z = zbuf[*nearest as usize];
        }
        (img, depth)
    }
}

/// Why the meshes could not be read.
#[derive(Debug, thiserror::Error)]
#[error("mesh {name}: {reason}")]
pub struct MeshError {
    name: String,
    reason: String,
}

/// Triangles and one colour per triangle.
type Triangles = (Vec<[Point3<f64>; 3]>, Vec<[f64; 3]>);

fn load_glb(name: &str, bytes: &[u8]) -> Result<Triangles, MeshError> {
    let err = |reason: String| MeshError {
        name: name.to_owned(),
        reason,
    };
    let glb = gltf::Gltf::from_slice(bytes).map_err(|e| err(e.to_string()))?;
    let blob = glb
        .blob
        .as_deref()
        .ok_or_else(|| err("no binary chunk".into()))?;
    let mut tris = Vec::new();
    let mut colours = Vec::new();
    for mesh in glb.meshes() {
        for prim in mesh.primitives() {
            let c = prim.material().pbr_metallic_roughness().base_color_factor();
            let colour = [f64::from(c[0]), f64::from(c[1]), f64::from(c[2])];
            let reader = prim.reader(|_| Some(blob));
            let pos: Vec<Point3<f64>> = reader
                .read_positions()
                .ok_or_else(|| err("a primitive without positions".into()))?
                .map(|p| Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
                .collect();
            let idx: Vec<u32> = match reader.read_indices() {
                Some(i) => i.into_u32().collect(),
                None => (0..pos.len() as u32).collect(),
            };
            for t in idx.chunks_exact(3) {
                let get = |i: u32| {
                    pos.get(i as usize)
                        .copied()
                        .ok_or_else(|| err(format!("index {i} past {} positions", pos.len())))
                };
                tris.push([get(t[0])?, get(t[1])?, get(t[2])?]);
                colours.push(colour);
            }
        }
    }
    Ok((tris, colours))
}

/// The FER's (Panda's) meshes, each on its frame of the chain: links 0-7,
/// the hand and its two fingers (open 4 cm each).
pub(crate) fn arm_meshes() -> Result<Vec<Mesh>, MeshError> {
    let set = franka_description::MeshSet::for_robot(franka_description::Robot::Fer);
    let mut meshes = Vec::new();
    for (k, glb) in set.links.iter().enumerate() {
        let (tris, colours) = load_glb(&format!("link{k}"), glb)?;
        meshes.push(Mesh {
            name: format!("link{k}"),
            frame: k,
            offset: Matrix4::identity(),
            tris,
            colours,
        });
    }
    // The hand: the flange yawed by -45 degrees; the fingers 5.84 cm
    // along its axis, open 4 cm each, the second turned half a turn.
    let hand = rot_z(-std::f64::consts::FRAC_PI_4);
    let (tris, colours) = load_glb("hand", set.hand)?;
    meshes.push(Mesh {
        name: "hand".into(),
        frame: 8,
        offset: hand,
        tris,
        colours,
    });
    let (ftris, fcolours) = load_glb("finger", set.finger)?;
    for (side, turn, name) in [
        (1.0, 0.0, "left finger"),
        (-1.0, std::f64::consts::PI, "right finger"),
    ] {
        meshes.push(Mesh {
            name: name.into(),
            frame: 8,
            offset: hand * translation(0.0, side * 0.04, 0.0584) * rot_z(turn),
            tris: ftris.clone(),
            colours: fcolours.clone(),
        });
    }
    Ok(meshes)
}

fn translation(x: f64, y: f64, z: f64) -> Matrix4<f64> {
    Matrix4::new_translation(&Vector3::new(x, y, z))
}

fn rot_z(angle: f64) -> Matrix4<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), angle).to_homogeneous()
}

impl Renderer {
    /// The FER's (Panda's) meshes through `camera`.
    ///
    /// # Errors
    /// When a built-in mesh cannot be parsed (a broken build).
    pub fn new(camera: CameraModel, config: RenderConfig) -> Result<Self, MeshError> {
        let meshes = arm_meshes()?;
        let lens = LensMap::of(&camera).map(std::sync::Arc::new);
        Ok(Self {
            camera,
            meshes: std::sync::Arc::new(meshes),
            config,
            lens,
        })
    }

    /// The same arm with other settings (the meshes are shared).
    pub fn with_config(&self, config: RenderConfig) -> Self {
        Self {
            camera: self.camera.clone(),
            meshes: self.meshes.clone(),
            config,
            lens: self.lens.clone(),
        }
    }

    /// Triangles drawn for the arm.
    pub fn n_triangles(&self) -> usize {
        self.meshes.iter().map(|m| m.tris.len()).sum()
    }

    /// The camera.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// The settings.
    pub fn config(&self) -> &RenderConfig {
        &self.config
    }

    /// Frame `seq` at time `t_secs`, the arm at `q_rad` moving at
    /// `qdot_rad_s` (for motion blur).
    pub fn render(
        &self,
        seq: u64,
        t_secs: f64,
        q_rad: &[f64; N_JOINTS],
        qdot_rad_s: &[f64; N_JOINTS],
    ) -> Frame {
        self.render_with_depth(seq, t_secs, q_rad, qdot_rad_s).0
    }

    /// The arm's silhouette at `q_rad`: true where the arm covers a pixel
    /// (row-major), with no table or boxes in front of it. What a
    /// background difference gives on a real camera.
    pub fn arm_silhouette(&self, q_rad: &[f64; N_JOINTS]) -> Vec<bool> {
        let bare = self.with_config(RenderConfig {
            table: false,
            boxes: Vec::new(),
            ..self.config.clone()
        });
        let light = Vector3::new(-0.3, -0.5, -0.7).normalize();
        let (_, depth) = bare.render_once(q_rad, 1.0, &light);
        depth.iter().map(|z| z.is_finite()).collect()
    }

    /// [`Renderer::render`] and the depth (distance along the optical
    /// axis, metres; +inf where nothing is drawn) of the sharp image at
    /// `q_rad`, row-major.
    pub fn render_with_depth(
        &self,
        seq: u64,
        t_secs: f64,
        q_rad: &[f64; N_JOINTS],
        qdot_rad_s: &[f64; N_JOINTS],
    ) -> (Frame, Vec<f64>) {
        let w = self.camera.intrinsics().width as usize;
        let h = self.camera.intrinsics().height as usize;
        let mut rng =
            ChaCha8Rng::seed_from_u64(self.config.seed ^ seq.wrapping_mul(0x9e37_79b9_7f4a_7c15));
        let (gain, light) =
            crate::raster::lighting(&mut rng, self.config.lighting_jitter, [-0.4, -0.5, -0.8]);
        let n = self.config.blur_samples.max(1);
        let mut depth = Vec::new();
        let mut rgb: Vec<u8> = Vec::new();
        let mut acc: Vec<u16> = Vec::new();
        for s in 0..n {
            let back = if n > 1 {
                self.config.exposure_secs * s as f64 / (n - 1) as f64
            } else {
                0.0
            };
            let q: [f64; N_JOINTS] = std::array::from_fn(|j| q_rad[j] - qdot_rad_s[j] * back);
            let (img, z) = self.render_once(&q, gain, &light);
            if s == 0 {
                depth = z;
            }
            if n == 1 {
                rgb = img;
            } else {
                acc.resize(img.len(), 0);
                for (a, v) in acc.iter_mut().zip(&img) {
                    *a += u16::from(*v);
                }
            }
        }
        if n > 1 {
            rgb = acc
                .iter()
                .map(|&v| (f64::from(v) / n as f64).round() as u8)
                .collect();
        }
        crate::raster::add_noise(&mut rgb, self.config.noise_levels, &mut rng);
        let frame = Frame::new(seq, t_secs, w as u32, h as u32, rgb)
            .expect("the buffer matches the camera");
        (frame, depth)
    }

    /// Whether a world point projects into the image unhidden: nothing
    /// drawn is nearer than the point by more than `tolerance_m` (a
    /// keypoint inside a link sits behind that link's own surface).
    pub fn visible(
        &self,
        depth: &[f64],
        point: &Point3<f64>,
        tolerance_m: f64,
    ) -> Option<[f64; 2]> {
        let p = self.camera.project(point)?;
        let intr = self.camera.intrinsics();
        let (x, y) = (p[0].floor(), p[1].floor());
        if x < 0.0 || y < 0.0 || x >= f64::from(intr.width) || y >= f64::from(intr.height) {
            return None;
        }
        let z = self.camera.camera_from_world().transform_point(point).z;
        let d = depth.get(y as usize * intr.width as usize + x as usize)?;
        (z <= d + tolerance_m).then_some(p)
    }

    /// One sharp image, RGB, and its depth.
    fn render_once(
        &self,
        q: &[f64; N_JOINTS],
        gain: f64,
        light_world: &Vector3<f64>,
    ) -> (Vec<u8>, Vec<f64>) {
        let intr = *self.camera.intrinsics();
        let (out_w, out_h) = (intr.width as usize, intr.height as usize);
        // With a lens, the undistorted canvas (resampled at the end).
        let (w, h, cx, cy) = self
            .lens
            .as_ref()
            .map_or((out_w, out_h, intr.cx, intr.cy), |l| (l.w, l.h, l.cx, l.cy));
        let mut img = vec![0u8; w * h * 3];
        crate::raster::backdrop(&mut img, w, h);
        let mut zbuf = vec![f64::INFINITY; w * h];
        let cam = *self.camera.camera_from_world();
        let light = (cam.fixed_view::<3, 3>(0, 0) * light_world).normalize();
        let mut raster = crate::raster::Raster {
            img: &mut img,
            zbuf: &mut zbuf,
            w,
            h,
            fx: intr.fx,
            fy: intr.fy,
            cx,
            cy,
            light,
            gain,
        };
        if self.config.table {
            raster.table(&cam);
        }
        for b in &self.config.boxes {
            raster.world_box(&cam, b.center_m, b.half_extents_m, b.rgb);
        }
        let frames = frames_in_world(q);
        for m in self.meshes.iter() {
            let t = cam * frames[m.frame] * m.offset;
            for (tri, colour) in m.tris.iter().zip(&m.colours) {
                raster.tri_in(&t, tri, *colour);
            }
        }
        match &self.lens {
            Some(lens) => lens.resample(&img, &zbuf, out_w, out_h),
            None => (img, zbuf),
        }
    }
}

/// The simulated Panda seen through its rendered camera: the robot is the
/// simulator, and each frame is the renderer's picture of the arm's pose
/// at that moment (time on the simulator's clock). Join it to a keypoint
/// detector with [`kspace_types::DetectingCamera`], which then is robot
/// and camera at once.
#[derive(Debug)]
pub struct RenderedSim {
    sim: crate::panda::SimPanda,
    renderer: Renderer,
    seq: u64,
}

impl RenderedSim {
    /// Renders `sim` through its own camera.
    ///
    /// # Errors
    /// When the built-in meshes cannot be read.
    pub fn new(sim: crate::panda::SimPanda, config: RenderConfig) -> Result<Self, MeshError> {
        let renderer = Renderer::new(sim.config().camera.clone(), config)?;
        Ok(Self {
            sim,
            renderer,
            seq: 0,
        })
    }

    /// The simulator (ground truth for judging).
    pub fn sim(&self) -> &crate::panda::SimPanda {
        &self.sim
    }

    /// The simulator, mutably (to place the arm).
    pub fn sim_mut(&mut self) -> &mut crate::panda::SimPanda {
        &mut self.sim
    }

    /// The renderer.
    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }

    /// The picture of the arm now.
    pub fn render_now(&mut self) -> Frame {
        let truth = self.sim.ground_truth();
        let mut qdot = [0.0; N_JOINTS];
        for (&j, v) in self
            .sim
            .config()
            .moving_joints
            .iter()
            .zip(&truth.moving_qdot_rad_s)
        {
            qdot[j] = *v;
        }
        let f = self
            .renderer
            .render(self.seq, truth.t_secs, &truth.q_rad, &qdot);
        self.seq += 1;
        f
    }
}

impl kspace_types::FrameSource for RenderedSim {
    fn info(&self) -> kspace_types::FrameSourceInfo {
        let i = *self.renderer.camera().intrinsics();
        kspace_types::FrameSourceInfo {
            description: format!(
                "simulated Panda, rendered ({} triangles, noise {} levels)",
                self.renderer.n_triangles(),
                self.renderer.config().noise_levels
            ),
            image_size_px: [i.width, i.height],
            intrinsics: Some(i),
            distortion: {
                let d = self.renderer.camera().distortion();
                (!d.is_none()).then(|| kspace_types::Distortion {
                    model: "brown_conrady".into(),
                    coeffs: [d.k1, d.k2, d.p1, d.p2, d.k3],
                })
            },
        }
    }

    fn next_frame(&mut self) -> Result<Option<Frame>, kspace_types::DeviceError> {
        Ok(Some(self.render_now()))
    }
}

impl kspace_types::VelocityRobot for RenderedSim {
    fn n_joints(&self) -> usize {
        self.sim.n_joints()
    }
    fn joint_ids(&self) -> Vec<usize> {
        self.sim.joint_ids()
    }
    fn limits(&self) -> kspace_types::JointLimits {
        kspace_types::VelocityRobot::limits(&self.sim)
    }
    fn set_velocity_target(&mut self, q: &[f64]) -> Result<(), kspace_types::DeviceError> {
        self.sim.set_velocity_target(q)
    }
    fn advance(&mut self, d: f64) -> Result<(), kspace_types::DeviceError> {
        self.sim.advance(d)
    }
    fn stop(&mut self) -> Result<(), kspace_types::DeviceError> {
        self.sim.stop()
    }
}

impl kspace_types::JointReadout for RenderedSim {
    fn read_joints_rad(&mut self) -> Result<Vec<f64>, kspace_types::DeviceError> {
        self.sim.read_joints_rad()
    }
}

pub use kspace_types::Labelled;

/// How auto-labelled frames are drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelConfig {
    /// Frames to make.
    pub n_frames: usize,
    /// Each moving joint uniform in these ranges, rad.
    pub ranges_rad: Vec<[f64; 2]>,
    /// Chance that a frame gets one or two boxes in front of the arm
    /// (occluders in random colours).
    pub occluder_prob: f64,
    /// A keypoint this far behind the nearest drawn surface still counts
    /// as seen (it sits inside its own link), metres.
    pub visibility_tolerance_m: f64,
    /// Seed of poses, occluders, noise and light.
    pub seed: u64,
}

/// Renders `cfg.n_frames` frames of the simulated arm at random poses,
/// labelled from the kinematics (what the authors' KPDataGenerator does
/// with the real robot's encoders and calibration). Poses with a keypoint
/// out of view are drawn again. `progress(done, total)` now and then.
///
/// # Errors
/// A bad simulator configuration, or ranges that do not match its moving
/// joints.
pub fn labelled_frames(
    sim: &crate::panda::SimConfig,
    render: &RenderConfig,
    cfg: &LabelConfig,
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<Labelled>, crate::panda::SimError> {
    let mut panda = crate::panda::SimPanda::new(sim.clone())?;
    if cfg.ranges_rad.len() != sim.moving_joints.len() {
        return Err(crate::panda::SimError::InvalidConfig(format!(
            "{} ranges for {} moving joints",
            cfg.ranges_rad.len(),
            sim.moving_joints.len()
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let base = Renderer::new(sim.camera.clone(), render.clone())
        .map_err(|e| crate::panda::SimError::InvalidConfig(e.to_string()))?;
    let mut out = Vec::with_capacity(cfg.n_frames);
    let mut tries = 0usize;
    while out.len() < cfg.n_frames {
        tries += 1;
        if tries > 50 * cfg.n_frames.max(1) {
            return Err(crate::panda::SimError::InvalidConfig(
                "almost no pose in these ranges keeps every keypoint in view".into(),
            ));
        }
        let q: Vec<f64> = cfg
            .ranges_rad
            .iter()
            .map(|r| r[0] + (r[1] - r[0]) * rng.random::<f64>())
            .collect();
        panda.set_moving_joints(&q)?;
        let truth = panda.ground_truth();
        let projected = panda.project_keypoints(&truth.q_rad);
        let w = f64::from(sim.camera.intrinsics().width);
        let h = f64::from(sim.camera.intrinsics().height);
        let in_view = projected
            .iter()
            .all(|p| p.is_some_and(|p| p[0] >= 0.0 && p[1] >= 0.0 && p[0] < w && p[1] < h));
        // The arm never goes through the table.
        let above = panda
            .keypoints_in_world()
            .iter()
            .skip(1)
            .all(|p| p.z > 0.05);
        if !in_view || !above {
            continue;
        }
        let mut boxes = render.boxes.clone();
        if rng.random::<f64>() < cfg.occluder_prob {
            for _ in 0..rng.random_range(1..=2) {
                boxes.push(WorldBox {
                    center_m: [
                        -0.2 + 1.1 * rng.random::<f64>(),
                        -0.65 + 0.35 * rng.random::<f64>(),
                        0.1 + 0.8 * rng.random::<f64>(),
                    ],
                    half_extents_m: std::array::from_fn(|_| 0.03 + 0.07 * rng.random::<f64>()),
                    rgb: std::array::from_fn(|_| rng.random::<u8>()),
                });
            }
        }
        let renderer = base.with_config(RenderConfig {
            boxes,
            seed: cfg.seed ^ 0x5eed,
            ..render.clone()
        });
        let seq = out.len() as u64;
        let (frame, depth) =
            renderer.render_with_depth(seq, seq as f64, &truth.q_rad, &[0.0; N_JOINTS]);
        let keypoints = panda
            .keypoints_in_world()
            .iter()
            .map(|p| renderer.visible(&depth, p, cfg.visibility_tolerance_m))
            .collect();
        out.push(Labelled { frame, keypoints });
        if out.len() % 20 == 0 {
            progress(out.len(), cfg.n_frames);
        }
    }
    progress(out.len(), cfg.n_frames);
    Ok(out)
}

/// A checksum of what the renderer and the labelling make of a few fixed
/// poses (three images with occluders, their pixels and labels): it
/// changes when the meshes, the camera, the shading, the noise, the
/// kinematics or the labelling change, so a detector trained on rendered
/// images can say whether it still matches them.
///
/// # Errors
/// As [`labelled_frames`].
pub fn fingerprint(
    sim: &crate::panda::SimConfig,
    render: &RenderConfig,
) -> Result<u64, crate::panda::SimError> {
    let cfg = LabelConfig {
        n_frames: 3,
        ranges_rad: crate::panda::label_ranges(&sim.moving_joints),
        occluder_prob: 1.0,
        visibility_tolerance_m: 0.2,
        seed: 0,
    };
    let mut h = kspace_types::Fnv1a64::new();
    for it in labelled_frames(sim, render, &cfg, |_, _| {})? {
        h.update(it.frame.rgb());
        for k in &it.keypoints {
            match k {
                Some(p) => {
                    h.update(&p[0].to_le_bytes());
                    h.update(&p[1].to_le_bytes());
                }
                None => h.update(b"-"),
            }
        }
    }
    Ok(h.finish())
}
