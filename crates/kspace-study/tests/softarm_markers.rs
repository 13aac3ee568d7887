//! The soft arm rendered with its marker bands, seen by the marker
//! detector with the settings in `fixtures/softarm/markers.json`: no model
//! of the arm, no training. Scored on held-out poses (random inputs, the
//! arm settled under gravity) against where each band's marker projects,
//! with sensor noise, lighting variation, a box behind the arm and one in
//! front of it that hides what passes behind.
#![cfg(feature = "softarm")]

use std::path::Path;

use kspace_sim::panda::render::WorldBox;
use kspace_sim::softarm::render::marker_hues_deg;
use kspace_sim::softarm::{RenderedSoftArm, SoftArm, SoftArmLook, SoftArmSimConfig};
use kspace_types::KeypointDetector;
use kspace_vision::markers::{MarkerConfig, MarkerDetector};
use rand::{Rng, SeedableRng};

fn fixture() -> MarkerConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/softarm/markers.json");
    MarkerConfig::load(&path).expect("the soft arm's marker settings load")
}

/// Whether hue `h` lies in the range `r` (which may wrap past red).
fn in_hues(r: [f64; 2], h: f64) -> bool {
    if r[0] <= r[1] {
        (r[0]..=r[1]).contains(&h)
    } else {
        h >= r[0] || h <= r[1]
    }
}

#[test]
fn the_fixture_names_the_rendered_bands_colours_in_order() {
    let cfg = fixture();
    let hues = marker_hues_deg(SoftArmSimConfig::default().arm.n_markers());
    assert_eq!(cfg.keypoints.len(), hues.len());
    for (k, (c, h)) in cfg.keypoints.iter().zip(&hues).enumerate() {
        assert!(
            in_hues(c.hue_deg, *h),
            "marker {k}: hue {h} outside {:?}",
            c.hue_deg
        );
        for (j, other) in hues.iter().enumerate() {
            assert!(
                j == k || !in_hues(c.hue_deg, *other),
                "marker {k}'s range {:?} also takes marker {j}'s hue {other}",
                c.hue_deg
            );
        }
    }
}

/// The quantile `q` of `v` (sorted in place).
fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn the_marker_detector_finds_the_rendered_bands_to_within_the_targets() {
    let look = SoftArmLook {
        boxes: vec![
            // Behind the arm's plane: seen round the arm, hides nothing.
            WorldBox {
                center_m: [0.32, 0.12, 0.55],
                half_extents_m: [0.06, 0.05, 0.08],
                rgb: [95, 95, 105],
            },
            // In front of it, low on the left: hides what passes behind.
            WorldBox {
                center_m: [-0.22, -0.15, 0.5],
                half_extents_m: [0.04, 0.02, 0.07],
                rgb: [70, 74, 80],
            },
        ],
        seed: 3,
        ..SoftArmLook::default()
    };
    let config = SoftArmSimConfig::default();
    let range = config.range_m;
    let arm = SoftArm::new(config).expect("the soft arm builds");
    let mut cam = RenderedSoftArm::new(arm, look).expect("the renderer takes the arm");
    let mut detector = MarkerDetector::new(fixture()).expect("valid settings");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let (mut errors, mut visible, mut hidden, mut ghosts) = (Vec::new(), 0usize, 0usize, 0usize);
    for _ in 0..30 {
        let inputs: Vec<f64> = (0..3)
            .map(|_| range * 0.95 * (2.0 * rng.random::<f64>() - 1.0))
            .collect();
        cam.arm_mut()
            .place(&inputs, 3.0)
            .expect("a placement within range");
        let (frame, truth) = cam.render_now();
        let found = detector.detect(&frame).expect("detects");
        assert_eq!(found.len(), truth.len());
        for (det, want) in found.iter().zip(&truth) {
            match (det, want) {
                (Some(d), Some(w)) => {
                    visible += 1;
                    errors.push((d.px[0] - w[0]).hypot(d.px[1] - w[1]));
                }
                (None, Some(_)) => visible += 1,
                (Some(_), None) => ghosts += 1,
                (None, None) => hidden += 1,
            }
        }
    }
    let found = errors.len();
    let median = quantile(&mut errors, 0.5);
    let p95 = quantile(&mut errors, 0.95);
    let worst = quantile(&mut errors, 1.0);
    println!(
        "{found}/{visible} visible markers found ({hidden} hidden, {ghosts} reported while hidden); \
         error median {median:.2} px, p95 {p95:.2} px, worst {worst:.2} px"
    );
    assert!(visible >= 150, "only {visible} markers in view");
    assert!(
        found as f64 >= 0.99 * visible as f64,
        "{found} of {visible} visible markers found"
    );
    assert!(median <= 1.5, "median error {median:.2} px");
    assert!(p95 <= 4.0, "p95 error {p95:.2} px");
}
