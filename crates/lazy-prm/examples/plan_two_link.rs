//! A roadmap over the image states of a planar two-link arm, and a lazy
//! query around an obstacle: only the edges on candidate paths are checked.
//!
//! ```sh
//! cargo run --release -p lazy-prm --example plan_two_link
//! ```

use collision_polygon::{CheckMode, PolygonChecker, Scene};
use kspace_types::ImageState;
use lazy_prm::{BuildConfig, Endpoint, Roadmap};
use metric_image::{ImageExactKnn, ImageMetric};

fn arm(q0: f64, q1: f64) -> Result<ImageState, kspace_types::TypesError> {
    let elbow = [320.0 + 150.0 * q0.cos(), 400.0 - 150.0 * q0.sin()];
    let tip = [
        elbow[0] + 120.0 * (q0 + q1).cos(),
        elbow[1] - 120.0 * (q0 + q1).sin(),
    ];
    ImageState::new(&[[320.0, 400.0], elbow, tip])
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut nodes = Vec::new();
    for i in 0..30 {
        for j in 0..30 {
            nodes.push(arm(
                0.2 + 2.7 * f64::from(i) / 29.0,
                -1.5 + 3.0 * f64::from(j) / 29.0,
            )?);
        }
    }
    let roadmap = Roadmap::build(
        nodes,
        &ImageMetric,
        &ImageExactKnn,
        BuildConfig {
            k: 10,
            ..BuildConfig::default()
        },
    )?;
    let scene = Scene::from_json(
        r#"{"image_size": [640, 480], "safety_margin_px": 10,
            "obstacles": [{"type": "circle", "center": [520, 262], "radius": 8}]}"#,
    )?;
    let checker = PolygonChecker::new(&scene, CheckMode::Swept)?;
    let mut cache = roadmap.edge_cache();
    let start = Endpoint::State(arm(0.3, 0.2)?);
    let goal = Endpoint::State(arm(1.3, -1.2)?);
    let path = roadmap.query(&start, &goal, &ImageMetric, &checker, &mut cache)?;
    println!(
        "{} nodes; path of {} states, {:.0} px; checked {} nodes and {} edges ({} edges in collision), {} searches",
        roadmap.n_nodes(),
        path.states.len(),
        path.cost,
        path.nodes_checked,
        path.edges_checked,
        path.edges_invalidated,
        path.searches
    );
    let free = roadmap.query(
        &start,
        &goal,
        &ImageMetric,
        &PolygonChecker::new(&Scene::empty([640, 480]), CheckMode::Swept)?,
        &mut roadmap.edge_cache(),
    )?;
    println!("without the obstacle: {:.0} px", free.cost);
    Ok(())
}
