//! The page on a rig, without HTTP and without hardware: a fake arm that
//! records every command and a fake camera that sees a fixed pose. A real
//! robot moves only once the run is confirmed; STOP ends the run with the
//! robot stopped and its last command zero; the simulator's shortcuts
//! (placing the arm, proposing obstacles) are refused with a reason.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use kspace_study::roadmaps::AnyMetric;
use kspace_types::{
    DeviceError, ImageState, JointLimits, KeypointCamera, LatestFrame, Observation, Sample,
    VelocityRobot,
};
use kspace_ui::{App, Devices, GoalPick, LoadedRoadmap, Motion, RigConfig, RigDevices, UiError};
use lazy_prm::{BuildConfig, Roadmap};
use metric_image::{ImageExactKnn, ImageMetric};

/// What the fake arm was told.
#[derive(Debug, Default)]
struct Log {
    targets: Vec<Vec<f64>>,
    stops: usize,
}

struct FakeArm(Arc<Mutex<Log>>);

impl VelocityRobot for FakeArm {
    fn n_joints(&self) -> usize {
        3
    }
    fn limits(&self) -> JointLimits {
        JointLimits::velocity_only(vec![1.0; 3]).expect("limits")
    }
    fn set_velocity_target(&mut self, qdot: &[f64]) -> Result<(), DeviceError> {
        self.0.lock().expect("the log").targets.push(qdot.to_vec());
        Ok(())
    }
    fn advance(&mut self, d: f64) -> Result<(), DeviceError> {
        // A real arm's clock: the run takes its time.
        std::thread::sleep(Duration::from_secs_f64(d));
        Ok(())
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        let mut log = self.0.lock().expect("the log");
        log.stops += 1;
        log.targets.push(vec![0.0; 3]);
        Ok(())
    }
}

/// Sees the arm at `pose`, a frame every 1/30 s; panics at frame
/// `panic_at` (a detector or backend bug).
struct FakeCamera {
    pose: Vec<[f64; 2]>,
    t: f64,
    frames: usize,
    panic_at: Option<usize>,
    /// Moves every keypoint right by this many pixels (the arm nudged).
    shift_px: Arc<Mutex<f64>>,
}

impl KeypointCamera for FakeCamera {
    fn n_keypoints(&self) -> usize {
        self.pose.len()
    }
    fn image_size_px(&self) -> [u32; 2] {
        [640, 480]
    }
    fn capture(&mut self) -> Result<Observation, DeviceError> {
        self.frames += 1;
        assert!(Some(self.frames) != self.panic_at, "the fake camera's bug");
        self.t += 1.0 / 30.0;
        Ok(Observation {
            t_secs: self.t,
            keypoints_px: {
                let dx = *self.shift_px.lock().expect("the shift");
                self.pose.iter().map(|&p| Some([p[0] + dx, p[1]])).collect()
            },
        })
    }
}

/// Nine keypoints (the servo's default features), shifted by `i`.
fn chain(i: usize) -> Vec<[f64; 2]> {
    let x = 200.0 + 6.0 * i as f64;
    (0..9)
        .map(|k| [x + 20.0 * k as f64, 300.0 - 8.0 * k as f64])
        .collect()
}

fn roadmap() -> LoadedRoadmap {
    let nodes: Vec<Sample> = (0..40)
        .map(|i| Sample::from(ImageState::new(&chain(i)).expect("state")))
        .collect();
    let rm = Roadmap::build(
        nodes,
        &ImageMetric,
        &ImageExactKnn,
        BuildConfig {
            k: 5,
            ..BuildConfig::default()
        },
    )
    .expect("builds");
    LoadedRoadmap {
        name: "image (test)".into(),
        roadmap: rm,
        metric: AnyMetric::Image(ImageMetric),
    }
}

fn world() -> kspace_ui::WorldConfig {
    kspace_ui::WorldConfig {
        profile: kspace_sim::panda::SimProfile::default(),
        sim: kspace_sim::panda::SimConfig::default(),
        render: kspace_sim::panda::render::RenderConfig::default(),
        start_node: 0,
        check: collision_polygon::CheckMode::Swept,
        body_radii_px: Vec::new(),
        servo: servo_adaptive::ServoConfig::default(),
        speed: 1.0,
        scene_path: None,
    }
}

fn rig_app(motion: Motion, log: &Arc<Mutex<Log>>) -> Arc<App> {
    rig_app_with(motion, log, None, Arc::default())
}

fn rig_app_panicking_at(
    motion: Motion,
    log: &Arc<Mutex<Log>>,
    panic_at: Option<usize>,
) -> Arc<App> {
    rig_app_with(motion, log, panic_at, Arc::default())
}

fn rig_app_with(
    motion: Motion,
    log: &Arc<Mutex<Log>>,
    panic_at: Option<usize>,
    shift_px: Arc<Mutex<f64>>,
) -> Arc<App> {
    let arm_log = Arc::clone(log);
    let open = Box::new(move || {
        Ok(RigDevices {
            robot: Box::new(FakeArm(arm_log)),
            camera: Box::new(FakeCamera {
                pose: chain(2),
                t: 0.0,
                frames: 0,
                panic_at,
                shift_px,
            }),
        })
    });
    let app = App::new(
        vec![roadmap()],
        None,
        world(),
        Devices::Rig(RigConfig {
            robot: "fake arm".into(),
            camera: "fake camera".into(),
            motion,
            live: false,
            latest: LatestFrame::new(),
            open,
        }),
    )
    .expect("the page starts");
    Arc::new(app)
}

fn wait_until(what: &str, secs: f64, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(
            t0.elapsed().as_secs_f64() < secs,
            "timed out waiting: {what}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_real_robot_moves_only_when_confirmed_and_stop_zeroes_it() {
    let log = Arc::new(Mutex::new(Log::default()));
    let app = rig_app(Motion::Real, &log);
    let info = app.info();
    assert_eq!(info.robot, "fake arm");
    assert!(!info.simulated);
    assert!(
        info.confirm
            .as_deref()
            .is_some_and(|c| c.contains("real robot")),
        "{info:?}"
    );
    let (id, _) = app.join().expect("joins");
    let id = id.as_str();
    // The observed start is what the camera sees.
    assert_eq!(app.state().seen.observed, chain(2));

    // The simulator's shortcuts are refused with a reason.
    let e = app.place(Some(id), 5).unwrap_err();
    assert!(
        matches!(&e, UiError::Refused(m) if m.contains("only the simulated arm")),
        "{e}"
    );
    let e = app.detect().unwrap_err();
    assert!(
        matches!(&e, UiError::Refused(m) if m.contains("scene detect")),
        "{e}"
    );

    app.set_goal(Some(id), &GoalPick::Node { node: 30 })
        .expect("goal");
    let plan = app.plan(Some(id), 0).expect("plans");
    assert!(plan.waypoints.len() >= 2);

    // Unconfirmed: refused, and the arm was sent nothing.
    let e = app.start_run(Some(id), None).unwrap_err();
    assert!(
        matches!(&e, UiError::Refused(m) if m.contains("confirm")),
        "{e}"
    );
    // A confirmation of another page, a guessed one, an old plan's, or
    // one used up: refused the same.
    let other = app.confirm_run(Some(id)).expect("confirms");
    let e = app
        .start_run(Some(id), Some("0123456789abcdef0123456789abcdef"))
        .unwrap_err();
    assert!(
        matches!(&e, UiError::Refused(m) if m.contains("confirm")),
        "{e}"
    );
    let e = app
        .start_run(Some(id), Some(&other.confirmation))
        .unwrap_err();
    assert!(
        matches!(&e, UiError::Refused(m) if m.contains("confirm")),
        "a refused attempt uses the confirmation up: {e}"
    );
    let (watcher, _) = app.join().expect("joins");
    let e = app.confirm_run(Some(&watcher)).unwrap_err();
    assert!(matches!(e, UiError::Conflict(_)), "{e}");
    let stale = app.confirm_run(Some(id)).expect("confirms");
    app.plan(Some(id), 0).expect("plans again");
    let e = app
        .start_run(Some(id), Some(&stale.confirmation))
        .unwrap_err();
    assert!(
        matches!(&e, UiError::Refused(m) if m.contains("confirm")),
        "{e}"
    );
    assert!(log.lock().expect("the log").targets.is_empty());

    // Confirmed: it moves.
    let confirmed = app.confirm_run(Some(id)).expect("confirms");
    app.start_run(Some(id), Some(&confirmed.confirmation))
        .expect("starts");
    wait_until("a command", 10.0, || {
        log.lock()
            .expect("the log")
            .targets
            .iter()
            .any(|t| t.iter().any(|v| *v != 0.0))
    });
    assert!(app.robot().running);
    app.stop();
    wait_until("the run's end", 10.0, || !app.state().seen.running);
    {
        let log = log.lock().expect("the log");
        assert!(log.stops >= 1, "the arm was never stopped");
        assert_eq!(log.targets.last(), Some(&vec![0.0; 3]), "the last command");
    }
    let r = app.robot();
    assert!(r.at_rest, "{r:?}");
    assert!(!r.ground_truth);
    let last = app.last_run().expect("a finished run");
    assert_eq!(
        last.summary.failure.as_deref(),
        Some("stopped from the page")
    );
    assert!(!last.summary.success);
    let outcome: serde_json::Value = serde_json::from_slice(&last.json).expect("json");
    assert_eq!(outcome["robot"], "fake arm");
    assert!(String::from_utf8_lossy(&last.csv).starts_with("t_secs,"));

    // The server's shutdown stops the arm once more on the way out.
    let before = log.lock().expect("the log").stops;
    assert!(app.shutdown(Duration::from_secs(5)));
    assert!(log.lock().expect("the log").stops > before);
}

#[test]
fn a_rehearsal_never_commands_the_robot() {
    let log = Arc::new(Mutex::new(Log::default()));
    let app = rig_app(Motion::Rehearsal { secs: 1.0 }, &log);
    assert!(app.info().confirm.is_none());
    assert!(app.info().rehearsal);
    let (id, _) = app.join().expect("joins");
    let id = id.as_str();
    app.set_goal(Some(id), &GoalPick::Node { node: 30 })
        .expect("goal");
    app.plan(Some(id), 0).expect("plans");
    app.start_run(Some(id), None)
        .expect("a rehearsal needs no confirmation");
    wait_until("the rehearsal's end", 20.0, || !app.state().seen.running);
    let last = app.last_run().expect("a finished run");
    assert!(
        last.summary
            .failure
            .as_deref()
            .is_some_and(|f| f.contains("rehearsal ended")),
        "{:?}",
        last.summary
    );
    // Steps were logged, commands computed, none sent: only stops.
    assert!(String::from_utf8_lossy(&last.csv).lines().count() > 5);
    assert!(
        log.lock()
            .expect("the log")
            .targets
            .iter()
            .all(|t| t.iter().all(|v| *v == 0.0)),
        "a rehearsal sent a command"
    );
}

#[test]
fn a_panic_mid_run_still_stops_the_robot_and_ends_the_run() {
    let log = Arc::new(Mutex::new(Log::default()));
    // Frames 1-3 are the looks at start, before planning and before the
    // run; the run's own fail from the 20th on.
    let app = rig_app_panicking_at(Motion::Real, &log, Some(20));
    let (id, _) = app.join().expect("joins");
    let id = id.as_str();
    let mut events = app.subscribe();
    app.set_goal(Some(id), &GoalPick::Node { node: 30 })
        .expect("goal");
    app.plan(Some(id), 0).expect("plans");
    let confirmed = app.confirm_run(Some(id)).expect("confirms");
    app.start_run(Some(id), Some(&confirmed.confirmation))
        .expect("starts");
    wait_until("the run's end", 20.0, || !app.state().seen.running);
    let mut end = None;
    while let Ok(e) = events.try_recv() {
        if e.contains("\"run_end\"") {
            end = Some(e.to_string());
        }
    }
    let end = end.expect("a run_end event");
    assert!(
        end.contains("panicked") && end.contains("the fake camera's bug"),
        "{end}"
    );
    assert!(end.contains("\"at_rest\":true"), "{end}");
    let log = log.lock().expect("the log");
    assert!(log.stops >= 1, "the arm was never stopped");
    assert_eq!(log.targets.last(), Some(&vec![0.0; 3]), "the last command");
    assert!(app.robot().at_rest);
}

/// A live camera's keypoints never come twice the same: a run starts when
/// the arm is within 10 px of where the plan left from, and is refused
/// ("plan again") when it has moved farther.
#[test]
fn a_run_is_refused_when_the_arm_moved_since_the_plan() {
    let log = Arc::new(Mutex::new(Log::default()));
    let shift = Arc::new(Mutex::new(0.0));
    let app = rig_app_with(
        Motion::Rehearsal { secs: 0.3 },
        &log,
        None,
        Arc::clone(&shift),
    );
    let (id, _) = app.join().expect("joins");
    let id = id.as_str();
    app.set_goal(Some(id), &GoalPick::Node { node: 30 })
        .expect("goal");
    app.plan(Some(id), 0).expect("plans");
    *shift.lock().expect("the shift") = 25.0;
    let e = app.start_run(Some(id), None).unwrap_err();
    assert!(
        matches!(&e, UiError::Refused(m) if m.contains("plan again")),
        "{e}"
    );
    assert!(!app.state().plan_is_current);
    // Back within the tolerance: the run looks again, and runs.
    *shift.lock().expect("the shift") = 3.0;
    app.start_run(Some(id), None)
        .expect("within 10 px of the plan's start");
    wait_until("the rehearsal's end", 20.0, || !app.state().seen.running);
}
