//! `planner-app run` on devices other than the simulator's own pair: a
//! camera that gives pictures, a keypoint detector, and a real arm (or,
//! with `--dry-run`, any robot that is never sent a command). The start is
//! what the camera sees; nothing but the camera judges the run.

use anyhow::{Context, Result, bail};

use collision_polygon::{PolygonChecker, Scene};
use kspace_types::{DryRun, ImageState, Interruptible, KeypointCamera, Rig, Sample, VelocityRobot};
use lazy_prm::{Endpoint, Roadmap};
use servo_adaptive::ServoConfig;

use kspace_vision::{TrackedCamera, Tracker, TrackerConfig};

use crate::common::AnyMetric;
use crate::devices::open_robot;
use crate::plan_cmd::Query;
use crate::run_cmd::RunArgs;
use crate::run_output::{dry_run_verdict, read_path};
use kspace_study::rig_run::{RigOutcome, RigRun, START_FRAMES, first_complete, follow_on_rig};
use kspace_study::sim_run::{Controller, write_csv};

pub fn run(a: &RunArgs) -> Result<()> {
    if a.start.is_some() {
        bail!(
            "--start places the simulated arm at a node; with --camera {} the run starts where the camera sees the arm: leave --start out",
            a.devices.camera
        );
    }
    let Query { rm, scene, checker } = a.query.load()?;
    if kspace_study::roadmaps::MetricKind::of(&rm)? == kspace_study::roadmaps::MetricKind::Joint {
        bail!(
            "the joint-space roadmap needs joint angles, which a vision-only run does not have: use an image or learned roadmap"
        );
    }
    if a.goal >= rm.n_nodes() {
        bail!(
            "node {} does not exist (the roadmap has {} nodes)",
            a.goal,
            rm.n_nodes()
        );
    }
    let metric = a.query.metric(&rm)?;
    let detecting = a.devices.keypoint_camera(rm.n_keypoints())?;
    // Misses, strays and occlusions: filled from the roadmap's states.
    let nodes: Vec<ImageState> = rm.nodes().iter().map(|n| n.image.clone()).collect();
    let tracker = Tracker::new(
        &nodes,
        TrackerConfig {
            min_seen: a.min_seen.min(rm.n_keypoints()),
            alpha: a.track_alpha,
            ..TrackerConfig::default()
        },
    )?;
    // As the page's: the detector's keypoints as they come, or through
    // the tracker.
    let camera: Box<dyn KeypointCamera> = if a.no_track {
        Box::new(detecting)
    } else {
        Box::new(TrackedCamera::new(detecting, tracker)?)
    };
    let size = camera.image_size_px();
    if size != scene.image_size {
        bail!(
            "the camera's frames are {}x{}, the scene is drawn on {}x{}",
            size[0],
            size[1],
            scene.image_size[0],
            scene.image_size[1]
        );
    }
    let robot = open_robot(&a.devices.robot)?;
    let interrupt = crate::common::interrupt();
    let plan = Plan {
        a,
        rm: &rm,
        scene: &scene,
        checker: &checker,
        metric: &metric,
    };
    if a.dry_run {
        let mut rig = Interruptible::new(
            Rig {
                robot: DryRun::new(robot),
                camera,
            },
            interrupt,
        );
        plan.drive(&mut rig)
    } else {
        let mut rig = Interruptible::new(Rig { robot, camera }, interrupt);
        plan.drive(&mut rig)
    }
}

struct Plan<'a> {
    a: &'a RunArgs,
    rm: &'a Roadmap<Sample>,
    scene: &'a Scene,
    checker: &'a PolygonChecker,
    metric: &'a AnyMetric,
}

impl Plan<'_> {
    fn drive<R: VelocityRobot + KeypointCamera>(&self, rig: &mut R) -> Result<()> {
        let a = self.a;
        let start = first_complete(rig, START_FRAMES)?;
        let path: Vec<ImageState> = match &a.path {
            Some(p) => read_path(p)?,
            None => {
                let planned = self
                    .rm
                    .query(
                        &Endpoint::State(Sample::from(start)),
                        &Endpoint::Node(a.goal),
                        self.metric.as_dyn(),
                        self.checker,
                        &mut self.rm.edge_cache(),
                    )
                    .context("planning from what the camera sees now")?;
                planned.states.into_iter().map(|s| s.image).collect()
            }
        };
        outln!("planned {} waypoints from the observed start", path.len());
        let cfg = ServoConfig::default();
        let dry = a.dry_run.then_some(a.dry_run_secs);
        let run = follow_on_rig(
            rig,
            &path,
            self.checker,
            Controller::from(a.controller),
            &cfg,
            dry,
            &mut |_| {},
        )?;
        let log = &run.log;
        if crate::common::was_interrupted() {
            bail!(
                "interrupted by Ctrl-C at t = {:.1} s; the arm was stopped",
                log.steps.last().map_or(0.0, |s| s.t_secs)
            );
        }
        let outcome = RigOutcome::of(
            &run,
            cfg.rate_hz,
            &a.devices.robot.to_string(),
            &a.devices.camera.to_string(),
        );
        let verdict = if a.dry_run {
            dry_run_verdict(log, run.failure.as_ref(), 0.0)
        } else {
            self.print(&run, &outcome);
            match (&run.failure, outcome.success) {
                (_, true) => Ok(()),
                (Some(f), false) => Err(anyhow::anyhow!("the run failed: {f}")),
                (None, false) => Err(anyhow::anyhow!("the run failed: goal not reached")),
            }
        };
        self.write(&path, &run, &outcome)?;
        verdict
    }

    /// What a run on the rig did, on standard output.
    fn print(&self, run: &RigRun, outcome: &RigOutcome) {
        let log = &run.log;
        if outcome.success {
            outln!(
                "success: reached the goal as the camera sees it ({} waypoints) in {:.1} s",
                log.n_waypoints,
                outcome.metrics.execution_secs
            );
        } else {
            outln!(
                "failure: {} (reached {}/{} waypoints)",
                run.failure
                    .as_ref()
                    .map_or_else(|| "goal not reached".to_owned(), ToString::to_string),
                log.reached_secs.len(),
                log.n_waypoints
            );
        }
        outln!(
            "camera delay {:.0} ms (frame age the servo compensated)",
            1000.0 * log.camera_delay_secs
        );
        if log.held_frames > 0 {
            outln!(
                "held the arm still for {} control periods (keypoints missing or stale frames; RUST_LOG=debug shows each)",
                log.held_frames
            );
        }
    }

    /// `--log`, `--json`, `--png` and `--plot`, a rehearsal's included.
    fn write(&self, path: &[ImageState], run: &RigRun, outcome: &RigOutcome) -> Result<()> {
        let a = self.a;
        let log = &run.log;
        if let Some(p) = &a.log {
            write_csv(p, log, None)?;
            outln!("wrote {}", p.display());
        }
        if let Some(p) = &a.plot
            && !log.steps.is_empty()
        {
            crate::run_output::write_plot(
                p,
                log,
                &format!("{} roadmap, {}", self.rm.metric_name(), a.devices.robot),
            )?;
        }
        if let Some(p) = &a.json {
            kspace_types::container::write_atomic(
                p,
                serde_json::to_string_pretty(outcome)?.as_bytes(),
            )
            .with_context(|| format!("cannot write {}", p.display()))?;
            outln!("wrote {}", p.display());
        }
        if let Some(p) = &a.png {
            let seen: Vec<ImageState> = log.steps.iter().map(|s| s.state.clone()).collect();
            let verdict = if a.dry_run {
                "rehearsal (commands checked, never sent)"
            } else if outcome.success {
                "success"
            } else {
                "failure"
            };
            let title = format!(
                "{} roadmap on {}: {verdict}",
                self.rm.metric_name(),
                a.devices.robot
            );
            crate::run_output::run_png(
                p,
                self.scene,
                path,
                &seen,
                &title,
                "black: as the camera saw it",
            )?;
        }
        Ok(())
    }
}
