//! The TorchScript detector keeps its model contract: a heatmap model
//! traced here finds coloured squares where they are, and models that break
//! the contract are refused at load with the reason.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use kspace_types::{Frame, KeypointDetector};
use kspace_vision::VisionError;
use kspace_vision::{KeypointChain, TorchDetector};
use tch::{CModule, Kind, Tensor};

const W: u32 = 64;
const H: u32 = 48;

/// Saves a traced module computing `f` on a `[1, 3, H, W]` frame.
fn traced(name: &str, f: impl Fn(&Tensor) -> Tensor) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"));
    let path = dir.join(format!("detector-{name}.pt"));
    let example = Tensor::zeros(
        [1, 3, i64::from(H), i64::from(W)],
        (Kind::Float, tch::Device::Cpu),
    );
    let m = CModule::create_by_tracing(&name.replace('-', "_"), "forward", &[example], &mut |xs| {
        vec![f(&xs[0])]
    })
    .unwrap();
    m.save(&path).unwrap();
    path
}

/// Heatmaps: red and green channels, pooled 4x4 (stride 4).
fn red_green(x: &Tensor) -> Tensor {
    x.avg_pool2d([4, 4], [4, 4], [0, 0], false, true, None::<i64>)
        .narrow(1, 0, 2)
}

/// Black, with a red square of side `s` at `red` and a green one at `green`
/// (top-left corners).
fn frame(red: [u32; 2], green: [u32; 2], s: u32) -> Frame {
    squares(&[(red, s)], (green, s))
}

#[test]
fn a_heatmap_model_finds_the_keypoints_where_they_are() {
    let path = traced("red-green", red_green);
    let mut d = TorchDetector::load(&path, 2, [W, H]).unwrap();
    assert_eq!(d.stride(), 4);
    // Squares on the pooling grid: exactly their centres, full confidence.
    let found = d.detect(&frame([8, 12], [40, 28], 4)).unwrap();
    let red = found[0].unwrap();
    let green = found[1].unwrap();
    assert_eq!(red.px, [9.5, 13.5]);
    assert_eq!(green.px, [41.5, 29.5]);
    assert!((red.confidence - 1.0).abs() < 1e-6);
    // Off the grid: within a pixel of the centre.
    let found = d.detect(&frame([10, 13], [30, 5], 4)).unwrap();
    for (det, centre) in found.iter().zip([[11.5, 14.5], [31.5, 6.5]]) {
        let p = det.unwrap().px;
        let err = ((p[0] - centre[0]).powi(2) + (p[1] - centre[1]).powi(2)).sqrt();
        assert!(err < 1.0, "found {p:?}, centre {centre:?}");
    }
    // A frame of another size is an error, not a guess.
    let small = Frame::new(0, 0.0, 32, 24, vec![0; 32 * 24 * 3]).unwrap();
    assert!(d.detect(&small).is_err());
}

#[test]
fn models_that_break_the_contract_are_refused_with_the_reason() {
    let sig = |e: VisionError| match e {
        VisionError::Signature { reason, .. } => reason,
        other => panic!("expected a signature error, got {other}"),
    };
    let three = traced("three", |x| {
        x.avg_pool2d([4, 4], [4, 4], [0, 0], false, true, None::<i64>)
    });
    let e = sig(TorchDetector::load(&three, 2, [W, H]).unwrap_err());
    assert!(e.contains("expected [1, 2, h, w]"), "{e}");
    let odd = traced("odd-stride", |x| {
        x.avg_pool2d([5, 5], [5, 5], [0, 0], false, true, None::<i64>)
            .narrow(1, 0, 2)
    });
    let e = sig(TorchDetector::load(&odd, 2, [W, H]).unwrap_err());
    assert!(e.contains("integer stride"), "{e}");
    let flat = traced("flat", |x| x.flatten(1, -1).narrow(1, 0, 4));
    let e = sig(TorchDetector::load(&flat, 2, [W, H]).unwrap_err());
    assert!(e.contains("heatmaps"), "{e}");
    let junk = Path::new(env!("CARGO_TARGET_TMPDIR")).join("detector-junk.pt");
    std::fs::write(&junk, b"not a model").unwrap();
    assert!(matches!(
        TorchDetector::load(&junk, 2, [W, H]),
        Err(VisionError::Load { .. })
    ));
}

/// Black, with red squares and a green one (top-left corner, side).
fn squares(red: &[([u32; 2], u32)], green: ([u32; 2], u32)) -> Frame {
    let mut rgb = vec![0u8; (W * H * 3) as usize];
    let red = red.iter().map(|&(c, s)| (c, s, 0));
    for (corner, s, ch) in red.chain([(green.0, green.1, 1)]) {
        for y in corner[1]..corner[1] + s {
            for x in corner[0]..corner[0] + s {
                rgb[((y * W + x) * 3 + ch) as usize] = 255;
            }
        }
    }
    Frame::new(0, 0.0, W, H, rgb).unwrap()
}

#[test]
fn the_keypoint_chain_beside_a_model_chooses_the_peak_on_the_chain() {
    let path = traced("chained", red_green);
    // A chain left by an earlier run would vouch for this model.
    let _ = std::fs::remove_file(KeypointChain::path_for(&path));
    // Labels put red 20-22 px left of green.
    let labels: Vec<Vec<Option<[f64; 2]>>> = vec![
        vec![Some([10.0, 10.0]), Some([30.0, 10.0])],
        vec![Some([20.0, 30.0]), Some([42.0, 30.0])],
    ];
    let checksum = TorchDetector::load(&path, 2, [W, H]).unwrap().checksum();
    let chain = KeypointChain::fit(labels.iter().map(Vec::as_slice), 2, 5.0, checksum).unwrap();
    // Green at (41.5, 29.5); a full red square far off (peak 1.0) and a
    // small one 20 px left of green (peak 0.25).
    let f = squares(&[([0, 0], 4), ([20, 28], 2)], ([40, 28], 4));
    let mut plain = TorchDetector::load(&path, 2, [W, H]).unwrap();
    assert!(plain.chain().is_none());
    assert_eq!(plain.detect(&f).unwrap()[0].unwrap().px, [1.5, 1.5]);
    chain.save(&KeypointChain::path_for(&path)).unwrap();
    let mut chained = TorchDetector::load(&path, 2, [W, H]).unwrap();
    assert!(chained.chain().is_some());
    let found = chained.detect(&f).unwrap();
    let red = found[0].unwrap();
    assert!(
        (red.px[0] - 21.5).abs() < 1.0 && (red.px[1] - 29.5).abs() < 1.0,
        "{red:?}"
    );
    assert!((red.confidence - 0.25).abs() < 1e-6, "{red:?}");
    assert_eq!(found[1].unwrap().px, [41.5, 29.5]);
    // With nothing red on the chain, red is missing, not misplaced.
    let found = chained
        .detect(&squares(&[([0, 0], 4)], ([40, 28], 4)))
        .unwrap();
    assert!(found[0].is_none(), "{found:?}");
    assert!(found[1].is_some());
    // Another model's chain is set aside at load, and refused when set.
    let mut other = chain.clone();
    other.model_fnv1a64 = format!("{:016x}", checksum ^ 1);
    other.save(&KeypointChain::path_for(&path)).unwrap();
    let mut d = TorchDetector::load(&path, 2, [W, H]).unwrap();
    assert!(d.chain().is_none());
    let e = d.set_chain(Some(other)).unwrap_err().to_string();
    assert!(e.contains("keypoint chain"), "{e}");
    // A malformed one too.
    std::fs::write(KeypointChain::path_for(&path), b"{").unwrap();
    assert!(
        TorchDetector::load(&path, 2, [W, H])
            .unwrap()
            .chain()
            .is_none()
    );
    d.set_chain(Some(chain)).unwrap();
    assert!(d.chain().is_some());
}
