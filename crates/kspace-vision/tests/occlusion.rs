//! Occlusion on the simulator's dataset: with a quarter of the keypoints
//! hidden (2 of 9), the tracker fills them from the roadmap nodes' states
//! within 5 px median of the truth, on frames that are not nodes.

#![allow(clippy::unwrap_used)]

use kspace_sim::panda::SimCollect;
use kspace_types::{ImageState, Observation};
use kspace_vision::{Tracker, TrackerConfig};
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
    let (mut false_rejections, mut frames, mut lost) = (0, 0, 0);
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
        let s = t.update(&obs);
        false_rejections += t.quality().rejected;
        frames += 1;
        // The seen keypoints may not pin a hidden one down (no history to
        // coast on): then the frame is lost, never guessed.
        let Some(s) = s else {
            assert!(t.quality().unresolved > 0, "{:?}", t.quality());
            lost += 1;
            continue;
        };
        for k in [a, b] {
            let p = s.points().nth(k).unwrap();
            errors.push((p[0] - truth[k][0]).hypot(p[1] - truth[k][1]));
        }
    }
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    let p95 = errors[errors.len() * 95 / 100];
    eprintln!(
        "{} hidden keypoints filled: median {median:.2} px, 95th percentile {p95:.2} px, max {:.2} px ({} nodes); {false_rejections} true detections rejected in {frames} frames; {lost} frames lost as ambiguous",
        errors.len(),
        errors.last().unwrap(),
        manifold.len()
    );
    assert!(median < 5.0, "median fill error {median} px");
    assert!(lost * 5 <= frames, "{lost} of {frames} frames lost");
    assert!(
        false_rejections * 100 <= frames,
        "{false_rejections} true detections rejected in {frames} frames"
    );
}

/// The wrist's three keypoints hidden leave joint 6 free: the tracker must
/// not guess them from the manifold. With no history the frame is lost;
/// right after seeing them they coast on their motion for a few frames,
/// then the frame is lost.
#[test]
fn a_hidden_wrist_is_never_guessed() {
    let (ds, _) = SimCollect::small().run(|_, _| {}).unwrap();
    let manifold: Vec<ImageState> = ds
        .node_frames()
        .iter()
        .map(|&i| ds.frames()[i].keypoints.clone())
        .collect();
    let wrist = [6, 7, 8];
    let obs = |k: usize, hide: bool| Observation {
        t_secs: k as f64 / 15.0,
        keypoints_px: ds.frames()[k]
            .keypoints
            .points()
            .enumerate()
            .map(|(j, p)| (!(hide && wrist.contains(&j))).then_some(p))
            .collect(),
    };
    let (mut ambiguous, mut tried, mut coast_errors) = (0, 0, Vec::new());
    let frames = ds.frames();
    for k in (10..frames.len() - 10).step_by(97) {
        // Only frames inside one run, so consecutive frames are close.
        if frames[k - 2].run != frames[k + 4].run {
            continue;
        }
        tried += 1;
        let mut fresh = Tracker::new(&manifold, TrackerConfig::default()).unwrap();
        if fresh.update(&obs(k, true)).is_some() {
            continue;
        }
        ambiguous += 1;
        assert!(fresh.quality().unresolved > 0, "{:?}", fresh.quality());
        let mut t = Tracker::new(&manifold, TrackerConfig::default()).unwrap();
        t.update(&obs(k - 2, false)).unwrap();
        t.update(&obs(k - 1, false)).unwrap();
        for step in 0..3 {
            let s = t.update(&obs(k + step, true)).unwrap();
            let q = t.quality();
            // Frame k is the ambiguous one: the manifold fit has no
            // memory, so there it must coast.
            assert!(
                q.coasted + q.filled == 3 && (step > 0 || q.coasted >= 1),
                "{q:?}"
            );
            for &j in &wrist {
                let (p, q) = (s.point(j), frames[k + step].keypoints.point(j));
                coast_errors.push((p[0] - q[0]).hypot(p[1] - q[1]));
            }
        }
        // One frame more: filled from the manifold where it can, never
        // coasted.
        let s = t.update(&obs(k + 3, true));
        let q = t.quality();
        assert_eq!(q.coasted, 0, "coasted past its limit: {q:?}");
        assert!(s.is_some() || q.unresolved > 0, "{q:?}");
    }
    coast_errors.sort_by(f64::total_cmp);
    eprintln!(
        "{ambiguous} of {tried} frames ambiguous with the wrist hidden; coasting error median {:.2} px, max {:.2} px",
        coast_errors
            .get(coast_errors.len() / 2)
            .copied()
            .unwrap_or(f64::NAN),
        coast_errors.last().copied().unwrap_or(f64::NAN)
    );
    assert!(
        ambiguous * 2 >= tried,
        "only {ambiguous} of {tried} frames ambiguous"
    );
    assert!(coast_errors[coast_errors.len() / 2] < 3.0);
}
