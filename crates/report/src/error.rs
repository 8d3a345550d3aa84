//! The error type of curb-report.
use std::path::PathBuf;

/// Result alias for curb-report.
pub type Result<T> = std::result::Result<T, Error>;

/// Report writing and plotting failures.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Plotting failed.
    #[error("plot {path}: {message}")]
    Plot {
        /// The PNG being drawn.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// A bad argument (e.g. k > n in a k-of-n policy).
    #[error("{0}")]
    Invalid(String),
}
