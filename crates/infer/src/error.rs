//! The one error type of curb-infer: every variant names the model file, so a user knows which
//! model (and which metadata key or input) is at fault.
use std::path::PathBuf;

/// Result alias for curb-infer.
pub type Result<T> = std::result::Result<T, Error>;

/// Everything that can go wrong loading or running an exported model.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The file could not be read.
    #[error(transparent)]
    Io(#[from] curb_fs::IoError),
    /// The file is not an ONNX model tract can load and optimize.
    #[error("{path}: cannot load ONNX model: {message}")]
    Onnx {
        /// The model file.
        path: PathBuf,
        /// tract's message, with its context chain.
        message: String,
    },
    /// The graph's inputs or outputs do not match the contract (names, ranks, shapes).
    #[error("{path}: {message}")]
    Contract {
        /// The model file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A frame given to the model lacks an input the model needs (or has the wrong length).
    #[error("{0}")]
    Input(String),
    /// tract failed while running the plan.
    #[error("{path}: inference failed: {message}")]
    Run {
        /// The model file.
        path: PathBuf,
        /// tract's message.
        message: String,
    },
    /// A curb-data error: bad contract metadata, a bad image, a frame lacking an input.
    #[error(transparent)]
    Data(#[from] curb_data::Error),
}

impl Error {}
