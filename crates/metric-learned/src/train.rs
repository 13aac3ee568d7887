//! Training the authors' network with `tch`, and its TorchScript export;
//! the model card written beside it is in `card`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::nn::{self, ModuleT, OptimizerConfig};
use tch::{Device, Kind, Tensor};

use crate::LearnedError;

mod card;

pub use card::*;

/// Training pairs laid out for the network.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingSet {
    /// Keypoints per state (the input width is `4 * n_keypoints`).
    pub n_keypoints: usize,
    /// Joints per displacement.
    pub n_joints: usize,
    /// Row-major inputs: `from` state then `to` state, raw pixels.
    pub inputs: Vec<f32>,
    /// Row-major targets: joint displacement, radians.
    pub targets: Vec<f32>,
    /// Each pair's two frame indices in the recording, for a split that
    /// keeps held-out frames out of training ([`split_by_frames`]); empty
    /// when unknown (then pairs are split one by one, which leaks: a test
    /// pair's frames and its mirror land in training).
    pub frames: Vec<[usize; 2]>,
}

impl TrainingSet {
    /// The training pairs of `ds` under `pairs` (consecutive frames and
    /// chains, labelled as `pairs.labels` says), at most `max_pairs` of
    /// them taken evenly through the recording (0: all).
    ///
    /// # Errors
    /// [`LearnedError::Training`] when the dataset yields no pairs or its
    /// frames lack the labels asked for.
    pub fn from_dataset(
        ds: &sampler_dataset::Dataset,
        pairs: &sampler_dataset::PairConfig,
        max_pairs: usize,
    ) -> Result<Self, LearnedError> {
        let mut found = sampler_dataset::training_pairs(ds, pairs)
            .map_err(|e| LearnedError::Training(e.to_string()))?;
        if max_pairs > 0 && found.len() > max_pairs {
            let step = found.len() as f64 / max_pairs as f64;
            found = (0..max_pairs)
                .map(|i| found[(i as f64 * step) as usize].clone())
                .collect();
        }
        if found.is_empty() {
            return Err(LearnedError::Training(
                "the dataset gives no training pairs".into(),
            ));
        }
        let (inputs, targets) = sampler_dataset::flatten_pairs(ds, &found);
        Ok(Self {
            n_keypoints: ds.meta().n_keypoints,
            n_joints: ds.meta().moving_joints.len(),
            inputs,
            targets,
            frames: found.iter().map(|p| [p.from, p.to]).collect(),
        })
    }

    /// Number of pairs.
    pub fn len(&self) -> usize {
        self.targets.len() / self.n_joints.max(1)
    }

    /// True when there are no pairs.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn validate(&self) -> Result<(), LearnedError> {
        let bad = |m: String| Err(LearnedError::Training(m));
        if self.n_keypoints < 2 || self.n_joints < 1 {
            return bad(format!(
                "{} keypoints and {} joints",
                self.n_keypoints, self.n_joints
            ));
        }
        let width = 4 * self.n_keypoints;
        if !self.inputs.len().is_multiple_of(width)
            || !self.targets.len().is_multiple_of(self.n_joints)
        {
            return bad("inputs or targets do not divide into rows".into());
        }
        if self.inputs.len() / width != self.len() {
            return bad(format!(
                "{} input rows but {} target rows",
                self.inputs.len() / width,
                self.len()
            ));
        }
        if self.len() < 20 {
            return bad(format!(
                "{} pairs are too few to split 80/10/10",
                self.len()
            ));
        }
        if self
            .inputs
            .iter()
            .chain(&self.targets)
            .any(|v| !v.is_finite())
        {
            return bad("a non-finite input or target".into());
        }
        Ok(())
    }
}

/// Hyper-parameters. Defaults follow the paper and the authors' code.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TrainConfig {
    /// Most epochs.
    pub epochs: usize,
    /// Mini-batch size.
    pub batch_size: usize,
    /// Adam's learning rate.
    pub learning_rate: f64,
    /// Stop after this many epochs without a better validation loss.
    pub patience: usize,
    /// Seed of the split, the shuffles and the weight initialisation.
    pub seed: u64,
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    /// Dropout after the first hidden layers (not the last).
    pub dropout: f64,
    /// Fractions for train and validation (the test split is the rest).
    pub split: [f64; 2],
    /// Frames per block of the recording in the split: whole blocks go to
    /// train, validation or test, and a pair whose frames lie in blocks of
    /// different splits is dropped.
    #[serde(default = "default_split_block_frames")]
    pub split_block_frames: usize,
}

fn default_split_block_frames() -> usize {
    500
}

/// At most `block_frames`, and small enough for at least 20 blocks.
fn effective_block(block_frames: usize, n_frames: usize) -> usize {
    block_frames.min(n_frames.div_ceil(20)).max(1)
}

/// Pair indices of each split.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Split {
    /// Training pairs.
    pub train: Vec<usize>,
    /// Validation pairs.
    pub val: Vec<usize>,
    /// Test pairs.
    pub test: Vec<usize>,
    /// Pairs whose frames lie in blocks of different splits.
    pub dropped: usize,
    /// Frames per block, as used (fewer than asked for a short recording).
    pub block_frames: usize,
}

/// Splits pairs by the frames they join: the recording's frames, in
/// blocks of `block_frames` (fewer for a recording of under 20 blocks),
/// are shuffled (seeded) and dealt to train,
/// validation and test by `fractions` (train, validation; at least one
/// block each for validation and test); a pair goes where both its frames
/// went, or nowhere. No held-out frame is ever in a training pair, and a
/// pair and its mirror always share a split.
pub fn split_by_frames(
    frames: &[[usize; 2]],
    fractions: [f64; 2],
    block_frames: usize,
    seed: u64,
) -> Split {
    let n_frames = frames.iter().flatten().max().map_or(0, |&f| f + 1);
    let block = effective_block(block_frames, n_frames);
    let n_blocks = n_frames.div_ceil(block);
    let mut order: Vec<usize> = (0..n_blocks).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ 0x5b17_b10c));
    let n_val = ((n_blocks as f64 * fractions[1]).round() as usize).max(1);
    let n_test = n_blocks
        .saturating_sub(((n_blocks as f64 * fractions[0]).round() as usize).max(1) + n_val)
        .max(1);
    // 0 train, 1 validation, 2 test.
    let mut which = vec![0u8; n_blocks];
    for (rank, &b) in order.iter().enumerate() {
        which[b] = if rank < n_test {
            2
        } else if rank < n_test + n_val {
            1
        } else {
            0
        };
    }
    let mut split = Split {
        block_frames: block,
        ..Split::default()
    };
    for (i, [a, b]) in frames.iter().enumerate() {
        match (which[a / block], which[b / block]) {
            (0, 0) => split.train.push(i),
            (1, 1) => split.val.push(i),
            (2, 2) => split.test.push(i),
            _ => split.dropped += 1,
        }
    }
    split
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 400,
            batch_size: 32,
            learning_rate: 0.005,
            patience: 30,
            seed: 42,
            hidden: vec![512, 256, 128],
            dropout: 0.3,
            split: [0.8, 0.1],
            split_block_frames: default_split_block_frames(),
        }
    }
}

/// Held-out accuracy for one joint, radians.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct JointScore {
    /// Root mean squared error.
    pub rmse: f64,
    /// Mean absolute error.
    pub mae: f64,
    /// Coefficient of determination.
    pub r2: f64,
    /// RMSE of predicting the training mean (the constant baseline).
    pub baseline_rmse: f64,
}

/// One epoch's losses (MSE on normalised targets).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct EpochLoss {
    /// Epoch, from 1.
    pub epoch: usize,
    /// Mean training loss.
    pub train: f64,
    /// Validation loss.
    pub val: f64,
}

/// What training did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TrainReport {
    /// Epochs run.
    pub epochs_run: usize,
    /// Epoch whose weights were kept.
    pub best_epoch: usize,
    /// Its validation loss.
    pub best_val_loss: f64,
    /// Losses per epoch.
    pub history: Vec<EpochLoss>,
    /// Test-split scores per joint.
    pub test: Vec<JointScore>,
    /// Pairs in each split.
    pub n_train: usize,
    /// Validation pairs.
    pub n_val: usize,
    /// Test pairs.
    pub n_test: usize,
    /// Pairs left out because their frames lay in blocks of different
    /// splits.
    #[serde(default)]
    pub n_dropped: usize,
    /// How the pairs were split (written "frame blocks of N" or "pairs").
    #[serde(default)]
    pub split_by: SplitBy,
    /// Largest |difference| between the exported TorchScript and the
    /// network in Rust on the test inputs, radians.
    pub torchscript_max_abs_diff: f64,
    /// Largest |difference| between the folded weights written beside the
    /// model (`MODEL.folded.ot`, the built-in inference) and the network
    /// in Rust on the test inputs, radians; `None` for a model trained
    /// before them.
    #[serde(default)]
    pub folded_max_abs_diff: Option<f64>,
    /// Wall time, seconds.
    pub secs: f64,
}

/// Progress after each epoch.
#[derive(Debug, Clone, PartialEq)]
pub struct EpochInfo {
    /// Epoch, from 1.
    pub epoch: usize,
    /// Most epochs.
    pub epochs: usize,
    /// Its losses.
    pub loss: EpochLoss,
    /// Best validation loss so far.
    pub best_val: f64,
}

/// Normalisation (inputs and outputs) around the authors' MLP, so the
/// exported model takes raw pixels and returns radians.
struct Net {
    in_mean: Tensor,
    in_std: Tensor,
    out_mean: Tensor,
    out_std: Tensor,
    body: nn::SequentialT,
    /// The hidden layers' weights, biases and BatchNorm `(gamma, beta,
    /// running mean, running variance)` and epsilon, shared with `body`,
    /// for [`crate::folded::FoldedMlp::fold`].
    hidden: Vec<(Tensor, Tensor, [Tensor; 4], f64)>,
    /// The output layer's weights and bias.
    last: (Tensor, Tensor),
}

impl std::fmt::Debug for Net {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Net")
    }
}

impl Net {
    fn new(p: &nn::Path<'_>, n_in: usize, n_out: usize, cfg: &TrainConfig) -> Self {
        let mut body = nn::seq_t();
        let mut hidden = Vec::with_capacity(cfg.hidden.len());
        let mut width = n_in as i64;
        let zeros = |n: i64| Tensor::zeros([n], (Kind::Float, Device::Cpu));
        for (i, &h) in cfg.hidden.iter().enumerate() {
            let h = h as i64;
            let fc = nn::linear(p / format!("fc{i}"), width, h, Default::default());
            let bn_cfg = nn::BatchNormConfig::default();
            let eps = bn_cfg.eps;
            let bn = nn::batch_norm1d(p / format!("bn{i}"), h, bn_cfg);
            let opt =
                |t: &Option<Tensor>| t.as_ref().map_or_else(|| zeros(h), Tensor::shallow_clone);
            hidden.push((
                fc.ws.shallow_clone(),
                opt(&fc.bs),
                [
                    bn.ws
                        .as_ref()
                        .map_or_else(|| zeros(h) + 1.0, Tensor::shallow_clone),
                    opt(&bn.bs),
                    bn.running_mean.shallow_clone(),
                    bn.running_var.shallow_clone(),
                ],
                eps,
            ));
            body = body.add(fc).add(bn).add_fn(|x| x.relu());
            if i + 1 < cfg.hidden.len() && cfg.dropout > 0.0 {
                let rate = cfg.dropout;
                body = body.add_fn_t(move |x, train| x.dropout(rate, train));
            }
            width = h;
        }
        let out = nn::linear(p / "out", width, n_out as i64, Default::default());
        let last = (
            out.ws.shallow_clone(),
            out.bs
                .as_ref()
                .map_or_else(|| zeros(n_out as i64), Tensor::shallow_clone),
        );
        body = body.add(out);
        Self {
            in_mean: p.zeros_no_train("in_mean", &[n_in as i64]),
            in_std: p.ones_no_train("in_std", &[n_in as i64]),
            out_mean: p.zeros_no_train("out_mean", &[n_out as i64]),
            out_std: p.ones_no_train("out_std", &[n_out as i64]),
            body,
            hidden,
            last,
        }
    }

    /// The trained network folded for the built-in inference.
    fn folded(&self) -> Result<crate::folded::FoldedMlp, LearnedError> {
        crate::folded::FoldedMlp::fold(
            &self.in_mean,
            &self.in_std,
            &self.hidden,
            (&self.last.0, &self.last.1),
            &self.out_mean,
            &self.out_std,
        )
        .map_err(|e| LearnedError::Training(format!("folding the network: {e}")))
    }

    /// Sets the input and output normalisation from the training rows;
    /// gives the outputs' `(mean, std)`.
    fn set_normalisation(&self, x_train: &Tensor, y_train: &Tensor) -> (Tensor, Tensor) {
        let (in_mean, in_std) = column_stats(x_train, INPUT_STD_FLOOR_PX);
        let (out_mean, out_std) = column_stats(y_train, TARGET_STD_FLOOR_RAD);
        tch::no_grad(|| {
            for (to, from) in [
                (&self.in_mean, &in_mean),
                (&self.in_std, &in_std),
                (&self.out_mean, &out_mean),
                (&self.out_std, &out_std),
            ] {
                to.shallow_clone().copy_(from);
            }
        });
        (out_mean, out_std)
    }

    /// The body on normalised inputs: normalised outputs.
    fn normalised(&self, x: &Tensor, train: bool) -> Tensor {
        self.body
            .forward_t(&((x - &self.in_mean) / &self.in_std), train)
    }
}

impl ModuleT for Net {
    fn forward_t(&self, x: &Tensor, train: bool) -> Tensor {
        self.normalised(x, train) * &self.out_std + &self.out_mean
    }
}

/// Column means and standard deviations, each deviation at least `floor`
/// (a keypoint that barely moves, such as the base's, is not blown up
/// into its noise; a constant one passes unscaled).
fn column_stats(t: &Tensor, floor: f64) -> (Tensor, Tensor) {
    let mean = t.mean_dim(0, false, Kind::Float);
    let std = t.std_dim(0, false, false).clamp_min(floor);
    (mean, std)
}

/// The input deviations' floor, pixels: about the detection noise.
const INPUT_STD_FLOOR_PX: f64 = 1.0;
/// The targets' floor, radians.
const TARGET_STD_FLOOR_RAD: f64 = 1e-6;

fn rows(t: &Tensor, idx: &[i64]) -> Tensor {
    t.index_select(0, &Tensor::from_slice(idx))
}

/// Trains the network on `set`, writes the TorchScript model to `out`, and
/// reports held-out scores. `on_epoch` is called after every epoch.
///
/// # Errors
/// [`LearnedError::Training`] for unusable data or configuration,
/// [`LearnedError::Inference`] for libtorch failures, [`LearnedError::Write`].
pub fn train(
    set: &TrainingSet,
    cfg: &TrainConfig,
    out: &Path,
    mut on_epoch: impl FnMut(&EpochInfo),
) -> Result<TrainReport, LearnedError> {
    train_until(set, cfg, out, |e| {
        on_epoch(e);
        std::ops::ControlFlow::Continue(())
    })
}

/// As [`train`], and `on_epoch` may end training after any epoch by
/// returning `Break` (a user's Ctrl-C): then nothing is written.
///
/// # Errors
/// As [`train`], and [`LearnedError::Interrupted`] when stopped.
pub fn train_until(
    set: &TrainingSet,
    cfg: &TrainConfig,
    out: &Path,
    on_epoch: impl FnMut(&EpochInfo) -> std::ops::ControlFlow<()>,
) -> Result<TrainReport, LearnedError> {
    let _span = tracing::info_span!("train", pairs = set.len(), epochs = cfg.epochs).entered();
    set.validate()?;
    check_config(cfg)?;
    let t0 = Instant::now();
    let _rng = crate::torch_rng_guard();
    tch::manual_seed(cfg.seed as i64);
    let n = set.len();
    let (n_in, n_out) = (4 * set.n_keypoints, set.n_joints);
    let x_all = Tensor::from_slice(&set.inputs).view([n as i64, n_in as i64]);
    let y_all = Tensor::from_slice(&set.targets).view([n as i64, n_out as i64]);

    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let split = split(set, cfg, &mut rng)?;
    let n_train = split.train.len();
    let (x_train, y_train) = (rows(&x_all, &split.train), rows(&y_all, &split.train));
    let (x_val, y_val) = (rows(&x_all, &split.val), rows(&y_all, &split.val));
    let (x_test, y_test) = (rows(&x_all, &split.test), rows(&y_all, &split.test));

    let mut vs = nn::VarStore::new(Device::Cpu);
    let net = Net::new(&vs.root(), n_in, n_out, cfg);
    let (out_mean, out_std) = net.set_normalisation(&x_train, &y_train);
    let y_train_n = (&y_train - &out_mean) / &out_std;
    let y_val_n = (&y_val - &out_mean) / &out_std;
    let fit = fit(
        &vs,
        &net,
        cfg,
        (&x_train, &y_train_n),
        (&x_val, &y_val_n),
        &mut rng,
        on_epoch,
    )?;

    let pred = tch::no_grad(|| net.forward_t(&x_test, false));
    let test = test_scores(&pred, &y_test, &out_mean);
    vs.freeze();
    let (torchscript_max_abs_diff, folded_max_abs_diff) = export(&net, &x_test, &pred, out)?;
    Ok(TrainReport {
        epochs_run: fit.history.len(),
        best_epoch: fit.best_epoch,
        best_val_loss: fit.best_val,
        history: fit.history,
        test,
        n_train,
        n_val: split.val.len(),
        n_test: split.test.len(),
        n_dropped: split.dropped,
        split_by: split.by,
        torchscript_max_abs_diff,
        folded_max_abs_diff: Some(folded_max_abs_diff),
        secs: t0.elapsed().as_secs_f64(),
    })
}

/// Refuses a configuration that cannot train.
fn check_config(cfg: &TrainConfig) -> Result<(), LearnedError> {
    if cfg.epochs == 0
        || cfg.batch_size == 0
        || cfg.learning_rate.is_nan()
        || cfg.learning_rate <= 0.0
        || cfg.hidden.is_empty()
    {
        return Err(LearnedError::Training(format!(
            "epochs {}, batch size {}, learning rate {} and hidden {:?} must be positive",
            cfg.epochs, cfg.batch_size, cfg.learning_rate, cfg.hidden
        )));
    }
    if !(0.0..1.0).contains(&cfg.dropout)
        || cfg.split.iter().any(|f| !(0.0..1.0).contains(f))
        || cfg.split[0] + cfg.split[1] >= 1.0
    {
        return Err(LearnedError::Training(format!(
            "dropout {} or split {:?} out of range",
            cfg.dropout, cfg.split
        )));
    }
    Ok(())
}

/// The rows of each part of the data, and how they were split.
struct Rows {
    train: Vec<i64>,
    val: Vec<i64>,
    test: Vec<i64>,
    /// Pairs that straddled two parts' blocks and were left out.
    dropped: usize,
    by: SplitBy,
}

/// Splits `set` into training, validation and test rows: by blocks of
/// frames when it names its frames (so no part shares frames with
/// another), else by pairs at random.
fn split(set: &TrainingSet, cfg: &TrainConfig, rng: &mut ChaCha8Rng) -> Result<Rows, LearnedError> {
    let n = set.len();
    if set.frames.is_empty() {
        let mut order: Vec<i64> = (0..n as i64).collect();
        order.shuffle(rng);
        let n_train = ((n as f64) * cfg.split[0]).round() as usize;
        let n_val = ((n as f64) * cfg.split[1]).round().max(1.0) as usize;
        let (train, rest) = order.split_at(n_train);
        let (val, test) = rest.split_at(n_val.min(rest.len() - 1));
        return Ok(Rows {
            train: train.to_vec(),
            val: val.to_vec(),
            test: test.to_vec(),
            dropped: 0,
            by: SplitBy::Pairs,
        });
    }
    if set.frames.len() != n {
        return Err(LearnedError::Training(format!(
            "{} frame pairs for {n} training pairs",
            set.frames.len()
        )));
    }
    let s = split_by_frames(&set.frames, cfg.split, cfg.split_block_frames, cfg.seed);
    if s.train.len() < 2 || s.val.is_empty() || s.test.is_empty() {
        return Err(LearnedError::Training(format!(
            "splitting by frame blocks of {} left {} training, {} validation and {} test pairs ({} dropped): record more frames or use smaller blocks",
            s.block_frames,
            s.train.len(),
            s.val.len(),
            s.test.len(),
            s.dropped
        )));
    }
    let idx = |v: Vec<usize>| -> Vec<i64> { v.into_iter().map(|i| i as i64).collect() };
    Ok(Rows {
        train: idx(s.train),
        val: idx(s.val),
        test: idx(s.test),
        dropped: s.dropped,
        by: SplitBy::FrameBlocks {
            block_frames: s.block_frames,
        },
    })
}

/// How the epochs went, and the best of them (whose weights the network
/// holds after [`fit`]).
struct Fit {
    history: Vec<EpochLoss>,
    best_epoch: usize,
    best_val: f64,
}

/// Trains `net` with Adam on normalised targets, epoch by epoch, until
/// `cfg.epochs` or `cfg.patience` epochs without a better validation loss;
/// then restores the best epoch's weights.
fn fit(
    vs: &nn::VarStore,
    net: &Net,
    cfg: &TrainConfig,
    (x_train, y_train_n): (&Tensor, &Tensor),
    (x_val, y_val_n): (&Tensor, &Tensor),
    rng: &mut ChaCha8Rng,
    mut on_epoch: impl FnMut(&EpochInfo) -> std::ops::ControlFlow<()>,
) -> Result<Fit, LearnedError> {
    let mut opt = nn::Adam::default().build(vs, cfg.learning_rate)?;
    let mut best_val = f64::INFINITY;
    let mut best_epoch = 0;
    let mut best_weights: Vec<(String, Tensor)> = Vec::new();
    let mut history = Vec::new();
    let mut train_order: Vec<i64> = (0..x_train.size()[0]).collect();
    let eval_loss = |net: &Net, x: &Tensor, y_n: &Tensor| -> f64 {
        tch::no_grad(|| {
            (net.normalised(x, false) - y_n)
                .square()
                .mean(Kind::Float)
                .double_value(&[])
        })
    };
    for epoch in 1..=cfg.epochs {
        train_order.shuffle(rng);
        let mut sum = 0.0;
        let mut batches = 0usize;
        for batch in train_order.chunks(cfg.batch_size) {
            if batch.len() < 2 {
                continue; // BatchNorm needs two rows
            }
            let idx = Tensor::from_slice(batch);
            let xb = x_train.index_select(0, &idx);
            let yb = y_train_n.index_select(0, &idx);
            let loss = (net.normalised(&xb, true) - yb).square().mean(Kind::Float);
            opt.backward_step(&loss);
            sum += loss.double_value(&[]);
            batches += 1;
        }
        let loss = EpochLoss {
            epoch,
            train: sum / batches.max(1) as f64,
            val: eval_loss(net, x_val, y_val_n),
        };
        if !loss.val.is_finite() {
            return Err(LearnedError::Training(format!(
                "validation loss became {} at epoch {epoch}",
                loss.val
            )));
        }
        if loss.val < best_val * (1.0 - 1e-4) {
            best_val = loss.val;
            best_epoch = epoch;
            best_weights = vs
                .variables()
                .into_iter()
                .map(|(k, v)| (k, v.detach().copy()))
                .collect();
        }
        let flow = on_epoch(&EpochInfo {
            epoch,
            epochs: cfg.epochs,
            loss: loss.clone(),
            best_val,
        });
        if flow.is_break() {
            return Err(LearnedError::Interrupted { epoch });
        }
        history.push(loss);
        if epoch - best_epoch >= cfg.patience {
            break;
        }
    }
    let vars = vs.variables();
    tch::no_grad(|| {
        for (name, saved) in &best_weights {
            if let Some(v) = vars.get(name) {
                v.shallow_clone().copy_(saved);
            }
        }
    });
    Ok(Fit {
        history,
        best_epoch,
        best_val,
    })
}

/// Each joint's scores on the test split, in radians: `pred` against
/// `y_test`, and the baseline that predicts the training mean.
fn test_scores(pred: &Tensor, y_test: &Tensor, out_mean: &Tensor) -> Vec<JointScore> {
    let err = pred - y_test;
    (0..y_test.size()[1])
        .map(|j| {
            let e = err.select(1, j);
            let y = y_test.select(1, j);
            let mse = e.square().mean(Kind::Float).double_value(&[]);
            let var = (&y - y.mean(Kind::Float))
                .square()
                .mean(Kind::Float)
                .double_value(&[]);
            let base = (&y - out_mean.double_value(&[j]))
                .square()
                .mean(Kind::Float)
                .double_value(&[]);
            JointScore {
                rmse: mse.sqrt(),
                mae: e.abs().mean(Kind::Float).double_value(&[]),
                r2: if var > 0.0 { 1.0 - mse / var } else { 0.0 },
                baseline_rmse: base.sqrt(),
            }
        })
        .collect()
}

/// Traces `net` (frozen, in eval mode) to TorchScript at `out` and writes
/// its folded weights beside it; reads both back and gives their largest
/// differences from `pred` on `x_test`: `(torchscript, folded)`.
fn export(
    net: &Net,
    x_test: &Tensor,
    pred: &Tensor,
    out: &Path,
) -> Result<(f64, f64), LearnedError> {
    let example = x_test.narrow(0, 0, x_test.size()[0].min(8));
    let module =
        tch::CModule::create_by_tracing("LearnedDistance", "forward", &[example], &mut |xs| {
            vec![net.forward_t(&xs[0], false)]
        })?;
    save_module(&module, out)?;
    let reloaded = tch::CModule::load(out)?;
    let ts = tch::no_grad(|| reloaded.forward_ts(&[x_test]))?;
    let torchscript_max_abs_diff = (&ts - pred).abs().max().double_value(&[]);

    // The folded weights beside it, for the built-in inference.
    let folded = net.folded()?;
    let model_bytes = std::fs::read(out).map_err(|e| LearnedError::Write {
        path: out.to_owned(),
        reason: format!("reading it back: {e}"),
    })?;
    let folded_path = crate::folded::FoldedMlp::path_for(out);
    folded
        .save(&folded_path, kspace_types::fnv1a64(&model_bytes))
        .map_err(|e| LearnedError::Write {
            path: folded_path.clone(),
            reason: e.to_string(),
        })?;
    let test_rows = Vec::<f32>::try_from(x_test.contiguous().view([-1]))
        .map_err(|e| LearnedError::Training(e.to_string()))?;
    let by_folded = folded
        .run(&test_rows, crate::metric::BATCH_ROWS)
        .map_err(LearnedError::Inference)?;
    let pred_rows = Vec::<f32>::try_from(pred.to_kind(Kind::Float).contiguous().view([-1]))
        .map_err(|e| LearnedError::Training(e.to_string()))?;
    let folded_max_abs_diff = by_folded
        .iter()
        .zip(&pred_rows)
        .map(|(a, b)| f64::from((a - b).abs()))
        .fold(0.0, f64::max);
    Ok((torchscript_max_abs_diff, folded_max_abs_diff))
}

/// Saves a TorchScript module to `out` through
/// [`kspace_types::container::write_atomic_with`] (parent folders made, a
/// unique temporary, a rename, only over a regular file).
///
/// The archive is written as `model.pt` in a folder of its own and moved
/// onto the temporary: libtorch names the archive's top folder after the
/// file it writes, so writing the temporary itself put its random name in
/// the bytes, and the same weights gave another checksum each time.
///
/// # Errors
/// [`LearnedError::Write`] naming `out`.
pub fn save_module(module: &tch::CModule, out: &Path) -> Result<(), LearnedError> {
    kspace_types::container::write_atomic_with(out, |tmp| {
        let dir = tmp.parent().unwrap_or_else(|| Path::new("."));
        let folder = tempfile::Builder::new()
            .prefix(".kspace-model.")
            .tempdir_in(dir)?;
        let fixed = folder.path().join(ARCHIVE_NAME);
        module
            .save(&fixed)
            .map_err(|e| std::io::Error::other(e.to_string()))?;
        std::fs::rename(&fixed, tmp)
    })
    .map_err(|e| LearnedError::Write {
        path: out.to_owned(),
        reason: e.to_string(),
    })
}

/// The file name a TorchScript archive is written under (its top folder
/// inside is `model`, whatever the model file is called).
const ARCHIVE_NAME: &str = "model.pt";

#[cfg(test)]
mod split_tests {
    use super::*;

    /// Consecutive and chained pairs with their mirrors, over 10,000
    /// frames: no frame of a held-out pair is in any training pair, and
    /// every pair's mirror shares its split.
    #[test]
    fn the_held_out_split_shares_no_frame_or_mirror_with_training() {
        let mut frames: Vec<[usize; 2]> = Vec::new();
        for i in 0..9_999 {
            frames.push([i, i + 1]);
            frames.push([i, (i * 7 + 13) % 10_000]);
        }
        let mirrors: Vec<[usize; 2]> = frames.iter().map(|[a, b]| [*b, *a]).collect();
        frames.extend(mirrors);
        let s = split_by_frames(&frames, [0.8, 0.1], 500, 42);
        assert_eq!(
            s.train.len() + s.val.len() + s.test.len() + s.dropped,
            frames.len()
        );
        let in_train: std::collections::HashSet<usize> =
            s.train.iter().flat_map(|&i| frames[i]).collect();
        for &i in s.test.iter().chain(&s.val) {
            for f in frames[i] {
                assert!(!in_train.contains(&f), "held-out frame {f} is in training");
            }
        }
        let split_of = |i: usize| {
            [&s.train, &s.val, &s.test]
                .iter()
                .position(|v| v.contains(&i))
        };
        let n = frames.len() / 2;
        for i in (0..n).step_by(97) {
            assert_eq!(split_of(i), split_of(i + n), "pair {i} and its mirror");
        }
        // Consecutive pairs nearly all survive; the blocks are dealt about
        // 80/10/10.
        assert!(
            s.test.len() > frames.len() / 40,
            "{} test pairs",
            s.test.len()
        );
        assert!(
            s.train.len() > frames.len() / 2,
            "{} training pairs",
            s.train.len()
        );
        // Deterministic for a seed, different for another.
        assert_eq!(split_by_frames(&frames, [0.8, 0.1], 500, 42), s);
        assert_ne!(split_by_frames(&frames, [0.8, 0.1], 500, 43).test, s.test);
    }
}
