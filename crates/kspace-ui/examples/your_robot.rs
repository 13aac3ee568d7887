//! Your own arm and camera behind the page: implement `VelocityRobot` and
//! `KeypointCamera`, hand them to a `RigConfig`, and the page plans and
//! servos on them like on the Panda. Here they are a toy: three joints
//! whose nine keypoints move linearly with the joint angles, seen exactly.
//!
//! ```sh
//! cargo run -p kspace-ui --example your_robot            # plan and servo once, print the outcome
//! cargo run -p kspace-ui --example your_robot -- --serve  # the page on http://127.0.0.1:8080/
//! ```

use std::sync::{Arc, Mutex};
use std::time::Duration;

use kspace_study::roadmaps::AnyMetric;
use kspace_types::{
    DeviceError, ImageState, JointLimits, KeypointCamera, LatestFrame, Observation, Sample,
    VelocityRobot,
};
use kspace_ui::{App, Devices, GoalPick, LoadedRoadmap, Motion, RigConfig, RigDevices, Server};
use lazy_prm::{BuildConfig, Roadmap};
use metric_image::{ImageExactKnn, ImageMetric};

/// The toy's state: its joint angles, the velocity it was told, its clock.
#[derive(Debug, Default)]
struct Toy {
    q: [f64; 3],
    qdot: [f64; 3],
    t_secs: f64,
    frames: u64,
}

fn lock(toy: &Mutex<Toy>) -> Result<std::sync::MutexGuard<'_, Toy>, DeviceError> {
    toy.lock()
        .map_err(|_| DeviceError::Fault("the toy's state is poisoned".into()))
}

/// Keypoint `k` at joint angles `q`: a fixed chain moved by a fixed
/// image Jacobian (pixels per radian), nothing like a real arm's, which the
/// servo estimates online anyway.
fn keypoints(q: &[f64; 3]) -> Vec<[f64; 2]> {
    (0..9)
        .map(|k| {
            let s = k as f64 / 8.0;
            [
                200.0 + 30.0 * k as f64 + 120.0 * s * q[0] + 60.0 * s * s * q[1],
                330.0 - 10.0 * k as f64 - 90.0 * s * q[1] + 50.0 * s * q[2],
            ]
        })
        .collect()
}

struct ToyArm(Arc<Mutex<Toy>>);

impl VelocityRobot for ToyArm {
    fn n_joints(&self) -> usize {
        3
    }
    fn limits(&self) -> JointLimits {
        JointLimits::velocity_only(vec![1.0; 3]).expect("positive limits")
    }
    fn set_velocity_target(&mut self, qdot: &[f64]) -> Result<(), DeviceError> {
        // A real backend streams the target to the arm (the caller has
        // checked it against `limits`); the toy keeps it for `advance`.
        let mut toy = lock(&self.0)?;
        for (t, v) in toy.qdot.iter_mut().zip(qdot) {
            *t = *v;
        }
        Ok(())
    }
    fn advance(&mut self, d: f64) -> Result<(), DeviceError> {
        // A real backend waits `d` seconds of the arm's clock.
        let mut toy = lock(&self.0)?;
        let qdot = toy.qdot;
        for (q, v) in toy.q.iter_mut().zip(qdot) {
            *q += v * d;
        }
        toy.t_secs += d;
        Ok(())
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        lock(&self.0)?.qdot = [0.0; 3];
        Ok(())
    }
}

struct ToyCamera(Arc<Mutex<Toy>>);

impl KeypointCamera for ToyCamera {
    fn n_keypoints(&self) -> usize {
        9
    }
    fn image_size_px(&self) -> [u32; 2] {
        [640, 480]
    }
    fn capture(&mut self) -> Result<Observation, DeviceError> {
        let mut toy = lock(&self.0)?;
        toy.frames += 1;
        Ok(Observation {
            // Every frame newer than the last.
            t_secs: toy.t_secs + 1e-6 * toy.frames as f64,
            keypoints_px: keypoints(&toy.q).into_iter().map(Some).collect(),
        })
    }
}

/// The toy's roadmap: image states on a grid of joint angles, as a sweep
/// would record them.
fn roadmap() -> anyhow::Result<LoadedRoadmap> {
    let grid = [-0.6, -0.3, 0.0, 0.3, 0.6];
    let mut nodes = Vec::new();
    for a in grid {
        for b in grid {
            for c in grid {
                nodes.push(Sample::from(ImageState::new(&keypoints(&[a, b, c]))?));
            }
        }
    }
    let rm = Roadmap::build(
        nodes,
        &ImageMetric,
        &ImageExactKnn,
        BuildConfig {
            k: 10,
            ..BuildConfig::default()
        },
    )?;
    Ok(LoadedRoadmap {
        name: "image (toy)".into(),
        roadmap: rm,
        metric: AnyMetric::Image(ImageMetric),
    })
}

fn main() -> anyhow::Result<()> {
    let toy = Arc::new(Mutex::new(Toy::default()));
    let (arm, eye) = (Arc::clone(&toy), Arc::clone(&toy));
    let rig = RigConfig {
        robot: "toy arm".into(),
        camera: "toy camera".into(),
        // A real arm: the page asks before every run.
        motion: Motion::Real,
        live: true,
        // The toy gives no pictures; a real camera tees its frames here.
        latest: LatestFrame::new(),
        open: Box::new(move || {
            Ok(RigDevices {
                robot: Box::new(ToyArm(arm)),
                camera: Box::new(ToyCamera(eye)),
            })
        }),
    };
    let world = kspace_ui::WorldConfig {
        profile: kspace_sim::panda::SimProfile::default(),
        sim: kspace_sim::panda::SimConfig::default(),
        render: kspace_sim::panda::render::RenderConfig::default(),
        start_node: 0,
        check: collision_polygon::CheckMode::Swept,
        body_radii_px: Vec::new(),
        servo: servo_adaptive::ServoConfig::default(),
        speed: 1.0,
        scene_path: None,
    };
    let app = App::new(vec![roadmap()?], None, world, Devices::Rig(rig))?;
    if std::env::args().any(|a| a == "--serve") {
        let server = Server::bind(app, "127.0.0.1:8080".parse()?)?;
        println!("the toy on {} (Ctrl-C stops it)", server.url()?);
        let stop = kspace_types::Interrupt::new();
        let on_ctrl_c = stop.clone();
        ctrlc::set_handler(move || on_ctrl_c.trigger())?;
        server.run(&stop)?;
        return Ok(());
    }
    // The page's calls, without the page.
    let app = Arc::new(app);
    let (page, _) = app.join()?;
    let page = Some(page.as_str());
    let goal = app.set_goal(page, &GoalPick::Node { node: 124 })?;
    let plan = app.plan(page, 0)?;
    println!(
        "planned {} waypoints to node {} in {:.2} ms ({} edges checked)",
        plan.waypoints.len(),
        goal.node,
        plan.planning_ms,
        plan.edges_checked
    );
    // The page asks the user, then sends the run this confirmation.
    let confirmed = app.confirm_run(page)?;
    app.start_run(page, Some(&confirmed.confirmation))?;
    while app.state().seen.running {
        std::thread::sleep(Duration::from_millis(20));
    }
    let run = app.last_run()?;
    println!(
        "{}: {} of {} waypoints, final error {:.2} px",
        if run.summary.success {
            "reached the goal"
        } else {
            run.summary.failure.as_deref().unwrap_or("goal not reached")
        },
        run.summary.waypoints_reached.unwrap_or(0),
        run.summary.waypoints.unwrap_or(0),
        run.summary.final_error_px.unwrap_or(f64::NAN)
    );
    app.shutdown(Duration::from_secs(5));
    if run.summary.success {
        Ok(())
    } else {
        anyhow::bail!("the toy did not reach its goal")
    }
}
