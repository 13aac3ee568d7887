//! The marker detector on drawn frames: colours told apart, markers of
//! one colour ordered along the chain, hidden markers and speckle, hues
//! that wrap through red, and settings that are refused.

#![cfg(feature = "markers")]

use kspace_types::{Frame, KeypointDetector};
use kspace_vision::markers::{MarkerColour, MarkerConfig, MarkerDetector};
use rand::{Rng, SeedableRng};

const W: usize = 320;
const H: usize = 240;

/// A grey, noisy frame with discs (centre, radius, RGB) drawn on it.
fn frame(discs: &[([f64; 2], f64, [u8; 3])], seed: u64) -> Frame {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut rgb: Vec<u8> = (0..W * H * 3)
        .map(|_| 110_u8.saturating_add(rng.random_range(0..20)))
        .collect();
    for &(c, r, colour) in discs {
        for y in 0..H {
            for x in 0..W {
                if (x as f64 - c[0]).hypot(y as f64 - c[1]) <= r {
                    rgb[(y * W + x) * 3..][..3].copy_from_slice(&colour);
                }
            }
        }
    }
    Frame::new(0, 0.0, W as u32, H as u32, rgb).expect("a frame")
}

const RED: [u8; 3] = [220, 30, 30];
const ORANGE: [u8; 3] = [240, 140, 20];
const BLUE: [u8; 3] = [40, 60, 220];

fn red() -> MarkerColour {
    MarkerColour::hue(340.0, 15.0)
}
fn orange() -> MarkerColour {
    MarkerColour::hue(25.0, 45.0)
}
fn blue() -> MarkerColour {
    MarkerColour::hue(210.0, 250.0)
}

/// The chain the tests draw: a red base marker, three orange bands (the
/// last the largest, so "largest first" would put it second), a blue tip.
fn chain() -> Vec<([f64; 2], f64, [u8; 3])> {
    vec![
        ([60.3, 200.2], 7.0, RED),
        ([95.7, 170.4], 6.0, ORANGE),
        ([130.2, 140.6], 6.0, ORANGE),
        ([168.8, 118.1], 9.0, ORANGE),
        ([210.4, 105.5], 7.0, BLUE),
    ]
}

fn detector(base: Option<[f64; 2]>) -> MarkerDetector {
    MarkerDetector::new(MarkerConfig {
        base_px: base,
        ..MarkerConfig::new(vec![red(), orange(), orange(), orange(), blue()])
    })
    .expect("a valid configuration")
}

#[test]
fn colours_are_told_apart_and_bands_of_one_colour_follow_the_chain() {
    let discs = chain();
    let mut d = detector(None);
    assert_eq!(d.n_keypoints(), 5);
    let found = d.detect(&frame(&discs, 1)).expect("detects");
    for (i, (want, det)) in discs.iter().zip(&found).enumerate() {
        let det = det.unwrap_or_else(|| panic!("keypoint {i} not found"));
        let err = (det.px[0] - want.0[0]).hypot(det.px[1] - want.0[1]);
        assert!(
            err < 0.5,
            "keypoint {i} at {:?}, drawn at {:?}",
            det.px,
            want.0
        );
        assert!(
            det.confidence > 0.8 && det.confidence <= 1.0,
            "a whole disc: {}",
            det.confidence
        );
    }
}

#[test]
fn hidden_markers_are_none_and_speckle_is_not_a_marker() {
    let mut discs = chain();
    discs.pop(); // the blue tip is out of view
    // Blue speckle and a 2 px blue fleck: noise, not the tip.
    for i in 0..40 {
        let p = [(i * 37 % W) as f64, (i * 53 % H) as f64];
        discs.push((p, 0.4, BLUE));
    }
    discs.push(([300.0, 20.0], 1.0, BLUE));
    let found = detector(None).detect(&frame(&discs, 2)).expect("detects");
    assert!(found[..4].iter().all(Option::is_some), "{found:?}");
    assert!(
        found[4].is_none(),
        "speckle taken for the tip: {:?}",
        found[4]
    );

    // The middle band hidden: the bands in view take the first two band
    // places, in chain order, and the last place is empty (from one
    // frame, the detector cannot tell which band is missing; the tracker
    // can, from the states it knows).
    let mut discs = chain();
    discs.remove(2);
    let found = detector(None).detect(&frame(&discs, 3)).expect("detects");
    let px = |i: usize| found[i].map(|d| d.px);
    assert!(
        px(1).is_some_and(|p| (p[0] - 95.7).abs() < 0.5),
        "{found:?}"
    );
    assert!(
        px(2).is_some_and(|p| (p[0] - 168.8).abs() < 0.5),
        "{found:?}"
    );
    assert!(found[3].is_none(), "{found:?}");
}

#[test]
fn a_base_point_orders_bands_when_nothing_else_does() {
    // Three orange bands alone: the chain starts at the base point, so the
    // order is base outwards, whichever band is largest.
    let discs = vec![
        ([250.0, 60.0], 9.0, ORANGE),
        ([180.0, 100.0], 6.0, ORANGE),
        ([110.0, 140.0], 6.0, ORANGE),
    ];
    let mut d = MarkerDetector::new(MarkerConfig {
        base_px: Some([80.0, 160.0]),
        ..MarkerConfig::new(vec![orange(); 3])
    })
    .expect("valid");
    let found = d.detect(&frame(&discs, 4)).expect("detects");
    let xs: Vec<f64> = found
        .iter()
        .map(|d| d.expect("found").px[0].round())
        .collect();
    assert_eq!(xs, [110.0, 180.0, 250.0]);
}

#[test]
fn a_hue_range_wraps_through_red() {
    let discs = [([100.0, 100.0], 8.0, [230, 20, 60])]; // hue about 350
    let find = |c: MarkerColour| {
        MarkerDetector::new(MarkerConfig::new(vec![c]))
            .expect("valid")
            .detect(&frame(&discs, 5))
            .expect("detects")[0]
    };
    assert!(find(MarkerColour::hue(340.0, 15.0)).is_some());
    assert!(find(MarkerColour::hue(15.0, 340.0)).is_none());
}

#[test]
fn settings_out_of_range_are_clear_errors() {
    let err = |cfg: MarkerConfig| {
        MarkerDetector::new(cfg)
            .expect_err("must be refused")
            .to_string()
    };
    assert!(err(MarkerConfig::new(Vec::new())).contains("1 to 64"));
    assert!(err(MarkerConfig::new(vec![MarkerColour::hue(f64::NAN, 20.0)])).contains("hue"));
    assert!(err(MarkerConfig::new(vec![MarkerColour::hue(10.0, 400.0)])).contains("0-360"));
    let mut c = MarkerColour::hue(10.0, 20.0);
    c.min_saturation = 1.5;
    assert!(err(MarkerConfig::new(vec![c])).contains("min_saturation"));
    let base = MarkerConfig::new(vec![red()]);
    assert!(
        err(MarkerConfig {
            max_step_px: f64::NAN,
            ..base.clone()
        })
        .contains("max_step_px")
    );
    assert!(
        err(MarkerConfig {
            min_area_px: 0.0,
            ..base.clone()
        })
        .contains("areas")
    );
    assert!(
        err(MarkerConfig {
            base_px: Some([f64::INFINITY, 0.0]),
            ..base
        })
        .contains("base_px")
    );

    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("markers.json");
    std::fs::write(&path, "{\"keypoints\": [{\"hue_deg\": [1, 2]}]}").expect("writes");
    let e = MarkerConfig::load(&path)
        .expect_err("a colour lacks fields")
        .to_string();
    assert!(
        e.contains("markers.json") && e.contains("min_saturation"),
        "{e}"
    );
    let good = serde_json::to_string(&MarkerConfig::new(vec![red(), blue()])).expect("json");
    std::fs::write(&path, good).expect("writes");
    assert_eq!(MarkerConfig::load(&path).expect("loads").keypoints.len(), 2);
}
