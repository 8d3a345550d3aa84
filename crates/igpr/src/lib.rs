//! Leddar M16 curb features ([`leddar`]) and a feature-based baseline classifier ([`baseline`])
//! on the iterative Gaussian process regression (iGPR) of "Curb Detection and Mapping via Robust
//! Iterative Gaussian Process Regression". The generic GP/iGPR core lives in curb-gp and is
//! re-exported here ([`gp`], [`igpr`], [`optimize`], [`robust`]), so `curb_igpr::GpParams` and
//! friends keep their paths. [`score`] measures the features against ground truth; with the
//! `plots` feature, `plot` draws a frame's analysis.
//!
//! ```
//! use curb_igpr::{IgprParams, Theta};
//! let x: Vec<f64> = (0..16).map(|i| 0.5 + 0.07 * i as f64).collect();
//! let mut y: Vec<f64> = x.iter().map(|_| 0.0).collect();
//! y[5] = 0.4; // a spurious return
//! let fit = IgprParams::default()
//!     .fixed_theta(Theta::new(0.05, 1.0, 0.01))
//!     .check()?
//!     .fit(&x, &y)?;
//! assert!(!fit.inliers[5]);
//! let (mean, var) = fit.predict(&[1.0]);
//! assert!(mean[0].abs() < 0.02 && var[0] > 0.0);
//! Ok::<(), curb_igpr::Error>(())
//! ```

// Numeric kernels index several arrays with one loop variable; iterator chains read worse.
#![allow(clippy::needless_range_loop)]

pub mod baseline;
pub mod error;
pub mod leddar;
#[cfg(feature = "plots")]
pub mod plot;
pub mod score;

pub use curb_gp::{gp, igpr, optimize, robust};

pub use baseline::{BaselineModel, baseline_predict};
/// The GP/iGPR core's error, wrapped by [`Error::Gp`].
pub use curb_gp::Error as GpError;
pub use curb_gp::{GpFit, GpParams, GpValidParams, Theta, ThetaBounds, log_marginal_likelihood};
pub use curb_gp::{IgprFit, IgprParams, IgprValidParams, InitialSet, PriorMean, Profile};
pub use curb_gp::{OptimizeReport, Optimizer};
pub use error::{Error, Result};
pub use leddar::{FeatureExtractor, LeddarFeatures, LeddarParams, leddar_points};
