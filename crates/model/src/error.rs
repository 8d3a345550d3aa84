//! The crate's error type: config, data, checkpoint and I/O errors, each naming what it is about.
use std::path::PathBuf;

/// Errors of curb-model.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A training/model config value is wrong (unknown key, wrong type, out of range); it names
    /// the dotted key, and the file and line when read from one.
    #[error(transparent)]
    Config(#[from] curb_config::ConfigError),
    /// A dataset problem the user must fix (wrapped curb-data errors keep their own type).
    #[error("data: {0}")]
    Data(String),
    /// An error from curb-data.
    #[error(transparent)]
    CurbData(#[from] curb_data::Error),
    /// An error from curb-report.
    #[error(transparent)]
    Report(#[from] curb_report::Error),
    /// A checkpoint cannot be read, or does not match the model it is loaded into.
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// The checkpoint file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// `--resume` on a run whose config differs from the one given.
    #[error("cannot resume {run}: {message}")]
    Resume {
        /// The run directory.
        run: PathBuf,
        /// What differs.
        message: String,
    },
    /// The loss became NaN or infinite; training stopped, the last good checkpoint is kept.
    #[error(
        "loss became {value} at epoch {epoch}, step {step}; training stopped. The last good checkpoint is kept in {kept} (lower train.lr or set train.grad_clip)"
    )]
    NonFinite {
        /// The bad loss value.
        value: f32,
        /// 1-based epoch.
        epoch: usize,
        /// Global optimizer step.
        step: u64,
        /// The checkpoint left untouched.
        kept: PathBuf,
    },
    /// The requested device is not in this build, not present, or failed on first use.
    #[error("device: {0}")]
    Device(String),
    /// A file-system error.
    #[error(transparent)]
    Io(#[from] curb_fs::IoError),
    /// Anything else that went wrong inside (a bug or an unsupported case).
    #[error("{0}")]
    Internal(String),
}

impl Error {
    /// Whether the error is caused by the user's input (config, data, checkpoint, resume) — the
    /// CLI maps these to exit code 2.
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            Error::Config(_)
                | Error::Data(_)
                | Error::CurbData(_)
                | Error::Checkpoint { .. }
                | Error::Resume { .. }
                | Error::Device(_)
        )
    }
}

/// Result with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
