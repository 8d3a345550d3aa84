//! One module per `curbfuse` command; command groups (`bench`, `lidar`) are folders.
pub(crate) mod bench;
pub(crate) mod check;
#[cfg(feature = "train")]
pub(crate) mod compare;
#[cfg(feature = "train")]
pub(crate) mod export;
pub(crate) mod features;
#[cfg(feature = "import")]
pub(crate) mod import;
pub(crate) mod lidar;
pub(crate) mod predict;
pub(crate) mod simulate;
#[cfg(feature = "train")]
pub(crate) mod train;
pub(crate) mod val;
