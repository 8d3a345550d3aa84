//! The crate's error type: every failure names the file and, where there is one, the line or record.
use std::path::PathBuf;

/// Result with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// Errors of curb-lidar.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The file could not be read or written.
    #[error(transparent)]
    Io(#[from] curb_fs::IoError),
    /// A binary file's size does not fit its format: it ends inside a record.
    #[error(
        "{path}: read as {format}: truncated record {record}: {bytes} bytes of data, not a multiple of the {record_size}-byte record"
    )]
    Truncated {
        /// File.
        path: PathBuf,
        /// The format the file was read as.
        format: &'static str,
        /// Index of the incomplete record (0-based).
        record: usize,
        /// File size in bytes.
        bytes: usize,
        /// Bytes per record.
        record_size: usize,
    },
    /// A text line has the wrong number of fields.
    #[error("{path}:{line}: wrong field count: expected {expected}, found {found}")]
    FieldCount {
        /// File.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Expected number of fields.
        expected: usize,
        /// Fields found.
        found: usize,
    },
    /// A field is not a number.
    #[error("{path}:{line}: field `{field}`: cannot parse {value:?} as a number")]
    Parse {
        /// File.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Field name.
        field: String,
        /// The text found.
        value: String,
    },
    /// A malformed or unsupported header or layout.
    #[error("{path}:{line}: {reason}")]
    Format {
        /// File.
        path: PathBuf,
        /// 1-based line number (0 when not tied to a line).
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A JSON file could not be read or written.
    #[error("{path}: {source}")]
    Json {
        /// File.
        path: PathBuf,
        /// Cause.
        source: serde_json::Error,
    },
    /// A parameter is out of range or a parameter file does not parse; it names the dotted
    /// key, and the file and line when read from one.
    #[error(transparent)]
    Config(#[from] curb_config::ConfigError),
    /// A plot could not be drawn or saved.
    #[error("{path}: cannot draw plot: {message}")]
    Plot {
        /// Output file.
        path: PathBuf,
        /// Cause.
        message: String,
    },
}

impl Error {
    /// A format error at `line` of `path`.
    pub fn format(path: impl Into<PathBuf>, line: usize, reason: impl Into<String>) -> Self {
        Error::Format {
            path: path.into(),
            line,
            reason: reason.into(),
        }
    }

    /// True for errors caused by the input (a bad file or parameter), i.e. exit code 2.
    pub fn is_bad_input(&self) -> bool {
        !matches!(self, Error::Plot { .. })
    }
}
