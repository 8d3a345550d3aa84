//! The one error type of curb-sim: configuration problems name the key, I/O problems the file.
use std::path::PathBuf;

/// Result alias for curb-sim.
pub type Result<T> = std::result::Result<T, Error>;

/// Everything that can go wrong configuring the simulator or writing a dataset.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration value out of range; `key` is the dotted TOML key (e.g. `camera.width`).
    #[error("{origin}: key `{key}`: {message}")]
    Config {
        /// Where the configuration came from (a file path or `built-in default`).
        origin: String,
        /// Dotted key of the offending value.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// A configuration file that does not parse (unknown key, wrong type, bad TOML).
    #[error("{path}: {message}")]
    ConfigParse {
        /// The configuration file.
        path: PathBuf,
        /// The parser's message (names the key and the line).
        message: String,
    },
    /// The output directory exists and is not empty.
    #[error("{path}: output directory is not empty (pass --exist-ok to write into it)")]
    OutDirNotEmpty {
        /// The directory.
        path: PathBuf,
    },
    /// The output path exists and is not a directory.
    #[error("{path}: output path exists and is not a directory")]
    OutNotDir {
        /// The path.
        path: PathBuf,
    },
    /// An I/O failure on a named file.
    #[error(transparent)]
    Io(#[from] curb_fs::IoError),
    /// PNG encoding failed.
    #[error("{path}: cannot encode image: {message}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// The encoder's message.
        message: String,
    },
    /// Writing the dataset through curb-data failed.
    #[error(transparent)]
    Data(#[from] curb_data::Error),
}

impl Error {
    /// Shorthand for [`Error::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io(curb_fs::IoError::new(path, source))
    }
}
