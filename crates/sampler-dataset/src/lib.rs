//! Image-state datasets: collection from any robot and camera behind the
//! `kspace-types` traits by the paper's eq. 1,
//! filtering and subsampling, training pairs for the learned distance, and
//! the on-disk formats.
//!
//! * [`collect`], [`collect_with_readout`]: sweep the moving joints with
//!   `v_j = min(M_j / (res_j * dt), v_max)` and record every frame; the
//!   turnarounds come from dead reckoning of the commands or from the
//!   robot's joint read-out.
//! * [`Dataset`]: frames, roadmap nodes and metadata; validated on every load.
//! * [`training_pairs`]: consecutive and chained pairs with their joint
//!   displacement (velocity × frame period, summed along a chain).
//! * Formats: a versioned, checksummed bincode file ([`Dataset::save`],
//!   [`Dataset::load`]), a JSON export/import ([`json`]) and an import of
//!   KPDataGenerator's per-image keypoint JSON ([`kpdg`]).

mod collect;
mod dataset;
mod error;
pub mod json;
pub mod kpdg;
mod pairs;
mod summary;

pub use collect::{
    CollectConfig, DropCounts, RigRecord, Turnarounds, collect, collect_with_readout,
};
pub use dataset::{DATASET_FILE_NAME, Dataset, DatasetMeta, DatasetSource, Frame};
pub use error::DatasetError;
pub use pairs::{Labels, PairConfig, TrainingPair, flatten_pairs, training_pairs};
pub use summary::{DatasetSummary, KeypointCoverage, LabelNoise};

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
