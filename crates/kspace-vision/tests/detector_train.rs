//! Training the heatmap detector: on small synthetic frames (a red and a
//! green dot) it learns, exports a model that keeps the contract, and
//! finds the dots; bad training sets are refused.

#![allow(clippy::unwrap_used)]

use kspace_types::{Frame, KeypointDetector};
use kspace_vision::{
    DetectorNet, DetectorReport, DetectorTrainConfig, LrSchedule, TorchDetector, detector_split,
    measure_detector, train_detector,
};
use rand::{Rng, SeedableRng};

/// libtorch's seed is global to the process: trainings in parallel test
/// threads would draw each other's initial weights, so they take turns.
static TRAINING: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    TRAINING
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

const W: u32 = 96;
const H: u32 = 64;

fn image(rng: &mut impl Rng) -> (Frame, Vec<Option<[f64; 2]>>) {
    let mut rgb = vec![30u8; (W * H * 3) as usize];
    let mut labels = Vec::new();
    for ch in 0..2 {
        let (cx, cy) = (rng.random_range(6..W - 6), rng.random_range(6..H - 6));
        for y in cy - 2..=cy + 2 {
            for x in cx - 2..=cx + 2 {
                let i = ((y * W + x) * 3) as usize;
                rgb[i..i + 3].copy_from_slice(&[30, 30, 30]);
                rgb[i + ch] = 250;
            }
        }
        labels.push(Some([f64::from(cx), f64::from(cy)]));
    }
    (Frame::new(0, 0.0, W, H, rgb).unwrap(), labels)
}

/// Trains `net` on the dots into `file` (in the test folder), checks it
/// learned them and that the file keeps the contract on a fresh frame.
fn learns_two_dots(net: DetectorNet, file: &str) -> DetectorReport {
    let _turn = one_at_a_time();
    metric_learned::set_threads(1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let images: Vec<_> = (0..120).map(|_| image(&mut rng)).collect();
    let out = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(file);
    let cfg = DetectorTrainConfig {
        epochs: 25,
        batch_size: 8,
        net,
        ..DetectorTrainConfig::default()
    };
    let report = train_detector(&images, 2, &cfg, &out, |_, _| {}).unwrap();
    eprintln!("{report:?}");
    let l = &report.epoch_loss;
    assert!(l[l.len() - 1] < 0.5 * l[0], "the loss did not fall: {l:?}");
    assert!(report.found_pct > 80.0, "{report:?}");
    assert!(report.median_px < 2.0, "{report:?}");
    // The file keeps the contract, and finds a fresh frame's dots, with
    // the chain fitted to the labels beside it.
    assert!(report.chain);
    let mut d = TorchDetector::load(&out, 2, [W, H]).unwrap();
    assert!(d.chain().is_some_and(|c| c.n_images == report.n_train));
    // Its own held-out images, measured again, give the report's figures.
    let (val, train) = detector_split(images.len(), cfg.seed, cfg.val_fraction);
    assert_eq!((val.len(), train.len()), (report.n_val, report.n_train));
    let again = measure_detector(
        &mut d,
        val.iter().map(|&i| (&images[i].0, images[i].1.as_slice())),
        cfg.min_confidence,
        f64::INFINITY,
    )
    .unwrap();
    assert_eq!(again.found_pct(), report.found_pct);
    assert_eq!(again.median_px, report.median_px);
    assert_eq!(
        again.found_pct_per_keypoint(),
        report.found_pct_per_keypoint
    );
    let (frame, labels) = image(&mut rng);
    let found = d.detect(&frame).unwrap();
    for (f, l) in found.iter().zip(&labels) {
        let (f, l) = (f.unwrap(), l.unwrap());
        assert!(
            (f.px[0] - l[0]).hypot(f.px[1] - l[1]) < 3.0,
            "{f:?} vs {l:?}"
        );
    }
    report
}

/// Both networks learn the dots, and the pyramid is another network: from
/// the same seed its losses differ from the dilated one's.
#[test]
fn each_network_learns_two_dots_and_keeps_the_contract() {
    let dilated = learns_two_dots(DetectorNet::Dilated, "dots.pt");
    let pyramid = learns_two_dots(DetectorNet::Pyramid, "dots-pyramid.pt");
    assert_ne!(pyramid.epoch_loss, dilated.epoch_loss);
}

/// The schedule reaches the optimiser: a cosine run and a constant run
/// from the same seed part after the first step.
#[test]
fn the_learning_rate_schedule_changes_the_training() {
    let _turn = one_at_a_time();
    metric_learned::set_threads(1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let images: Vec<_> = (0..40).map(|_| image(&mut rng)).collect();
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"));
    let run = |lr_schedule, name: &str| {
        let cfg = DetectorTrainConfig {
            epochs: 3,
            lr_schedule,
            ..DetectorTrainConfig::default()
        };
        train_detector(&images, 2, &cfg, &dir.join(name), |_, _| {})
            .unwrap()
            .epoch_loss
    };
    let constant = run(LrSchedule::Constant, "constant.pt");
    assert_eq!(constant, run(LrSchedule::Constant, "constant2.pt"));
    let cosine = run(LrSchedule::Cosine, "cosine.pt");
    assert_ne!(cosine, constant);
}

#[test]
fn bad_training_sets_are_refused() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let out = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("never.pt");
    let few: Vec<_> = (0..5).map(|_| image(&mut rng)).collect();
    let cfg = DetectorTrainConfig::default();
    assert!(train_detector(&few, 2, &cfg, &out, |_, _| {}).is_err());
    let mut mixed: Vec<_> = (0..12).map(|_| image(&mut rng)).collect();
    mixed[3].1.pop();
    let e = train_detector(&mixed, 2, &cfg, &out, |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("image 3"), "{e}");
    let odd: Vec<_> = (0..12)
        .map(|_| {
            (
                Frame::new(0, 0.0, 30, 30, vec![0; 2700]).unwrap(),
                vec![None, None],
            )
        })
        .collect();
    let e = train_detector(&odd, 2, &cfg, &out, |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("stride"), "{e}");
}
