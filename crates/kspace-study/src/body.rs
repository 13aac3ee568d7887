//! The arm's width around its keypoint chain, measured from pictures of
//! the dataset's poses, so the planner can keep the whole arm (not only
//! the chain) clear of obstacles.

use crate::error::{Result, StudyError};

use collision_polygon::body_radii_from_mask;
use kspace_sim::panda::SimConfig;
use kspace_sim::panda::render::{RenderConfig, Renderer};
use kspace_types::Sample;

/// All seven joint angles of the default simulator with its moving joints
/// at `q` (benchmark set-up: the trial's pose in the simulator).
pub fn full_q(q: &[f64]) -> [f64; 7] {
    let cfg = SimConfig::default();
    let mut full = cfg.initial_q_rad;
    for (&j, &v) in cfg.moving_joints.iter().zip(q) {
        full[j] = v;
    }
    full
}

/// Each chain segment's radius, pixels: the largest over `frames` of the
/// dataset's nodes (evenly spread) of the arm's silhouette around that
/// segment ([`body_radii_from_mask`]), from the simulated camera's
/// pictures of the nodes' recorded poses and their recorded keypoints.
///
/// # Errors
/// For no nodes, nodes without joint angles, or broken built-in meshes.
pub fn measure_body_radii(nodes: &[Sample], frames: usize) -> Result<Vec<f64>> {
    if nodes.is_empty() || frames == 0 {
        return Err(StudyError::Input(
            "measuring the arm's width needs nodes and at least one frame".into(),
        ));
    }
    let cfg = SimConfig::default();
    let renderer = Renderer::new(cfg.camera.clone(), RenderConfig::default())?;
    let width = cfg.camera.intrinsics().width as usize;
    let step = (nodes.len() / frames).max(1);
    let mut masks = Vec::new();
    for node in nodes.iter().step_by(step).take(frames) {
        let Some(q) = &node.joints_rad else {
            return Err(StudyError::Input(
                "measuring the arm's width needs the nodes' recorded joint angles".into(),
            ));
        };
        masks.push((renderer.arm_silhouette(&full_q(q.as_slice())), &node.image));
    }
    // First each segment's typical width (the median over the pictures of
    // its nearest pixels' reach), then whatever those capsules leave
    // uncovered in any picture widens the segment it is least beyond.
    let natural: Vec<Vec<f64>> = masks
        .iter()
        .map(|(m, chain)| body_radii_from_mask(m, width, chain, &[]))
        .collect();
    let n_seg = natural.first().map_or(0, Vec::len);
    let base: Vec<f64> = (0..n_seg)
        .map(|i| {
            let mut v: Vec<f64> = natural.iter().filter_map(|r| r.get(i).copied()).collect();
            v.sort_by(f64::total_cmp);
            crate::stats::quantile(&v, 0.5)
        })
        .collect();
    let mut radii = base.clone();
    for (m, chain) in &masks {
        for (a, b) in radii
            .iter_mut()
            .zip(body_radii_from_mask(m, width, chain, &base))
        {
            *a = a.max(b);
        }
    }
    Ok(radii)
}

#[cfg(test)]
mod tests {
    use super::*;
    use collision_polygon::{CheckMode, PolygonChecker, Scene};
    use kspace_sim::panda::SimPanda;
    use kspace_types::JointVector;
    use rand::{Rng, SeedableRng};

    /// With the measured radii, a pose whose chain the image-space check
    /// calls clear of an obstacle is clear of its body in 3-D; without
    /// them, some are not.
    #[test]
    fn measured_radii_keep_the_whole_arm_clear() {
        let sim = SimPanda::new(SimConfig::default()).expect("sim");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut pose = || loop {
            let q = [
                rng.random_range(-1.0..1.0),
                rng.random_range(-2.8..-0.5),
                rng.random_range(0.5..3.3),
            ];
            if let Some(image) = sim.image_state_at(&q) {
                return Sample {
                    image,
                    joints_rad: Some(JointVector::new(q.to_vec()).expect("finite")),
                };
            }
        };
        let nodes: Vec<Sample> = (0..60).map(|_| pose()).collect();
        let radii = measure_body_radii(&nodes, 60).expect("radii");
        assert_eq!(radii.len(), 8);
        assert!(radii.iter().all(|r| (5.0..120.0).contains(r)), "{radii:?}");
        let (mut thin_misses, mut checked) = (0, 0);
        for (k, node) in nodes.iter().enumerate() {
            // A 30 px box near the chain's middle keypoints.
            let p = node.image.point(3 + k % 4);
            let scene = Scene::from_json(&format!(
                r#"{{"image_size": [640, 480], "safety_margin_px": 0, "obstacles": [
                   {{"type": "rectangle", "center": [{}, {}], "size": [30, 30]}}]}}"#,
                p[0] + 40.0 + (k % 5) as f64 * 10.0,
                p[1] - 30.0
            ))
            .expect("scene");
            let judge = crate::sim_run::judge_of(&scene).expect("judge");
            let q = full_q(node.joints_rad.as_ref().expect("joints").as_slice());
            let touching = judge.clearance(&q).distance_m <= 0.0;
            let thin = PolygonChecker::new(&scene, CheckMode::Swept).expect("checker");
            let thick = thin.clone().with_body_radii(radii.clone()).expect("radii");
            if !thick.state_hits(&node.image, 0.0) {
                checked += 1;
                // Ignore the table (the judge's other body).
                let c = judge.clearance(&q);
                assert!(!touching || c.body == "table", "pose {k}: {c:?}");
            }
            if !thin.state_hits(&node.image, 0.0) && touching {
                thin_misses += 1;
            }
        }
        assert!(checked > 5, "{checked} poses judged clear");
        println!("radii {radii:?} checked {checked} thin misses {thin_misses}");
        assert!(thin_misses > 0, "a thin chain should miss some contacts");
    }
}
