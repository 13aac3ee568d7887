//! `planner-app robot check`: connect to the robot (and camera), print what
//! they report, optionally run a short test motion.

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};

use hal_panda::{RobotSpec, SimConfig, SimPanda, check_motion};
use kspace_types::{JointReadout, KeypointCamera, VelocityRobot};

#[derive(Debug, Subcommand)]
pub enum RobotCommand {
    /// Connect, print joint angles, limits and the camera, grab one frame;
    /// with --motion, move the commanded joints a little out and back.
    Check(CheckArgs),
}

#[derive(Debug, Args)]
pub struct CheckArgs {
    /// The robot: `sim` or `franka:HOST` (build with feature `franka`).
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
    let fmt = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.4}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!("joint angles (rad): [{}]", fmt(&q));
    let ids: Vec<String> = robot
        .joint_ids()
        .iter()
        .map(|j| (j + 1).to_string())
        .collect();
    println!("commanded joints: {}", ids.join(", "));
    let l = robot.limits();
    println!("velocity limits (rad/s): [{}]", fmt(l.velocity_rad_s()));
    println!(
        "acceleration limits (rad/s^2): [{}]",
        fmt(l.acceleration_rad_s2())
    );
    println!("jerk limits (rad/s^3): [{}]", fmt(l.jerk_rad_s3()));
    Ok(())
}

fn motion(robot: &mut dyn VelocityRobot, speed: f64) -> Result<()> {
    if !(speed.is_finite() && speed > 0.0) {
        bail!("--speed {speed} must be positive");
    }
    let m =
        check_motion(robot, speed, 1.0).context("the test motion failed; the robot was stopped")?;
    println!(
        "test motion: {} control periods in {:.2} s wall time, ended at rest",
        m.n_periods, m.wall_secs
    );
    Ok(())
}

fn check(a: &CheckArgs) -> Result<()> {
    match &a.robot {
        RobotSpec::Sim => {
            let mut sim = SimPanda::new(SimConfig::default())?;
            println!("robot: simulated Panda (hal-panda)");
            print_robot(&mut sim)?;
            let c = *sim.config().camera.intrinsics();
            println!(
                "camera: simulated, {}x{} fx {:.1} fy {:.1} cx {:.1} cy {:.1}",
                c.width, c.height, c.fx, c.fy, c.cx, c.cy
            );
            let obs = sim.capture()?;
            println!(
                "one frame: {} keypoints, {} seen",
                obs.keypoints_px.len(),
                obs.keypoints_px.iter().flatten().count()
            );
            if a.motion {
                motion(&mut sim, a.speed)?;
            }
            Ok(())
        }
        RobotSpec::Franka(host) => franka(host, a),
    }
}

#[cfg(feature = "franka")]
fn franka(host: &str, a: &CheckArgs) -> Result<()> {
    let mut robot = hal_panda::FrankaRobot::connect(hal_panda::FrankaConfig::new(host))?;
    println!(
        "robot: Franka arm at {host} (FCI protocol version {})",
        robot.server_version()
    );
    print_robot(&mut robot)?;
    println!("camera: none given");
    if a.motion {
        motion(&mut robot, a.speed)?;
        let peak = robot.peak_velocity_rad_s();
        println!(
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
