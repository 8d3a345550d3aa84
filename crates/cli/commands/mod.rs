//! One module per `curbfuse` command.
pub mod bench;
pub mod bench_data;
pub mod bench_igpr;
pub mod bench_lidar;
pub mod bench_onnx;
pub mod bench_sim;
pub mod check;
pub mod compare;
#[cfg(feature = "train")]
pub mod export;
pub mod features;
pub mod lidar;
pub mod predict;
pub mod simulate;
#[cfg(feature = "train")]
pub mod train;
pub mod val;
