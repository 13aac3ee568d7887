//! The image-space metric (the paper's eq. 5) and its exact k-nearest
//! search over a set of image states.
//!
//! ```sh
//! cargo run --release -p metric-image --example nearest
//! ```

use kspace_types::{ImageState, KNearest, Metric};
use metric_image::{ImageExactKnn, ImageMetric};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // A planar two-link arm swept over a grid of angles.
    let mut states = Vec::new();
    for i in 0..40 {
        for j in 0..40 {
            let (q0, q1) = (
                0.2 + 2.7 * f64::from(i) / 39.0,
                -1.5 + 3.0 * f64::from(j) / 39.0,
            );
            let elbow = [320.0 + 150.0 * q0.cos(), 400.0 - 150.0 * q0.sin()];
            let tip = [
                elbow[0] + 120.0 * (q0 + q1).cos(),
                elbow[1] - 120.0 * (q0 + q1).sin(),
            ];
            states.push(ImageState::new(&[[320.0, 400.0], elbow, tip])?);
        }
    }
    let d = ImageMetric.distance(&states[0], &states[1])?;
    println!(
        "{} states; distance from state 0 to state 1: {d:.2} px",
        states.len()
    );
    let started = std::time::Instant::now();
    let knn = ImageExactKnn.k_nearest(&states, 25)?;
    println!(
        "25 nearest of every state in {:.1} ms; state 0's nearest: {:?}",
        started.elapsed().as_secs_f64() * 1e3,
        &knn[0][..3]
    );
    Ok(())
}
