//! `planner-app robot check`: connect to the robot (and camera), print what
//! they report, optionally run a short test motion.

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};

use std::path::PathBuf;

use hal_panda::{CameraSpec, RobotSpec, check_motion};
use kspace_sim::panda::{SimConfig, SimPanda};
use kspace_types::{
    FrameSource, Interruptible, JointReadout, KeypointCamera, KeypointDetector, VelocityRobot,
};

#[derive(Debug, Subcommand)]
pub enum RobotCommand {
    /// Connect, print joint angles, limits and the camera, grab one frame;
    /// with --motion, move the commanded joints a little out and back.
    Check(CheckArgs),
}

#[derive(Debug, Args)]
pub struct CheckArgs {
    /// The robot: `sim`, `softarm` or `franka:HOST` (build with feature
    /// `franka`).
    #[arg(long, default_value = "sim")]
    pub robot: RobotSpec,
    /// Also run a short test motion (each commanded joint at 10 % of its
    /// speed limit, at most --speed, out for 1 s and back). Moves the arm:
    /// keep the space around it clear and the stop button at hand.
    #[arg(long)]
    pub motion: bool,
    /// Largest joint speed of the test motion, rad/s.
    #[arg(long, default_value_t = 0.1)]
    pub speed: f64,
    /// The camera: `sim`, `realsense[:SERIAL]` (feature `realsense`),
    /// `video:FILE` or `frames:DIR`. Default: `sim` with the simulated
    /// robot, none with a real one.
    #[arg(long)]
    pub camera: Option<CameraSpec>,
    /// Run this keypoint detector on the frame: a TorchScript heatmap
    /// model, or colour-marker settings (FILE.json, see docs/your-arm.md).
    #[arg(long)]
    pub detector: Option<PathBuf>,
    /// Keypoints the detector reports.
    #[arg(long, default_value_t = 9, value_parser = crate::common::parse_keypoints)]
    pub keypoints: usize,
    /// Save the grabbed frame as an image (PNG, JPEG by extension); with
    /// the simulated camera, its rendered view of the arm.
    #[arg(long)]
    pub save_frame: Option<PathBuf>,
}

pub fn run(c: RobotCommand) -> Result<()> {
    match c {
        RobotCommand::Check(a) => check(&a),
    }
}

fn print_robot(robot: &mut (impl VelocityRobot + JointReadout)) -> Result<()> {
    let q = robot
        .read_joints_rad()
        .context("reading the joint angles")?;
    outln!("joint angles (rad): [{}]", fmt_values(&q));
    let ids: Vec<String> = robot
        .joint_ids()
        .iter()
        .map(|j| (j + 1).to_string())
        .collect();
    outln!("commanded joints: {}", ids.join(", "));
    print_limits(&robot.limits(), "rad");
    Ok(())
}

/// `[a, b, c]` to 4 decimals.
fn fmt_values(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:.4}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The velocity, acceleration and jerk limits, in `unit` (rad, or m for
/// the soft arm's tendon inputs) per second, s^2 and s^3.
fn print_limits(l: &kspace_types::JointLimits, unit: &str) {
    outln!(
        "velocity limits ({unit}/s): [{}]",
        fmt_values(l.velocity_rad_s())
    );
    outln!(
        "acceleration limits ({unit}/s^2): [{}]",
        fmt_values(l.acceleration_rad_s2())
    );
    outln!(
        "jerk limits ({unit}/s^3): [{}]",
        fmt_values(l.jerk_rad_s3())
    );
}

fn motion(robot: &mut dyn VelocityRobot, speed: f64) -> Result<()> {
    if !(speed.is_finite() && speed > 0.0) {
        bail!("--speed {speed} must be positive");
    }
    let mut robot = Interruptible::new(robot, crate::common::interrupt());
    let m = check_motion(&mut robot, speed, 1.0)
        .context("the test motion failed; the robot was stopped")?;
    outln!(
        "test motion: {} control periods in {:.2} s wall time, ended at rest",
        m.n_periods,
        m.wall_secs
    );
    Ok(())
}

fn check(a: &CheckArgs) -> Result<()> {
    if !(1..=64).contains(&a.keypoints) {
        bail!("--keypoints {} must lie in 1..=64", a.keypoints);
    }
    let sim_camera = match (&a.robot, &a.camera) {
        (RobotSpec::Sim | RobotSpec::SoftArm, None | Some(CameraSpec::Sim)) => true,
        (RobotSpec::SoftArm, Some(CameraSpec::SimRgb)) => false,
        (RobotSpec::SoftArm, Some(c)) => bail!(
            "the simulated soft arm is seen by its own cameras: --camera sim (its exact markers) or sim-rgb (its rendered pictures), not {c}"
        ),
        (RobotSpec::Franka(_), Some(CameraSpec::Sim)) => bail!(
            "the simulated camera watches the simulated arm, not {}: name the camera that sees it",
            a.robot
        ),
        _ => false,
    };
    if let Some(p) = &a.save_frame {
        crate::common::refuse_overwriting_inputs(&[a.detector.as_deref()], &[Some(p)])?;
    }
    if a.robot == RobotSpec::SoftArm {
        return soft_arm(a);
    }
    // The camera first, so a camera problem shows before the arm moves.
    if let Some(c) = a.camera.as_ref().filter(|c| c.gives_frames()) {
        frame_camera(c, a)?;
    } else if sim_camera && (a.save_frame.is_some() || a.detector.is_some()) {
        // The simulated camera gives keypoints, not pictures: the frame to
        // save (or to detect in) is its rendered view of the same arm.
        frame_camera(&CameraSpec::SimRgb, a)?;
    }
    match &a.robot {
        RobotSpec::Sim => {
            let mut sim = SimPanda::new(SimConfig::default())?;
            outln!("robot: simulated Panda (hal-panda)");
            print_robot(&mut sim)?;
            if sim_camera {
                let c = *sim.config().camera.intrinsics();
                outln!(
                    "camera: simulated, {}x{} fx {:.1} fy {:.1} cx {:.1} cy {:.1}",
                    c.width,
                    c.height,
                    c.fx,
                    c.fy,
                    c.cx,
                    c.cy
                );
                let obs = sim.capture()?;
                outln!(
                    "one frame: {} keypoints, {} seen",
                    obs.keypoints_px.len(),
                    obs.keypoints_px.iter().flatten().count()
                );
            }
            if a.motion {
                motion(&mut sim, a.speed)?;
            }
            Ok(())
        }
        RobotSpec::SoftArm => soft_arm(a),
        RobotSpec::Franka(host) => franka(host, a),
    }
}

/// `robot check --robot softarm`: the simulated soft arm's inputs and
/// limits, one frame of its markers, and with `--motion` the test motion.
#[cfg(feature = "softarm")]
fn soft_arm(a: &CheckArgs) -> Result<()> {
    use kspace_sim::softarm::{RenderedSoftArm, SoftArm, SoftArmLook, SoftArmSimConfig};
    let mut arm = SoftArm::new(SoftArmSimConfig::default())?;
    // The rendered camera first (with --camera sim-rgb, or to save a frame
    // or run a detector), so a camera problem shows before the arm moves.
    if a.camera == Some(CameraSpec::SimRgb) || a.save_frame.is_some() || a.detector.is_some() {
        let n = arm.config().arm.n_markers();
        let exact = arm.capture()?;
        let mut rendered = RenderedSoftArm::new(arm, SoftArmLook::default())?;
        let found = check_frames(&mut rendered, a, n)?;
        for (k, (det, want)) in found.iter().zip(&exact.keypoints_px).enumerate() {
            if let (Some(d), Some(w)) = (det, want) {
                outln!(
                    "marker {k}: {:.2} px from the simulator's own",
                    (d.px[0] - w[0]).hypot(d.px[1] - w[1])
                );
            }
        }
        arm = SoftArm::new(SoftArmSimConfig::default())?;
    }
    let c = arm.config().arm.clone();
    outln!(
        "robot: simulated soft arm (MuJoCo), {} sections of {} segments, {:.2} m; no joint read-out",
        c.sections,
        c.segments_per_section,
        c.length_m
    );
    outln!(
        "commanded inputs: {} tendon displacements, each within +-{} m",
        arm.n_joints(),
        arm.config().range_m
    );
    print_limits(&arm.limits(), "m");
    let obs = arm.capture()?;
    outln!(
        "one frame: {} markers, {} seen",
        obs.keypoints_px.len(),
        obs.keypoints_px.iter().flatten().count()
    );
    if a.motion {
        // 10 % of each input's rate limit at most (`check_motion`).
        motion(&mut arm, a.speed)?;
    }
    Ok(())
}

#[cfg(not(feature = "softarm"))]
fn soft_arm(_: &CheckArgs) -> Result<()> {
    bail!("this planner-app was built without the soft arm; rebuild with `--features softarm`")
}

/// Opens a camera that gives pictures, prints what it knows, grabs a frame
/// (saving it with --save-frame) and runs --detector on it.
fn frame_camera(spec: &CameraSpec, a: &CheckArgs) -> Result<()> {
    let mut source = crate::devices::open_frames(spec)?;
    check_frames(&mut source, a, a.keypoints).map(drop)
}

/// Prints what `source` knows, grabs a frame (saving it with
/// --save-frame) and runs --detector on it for `n_keypoints` keypoints,
/// returning what it found (nothing without --detector).
fn check_frames(
    source: &mut dyn FrameSource,
    a: &CheckArgs,
    n_keypoints: usize,
) -> Result<Vec<Option<kspace_types::Detection>>> {
    let info = source.info();
    outln!("camera: {}", info.description);
    outln!(
        "frame size: {}x{}",
        info.image_size_px[0],
        info.image_size_px[1]
    );
    match &info.intrinsics {
        Some(c) => outln!(
            "intrinsics: fx {:.2} fy {:.2} cx {:.2} cy {:.2}",
            c.fx,
            c.fy,
            c.cx,
            c.cy
        ),
        None => outln!("intrinsics: not known to this source"),
    }
    if let Some(d) = &info.distortion {
        outln!("distortion: {} {:?}", d.model, d.coeffs);
    }
    let frame = source
        .next_frame()
        .context("grabbing a frame")?
        .context("the recording holds no frame")?;
    outln!(
        "one frame: #{} at {:.3} s, {}x{}",
        frame.seq(),
        frame.t_secs(),
        frame.width(),
        frame.height()
    );
    if let Some(p) = &a.save_frame {
        let mat = hal_panda::frame_to_bgr(&frame)?;
        crate::draw::write_image(p, &mat)?;
        outln!("wrote {}", p.display());
    }
    let Some(model) = &a.detector else {
        return Ok(Vec::new());
    };
    let mut d = crate::devices::open_detector(model, n_keypoints, info.image_size_px)?;
    let found = d
        .detect(&frame)
        .map_err(|e| anyhow::anyhow!("keypoint detector: {e}"))?;
    for (k, det) in found.iter().enumerate() {
        match det {
            Some(det) => outln!(
                "keypoint {k}: ({:.1}, {:.1}) confidence {:.2}",
                det.px[0],
                det.px[1],
                det.confidence
            ),
            None => outln!("keypoint {k}: not found"),
        }
    }
    Ok(found)
}

#[cfg(feature = "franka")]
fn franka(host: &str, a: &CheckArgs) -> Result<()> {
    let mut robot = hal_panda::FrankaRobot::connect(hal_panda::FrankaConfig::new(host))?;
    outln!(
        "robot: Franka arm at {host} (FCI protocol version {})",
        robot.server_version()
    );
    print_robot(&mut robot)?;
    if a.motion {
        motion(&mut robot, a.speed)?;
        let peak = robot.peak_velocity_rad_s();
        outln!(
            "peak joint speeds reported by the robot (rad/s): {:?}; watchdog trips: {}",
            peak,
            robot.watchdog_trips()
        );
    }
    Ok(())
}

#[cfg(not(feature = "franka"))]
fn franka(host: &str, _: &CheckArgs) -> Result<()> {
    bail!(
        "this planner-app was built without the Franka backend; rebuild with `--features franka` to reach {host}"
    )
}
