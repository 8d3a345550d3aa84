//! Device runtime: load an exported .onnx with its contract, preprocess with curb-data, run with
//! tract. Nothing here depends on burn, so a `--no-default-features` build of curbfuse carries
//! tract alone.
//!
//! ```no_run
//! use curb_infer::{InferOptions, OnnxModel};
//! let mut model = OnnxModel::load("best.onnx".as_ref(), InferOptions::default())?;
//! let frame = curb_data::preprocess::load_gray_frame("frame.png".as_ref())?;
//! let leddar = [Some(1.6f32); 16];
//! let logits = model.run_frame(Some(&frame), Some(&leddar))?;
//! # let _ = logits;
//! Ok::<(), curb_infer::Error>(())
//! ```

pub mod error;
pub mod meta;
pub mod runtime;

pub use error::{Error, Result};
pub use meta::{Branches, MODEL_IO_VERSION, ModelMeta};
pub use runtime::{Batch, InferOptions, NodeTime, OnnxModel};
