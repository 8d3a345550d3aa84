//! Exact 1-D Gaussian process regression and iterative GPR (iGPR) after "Curb Detection and
//! Mapping via Robust Iterative Gaussian Process Regression": the SE-kernel GP ([`gp`]),
//! hyper-parameter learning ([`optimize`]), the robust iterative loop ([`igpr`]) and its robust
//! helpers ([`robust`]). Generic over the data: x and y are plain `f64` slices.
//!
//! ```
//! use curb_gp::{IgprParams, Theta};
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
//! Ok::<(), curb_gp::Error>(())
//! ```

// Numeric kernels index several arrays with one loop variable; iterator chains read worse.
#![allow(clippy::needless_range_loop)]

pub mod error;
pub mod gp;
pub mod igpr;
pub mod optimize;
pub mod robust;

pub use error::{Error, Result};
pub use gp::{GpFit, GpParams, GpValidParams, Theta, ThetaBounds, log_marginal_likelihood};
pub use igpr::{IgprFit, IgprParams, IgprValidParams, InitialSet, PriorMean, Profile};
pub use optimize::{OptimizeReport, Optimizer};
