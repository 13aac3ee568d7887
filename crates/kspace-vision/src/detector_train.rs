//! Training the project's keypoint detector with `tch`: a small heatmap
//! network sized for a 2-core CPU, exported as TorchScript that keeps the
//! model contract of [`crate::detector`].
//!
//! The network ([`DetectorNet::Dilated`]): the frame averaged down 4x
//! (640x480 -> 160x120), a 3x3 convolution (16 channels), a stride-2 3x3
//! convolution (32), three 3x3 convolutions dilated 2, 4 and 8 (a
//! receptive field of about 60 input cells, 240 image pixels), nearest
//! upsampling back to 160x120 joined to the first layer's features, a 1x1
//! convolution (16) and a 3x3 head with one sigmoid heatmap per keypoint:
//! stride 4. About 0.2 GMAC a frame. [`DetectorNet::Pyramid`] adds a
//! coarser level on top (a stride-2 convolution to 64 channels at 40x30,
//! two residual convolutions dilated 2 and 4, joined back to the 80x60
//! features by a 1x1 convolution): a receptive field of about 460 image
//! pixels, most of the frame, for poses that fold one link over another.
//! About 0.33 GMAC a frame. Trained with CenterNet's focal loss against
//! Gaussian heatmaps (sigma 1 cell) at the labels; a hidden keypoint's
//! target is all zeros, so the model learns to report it as not found.

use std::path::Path;
use std::time::Instant;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::nn::{self, Module, OptimizerConfig};
use tch::{Device, Kind, Tensor};

use kspace_types::Frame;

use crate::detector::measure_detector;
use crate::{KeypointChain, TorchDetector, VisionError};

/// The output stride of the trained network.
pub const STRIDE: i64 = 4;

/// How a rendered-image detector was made: enough to tell whether it still
/// matches the renderer and the settings asked for (`MODEL.recipe.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Recipe {
    /// `kspace_sim::panda::render::fingerprint` of the default simulator and
    /// renderer, hex (empty in [`Recipe::SHIPPED`]: filled in when used).
    pub renderer_fingerprint: String,
    /// Images rendered.
    pub frames: usize,
    /// Chance of occluding boxes.
    pub occluders: f64,
    /// Seed of the images.
    pub data_seed: u64,
    /// Training epochs.
    pub epochs: usize,
    /// Images per step.
    pub batch_size: usize,
    /// Learning rate.
    pub lr: f64,
    /// How the learning rate moves over the training (absent in recipes
    /// written before it existed: constant).
    #[serde(default)]
    pub lr_schedule: LrSchedule,
    /// The network (absent in recipes written before there was a choice:
    /// dilated).
    #[serde(default)]
    pub net: DetectorNet,
    /// Seed of the training.
    pub train_seed: u64,
}

/// Which heatmap network to train (the module docs draw both).
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum DetectorNet {
    /// Stride-8 features with dilated convolutions: about 240 px of
    /// context.
    #[default]
    Dilated,
    /// The dilated network with a stride-16 level on top: about 460 px of
    /// context.
    Pyramid,
}

impl std::str::FromStr for DetectorNet {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "dilated" => Ok(Self::Dilated),
            "pyramid" => Ok(Self::Pyramid),
            _ => Err(format!(
                "unknown detector network {s:?}: dilated or pyramid"
            )),
        }
    }
}

impl std::fmt::Display for DetectorNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Dilated => "dilated",
            Self::Pyramid => "pyramid",
        })
    }
}

/// How the learning rate moves over a training run.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum LrSchedule {
    /// The same rate at every step.
    #[default]
    Constant,
    /// Half a cosine, step by step, from the rate down to a hundredth of
    /// it at the last step.
    Cosine,
}

impl LrSchedule {
    /// The rate at `step` of `steps` (from 0) for a base rate `lr`.
    pub fn rate(self, lr: f64, step: usize, steps: usize) -> f64 {
        match self {
            Self::Constant => lr,
            Self::Cosine => {
                let t = if steps > 1 {
                    step.min(steps - 1) as f64 / (steps - 1) as f64
                } else {
                    1.0
                };
                let floor = lr / 100.0;
                floor + 0.5 * (lr - floor) * (1.0 + (std::f64::consts::PI * t).cos())
            }
        }
    }
}

impl std::str::FromStr for LrSchedule {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "constant" => Ok(Self::Constant),
            "cosine" => Ok(Self::Cosine),
            _ => Err(format!(
                "unknown learning-rate schedule {s:?}: constant or cosine"
            )),
        }
    }
}

impl std::fmt::Display for LrSchedule {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Constant => "constant",
            Self::Cosine => "cosine",
        })
    }
}

impl Recipe {
    /// The settings of `fixtures/detector/panda-sim.pt`, the defaults of
    /// `planner-app detector make`.
    pub const SHIPPED: Recipe = Recipe {
        renderer_fingerprint: String::new(),
        frames: 2000,
        occluders: 0.3,
        data_seed: 3,
        epochs: 30,
        batch_size: 8,
        lr: 2e-3,
        lr_schedule: LrSchedule::Constant,
        net: DetectorNet::Dilated,
        train_seed: 1,
    };

    /// The recipe file beside a model.
    pub fn path_for(model: &std::path::Path) -> std::path::PathBuf {
        model.with_extension("recipe.json")
    }

    /// Whether `model` exists with a recipe file equal to this one.
    pub fn matches(&self, model: &std::path::Path) -> bool {
        model.is_file()
            && kspace_types::input::read_bounded(
                &Self::path_for(model),
                kspace_types::input::limits::SMALL_JSON_BYTES,
            )
            .ok()
            .and_then(|b| serde_json::from_slice::<Recipe>(&b).ok())
            .is_some_and(|r| &r == self)
    }
}

/// Training settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectorTrainConfig {
    /// Passes over the training images.
    pub epochs: usize,
    /// Images per step.
    pub batch_size: usize,
    /// Adam's learning rate.
    pub learning_rate: f64,
    /// How the learning rate moves over the steps.
    pub lr_schedule: LrSchedule,
    /// The network.
    pub net: DetectorNet,
    /// Share of the images held out for the report.
    pub val_fraction: f64,
    /// A keypoint counts as found at this confidence.
    pub min_confidence: f64,
    /// Seed of the split, the order and the initial weights.
    pub seed: u64,
}

impl Default for DetectorTrainConfig {
    fn default() -> Self {
        Self {
            epochs: 12,
            batch_size: 8,
            learning_rate: 2e-3,
            lr_schedule: LrSchedule::Constant,
            net: DetectorNet::Dilated,
            val_fraction: 0.1,
            min_confidence: 0.5,
            seed: 1,
        }
    }
}

/// What training measured, on the held-out images (`MODEL.report.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct DetectorReport {
    /// Images trained on / held out.
    pub n_train: usize,
    /// Held-out images.
    pub n_val: usize,
    /// Mean training loss of each epoch.
    pub epoch_loss: Vec<f64>,
    /// Median pixel error of the visible keypoints found.
    pub median_px: f64,
    /// 95th percentile pixel error.
    pub p95_px: f64,
    /// Share of the visible keypoints found (confidence >= the threshold), %.
    pub found_pct: f64,
    /// Hidden keypoints reported as found, % of hidden ones.
    pub false_found_pct: f64,
    /// Share of each keypoint's visible instances found, %.
    pub found_pct_per_keypoint: Vec<f64>,
    /// Each keypoint's median error, pixels.
    pub median_px_per_keypoint: Vec<f64>,
    /// Inference time per frame of the exported model, milliseconds.
    pub ms_per_frame: f64,
    /// Training wall time, seconds.
    pub train_secs: f64,
    /// Whether the held-out figures chose peaks along the keypoint chain
    /// fitted to the training images' labels (`MODEL.chain.json`; reports
    /// written before there was one read `false`).
    #[serde(default)]
    pub chain: bool,
}

#[derive(Debug)]
struct Net {
    c1: nn::Conv2D,
    c2: nn::Conv2D,
    d2: nn::Conv2D,
    d4: nn::Conv2D,
    d8: nn::Conv2D,
    mix: nn::Conv2D,
    head: nn::Conv2D,
    coarse: Option<Coarse>,
}

/// [`DetectorNet::Pyramid`]'s stride-16 level.
#[derive(Debug)]
struct Coarse {
    down: nn::Conv2D,
    e2: nn::Conv2D,
    e4: nn::Conv2D,
    join: nn::Conv2D,
}

impl Net {
    /// The layers are made in a fixed order, the coarse level last, so a
    /// seed gives the dilated network the same first weights either way.
    fn new(p: &nn::Path<'_>, k: i64, kind: DetectorNet) -> Self {
        let conv = |name: &str, i: i64, o: i64, ks: i64, stride: i64, dil: i64| {
            nn::conv2d(
                p / name,
                i,
                o,
                ks,
                nn::ConvConfig {
                    stride,
                    padding: dil * (ks / 2),
                    dilation: dil,
                    ..Default::default()
                },
            )
        };
        Self {
            c1: conv("c1", 3, 16, 3, 1, 1),
            c2: conv("c2", 16, 32, 3, 2, 1),
            d2: conv("d2", 32, 32, 3, 1, 2),
            d4: conv("d4", 32, 32, 3, 1, 4),
            d8: conv("d8", 32, 32, 3, 1, 8),
            mix: conv("mix", 48, 16, 1, 1, 1),
            head: conv("head", 16, k, 3, 1, 1),
            coarse: (kind == DetectorNet::Pyramid).then(|| Coarse {
                down: conv("down", 32, 64, 3, 2, 1),
                e2: conv("e2", 64, 64, 3, 1, 2),
                e4: conv("e4", 64, 64, 3, 1, 4),
                join: conv("join", 96, 32, 1, 1, 1),
            }),
        }
    }
}

impl Module for Net {
    fn forward(&self, x: &Tensor) -> Tensor {
        let x = x.avg_pool2d(
            [STRIDE, STRIDE],
            [STRIDE, STRIDE],
            [0, 0],
            false,
            true,
            None::<i64>,
        );
        let f1 = x.apply(&self.c1).relu();
        let f = f1.apply(&self.c2).relu();
        let f = f.apply(&self.d2).relu();
        let f = (&f + f.apply(&self.d4).relu()).relu();
        let mut f = (&f + f.apply(&self.d8).relu()).relu();
        if let Some(c) = &self.coarse {
            let g = f.apply(&c.down).relu();
            let g = (&g + g.apply(&c.e2).relu()).relu();
            let g = (&g + g.apply(&c.e4).relu()).relu();
            let fs = f.size();
            let up = g.upsample_nearest2d([fs[2], fs[3]], None, None);
            f = (&f
                + Tensor::cat(&[up, f.shallow_clone()], 1)
                    .apply(&c.join)
                    .relu())
            .relu();
        }
        let size = f1.size();
        let up = f.upsample_nearest2d([size[2], size[3]], None, None);
        Tensor::cat(&[up, f1], 1)
            .apply(&self.mix)
            .relu()
            .apply(&self.head)
            .sigmoid()
    }
}

/// CenterNet's penalty-reduced focal loss: the cells at a label's peak
/// pull the prediction to 1, the others push it to 0 less near a label.
fn focal_loss(pred: &Tensor, target: &Tensor) -> Tensor {
    let pos = target.ge(0.9).to_kind(Kind::Float);
    let neg: Tensor = pos.neg() + 1.0;
    let one_minus: Tensor = pred.neg() + 1.0;
    let far: Tensor = target.neg() + 1.0;
    let pos_loss = (one_minus.square() * pred.log() * &pos).sum(Kind::Float);
    let neg_loss =
        (far.pow_tensor_scalar(4) * pred.square() * one_minus.log() * neg).sum(Kind::Float);
    let n = pos.sum(Kind::Float).clamp_min(1.0);
    -(pos_loss + neg_loss) / n
}

/// A labelled image: the frame and each keypoint's position where seen.
pub type LabelledImage = (Frame, Vec<Option<[f64; 2]>>);

fn image_tensor(frames: &[&Frame]) -> Tensor {
    let (w, h) = (i64::from(frames[0].width()), i64::from(frames[0].height()));
    let mut bytes = Vec::with_capacity(frames.len() * (w * h * 3) as usize);
    for f in frames {
        bytes.extend_from_slice(f.rgb());
    }
    Tensor::from_slice(&bytes)
        .view([frames.len() as i64, h, w, 3])
        .permute([0, 3, 1, 2])
        .to_kind(Kind::Float)
        .divide_scalar(255.0)
}

/// Gaussian heatmaps `[B, K, h, w]` for the labels, on the stride grid.
fn targets(labels: &[&Vec<Option<[f64; 2]>>], k: usize, gw: i64, gh: i64) -> Tensor {
    let mut t = vec![0f32; labels.len() * k * (gw * gh) as usize];
    let cells = (gw * gh) as usize;
    for (b, l) in labels.iter().enumerate() {
        for (j, p) in l.iter().enumerate() {
            let Some(p) = p else { continue };
            let cx = (p[0] + 0.5) / STRIDE as f64 - 0.5;
            let cy = (p[1] + 0.5) / STRIDE as f64 - 0.5;
            let base = (b * k + j) * cells;
            let (x0, x1) = (
                (cx - 4.0).floor().max(0.0) as i64,
                (cx + 4.0).ceil().min(gw as f64 - 1.0) as i64,
            );
            let (y0, y1) = (
                (cy - 4.0).floor().max(0.0) as i64,
                (cy + 4.0).ceil().min(gh as f64 - 1.0) as i64,
            );
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let d2 = (x as f64 - cx).powi(2) + (y as f64 - cy).powi(2);
                    t[base + (y * gw + x) as usize] = (-d2 / 2.0).exp() as f32;
                }
            }
            // The nearest cell is the peak (the focal loss's positive).
            let (px, py) = (
                cx.round().clamp(0.0, gw as f64 - 1.0),
                cy.round().clamp(0.0, gh as f64 - 1.0),
            );
            t[base + (py as i64 * gw + px as i64) as usize] = 1.0;
        }
    }
    Tensor::from_slice(&t).view([labels.len() as i64, k as i64, gh, gw])
}

/// Draws the held-out images (first) and the training images from `rng`.
fn split_with(rng: &mut ChaCha8Rng, n: usize, val_fraction: f64) -> (Vec<usize>, Vec<usize>) {
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(rng);
    let n_val = ((n as f64 * val_fraction).round() as usize).clamp(1, (n / 2).max(1));
    let train = order.split_off(n_val.min(n));
    (order, train)
}

/// The indices of `n` images that [`train_detector`] holds out and trains
/// on with `seed` and `val_fraction` ([`DetectorTrainConfig`]): to measure
/// a trained model on its own held-out images again.
pub fn detector_split(n: usize, seed: u64, val_fraction: f64) -> (Vec<usize>, Vec<usize>) {
    split_with(&mut ChaCha8Rng::seed_from_u64(seed), n, val_fraction)
}

/// Trains a detector for `n_keypoints` keypoints on `images`, writes its
/// TorchScript to `out` and its keypoint chain (fitted to the training
/// images' labels) beside it, reloads it through [`TorchDetector`] (the
/// contract) and measures it on the held-out images.
/// `progress(epoch, mean_loss)` after every epoch.
///
/// # Errors
/// Too few or inconsistent images, a write that fails, libtorch errors.
pub fn train_detector(
    images: &[LabelledImage],
    n_keypoints: usize,
    cfg: &DetectorTrainConfig,
    out: &Path,
    mut progress: impl FnMut(usize, f64),
) -> Result<DetectorReport, VisionError> {
    let _span = tracing::info_span!("detector_train", images = images.len()).entered();
    let (w, h) = check_inputs(images, n_keypoints, cfg)?;
    let _rng = metric_learned::torch_rng_guard();
    tch::manual_seed(cfg.seed as i64);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let (val, mut train) = split_with(&mut rng, images.len(), cfg.val_fraction);

    let mut vs = nn::VarStore::new(Device::Cpu);
    let mut net = Net::new(&vs.root(), n_keypoints as i64, cfg.net);
    // Start every heatmap near 0.1 so the rare peaks can be learned.
    if let Some(b) = net.head.bs.as_mut() {
        tch::no_grad(|| {
            let _ = b.fill_(-2.19);
        });
    }
    let t0 = Instant::now();
    let epoch_loss = fit(
        &vs,
        &net,
        images,
        n_keypoints,
        cfg,
        (&mut train, &mut rng),
        &mut progress,
    )?;
    let train_secs = t0.elapsed().as_secs_f64();

    // Export: trace, save, reload through the contract's loader.
    vs.freeze();
    let example = Tensor::zeros(
        [1, 3, i64::from(h), i64::from(w)],
        (Kind::Float, Device::Cpu),
    );
    let module =
        tch::CModule::create_by_tracing("KeypointHeatmaps", "forward", &[example], &mut |xs| {
            vec![net.forward(&xs[0])]
        })?;
    // A stale chain must not serve the new model: it is replaced.
    let chain_path = KeypointChain::path_for(out);
    if chain_path.exists() {
        std::fs::remove_file(&chain_path).map_err(|e| {
            VisionError::Training(format!("cannot remove {}: {e}", chain_path.display()))
        })?;
    }
    metric_learned::save_module(&module, out)?;
    let mut detector = TorchDetector::load(out, n_keypoints, [w, h])?;
    // The chain from the training images only, so the held-out figures
    // are honest.
    let chain = KeypointChain::fit(
        train.iter().map(|&i| images[i].1.as_slice()),
        n_keypoints,
        crate::chain::DEFAULT_MARGIN_PX,
        detector.checksum(),
    )
    .map_err(VisionError::Training)?;
    chain.save(&chain_path).map_err(|e| {
        VisionError::Training(format!("cannot write {}: {e}", chain_path.display()))
    })?;
    detector.set_chain(Some(chain))?;

    // Held-out measurement.
    let m = measure_detector(
        &mut detector,
        val.iter().map(|&i| (&images[i].0, images[i].1.as_slice())),
        cfg.min_confidence,
        f64::INFINITY,
    )?;
    Ok(DetectorReport {
        found_pct_per_keypoint: m.found_pct_per_keypoint(),
        median_px_per_keypoint: m.median_px_per_keypoint.clone(),
        n_train: train.len(),
        n_val: val.len(),
        epoch_loss,
        median_px: m.median_px,
        p95_px: m.p95_px,
        found_pct: m.found_pct(),
        false_found_pct: m.hidden_reported_pct(),
        ms_per_frame: m.ms_per_frame,
        train_secs,
        chain: true,
    })
}

/// Refuses too few images, images of other sizes or label counts, sizes
/// the stride does not divide, and a configuration that cannot train;
/// gives the images' size.
fn check_inputs(
    images: &[LabelledImage],
    n_keypoints: usize,
    cfg: &DetectorTrainConfig,
) -> Result<(u32, u32), VisionError> {
    let bad = |m: String| Err(VisionError::Training(m));
    if images.len() < 10 {
        return bad(format!(
            "{} labelled images; at least 10 are needed",
            images.len()
        ));
    }
    let (w, h) = (images[0].0.width(), images[0].0.height());
    if i64::from(w) % STRIDE != 0 || i64::from(h) % STRIDE != 0 {
        return bad(format!(
            "{w}x{h} images do not divide by the stride {STRIDE}"
        ));
    }
    for (i, (f, l)) in images.iter().enumerate() {
        if [f.width(), f.height()] != [w, h] || l.len() != n_keypoints {
            return bad(format!(
                "image {i} is {}x{} with {} labels; the first is {w}x{h}, {n_keypoints} keypoints",
                f.width(),
                f.height(),
                l.len()
            ));
        }
    }
    if cfg.epochs == 0
        || cfg.batch_size == 0
        || !cfg.learning_rate.is_finite()
        || cfg.learning_rate <= 0.0
    {
        return bad(format!(
            "epochs, batch size and learning rate must be positive: {cfg:?}"
        ));
    }
    Ok((w, h))
}

/// Trains `net` with Adam on the focal loss, epoch by epoch over `train`
/// (shuffled in place by `rng`), the learning rate by `cfg.lr_schedule`;
/// gives each epoch's mean loss.
fn fit(
    vs: &nn::VarStore,
    net: &Net,
    images: &[LabelledImage],
    n_keypoints: usize,
    cfg: &DetectorTrainConfig,
    (train, rng): (&mut [usize], &mut ChaCha8Rng),
    progress: &mut impl FnMut(usize, f64),
) -> Result<Vec<f64>, VisionError> {
    let (w, h) = (images[0].0.width(), images[0].0.height());
    let mut opt = nn::Adam::default().build(vs, cfg.learning_rate)?;
    let (gw, gh) = (i64::from(w) / STRIDE, i64::from(h) / STRIDE);
    let mut epoch_loss = Vec::new();
    let steps = cfg.epochs * train.len().div_ceil(cfg.batch_size);
    let mut step = 0;
    for epoch in 0..cfg.epochs {
        train.shuffle(rng);
        let (mut sum, mut n) = (0.0, 0);
        for batch in train.chunks(cfg.batch_size) {
            opt.set_lr(cfg.lr_schedule.rate(cfg.learning_rate, step, steps));
            step += 1;
            let frames: Vec<&Frame> = batch.iter().map(|&i| &images[i].0).collect();
            let labels: Vec<&Vec<Option<[f64; 2]>>> = batch.iter().map(|&i| &images[i].1).collect();
            let x = image_tensor(&frames);
            let y = targets(&labels, n_keypoints, gw, gh);
            let pred = net.forward(&x).clamp(1e-4, 1.0 - 1e-4);
            let loss = focal_loss(&pred, &y);
            opt.backward_step(&loss);
            sum += loss.double_value(&[]);
            n += 1;
        }
        let mean = sum / f64::from(n.max(1));
        epoch_loss.push(mean);
        progress(epoch + 1, mean);
    }
    Ok(epoch_loss)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    #[test]
    fn the_cosine_schedule_falls_from_the_rate_to_a_hundredth() {
        let (lr, steps) = (2e-3, 1000);
        let rates: Vec<f64> = (0..steps)
            .map(|s| LrSchedule::Cosine.rate(lr, s, steps))
            .collect();
        assert!((rates[0] - lr).abs() < 1e-12, "{}", rates[0]);
        assert!((rates[steps - 1] - lr / 100.0).abs() < 1e-12);
        assert!(rates.windows(2).all(|w| w[1] <= w[0]));
        // Half way, half way between the two.
        let mid = LrSchedule::Cosine.rate(lr, 1, 3);
        assert!((mid - (lr + lr / 100.0) / 2.0).abs() < 1e-12, "{mid}");
        assert!((0..steps).all(|s| LrSchedule::Constant.rate(lr, s, steps) == lr));
        // One step, or a step past the end: the last rate, never a NaN.
        assert!((LrSchedule::Cosine.rate(lr, 0, 1) - lr / 100.0).abs() < 1e-12);
        assert!((LrSchedule::Cosine.rate(lr, 5000, steps) - lr / 100.0).abs() < 1e-12);
    }

    #[test]
    fn a_recipe_from_before_the_schedule_reads_as_constant() {
        let old = r#"{"renderer_fingerprint": "533b697a01ed6840", "frames": 2000,
            "occluders": 0.3, "data_seed": 3, "epochs": 30, "batch_size": 8,
            "lr": 0.002, "train_seed": 1}"#;
        let r: Recipe = serde_json::from_str(old).unwrap();
        assert_eq!(r.lr_schedule, LrSchedule::Constant);
        let cosine = serde_json::to_string(&Recipe {
            lr_schedule: LrSchedule::Cosine,
            ..r.clone()
        })
        .unwrap();
        assert!(cosine.contains(r#""lr_schedule":"cosine""#), "{cosine}");
        assert_ne!(serde_json::from_str::<Recipe>(&cosine).unwrap(), r);
        assert_eq!("cosine".parse::<LrSchedule>().unwrap(), LrSchedule::Cosine);
        let e = "step".parse::<LrSchedule>().unwrap_err();
        assert!(e.contains("constant or cosine"), "{e}");
    }

    #[test]
    fn a_recipe_from_before_the_network_choice_reads_as_dilated() {
        let old = r#"{"renderer_fingerprint": "533b697a01ed6840", "frames": 2000,
            "occluders": 0.3, "data_seed": 3, "epochs": 30, "batch_size": 8,
            "lr": 0.002, "lr_schedule": "constant", "train_seed": 1}"#;
        let r: Recipe = serde_json::from_str(old).unwrap();
        assert_eq!(r.net, DetectorNet::Dilated);
        let pyramid = serde_json::to_string(&Recipe {
            net: DetectorNet::Pyramid,
            ..r.clone()
        })
        .unwrap();
        assert!(pyramid.contains(r#""net":"pyramid""#), "{pyramid}");
        assert_ne!(serde_json::from_str::<Recipe>(&pyramid).unwrap(), r);
        assert_eq!(
            "pyramid".parse::<DetectorNet>().unwrap(),
            DetectorNet::Pyramid
        );
        assert_eq!(DetectorNet::Pyramid.to_string(), "pyramid");
        let e = "resnet".parse::<DetectorNet>().unwrap_err();
        assert!(e.contains("dilated or pyramid"), "{e}");
    }
}
