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
    cpu_kernels, save_module, train, train_until,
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

/// Holds libtorch's random generator for one seeded piece of work.
///
/// libtorch has one generator for the whole process: weight initialisation
/// and dropout draw from it after `tch::manual_seed`. Two trainings on two
/// threads of one process (tests run so, and a host that trains in the
/// background could) take turns drawing from it, and each then gets weights
/// that depend on the other's timing. [`train()`] and the keypoint
/// detector's training hold this guard from their seed to their last draw,
/// so one seed gives one model whatever else the process does.
pub fn torch_rng_guard() -> std::sync::MutexGuard<'static, ()> {
    static TORCH_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());
    // A training that panicked leaves nothing to repair: the next one seeds
    // the generator again.
    TORCH_RNG
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The CPU kernels [`pin_cpu_kernels`] pins, as the variables libtorch
/// (`ATEN_CPU_CAPABILITY`) and its MKL (`MKL_CBWR`) read them.
pub const PINNED_KERNELS: [(&str, &str); 2] =
    [("ATEN_CPU_CAPABILITY", "avx2"), ("MKL_CBWR", "AVX2")];

/// Pins libtorch's CPU kernels to the AVX2 ones on an x86-64 machine that
/// has AVX2 and FMA, leaving a variable the user has set as it is; returns
/// the variables it set.
///
/// libtorch and MKL choose their kernels by the processor (AVX2 or
/// AVX-512), and the kernels round differently, so without this the same
/// training on two machines of the same kind but other processors gives
/// two models. With it, and a fixed thread count, training is the same on
/// any such machine; on one with AVX-512 the network runs somewhat slower.
///
/// # Safety of the call
/// Call it first thing in `main`, before any thread starts and before
/// libtorch runs anything (both read the variables once, at their first
/// use).
// Setting a variable is `unsafe` since the environment is shared with
// every thread; at the start of `main` there is no other thread.
#[allow(unsafe_code)]
pub fn pin_cpu_kernels() -> Vec<(&'static str, &'static str)> {
    let mut set = Vec::new();
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        for (name, value) in PINNED_KERNELS {
            if std::env::var_os(name).is_none() {
                // SAFETY: see above; the caller runs before any other thread.
                unsafe { std::env::set_var(name, value) };
                set.push((name, value));
            }
        }
    }
    set
}

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
