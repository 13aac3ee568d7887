//! The error type of `sampler-dataset`.

use std::path::PathBuf;

/// What can go wrong while collecting, validating, reading or writing a dataset.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    /// Reading or writing a file failed.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        cause: std::io::Error,
    },
    /// The file's header is wrong: truncated, another format, another
    /// version, or corrupt.
    #[error("{path}: {cause}")]
    Container {
        /// The file.
        path: PathBuf,
        /// What is wrong with the header.
        cause: kspace_types::container::ContainerError,
    },
    /// The payload does not decode.
    #[error("{path}: cannot decode dataset: {reason}")]
    Decode {
        /// The file.
        path: PathBuf,
        /// The decoder's message.
        reason: String,
    },
    /// The JSON does not parse or has the wrong shape.
    #[error("{path}: {reason}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        reason: String,
    },
    /// The content parsed but is inconsistent.
    #[error("{context}: {reason}")]
    Invalid {
        /// Where: a file, or "dataset".
        context: String,
        /// What is inconsistent, naming the frame or field.
        reason: String,
    },
    /// A collection configuration value is out of range.
    #[error("invalid collection configuration: {0}")]
    Config(String),
    /// The simulator refused a command or configuration.
    #[error("robot: {0}")]
    Robot(String),
}

impl DatasetError {
    pub(crate) fn invalid(context: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::Invalid {
            context: context.into(),
            reason: reason.into(),
        }
    }
}
