//! A scene of inflated obstacles, and the checks a planner asks of it: is a
//! state free, is the motion between two states free (the swept polygons
//! of the arm's segments against the obstacles).
//!
//! ```sh
//! cargo run -p collision-polygon --example check_edge
//! ```

use collision_polygon::{CheckMode, PolygonChecker, Scene};
use kspace_types::{EdgeChecker, ImageState};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let scene = Scene::from_json(
        r#"{"image_size": [640, 480], "safety_margin_px": 10, "obstacles": [
            {"type": "rectangle", "center": [420, 170], "size": [40, 40], "angle_deg": 30},
            {"type": "polygon", "points": [[100, 100], [200, 100], [150, 140], [200, 180], [100, 180]]}]}"#,
    )?;
    let checker = PolygonChecker::new(&scene, CheckMode::Swept)?;
    let low = ImageState::new(&[[320.0, 400.0], [440.0, 330.0], [560.0, 330.0]])?;
    let high = ImageState::new(&[[320.0, 400.0], [350.0, 260.0], [330.0, 120.0]])?;
    let left = ImageState::new(&[[320.0, 400.0], [200.0, 330.0], [80.0, 330.0]])?;
    println!("low state free: {}", checker.state_free(&low)?);
    println!("high state free: {}", checker.state_free(&high)?);
    println!("low -> high free: {}", checker.edge_free(&low, &high)?);
    println!("high -> left free: {}", checker.edge_free(&high, &left)?);
    if let Some((d, _dir)) = checker.nearest_obstacle([330.0, 120.0]) {
        println!("the high tip is {d:.1} px from the nearest inflated obstacle");
    }
    Ok(())
}
