//! The one error type of curb-gp: bad hyper-parameters, bad data and numerical failures.

/// Result alias for curb-gp.
pub type Result<T> = std::result::Result<T, Error>;

/// Everything that can go wrong validating parameters, fitting or predicting.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A parameter is zero, negative, non-finite or outside its documented range.
    #[error("invalid hyper-parameter `{name}` = {value}: {reason}")]
    InvalidHyperParameter {
        /// Parameter name as documented in the rustdoc table.
        name: &'static str,
        /// The rejected value.
        value: f64,
        /// The allowed range or the rule it breaks.
        reason: &'static str,
    },
    /// Fewer points than the model needs.
    #[error("too few points: {got} (need at least {need})")]
    TooFewPoints {
        /// Points supplied (after removing no-echo channels, where that applies).
        got: usize,
        /// The minimum.
        need: usize,
    },
    /// `x` and `y` (or another pair of inputs) differ in length.
    #[error("length mismatch: {what} ({left} vs {right})")]
    LengthMismatch {
        /// Which inputs.
        what: &'static str,
        /// First length.
        left: usize,
        /// Second length.
        right: usize,
    },
    /// Two training inputs share the same x (the noise-free kernel would be singular).
    #[error("duplicate x = {x} at indices {first} and {second}")]
    DuplicateX {
        /// The repeated input value.
        x: f64,
        /// Index of the first occurrence.
        first: usize,
        /// Index of the second occurrence.
        second: usize,
    },
    /// A NaN or infinite input value.
    #[error("non-finite {what} at index {index}")]
    NonFinite {
        /// Which input (x, y, distance, …).
        what: &'static str,
        /// Position of the bad value.
        index: usize,
    },
    /// The kernel matrix stayed non-positive-definite after adding the maximum jitter.
    #[error("kernel matrix is not positive definite (pivot {pivot}) even with jitter {jitter:e}")]
    NotPositiveDefinite {
        /// First failing pivot of the last attempt.
        pivot: usize,
        /// The largest jitter tried (added to the diagonal).
        jitter: f64,
    },
    /// Hyper-parameter optimisation failed on every start.
    #[error("hyper-parameter optimisation did not converge: {reason}")]
    NotConverged {
        /// What the optimiser reported.
        reason: String,
    },
}
