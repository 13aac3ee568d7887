//! `planner-app model ...`: train the learned distance, inspect a model.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};

use metric_learned::{Inference, LearnedMetric, ModelCard, TrainConfig, TrainingSet};
use sampler_dataset::{Dataset, PairConfig};

use crate::common::bar;

#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// Train the learned distance on a dataset's pairs; writes MODEL.pt
    /// (TorchScript) and MODEL.card.json.
    Train(TrainArgs),
    /// Load a model, check it against a keypoint count, print its card.
    Info {
        /// The TorchScript model.
        model: PathBuf,
        /// Keypoints per state it should take (2 to 4096; default: its
        /// card's count, or the Panda's 9 without a card).
        #[arg(long, value_parser = crate::common::parse_keypoints)]
        keypoints: Option<usize>,
    },
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Dataset folder (or file).
    #[arg(long)]
    pub dataset: PathBuf,
    /// The TorchScript file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Most epochs (early stopping on the validation loss ends sooner).
    #[arg(long, default_value_t = 400, value_parser = crate::common::count(crate::common::bounds::EPOCHS))]
    pub epochs: usize,
    /// Mini-batch size (the paper: 32).
    #[arg(long, default_value_t = 32, value_parser = crate::common::count(crate::common::bounds::BATCH))]
    pub batch_size: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 0.005)]
    pub lr: f64,
    /// Epochs without a better validation loss before stopping.
    #[arg(long, default_value_t = 30, value_parser = crate::common::count(crate::common::bounds::PATIENCE))]
    pub patience: usize,
    /// Seed of the split, shuffles and initial weights.
    #[arg(long, default_value_t = 42)]
    pub seed: u64,
    /// Use at most this many pairs (evenly spread); 0 = all.
    #[arg(long, default_value_t = 0, value_parser = crate::common::count(crate::common::bounds::PAIRS))]
    pub max_pairs: usize,
    /// Chained pairs per frame.
    #[arg(long, default_value_t = 3, value_parser = crate::common::count(crate::common::bounds::CHAINS))]
    pub chains_per_frame: usize,
    /// Longest chain, frame periods (lengths are drawn log-uniformly).
    #[arg(long, default_value_t = 20_000, value_parser = crate::common::count(crate::common::bounds::CHAIN_STEPS))]
    pub max_chain_steps: usize,
    /// libtorch threads. The default, 2 whatever the machine's cores, keeps
    /// the model the same on any machine: libtorch splits its sums by
    /// thread, so another count trains another model (more threads train
    /// faster).
    #[arg(long, default_value_t = TRAIN_THREADS, value_parser = crate::common::threads)]
    pub threads: usize,
    /// Training labels: `commanded` (the commanded velocities, as the
    /// authors train; all an arm without encoders has) or `executed` (the
    /// joint angles read during collection: no label noise from the arm's
    /// lag, rate limits or drift).
    #[arg(long, default_value = "commanded")]
    pub labels: sampler_dataset::Labels,
}

/// Training's default libtorch threads ([`TrainArgs::threads`]).
pub const TRAIN_THREADS: usize = 2;

impl TrainArgs {
    /// The demo's training of `dataset` into `out` with `seed` (60,000
    /// pairs, at most 60 epochs of batches of 128, patience 10): about a
    /// minute on 2 cores.
    pub fn demo(dataset: PathBuf, out: PathBuf, seed: u64) -> Self {
        Self {
            dataset,
            out,
            epochs: 60,
            batch_size: 128,
            lr: 0.005,
            patience: 10,
            seed,
            max_pairs: 60_000,
            chains_per_frame: 3,
            max_chain_steps: 20_000,
            threads: TRAIN_THREADS,
            labels: sampler_dataset::Labels::Commanded,
        }
    }

    /// Whether `card` is of a model this training would make from a
    /// dataset of checksum `dataset_checksum` (`{:016x}`).
    pub fn made(&self, card: &ModelCard, dataset_checksum: &str) -> bool {
        card.dataset_checksum == dataset_checksum
            && card.report.split_by.by_frames()
            && card.labels == self.labels
            && card.config.seed == self.seed
            && card.config.epochs == self.epochs
            && card.config.batch_size == self.batch_size
            && card.config.patience == self.patience
            && card.threads == self.threads
            && card.cpu_kernels == metric_learned::cpu_kernels()
    }
}

pub fn run(cmd: ModelCommand) -> Result<()> {
    match cmd {
        ModelCommand::Train(a) => train(&a).map(|_| ()),
        ModelCommand::Info { model, keypoints } => {
            let card = ModelCard::path_for(&model);
            let keypoints = match keypoints {
                Some(n) => n,
                None if card.exists() => ModelCard::read(&card)?.n_keypoints,
                None => 9,
            };
            let m = LearnedMetric::load(&model, keypoints)?;
            outln!(
                "{}: takes [B, {}] (two states of {keypoints} keypoints), returns [B, {}] joint displacements; checksum {:016x}",
                model.display(),
                4 * keypoints,
                m.n_joints(),
                m.checksum()
            );
            let folded = LearnedMetric::folded_path(&model);
            if m.inference() == Inference::Folded {
                outln!("runs its folded weights {}", folded.display());
            } else {
                outln!(
                    "runs as TorchScript (no usable folded weights at {})",
                    folded.display()
                );
            }
            if let Some(c) = m.card() {
                outln!(
                    "matches its card {} (checksum, keypoints, joints)",
                    ModelCard::path_for(&model).display()
                );
                outln!(
                    "dataset {}  epochs {} (best {})  seed {}",
                    c.dataset_checksum,
                    c.report.epochs_run,
                    c.report.best_epoch,
                    c.config.seed
                );
                if c.threads > 0 {
                    outln!(
                        "trained with {} libtorch threads, CPU kernels {}",
                        c.threads,
                        c.cpu_kernels
                    );
                }
                for (j, s) in c.report.test.iter().enumerate() {
                    outln!(
                        "  joint {j}: RMSE {:.4} rad  MAE {:.4} rad  R^2 {:.4}",
                        s.rmse,
                        s.mae,
                        s.r2
                    );
                }
            } else {
                outln!(
                    "no card beside it ({}): not verified; a damaged file would load too",
                    ModelCard::path_for(&model).display()
                );
            }
            Ok(())
        }
    }
}

/// The card of the model at `a.out` when it is one that `a` would train
/// from a dataset of checksum `dataset_checksum` (its card says so, and the
/// model loads with its folded weights for states of `n_keypoints`):
/// training again would only make the same file.
pub fn trained(a: &TrainArgs, dataset_checksum: &str, n_keypoints: usize) -> Option<ModelCard> {
    if !a.out.exists() {
        return None;
    }
    let card = ModelCard::read(&ModelCard::path_for(&a.out)).ok()?;
    // A model without usable folded weights (from before them) runs
    // slower and cannot screen.
    let usable = a.made(&card, dataset_checksum)
        && LearnedMetric::load(&a.out, n_keypoints)
            .is_ok_and(|m| m.inference() == Inference::Folded);
    usable.then_some(card)
}

/// Trains and writes the model and its card; returns the card.
pub fn train(a: &TrainArgs) -> Result<ModelCard> {
    crate::common::refuse_overwriting_inputs(
        &[Some(&a.dataset)],
        &[Some(&a.out), Some(&ModelCard::path_for(&a.out))],
    )?;
    let ds = Dataset::load(&a.dataset)?;
    let pair_cfg = PairConfig {
        chains_per_frame: a.chains_per_frame,
        max_chain_steps: a.max_chain_steps,
        seed: a.seed,
        labels: a.labels,
        ..PairConfig::default()
    };
    let set = TrainingSet::from_dataset(&ds, &pair_cfg, a.max_pairs)
        .with_context(|| a.dataset.display().to_string())?;
    let cfg = TrainConfig {
        epochs: a.epochs,
        batch_size: a.batch_size,
        learning_rate: a.lr,
        patience: a.patience,
        seed: a.seed,
        ..TrainConfig::default()
    };
    metric_learned::set_threads(a.threads);
    eprintln!(
        "training on {} pairs ({} keypoints, {} joints)",
        set.len(),
        set.n_keypoints,
        set.n_joints
    );
    let pb = bar(cfg.epochs as u64, "epochs");
    let report = metric_learned::train(&set, &cfg, &a.out, |e| {
        pb.set_position(e.epoch as u64);
        pb.set_message(format!("val {:.4}", e.loss.val));
    })?;
    pb.finish_and_clear();
    let metric = LearnedMetric::load_without_card(&a.out, set.n_keypoints)?;
    let mut card = ModelCard::describe(&a.out, &metric, ds.checksum(), cfg, report);
    card.labels = a.labels;
    let card_path = ModelCard::path_for(&a.out);
    card.write(&card_path)?;
    let r = &card.report;
    outln!(
        "trained {} epochs (best {}) on {} pairs in {:.1} s; TorchScript matches within {:.1e}",
        r.epochs_run,
        r.best_epoch,
        r.n_train,
        r.secs,
        r.torchscript_max_abs_diff
    );
    outln!(
        "held out by {}: {} validation and {} test pairs whose frames training never saw ({} pairs across splits left out)",
        r.split_by,
        r.n_val,
        r.n_test,
        r.n_dropped
    );
    for (j, s) in r.test.iter().enumerate() {
        outln!(
            "  joint {j}: RMSE {:.4} rad  MAE {:.4} rad  R^2 {:.4}  (constant baseline RMSE {:.4})",
            s.rmse,
            s.mae,
            s.r2,
            s.baseline_rmse
        );
    }
    if let Some(d) = r.folded_max_abs_diff {
        outln!(
            "folded weights (BatchNorm and scaling in the linear layers, run instead of the TorchScript) match within {d:.1e}"
        );
    }
    outln!(
        "wrote {}, {} and {}",
        a.out.display(),
        LearnedMetric::folded_path(&a.out).display(),
        card_path.display()
    );
    Ok(card)
}
