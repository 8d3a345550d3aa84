//! FusionNet (CNN + ANN) in burn: model, training loop, checkpoints, ONNX export.
//!
//! - [`model`]: [`FusionNetConfig`] → [`FusionNet`] (`fusion`, `camera`, `leddar` branches).
//! - [`checkpoint`]: one-file checkpoints (`weights/last.ckpt`, `weights/best.ckpt`), atomic.
//! - [`conv`]: fused conv + bias + ReLU with a hand-written backward on burn-flex.
//! - [`norm`]: training-mode BatchNorm as one operation on burn-flex.
//! - [`config`]: [`TrainConfig`], the TOML training config (defaults, unknown keys refused).
//! - [`ema`]: the moving average of the weights that validation, `best` and the export use.
//! - [`data`]: dataset → samples → batches through curb-data.
//! - [`train`]: the training loop and the run directory; validation goes through curb-report's
//!   one evaluation path ([`curb_report::eval`]).
//! - [`trained`]: [`Trained`] loads a checkpoint for evaluation and export.
//! - [`device`]: [`DeviceChoice`] (`cpu`, `wgpu`, `cuda[:N]`) and opening it.
//!
//! The model I/O contract (tensor names, [`Branches`], metadata) comes from curb-data, so this
//! crate does not depend on the tract runtime. Backends: burn-flex (pure-Rust CPU, multi-threaded
//! through rayon's global pool) always; burn's wgpu and CUDA backends with the `wgpu` and
//! `cuda` features. Checkpoints hold plain tensor data, so a run trained on one device resumes,
//! evaluates and exports on another.

pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod conv;
pub mod data;
pub mod device;
pub mod ema;
pub mod error;
pub mod export;
pub mod model;
pub mod norm;
pub mod train;
pub mod trained;

pub use config::TrainConfig;
pub use device::DeviceChoice;
pub use error::{Error, Result};
pub use model::{Branches, FusionNet, FusionNetConfig};
pub use trained::Trained;

/// The default device: burn-flex on the CPU.
pub fn default_device() -> burn::prelude::Device {
    burn::prelude::Device::flex()
}
