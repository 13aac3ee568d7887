//! Opening what `--robot`, `--camera` and `--detector` name.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;

use hal_panda::{CameraSpec, RobotSpec};
use kspace_sim::panda::render::RenderConfig;
use kspace_sim::panda::{SimConfig, SimPanda};
use kspace_study::sim_run::Vision;
use kspace_types::{
    DetectingCamera, FrameSource, ImageState, KeypointDetector, LatestFrame, TeeFrames,
    VelocityRobot,
};
use kspace_vision::TorchDetector;
use kspace_vision::TrackerConfig;

/// The devices a command drives and watches.
#[derive(Debug, Clone, Args)]
pub struct DeviceArgs {
    /// The robot: `sim` (the Panda), `softarm` (the soft arm in MuJoCo,
    /// seen through its markers) or `franka:HOST` (build with feature
    /// `franka`).
    #[arg(long, default_value = "sim")]
    pub robot: RobotSpec,
    /// The camera: `sim`, `realsense[:SERIAL]` (feature `realsense`),
    /// `video:FILE` or `frames:DIR`. All but `sim` give pictures and need
    /// --detector.
    #[arg(long, default_value = "sim")]
    pub camera: CameraSpec,
    /// The keypoint detector for a camera that gives pictures: a
    /// TorchScript heatmap model (docs/detector.md), or a marker
    /// detector's settings, FILE.json (an arm wearing coloured markers;
    /// docs/your-arm.md).
    #[arg(long)]
    pub detector: Option<PathBuf>,
    /// Detections below this confidence count as missing keypoints (the
    /// tracker rejects the low ones that disagree with the rest).
    #[arg(long, default_value_t = DEFAULT_MIN_CONFIDENCE)]
    pub min_confidence: f64,
}

/// The default detection threshold: on the tuning trials (seed 11) the
/// tracked vision runs reached more goals at 0.25 than at 0.5, the tracker
/// rejecting the low detections that disagree with the others.
pub const DEFAULT_MIN_CONFIDENCE: f64 = 0.25;

/// Refuses a `--min-confidence` outside 0..1.
pub fn check_min_confidence(v: f64) -> Result<()> {
    if !(0.0..=1.0).contains(&v) {
        bail!("--min-confidence {v} must lie in 0..1");
    }
    Ok(())
}

impl Default for DeviceArgs {
    fn default() -> Self {
        Self {
            robot: RobotSpec::Sim,
            camera: CameraSpec::Sim,
            detector: None,
            min_confidence: DEFAULT_MIN_CONFIDENCE,
        }
    }
}

impl DeviceArgs {
    /// Whether robot and camera are the simulator's own pair (its exact
    /// keypoints, or its rendered camera).
    pub fn is_sim(&self) -> bool {
        self.robot == RobotSpec::Sim && matches!(self.camera, CameraSpec::Sim | CameraSpec::SimRgb)
    }

    /// Refuses pairings that cannot watch the arm being driven: the
    /// simulator's camera with a real arm; a real camera or recording with
    /// the simulated arm, unless nothing moves (`rehearsal`).
    pub fn check_pairing(&self, rehearsal: bool) -> Result<()> {
        match (&self.robot, &self.camera) {
            (RobotSpec::SoftArm, CameraSpec::Sim | CameraSpec::SimRgb) => Ok(()),
            (RobotSpec::SoftArm, c) => bail!(
                "the simulated soft arm is seen by its own cameras: --camera sim (its exact markers) or sim-rgb (its rendered pictures), not {c}"
            ),
            (RobotSpec::Franka(_), CameraSpec::Sim | CameraSpec::SimRgb) => bail!(
                "the simulated camera watches the simulated arm, not {}: name the camera that sees it (--camera realsense, ...)",
                self.robot
            ),
            (RobotSpec::Sim, CameraSpec::SimRgb) => Ok(()),
            (RobotSpec::Sim, c) if c.gives_frames() && !rehearsal => bail!(
                "--camera {c} does not watch the simulated arm: drive the arm it sees (--robot franka:HOST), or add --dry-run to rehearse without motion"
            ),
            _ => Ok(()),
        }
    }

    /// Refuses the soft arm for a command that does not drive it yet.
    pub fn refuse_soft_arm(&self, command: &str) -> Result<()> {
        if self.robot == RobotSpec::SoftArm {
            bail!("{command} {SOFT_ARM_NOT_YET}");
        }
        Ok(())
    }

    /// Refuses a `--min-confidence` outside 0..1.
    pub fn check_min_confidence(&self) -> Result<()> {
        check_min_confidence(self.min_confidence)
    }

    /// A camera that gives pictures, joined to its keypoint detector.
    pub fn keypoint_camera(&self, n_keypoints: usize) -> Result<PictureCamera> {
        self.keypoint_camera_teed(n_keypoints, None)
    }

    /// [`Self::keypoint_camera`], its frames also teed into `tee` (for a
    /// viewer beside the controller).
    pub fn keypoint_camera_teed(
        &self,
        n_keypoints: usize,
        tee: Option<LatestFrame>,
    ) -> Result<PictureCamera> {
        self.check_min_confidence()?;
        let Some(model) = &self.detector else {
            bail!(
                "--camera {} gives pictures: pass the keypoint detector that finds the arm's {n_keypoints} keypoints in them with --detector MODEL.pt (docs/detector.md)",
                self.camera
            );
        };
        let source = open_frames(&self.camera)?;
        let source: Box<dyn FrameSource> = match tee {
            Some(t) => Box::new(TeeFrames::new(source, t)),
            None => source,
        };
        let size = source.info().image_size_px;
        let detector = open_detector(model, n_keypoints, size)?;
        Ok(DetectingCamera::new(source, detector, self.min_confidence))
    }

    /// The rendered camera's pixel path when `--camera sim-rgb` asks for it
    /// (`None` for any other camera), tracking from `track_states`.
    ///
    /// # Errors
    /// `sim-rgb` without `--detector`.
    pub fn sim_vision(
        &self,
        track_states: Option<Vec<ImageState>>,
        tracker: TrackerConfig,
        render: RenderConfig,
    ) -> Result<Option<Vision>> {
        if self.camera != CameraSpec::SimRgb {
            return Ok(None);
        }
        let Some(detector) = &self.detector else {
            bail!(
                "--camera sim-rgb gives pictures: pass the keypoint detector with --detector MODEL.pt (`planner-app detector train`)"
            );
        };
        if self.robot == RobotSpec::Sim && is_marker_settings(detector) {
            bail!(
                "--camera sim-rgb renders the Panda, which wears no markers: pass its heatmap detector with --detector MODEL.pt, not {}",
                detector.display()
            );
        }
        Ok(Some(Vision {
            detector: detector.clone(),
            min_confidence: self.min_confidence,
            track_states,
            tracker,
            render,
        }))
    }
}

/// Opens a camera that gives pictures; `sim-rgb` renders a simulator at
/// its default pose.
pub fn open_frames(spec: &CameraSpec) -> Result<Box<dyn FrameSource>> {
    if *spec == CameraSpec::SimRgb {
        let sim = SimPanda::new(SimConfig::default())?;
        return Ok(Box::new(kspace_sim::panda::render::RenderedSim::new(
            sim,
            kspace_sim::panda::render::RenderConfig::default(),
        )?));
    }
    spec.open_frames()
        .with_context(|| format!("opening camera {spec}"))
}

/// A camera that gives pictures, joined to the detector `--detector`
/// names.
pub type PictureCamera = DetectingCamera<Box<dyn FrameSource>, Box<dyn KeypointDetector + Send>>;

pub use kspace_vision::is_marker_settings;

/// Opens the detector `path` names for `n_keypoints` keypoints on `size`
/// frames: a marker detector from its settings (`.json`), else a
/// TorchScript heatmap model.
pub fn open_detector(
    path: &Path,
    n_keypoints: usize,
    size: [u32; 2],
) -> Result<Box<dyn KeypointDetector + Send>> {
    kspace_vision::open_detector(path, n_keypoints, size).with_context(|| {
        format!(
            "loading the keypoint detector for {n_keypoints} keypoints on {}x{} frames",
            size[0], size[1]
        )
    })
}

/// Loads a TorchScript detector for `n_keypoints` keypoints on `size`
/// frames.
pub fn load_detector(model: &Path, n_keypoints: usize, size: [u32; 2]) -> Result<TorchDetector> {
    TorchDetector::load(model, n_keypoints, size).with_context(|| {
        format!(
            "loading the keypoint detector for {n_keypoints} keypoints on {}x{} frames",
            size[0], size[1]
        )
    })
}

/// What the commands that do not take `--robot softarm` yet say.
pub const SOFT_ARM_NOT_YET: &str = "does not drive the soft arm yet: it goes through `dataset collect`, `robot check`, `model train`, `roadmap build`, `plan` and `run` so far (docs/softarm.md)";

/// The robot `spec` names; the simulator at its default pose.
pub fn open_robot(spec: &RobotSpec) -> Result<Box<dyn VelocityRobot>> {
    match spec {
        RobotSpec::Sim => Ok(Box::new(SimPanda::new(SimConfig::default())?)),
        RobotSpec::SoftArm => bail!("this command {SOFT_ARM_NOT_YET}"),
        RobotSpec::Franka(host) => open_franka(host),
    }
}

#[cfg(feature = "franka")]
fn open_franka(host: &str) -> Result<Box<dyn VelocityRobot>> {
    Ok(Box::new(hal_panda::FrankaRobot::connect(
        hal_panda::FrankaConfig::new(host),
    )?))
}

#[cfg(not(feature = "franka"))]
fn open_franka(host: &str) -> Result<Box<dyn VelocityRobot>> {
    bail!(
        "this planner-app was built without the Franka backend; rebuild with `--features franka` to reach {host}"
    )
}
