//! Adaptive visual servoing of the simulated Panda through three image-space
//! waypoints, with no robot model: the Jacobian is estimated online.
//!
//! ```sh
//! cargo run --release -p servo-adaptive --example servo_sim
//! ```

use kspace_sim::panda::{SimConfig, SimPanda};
use servo_adaptive::{ServoConfig, follow_path};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut sim = SimPanda::new(SimConfig::default())?;
    let q = sim.ground_truth().moving_q_rad;
    // Waypoints rendered from joint angles here only to make the example
    // self-contained; a planner gives image states.
    let path = (1..=3)
        .map(|i| {
            let t = f64::from(i) / 3.0;
            sim.image_state_at(&[q[0] + 0.3 * t, q[1] + 0.4 * t, q[2] - 0.3 * t])
                .ok_or("waypoint out of view")
        })
        .collect::<Result<Vec<_>, _>>()?;
    let log = follow_path(&mut sim, &path, &ServoConfig::default(), |_, _| Ok(()))
        .map_err(|f| f.error)?;
    let last = log.steps.last().ok_or("no steps")?;
    println!(
        "reached: {}; {} control steps, final keypoint error {:.1} px",
        log.succeeded(),
        log.steps.len(),
        last.error_px
    );
    Ok(())
}
