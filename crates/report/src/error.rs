//! The error type of curb-report.
use std::path::PathBuf;

/// Result alias for curb-report.
pub type Result<T> = std::result::Result<T, Error>;

/// Report writing and plotting failures.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be written.
    #[error(transparent)]
    Io(#[from] curb_fs::IoError),
    /// Plotting failed.
    #[error("plot {path}: {message}")]
    Plot {
        /// The PNG being drawn.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// A bad argument (e.g. k > n in a k-of-n policy, a dataset without the model's inputs).
    #[error("{0}")]
    Invalid(String),
    /// The dataset could not be read, paired or preprocessed.
    #[error(transparent)]
    Data(#[from] curb_data::Error),
    /// The model's runtime failed on a batch.
    #[error("{runtime} failed")]
    Model {
        /// The runtime (`burn`, `tract`).
        runtime: &'static str,
        /// The runtime's error.
        #[source]
        cause: crate::eval::SourceError,
    },
    /// The caller's per-batch observer stopped the evaluation with this error.
    #[error(transparent)]
    Observer(crate::eval::SourceError),
}

impl Error {
    /// Whether the user's input caused the error (a bad argument or bad data), as opposed to a
    /// failure of the machine or the runtime.
    pub fn is_bad_input(&self) -> bool {
        matches!(self, Error::Invalid(_) | Error::Data(_))
    }
}
