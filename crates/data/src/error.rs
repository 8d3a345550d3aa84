//! The one error type of curb-data: every variant names the file and, where there is one, the
//! line and the field, so a user can fix the input.
use std::path::PathBuf;

/// Result alias for curb-data.
pub type Result<T> = std::result::Result<T, Error>;

/// Everything that can go wrong reading, validating or preprocessing walker data.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An I/O failure on a named file.
    #[error(transparent)]
    Io(#[from] curb_fs::IoError),
    /// Bad content at a place in a file. `line` is 1-based (the header is line 1 in CSVs).
    #[error("{path}:{line}: field `{field}`: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// 1-based line number, 0 when the problem is not tied to a line.
        line: usize,
        /// The column, key or field name.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// Bad content in one message of a recording that is not line-based (a ROS 2 bag): the
    /// topic and the 0-based index of the message on it.
    #[error("{path}: topic `{topic}` message {index}: field `{field}`: {message}")]
    Message {
        /// The recording.
        path: PathBuf,
        /// The topic of the message.
        topic: String,
        /// 0-based index of the message on its topic.
        index: usize,
        /// The message field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A dataset-level problem (no frames, one class only, …).
    #[error("{path}: {message}")]
    Dataset {
        /// The dataset root or the file concerned.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A model's contract metadata (`metadata_props` or `model.json`) is missing a key or does
    /// not match the model I/O contract.
    #[error("{path}: metadata `{key}`: {message}")]
    Metadata {
        /// The model file (or sidecar).
        path: PathBuf,
        /// The metadata key.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// A frame given to a model lacks an input the model needs, or has the wrong size.
    #[error("{0}")]
    Frame(String),
    /// An image that cannot be decoded or has a zero dimension.
    #[error("{path}: bad image: {message}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(
        path: impl Into<PathBuf>,
        line: usize,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Error::Invalid {
            path: path.into(),
            line,
            field: field.into(),
            message: message.into(),
        }
    }
}
