//! `planner-app ui`: the local web page (crate `kspace-ui`): draw scenes
//! on the camera image, plan, watch runs live; on the simulator by
//! default, on a camera and a robot (real or rehearsing) with `--camera`
//! and `--robot`.

use std::io::Write;
use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;

use collision_polygon::Scene;
use hal_panda::{CameraSpec, RobotSpec};
use kspace_sim::panda::render::{RenderConfig, WorldBox};
use kspace_types::{ImageState, LatestFrame};
use kspace_ui::{App, Devices, LoadedRoadmap, Motion, RigConfig, RigDevices, Server, WorldConfig};
use kspace_vision::{TrackedCamera, Tracker, TrackerConfig};
use servo_adaptive::ServoConfig;

use crate::common::AnyMetric;
use crate::devices::{DeviceArgs, open_robot};
use crate::plan_cmd::CheckKind;

#[derive(Debug, Args)]
pub struct UiArgs {
    /// A roadmap to plan on; repeat it to choose on the page (an image and
    /// a learned one). The first one's nodes are the goals a click picks
    /// and the arm's start.
    #[arg(long, required = true)]
    pub roadmap: Vec<PathBuf>,
    /// The learned model, for a learned roadmap.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The scene file: read when it exists, written when the page saves.
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Boxes in the simulated world, JSON (`[{"center_m": [x, y, z],
    /// "half_extents_m": [..], "rgb": [r, g, b]}, ...]`): drawn in the
    /// camera frame, where "Propose obstacles" finds them.
    #[arg(long)]
    pub world: Option<PathBuf>,
    /// The node (of the first roadmap) the simulated arm starts at
    /// (default 0; on a camera that gives pictures the start is where it
    /// sees the arm).
    #[arg(long)]
    pub start: Option<usize>,
    /// The port (0 picks a free one and prints it).
    #[arg(long, default_value_t = 8080)]
    pub port: u16,
    /// The address to listen on. Keep it local and reach the page from
    /// another machine through an SSH port forward: whoever reaches the
    /// port can drive the robot.
    #[arg(long, default_value = "127.0.0.1")]
    pub bind: IpAddr,
    /// Runs' real-time factor (1: the arm moves at its real speed).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Keypoint noise, pixels (standard deviation).
    #[arg(long, default_value_t = 0.5)]
    pub noise_px: f64,
    /// Seed of the noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The edge test used for planning.
    #[arg(long, value_enum, default_value_t = CheckKind::Swept)]
    pub check: CheckKind,
    /// The arm's radius around each segment of its keypoint chain, pixels
    /// (as `run --body-radii-px`).
    #[arg(long, value_delimiter = ',')]
    pub body_radii_px: Vec<f64>,
    /// The simulator's fidelity (as `run --sim-profile`).
    #[arg(long, default_value_t = kspace_sim::panda::SimProfile::Limits)]
    pub sim_profile: kspace_sim::panda::SimProfile,
    /// The robot and camera (as `run`): by default the simulator and its
    /// exact keypoints; `--camera sim-rgb --detector M` sees the simulated
    /// arm through its rendered camera; a real camera or a recording with
    /// `--robot sim` rehearses (commands checked, never sent); with
    /// `--robot franka:HOST` every run moves the real arm once the user
    /// confirms it on the page.
    #[command(flatten)]
    pub devices: DeviceArgs,
    /// How long a rehearsal lasts, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub rehearse_secs: f64,
}

/// At most this many roadmaps on one page.
const MAX_ROADMAPS: usize = 8;

pub fn run(a: &UiArgs) -> Result<()> {
    if a.roadmap.len() > MAX_ROADMAPS {
        bail!(
            "at most {MAX_ROADMAPS} roadmaps on one page ({} given)",
            a.roadmap.len()
        );
    }
    if !(a.speed.is_finite() && a.speed > 0.0 && a.speed <= 100.0) {
        bail!("--speed {} must lie in (0, 100]", a.speed);
    }
    if !(a.noise_px.is_finite() && (0.0..=100.0).contains(&a.noise_px)) {
        bail!("--noise-px {} must lie in 0..=100", a.noise_px);
    }
    if !(a.rehearse_secs.is_finite() && a.rehearse_secs > 0.0 && a.rehearse_secs <= 3600.0) {
        bail!("--rehearse-secs {} must lie in (0, 3600]", a.rehearse_secs);
    }
    let mut roadmaps = Vec::new();
    for p in &a.roadmap {
        let rm = crate::common::load_roadmap(p)?;
        let metric = AnyMetric::for_roadmap(&rm, a.model.as_deref())?;
        rm.warm_up(metric.as_dyn())?;
        let file = p.file_name().map_or_else(
            || p.display().to_string(),
            |f| f.to_string_lossy().into_owned(),
        );
        roadmaps.push(LoadedRoadmap {
            name: format!("{} ({file})", rm.metric_name()),
            roadmap: rm,
            metric,
        });
    }
    let scene = match &a.scene {
        Some(p) if p.exists() => Some(Scene::load(p)?),
        _ => None,
    };
    let boxes = match &a.world {
        Some(p) => read_world(p)?,
        None => Vec::new(),
    };
    let sim = a.sim_profile.apply(kspace_sim::panda::SimConfig {
        noise_px: a.noise_px,
        seed: a.seed,
        ..kspace_sim::panda::SimConfig::default()
    });
    let render = RenderConfig {
        boxes,
        seed: a.seed,
        ..RenderConfig::default()
    };
    let nodes: Vec<ImageState> = roadmaps[0]
        .roadmap
        .nodes()
        .iter()
        .map(|n| n.image.clone())
        .collect();
    let devices = devices(a, nodes, &render)?;
    let app = App::new(
        roadmaps,
        scene,
        WorldConfig {
            profile: a.sim_profile,
            sim,
            render,
            start_node: a.start.unwrap_or(0),
            check: a.check.into(),
            body_radii_px: a.body_radii_px.clone(),
            servo: ServoConfig::default(),
            speed: a.speed,
            scene_path: a.scene.clone(),
        },
        devices,
    )?;
    let server = Server::bind(app, SocketAddr::new(a.bind, a.port))?;
    let addr = server.addr()?;
    if !a.bind.is_loopback() {
        eprintln!(
            "warning: listening on {addr}, not only this machine: whoever reaches it can drive the robot"
        );
    }
    // The token is the page's key: printed here once, never logged.
    outln!(
        "serving the page on {} (open this address: its token is required; Ctrl-C stops the server and any run)",
        server.url()?
    );
    std::io::stdout().flush()?;
    server.run(&crate::common::interrupt())?;
    outln!("stopped; the arm is at rest");
    Ok(())
}

/// What the page sees and drives, from `--robot`, `--camera` and
/// `--detector`; the rig's devices are opened on the page's worker thread.
fn devices(a: &UiArgs, nodes: Vec<ImageState>, render: &RenderConfig) -> Result<Devices> {
    let d: &DeviceArgs = &a.devices;
    d.refuse_soft_arm("ui")?;
    d.check_min_confidence()?;
    let n = nodes.first().map_or(0, ImageState::n_keypoints);
    let tracker = TrackerConfig {
        min_seen: TrackerConfig::default().min_seen.min(n),
        ..TrackerConfig::default()
    };
    if d.is_sim() {
        return Ok(match d.sim_vision(Some(nodes), tracker, render.clone())? {
            Some(v) => Devices::SimulatorVision(v),
            None => Devices::Simulator,
        });
    }
    if a.start.is_some() {
        bail!(
            "--start places the simulated arm at a node; with --camera {} the page starts where the camera sees the arm: leave --start out",
            d.camera
        );
    }
    // A camera that does not watch the simulated arm only rehearses.
    d.check_pairing(true)?;
    let motion = match d.robot {
        RobotSpec::Sim => Motion::Rehearsal {
            secs: a.rehearse_secs,
        },
        RobotSpec::Franka(_) => Motion::Real,
        RobotSpec::SoftArm => bail!("ui {}", crate::devices::SOFT_ARM_NOT_YET),
    };
    let latest = LatestFrame::new();
    let tee = latest.clone();
    let devices = d.clone();
    let open = Box::new(move || {
        let open = || -> Result<RigDevices> {
            let detecting = devices.keypoint_camera_teed(n, Some(tee))?;
            let tracked = TrackedCamera::new(detecting, Tracker::new(&nodes, tracker)?)?;
            let robot = open_robot(&devices.robot)?;
            Ok(RigDevices {
                robot,
                camera: Box::new(tracked),
            })
        };
        open().map_err(Into::into)
    });
    Ok(Devices::Rig(RigConfig {
        robot: match motion {
            Motion::Real => d.robot.to_string(),
            Motion::Rehearsal { .. } => "rehearsal (no robot moves)".to_owned(),
        },
        camera: d.camera.to_string(),
        motion,
        live: matches!(d.camera, CameraSpec::RealSense(_)),
        latest,
        open,
    }))
}

/// The world's boxes, checked.
fn read_world(p: &std::path::Path) -> Result<Vec<WorldBox>> {
    let text = kspace_types::input::read_text_bounded(p, kspace_types::input::limits::SCENE_BYTES)
        .with_context(|| format!("cannot read {}", p.display()))?;
    let boxes: Vec<WorldBox> = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a list of boxes", p.display()))?;
    if boxes.len() > 64 {
        bail!("{}: at most 64 boxes ({} given)", p.display(), boxes.len());
    }
    for (i, b) in boxes.iter().enumerate() {
        let ok = b.center_m.iter().all(|v| v.is_finite() && v.abs() <= 10.0)
            && b.half_extents_m
                .iter()
                .all(|v| v.is_finite() && *v > 0.0 && *v <= 5.0);
        if !ok {
            bail!(
                "{}: box {}: the centre must lie within 10 m and each half extent in (0, 5] m",
                p.display(),
                i + 1
            );
        }
    }
    Ok(boxes)
}
