//! Occlusion on the simulator's dataset: with a quarter of the keypoints
//! hidden (2 of 9), the tracker fills them from the roadmap nodes' states
//! within 5 px median of the truth, on frames that are not nodes.

#![allow(clippy::unwrap_used)]

use hal_panda::SimCollect;
use kspace_types::{ImageState, Observation};
use metric_image::{Tracker, TrackerConfig};
use rand::{Rng, SeedableRng};

#[test]
fn a_quarter_hidden_is_filled_within_5_px_median() {
    let (ds, _) = SimCollect::small().run(|_, _| {}).unwrap();
    let nodes: Vec<usize> = ds.node_frames().to_vec();
    let manifold: Vec<ImageState> = nodes
        .iter()
        .map(|&i| ds.frames()[i].keypoints.clone())
        .collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut errors = Vec::new();
    let (mut false_rejections, mut frames) = (0, 0);
    for (i, f) in ds.frames().iter().enumerate().step_by(7) {
        if nodes.binary_search(&i).is_ok() {
            continue;
        }
        // A fresh tracker per frame: no history helps the fill.
        let mut t = Tracker::new(&manifold, TrackerConfig::default()).unwrap();
        let truth: Vec<[f64; 2]> = f.keypoints.points().collect();
        let a = rng.random_range(0..9);
        let b = (a + rng.random_range(1..9)) % 9;
        let obs = Observation {
            t_secs: 0.0,
            keypoints_px: truth
                .iter()
                .enumerate()
                .map(|(k, p)| (k != a && k != b).then_some(*p))
                .collect(),
        };
        let s = t.update(&obs).unwrap();
        false_rejections += t.quality().rejected;
        frames += 1;
        for k in [a, b] {
            let p = s.points().nth(k).unwrap();
            errors.push((p[0] - truth[k][0]).hypot(p[1] - truth[k][1]));
        }
    }
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    let p95 = errors[errors.len() * 95 / 100];
    eprintln!(
        "{} hidden keypoints filled: median {median:.2} px, 95th percentile {p95:.2} px, max {:.2} px ({} nodes); {false_rejections} true detections rejected in {frames} frames",
        errors.len(),
        errors.last().unwrap(),
        manifold.len()
    );
    assert!(median < 5.0, "median fill error {median} px");
    assert!(
        false_rejections * 100 <= frames,
        "{false_rejections} true detections rejected in {frames} frames"
    );
}
