//! Image-state datasets: collection from a robot by the paper's eq. 1,
//! filtering and subsampling, training pairs for the learned distance, and
//! the on-disk formats.
//!
//! * [`collect`]: sweeps the moving joints with
//!   `v_j = min(M_j / (res_j * dt), v_max)` and records every frame.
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

pub use collect::{CollectConfig, collect};
pub use dataset::{DATASET_FILE_NAME, Dataset, DatasetMeta, DatasetSource, Frame};
pub use error::DatasetError;
pub use pairs::{PairConfig, TrainingPair, flatten_pairs, training_pairs};
pub use summary::{DatasetSummary, KeypointCoverage};
