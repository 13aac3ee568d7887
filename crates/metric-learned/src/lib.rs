//! The learned distance of the paper: a network predicts the joint
//! displacement between two image states, and the distance is its norm.
//!
//! * [`train()`]: the authors' network (concat of both states -> 512 -> 256 ->
//!   128 -> joint displacement, BatchNorm, ReLU, dropout), trained with
//!   MSE and Adam in Rust through `tch`, with the input and output
//!   normalisation inside the model; exported as TorchScript traced in eval
//!   mode, plus a [`ModelCard`].
//! * [`LearnedMetric`]: loads any TorchScript model with the expected
//!   signature (`[B, 4N]` raw pixels in, `[B, J]` radians out), checks its
//!   width, and evaluates distances in batches. Not symmetric: roadmaps
//!   built with it are directed.
//! * [`LearnedExactKnn`] (all pairs, batched) and [`LearnedFastKnn`]
//!   (candidates from an embedding and an image-space search, re-ranked by
//!   the network): the k-nearest searches for roadmap building.
//! * [`probe`]: libtorch work with a deadline (a model that never answers
//!   is an error, and [`exit`] ends the process safely after one); the
//!   keypoint detectors of `kspace-vision` load through it too.
//!
//! libtorch comes from `cargo xtask setup` (the PyPI wheel, CPU).

mod error;
mod folded;
mod knn;
mod metric;
pub mod train;

pub use error::LearnedError;
pub use knn::{LearnedExactKnn, LearnedFastKnn, LearnedScreenedKnn};
pub use metric::{
    CardPolicy, Inference, LearnedMetric, LoadOptions, MAX_MODEL_KEYPOINTS, PROBE_TIMEOUT, exit,
    stuck_probes,
};
pub use train::{
    EpochInfo, MODEL_CARD_FORMAT, ModelCard, SplitBy, TrainConfig, TrainReport, TrainingSet,
    save_module, train,
};

/// Work in libtorch with a deadline.
pub mod probe {
    pub use crate::metric::{ProbeWait, on_probe_thread};
}

/// Sets libtorch's intra-op thread count (1 in tests: on a small shared
/// machine more threads make timing outliers, not speed).
pub fn set_threads(n: usize) {
    tch::set_num_threads(i32::try_from(n.max(1)).unwrap_or(1));
}

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
