//! The one error type of curb-igpr: a GP/iGPR error (bad hyper-parameters, bad data, numerical
//! failures), a baseline classifier that cannot be trained, or a plot that cannot be written.

/// Result alias for curb-igpr.
pub type Result<T> = std::result::Result<T, Error>;

/// Everything that can go wrong extracting Leddar features, training the baseline or plotting.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A parameter, input or fit error of the GP/iGPR core (its message unchanged).
    #[error(transparent)]
    Gp(#[from] curb_gp::Error),
    /// The classifier's training data cannot fit a model (one class only, no usable feature).
    #[error("cannot train the baseline: {reason}")]
    Baseline {
        /// What is missing.
        reason: String,
    },
    /// A plot could not be drawn or written.
    #[error("{}: {message}", path.display())]
    Plot {
        /// The PNG being written.
        path: std::path::PathBuf,
        /// What failed.
        message: String,
    },
}

impl Error {
    /// A rejected parameter value (see the rustdoc tables for the ranges).
    pub fn invalid(name: &'static str, value: f64, reason: &'static str) -> Self {
        Error::Gp(curb_gp::Error::InvalidHyperParameter {
            name,
            value,
            reason,
        })
    }
}
