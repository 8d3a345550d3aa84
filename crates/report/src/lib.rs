//! Evaluation reports shared by every model kind (burn weights, ONNX under tract, the iGPR
//! baseline): confusion matrix, per-class precision/recall/F1, per-tag slices, a sequence
//! warning policy, the decision threshold for a target recall and the calibration of the
//! probabilities ([`operating`]), comparison tables, and PNG plots (feature `plots`).
//!
//! Every evaluation goes through [`eval`] (frames → loader → logits → predictions → report), so
//! the same frames give the same report whichever command or runtime produced the logits.

pub mod compare;
pub mod error;
pub mod eval;
pub mod metrics;
pub mod operating;
#[cfg(feature = "plots")]
pub mod plots;
pub mod policy;
pub mod predictions;

pub use compare::ComparisonTable;
pub use error::{Error, Result};
pub use eval::{Evaluation, LogitsSource, SplitChoice};
pub use metrics::{ClassMetrics, Prediction, Report, SliceReport, evaluate};
pub use operating::{Calibration, OperatingPoint, calibration, choose_threshold, pr_curve};
pub use policy::{KOfN, PolicyReport, evaluate_policy};
pub use predictions::predictions_csv;
