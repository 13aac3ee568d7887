//! `planner-app run`: plan (or read a plan) and servo the arm: the
//! simulated Panda by default (judged from its ground truth), or a real arm
//! watched by a real camera (`--robot`, `--camera`, `--detector`); with
//! `--dry-run`, the camera, planner and controller run and the commands are
//! logged, never sent.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;

use collision_polygon::{PolygonChecker, Scene};
use kspace_types::ImageState;
use lazy_prm::Endpoint;
use servo_adaptive::ServoConfig;

use crate::common::AnyMetric;
use crate::devices::DeviceArgs;
use crate::draw::{Canvas, ramp};
use crate::plan_cmd::CheckKind;
use kspace_study::RunFailure;
use kspace_study::sim_run::{Controller, SimRunOptions, simulate_with, write_csv};

/// Which controller drives the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ControllerArg {
    /// Adaptive visual servoing along the planned path.
    Servo,
    /// The artificial potential field, straight at the goal.
    Apf,
}

impl From<ControllerArg> for Controller {
    fn from(c: ControllerArg) -> Self {
        match c {
            ControllerArg::Servo => Self::Servo,
            ControllerArg::Apf => Self::Apf,
        }
    }
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// The roadmap file.
    #[arg(long)]
    pub roadmap: PathBuf,
    /// The scene (obstacles in pixels, JSON).
    #[arg(long)]
    pub scene: PathBuf,
    /// Start node id (the simulator is placed at its recorded joints).
    /// Required on the simulator; with a real camera the start is what it
    /// sees now, and a node id given here is refused.
    #[arg(long)]
    pub start: Option<usize>,
    /// Goal node id.
    #[arg(long)]
    pub goal: usize,
    /// Follow this path file (from `plan`) instead of planning.
    #[arg(long)]
    pub path: Option<PathBuf>,
    /// The controller.
    #[arg(long, value_enum, default_value_t = ControllerArg::Servo)]
    pub controller: ControllerArg,
    /// Keypoint noise, pixels (standard deviation).
    #[arg(long, default_value_t = 0.5)]
    pub noise_px: f64,
    /// Seed of the keypoint noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The learned model, for a learned roadmap.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The edge test used for planning.
    #[arg(long, value_enum, default_value_t = CheckKind::Swept)]
    pub check: CheckKind,
    /// The arm's radius around each segment of its keypoint chain, pixels
    /// (comma-separated, one a segment; `dataset body-width` measures them):
    /// every obstacle grows by its margin plus the segment's radius, so the
    /// whole arm, not only the chain, keeps clear. Default: a chain of zero
    /// width.
    #[arg(long, value_delimiter = ',')]
    pub body_radii_px: Vec<f64>,
    /// Write the error log (CSV).
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Write the outcome and metrics (JSON).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Draw the planned and executed keypoint paths.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Plot the run's keypoint error over time (PNG).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Robot, camera and keypoint detector.
    #[command(flatten)]
    pub devices: DeviceArgs,
    /// Rehearse: the camera, planning and the controller run live, every
    /// command is checked against the robot's limits and logged (--log),
    /// and none is sent; the arm stays at rest.
    #[arg(long)]
    pub dry_run: bool,
    /// How long a dry run lasts, seconds (robot clock).
    #[arg(long, default_value_t = 10.0)]
    pub dry_run_secs: f64,
    /// With a camera that gives pictures: use the detector's keypoints as
    /// they come, without the tracker (which rejects strays and fills
    /// missed or occluded keypoints from the roadmap's states).
    #[arg(long)]
    pub no_track: bool,
    /// The tracker loses a frame (the robot holds still) when fewer
    /// keypoints than this are seen.
    #[arg(long, default_value_t = 4, value_parser = crate::common::parse_keypoints)]
    pub min_seen: usize,
    /// The tracker's smoothing: weight of a new detection against the
    /// prediction (1 = none; lower is smoother and lags more).
    #[arg(long, default_value_t = 1.0)]
    pub track_alpha: f64,
    /// The simulator's fidelity: `ideal` (commands executed at once, exact
    /// frames), `limits` (Franka's rate limits, frames on time; noise from
    /// --noise-px) or `paper` (a 20 ms velocity lag, frames 67 ms late,
    /// 0.5 px noise, missed, stray and swapped keypoints, drifting joints).
    #[arg(long, default_value_t = kspace_sim::panda::SimProfile::Limits)]
    pub sim_profile: kspace_sim::panda::SimProfile,
}

/// The waypoints of a path file (`plan --out`), validated.
pub fn read_path(path: &std::path::Path) -> Result<Vec<ImageState>> {
    Ok(lazy_prm::PathFile::read(path)?.states())
}

pub fn run(a: &RunArgs) -> Result<()> {
    crate::common::refuse_overwriting_inputs(
        &[
            Some(&a.roadmap),
            Some(&a.scene),
            a.path.as_deref(),
            a.model.as_deref(),
        ],
        &[
            a.log.as_deref(),
            a.json.as_deref(),
            a.png.as_deref(),
            a.plot.as_deref(),
        ],
    )?;
    if a.dry_run
        && !(a.dry_run_secs.is_finite() && a.dry_run_secs > 0.0 && a.dry_run_secs <= 3600.0)
    {
        bail!("--dry-run-secs {} must lie in (0, 3600]", a.dry_run_secs);
    }
    a.devices.check_pairing(a.dry_run)?;
    if !a.devices.is_sim() {
        return crate::rig_run::run(a);
    }
    let Some(start) = a.start else {
        bail!("--start NODE is required on the simulator (it places the arm at that node)");
    };
    let rm = crate::common::load_roadmap(&a.roadmap)?;
    let scene = Scene::load(&a.scene)?;
    let checker =
        PolygonChecker::new(&scene, a.check.into())?.with_body_radii(a.body_radii_px.clone())?;
    checker.check_chain(rm.n_keypoints())?;
    for id in [start, a.goal] {
        if id >= rm.n_nodes() {
            bail!(
                "node {id} does not exist (the roadmap has {} nodes)",
                rm.n_nodes()
            );
        }
    }
    let path: Vec<ImageState> = match &a.path {
        Some(p) => {
            // A path file has at least one waypoint (PathFile checks it).
            let path = read_path(p)?;
            let goal = &rm.nodes()[a.goal].image;
            let ends_at_goal = path
                .last()
                .and_then(|last| last.euclidean_px(goal))
                .is_some_and(|d| d <= 1e-6);
            if !ends_at_goal {
                bail!(
                    "{} does not end at goal node {}: its last state is not that node's (plan it with --goal {1}, or give the goal the path ends at)",
                    p.display(),
                    a.goal
                );
            }
            path
        }
        None => {
            let metric = AnyMetric::for_roadmap(&rm, a.model.as_deref())?;
            rm.warm_up(metric.as_dyn())?;
            let planned = rm.query(
                &Endpoint::Node(start),
                &Endpoint::Node(a.goal),
                metric.as_dyn(),
                &checker,
                &mut rm.edge_cache(),
            )?;
            planned.states.into_iter().map(|s| s.image).collect()
        }
    };
    let cfg = ServoConfig::default();
    let vision = vision(a, &rm)?;
    if let Some(v) = &vision {
        outln!(
            "seeing through the rendered camera: detector {}, tracking {}",
            v.detector.display(),
            if v.track_states.is_some() {
                "on"
            } else {
                "off"
            }
        );
    }
    let outcome = simulate_with(
        &rm.nodes()[start],
        &path,
        &checker,
        a.controller.into(),
        a.noise_px,
        a.seed,
        &cfg,
        &SimRunOptions {
            dry_run_secs: a.dry_run.then_some(a.dry_run_secs),
            interrupt: Some(crate::common::interrupt()),
            vision,
            profile: a.sim_profile,
            track_exact: None,
            judge: Some(std::sync::Arc::new(kspace_study::sim_run::judge_of(
                &scene,
            )?)),
            observer: None,
        },
    )?;
    if crate::common::was_interrupted() {
        bail!(
            "interrupted by Ctrl-C at t = {:.1} s; the arm was stopped",
            outcome.log.steps.last().map_or(0.0, |s| s.t_secs)
        );
    }
    let verdict = if a.dry_run {
        dry_run_verdict(
            &outcome.log,
            outcome.failure.as_ref(),
            outcome.executed_joint_rad,
        )
    } else {
        print_sim_outcome(&outcome);
        match outcome.failure_reason() {
            // The exit code says the job failed; the outputs are written.
            Some(f) => Err(anyhow::anyhow!("the run failed: {f}")),
            None => Ok(()),
        }
    };
    write_sim_outputs(a, &rm, &scene, &path, &outcome)?;
    verdict
}

/// What a simulated run did, on standard output.
fn print_sim_outcome(outcome: &kspace_study::sim_run::RunOutcome) {
    let m = &outcome.metrics;
    let fmt = |v: Option<f64>| v.map_or_else(|| "n/a".to_owned(), |s| format!("{s:.1} s"));
    match outcome.failure_reason() {
        None => outln!(
            "success: reached the goal ({} waypoints), final error {:.1} px",
            outcome.waypoints,
            outcome.final_error_px
        ),
        Some(f) => outln!(
            "failure: {f} (reached {}/{} waypoints)",
            outcome.waypoints_reached,
            outcome.waypoints
        ),
    }
    outln!(
        "system rise {} settling {}; end effector rise {} settling {}; overshoot {:.2} %; execution {:.1} s; joint motion {:.2} rad",
        fmt(m.system.rise_secs),
        fmt(m.system.settling_secs),
        fmt(m.end_effector.rise_secs),
        fmt(m.end_effector.settling_secs),
        m.system.overshoot_pct,
        m.execution_secs,
        outcome.executed_joint_rad
    );
    outln!(
        "as the authors' script scores it: system rise {} settling {}; end effector rise {} settling {}; overshoot {:.2} %",
        fmt(m.authors.system.rise_secs),
        fmt(m.authors.system.settling_secs),
        fmt(m.authors.end_effector.rise_secs),
        fmt(m.authors.end_effector.settling_secs),
        m.authors.system.overshoot_pct,
    );
    outln!(
        "camera delay {:.0} ms (frame age the servo compensated); least 3-D clearance {} ({})",
        1000.0 * outcome.log.camera_delay_secs,
        if outcome.min_clearance_m.is_finite() {
            format!("{:.0} mm", 1000.0 * outcome.min_clearance_m)
        } else {
            "n/a".into()
        },
        if outcome.nearest.is_empty() {
            "nothing near"
        } else {
            &outcome.nearest
        }
    );
    if outcome.log.held_frames > 0 {
        outln!(
            "held the arm still for {} control periods (keypoints missing or stale frames)",
            outcome.log.held_frames
        );
    }
}

/// `--log`, `--json`, `--png` and `--plot` of a simulated run, a dry run
/// included.
fn write_sim_outputs(
    a: &RunArgs,
    rm: &lazy_prm::Roadmap<kspace_types::Sample>,
    scene: &Scene,
    path: &[ImageState],
    outcome: &kspace_study::sim_run::RunOutcome,
) -> Result<()> {
    if let Some(p) = &a.log {
        write_csv(p, &outcome.log, Some(&outcome.true_joints_rad))?;
        outln!(
            "wrote {} ({}true_q columns: the simulator's ground truth)",
            p.display(),
            if a.dry_run {
                "the commands held back; "
            } else {
                ""
            }
        );
    }
    if let Some(p) = &a.json {
        kspace_types::container::write_atomic(p, serde_json::to_string_pretty(outcome)?.as_bytes())
            .with_context(|| format!("cannot write {}", p.display()))?;
        outln!("wrote {}", p.display());
    }
    if let Some(p) = &a.png {
        let verdict = if a.dry_run {
            "dry run (commands held back)"
        } else if outcome.success {
            "success"
        } else {
            "failure"
        };
        let title = format!(
            "{:?} on the {} roadmap: {verdict}",
            Controller::from(a.controller),
            rm.metric_name(),
        );
        run_png(p, scene, path, &outcome.executed, &title, "black: executed")?;
    }
    if let Some(p) = &a.plot {
        write_plot(
            p,
            &outcome.log,
            &format!("{} roadmap, simulated run", rm.metric_name()),
        )?;
    }
    Ok(())
}

/// `--png`: the scene, the planned path's chains and tool-tip track
/// (green) and the executed tool-tip track (black) with the last chain.
pub fn run_png(
    p: &std::path::Path,
    scene: &Scene,
    path: &[ImageState],
    executed: &[ImageState],
    title: &str,
    executed_note: &str,
) -> Result<()> {
    let mut c = Canvas::new(scene.image_size[0], scene.image_size[1])?;
    c.scene(scene)?;
    let n = path.len().max(2) - 1;
    for (i, s) in path.iter().enumerate() {
        c.chain(s, ramp(i as f64 / n as f64), 1)?;
    }
    let planned: Vec<[f64; 2]> = path.iter().filter_map(|s| s.points().last()).collect();
    c.polyline(&planned, (30, 150, 30), 2)?;
    let tips: Vec<[f64; 2]> = executed.iter().filter_map(|s| s.points().last()).collect();
    c.polyline(&tips, (20, 20, 20), 1)?;
    if let Some(last) = executed.last() {
        c.chain(last, (20, 20, 20), 2)?;
    }
    c.label(title, 0)?;
    c.label(&format!("green: planned tool-tip path; {executed_note}"), 1)?;
    c.save(p)?;
    outln!("wrote {}", p.display());
    Ok(())
}

/// `--plot`: the run's error over time.
pub fn write_plot(path: &std::path::Path, log: &servo_adaptive::RunLog, title: &str) -> Result<()> {
    let chart = kspace_study::charts::run_error(log, title, 720, 420)?;
    crate::draw::save_chart(path, &chart)?;
    outln!("wrote {}", path.display());
    Ok(())
}

/// The rendered camera's pixel path, when `--camera sim-rgb` asks for it.
fn vision(
    a: &RunArgs,
    rm: &lazy_prm::Roadmap<kspace_types::Sample>,
) -> Result<Option<kspace_study::sim_run::Vision>> {
    a.devices.sim_vision(
        (!a.no_track).then(|| rm.nodes().iter().map(|n| n.image.clone()).collect()),
        kspace_vision::TrackerConfig {
            alpha: a.track_alpha,
            min_seen: a.min_seen.min(rm.n_keypoints()),
            ..kspace_vision::TrackerConfig::default()
        },
        kspace_sim::panda::render::RenderConfig {
            seed: a.seed,
            ..kspace_sim::panda::render::RenderConfig::default()
        },
    )
}

/// Prints what a dry run did; fails when a device failed (the camera or
/// the robot: a recording with an unreadable frame) or no command was
/// computed. The controller's own stops (divergence, with an arm that does
/// not move) are what a rehearsal expects.
pub fn dry_run_verdict(
    log: &servo_adaptive::RunLog,
    failure: Option<&RunFailure>,
    moved_rad: f64,
) -> Result<()> {
    let n = log.steps.len();
    let peak = log
        .steps
        .iter()
        .flat_map(|s| s.qdot_rad_s.iter())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    outln!(
        "dry run: {n} commands computed and held back over {:.1} s (largest |qdot| {peak:.3} rad/s); the arm moved {moved_rad:.4} rad",
        log.steps.last().map_or(0.0, |s| s.t_secs)
    );
    match failure {
        Some(RunFailure::RehearsalEnded { .. }) => {}
        Some(RunFailure::Servo(servo_adaptive::ServoError::RecordingEnded)) => {
            outln!("the recording ended before the rehearsal's time");
        }
        Some(f) if f.is_device() => bail!("the dry run stopped on a device fault: {f}"),
        Some(f) => outln!(
            "the controller stopped: {f} (expected without motion: it learns its Jacobian from the arm's response)"
        ),
        None => outln!("the controller finished"),
    }
    if n == 0 {
        bail!("the dry run computed no command");
    }
    Ok(())
}
