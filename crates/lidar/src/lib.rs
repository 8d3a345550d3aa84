//! 3D LiDAR curb detection with iGPR: point clouds in, polar road profile, curb candidates, synthetic scans, evaluation.
//!
//! The pipeline follows "Curb Detection and Mapping via Robust Iterative GPR" (§3):
//! [`cloud`] reads a scan (KITTI `.bin`, nuScenes `.pcd.bin`, PCD, CSV) and assigns rings,
//! [`sensor`] knows the laser tables and estimates the mounting, [`polar`] partitions it
//! into sectors, [`profile`] fits a road profile per azimuth segment (iGPR, or the
//! [`ransac`] single-plane baseline) and labels each point road or obstacle, [`candidates`]
//! picks curb points per ring, [`chains`] keeps those that line up across rings, [`sim`]
//! ray-casts synthetic HDL-64E-like scans with ground truth and [`eval`] scores detections
//! against it. [`pipeline`] chains the stages.
pub mod candidates;
pub mod chains;
pub mod cloud;
pub mod error;
pub mod eval;
pub mod gp;
pub mod params;
pub mod pipeline;
pub mod plot;
pub mod polar;
pub mod profile;
pub mod ransac;
pub mod sensor;
pub mod sim;

pub use error::{Error, Result};
