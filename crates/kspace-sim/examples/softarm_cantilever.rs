//! The soft arm's bare beam (no gravity, no tendons) under a tip load,
//! against the Euler-Bernoulli cantilever `P L^3 / (3 EI)`: one line per
//! chain length and load. `docs/softarm.md` quotes its output.
//!
//! ```text
//! cargo run --release -p kspace-sim --features softarm --example softarm_cantilever
//! ```

use kspace_sim::softarm::{SoftArm, SoftArmConfig, SoftArmSimConfig};
use kspace_types::VelocityRobot;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (ei, l) = (0.05, 0.6);
    println!("segments | load (N) | tip (mm) | closed form (mm) | error");
    for segments_per_section in [4, 8, 16] {
        for ratio in [0.005, 0.02, 0.1] {
            let p = ratio * 3.0 * ei / (l * l);
            let mut arm = SoftArm::new(SoftArmSimConfig {
                arm: SoftArmConfig::bare_beam(ei, segments_per_section),
                ..SoftArmSimConfig::default()
            })?;
            arm.set_tip_load([p, 0.0, 0.0])?;
            arm.advance(30.0)?;
            let t = arm.ground_truth();
            let tip = t.markers_m.last().ok_or("no tip marker")?;
            let got = tip[0] - t.markers_m[0][0];
            let closed = p * l.powi(3) / (3.0 * ei);
            println!(
                "{:>8} | {p:>8.5} | {:>8.3} | {:>16.3} | {:>+5.2} %",
                3 * segments_per_section,
                1e3 * got,
                1e3 * closed,
                100.0 * (got - closed) / closed
            );
        }
    }
    Ok(())
}
