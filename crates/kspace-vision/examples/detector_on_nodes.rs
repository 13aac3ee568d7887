//! The detector on rendered frames of a dataset's nodes (the poses the
//! servo meets): each keypoint's error against the kinematics, and the
//! worst nodes.
//!
//! `cargo run --release -p kspace-vision --example detector_on_nodes -- DETECTOR.pt DATASET [N]`

#![allow(clippy::unwrap_used, clippy::expect_used)]

use kspace_sim::panda::render::{RenderConfig, Renderer};
use kspace_sim::panda::{SimConfig, SimPanda};
use kspace_types::KeypointDetector;
use kspace_vision::TorchDetector;
use sampler_dataset::Dataset;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let model = std::path::Path::new(&args[0]);
    let ds = Dataset::load(std::path::Path::new(&args[1])).unwrap();
    let n: usize = args.get(2).map_or(200, |s| s.parse().unwrap());
    let sim_cfg = SimConfig::default();
    let mut sim = SimPanda::new(sim_cfg.clone()).unwrap();
    let renderer = Renderer::new(sim_cfg.camera.clone(), RenderConfig::default()).unwrap();
    let mut det = TorchDetector::load(model, 9, [640, 480]).unwrap();
    let nodes = ds.node_samples();
    let step = (nodes.len() / n).max(1);
    let mut per: Vec<Vec<f64>> = vec![Vec::new(); 9];
    let mut missed = [0usize; 9];
    let mut worst = Vec::new();
    let mut low: Vec<(f64, f64)> = Vec::new();
    for (i, node) in nodes.iter().enumerate().step_by(step) {
        let q = node.joints_rad.as_ref().unwrap();
        sim.set_moving_joints(q.as_slice()).unwrap();
        let truth = sim.ground_truth();
        let frame = renderer.render(i as u64, i as f64, &truth.q_rad, &[0.0; 7]);
        let found = det.detect(&frame).unwrap();
        let mut node_max = 0.0f64;
        for (k, (d, t)) in found.iter().zip(node.image.points()).enumerate() {
            match d {
                Some(d) if d.confidence >= 0.5 => {
                    let e = (d.px[0] - t[0]).hypot(d.px[1] - t[1]);
                    per[k].push(e);
                    node_max = node_max.max(e);
                }
                Some(d) => {
                    missed[k] += 1;
                    let e = (d.px[0] - t[0]).hypot(d.px[1] - t[1]);
                    low.push((d.confidence, e));
                }
                None => missed[k] += 1,
            }
        }
        worst.push((node_max, i, q.as_slice().to_vec()));
    }
    for (k, v) in per.iter_mut().enumerate() {
        v.sort_by(f64::total_cmp);
        let q = |f: f64| {
            v.get(((v.len() - 1) as f64 * f) as usize)
                .copied()
                .unwrap_or(f64::NAN)
        };
        println!(
            "keypoint {k}: median {:.2} p95 {:.2} max {:.1} px, missed {}",
            q(0.5),
            q(0.95),
            q(1.0),
            missed[k]
        );
    }
    low.sort_by(|a, b| a.0.total_cmp(&b.0));
    for th in [0.1, 0.2, 0.3, 0.4] {
        let above: Vec<&(f64, f64)> = low.iter().filter(|l| l.0 >= th).collect();
        let good = above.iter().filter(|l| l.1 < 5.0).count();
        println!(
            "below 0.5 but >= {th}: {} ({} within 5 px)",
            above.len(),
            good
        );
    }
    worst.sort_by(|a, b| b.0.total_cmp(&a.0));
    for (e, i, q) in worst.iter().take(10) {
        println!("node {i}: worst {e:.1} px at q {q:.2?}");
    }
}
