//! The one error type of curb-sim: configuration problems name the file, line and key, I/O
//! problems the file.
use std::path::PathBuf;

/// Result alias for curb-sim.
pub type Result<T> = std::result::Result<T, Error>;

/// Everything that can go wrong configuring the simulator or writing a dataset.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration that does not parse (unknown key, wrong type, bad TOML) or holds a value
    /// out of range; it names the file (once read from one), the line and the dotted key.
    #[error(transparent)]
    Config(#[from] curb_config::ConfigError),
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

impl Error {}
