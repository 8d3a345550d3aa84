//! Walker-dataset v1: spec types, readers, validation, pairing, split, preprocessing (the ONE
//! implementation shared by training, inference and evaluation), augmentation and a frame cache.
//!
//! Data flow: [`Dataset::open`] reads and validates a dataset directory, [`pair`] turns the
//! camera and Leddar streams into [`Sample`]s, [`split`] assigns train/val, [`preprocess`] turns
//! an image into the 225×225 gray `u8` frame the cache stores and then into the normalized `f32`
//! tensor layout the model sees. [`contract`] is the model I/O contract every runtime shares.

pub mod augment;
pub mod bench;
pub mod cache;
pub mod contract;
pub mod error;
pub mod ljr;
pub mod loader;
pub mod pairing;
pub mod preprocess;
pub mod read;
pub mod selection;
pub mod spec;
pub mod split;
pub mod write;

pub use augment::AugmentConfig;
pub use cache::FrameCache;
pub use contract::{Branches, MODEL_IO_VERSION, ModelMeta, RunSplit};
pub use error::{Error, Result};
pub use loader::{Batch, Inputs, Loader};
pub use pairing::{
    PairOptions, Pairing, PairingMode, PairingStats, Sample, default_mode, pair, pair_with,
    repair_by_label,
};
pub use preprocess::{
    GrayFrame, GroundProfile, IMAGE_SIZE, ImagePreprocess, LeddarPreprocess, N_CHANNELS, Preprocess,
};
pub use read::{Dataset, DatasetSummary, StreamSummary};
pub use selection::{Selection, select};
pub use spec::{
    CameraRecord, DatasetToml, Label, LeddarDistances, LeddarGeometry, LeddarRecord, LjrSource,
    SPEC_VERSION, SessionLeddar, Split, Tags,
};
pub use split::{ClassBalance, SplitReport, assign_splits, split_report};
pub use write::{CameraCsvWriter, LeddarCsvWriter, write_dataset_toml};
