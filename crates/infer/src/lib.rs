//! Device runtime: load an exported .onnx with its contract, preprocess with curb-data, run with
//! tract. Nothing here depends on burn, so a `--no-default-features` build of curbfuse carries
//! tract alone.
//!
//! ```no_run
//! use curb_infer::{InferOptions, OnnxModel};
//! let mut model = OnnxModel::load("best.onnx".as_ref(), InferOptions::default())?;
//! let frame = curb_data::preprocess::load_gray_frame("frame.png".as_ref())?;
//! let leddar = [Some(1.6f32); 16];
//! // The mounting of this device's Leddar (here the walker's reference one).
//! let mounting = curb_data::LeddarGeometry::default();
//! let logits = model.run_frame(Some(&frame), Some(&leddar), &mounting)?;
//! # let _ = logits;
//! Ok::<(), curb_infer::Error>(())
//! ```

pub mod broadcast;
pub mod conv;
pub mod error;
pub mod runtime;

/// The model I/O contract lives in curb-data (shared with training and export); re-exported here
/// for device code that only needs this crate.
pub use curb_data::contract::{self as meta, Branches, MODEL_IO_VERSION, ModelMeta};
pub use curb_data::loader::Batch;
pub use error::{Error, Result};
pub use runtime::{FRAMES_BATCH, InferOptions, NodeTime, OnnxModel};
