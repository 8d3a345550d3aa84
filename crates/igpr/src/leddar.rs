//! Leddar M16 curb features: the 16 channel distances become (forward distance, height) points
//! with the mounting geometry, iGPR (fixed, pre-trained θ) finds the pavement profile, and the
//! points beyond it give the step.
//!
//! Geometry: channel c with depression angle a (below horizontal) and distance d gives
//! x = d cos a (metres forward of the sensor) and z = h − d sin a (metres above the pavement
//! the walker stands on, h = mount height), so flat pavement is z = 0.
//!
//! ```
//! use curb_data::LeddarGeometry;
//! use curb_igpr::{FeatureExtractor, LeddarParams};
//! let g = LeddarGeometry::default();
//! let ex = FeatureExtractor::new(&g, LeddarParams::default())?;
//! // Flat pavement up to 1.8 m, then a 12 cm drop: d = (h + drop)/sin a beyond the edge.
//! let mut d = [None; 16];
//! for (c, a) in g.channel_depression_deg.iter().enumerate() {
//!     let s = a.to_radians().sin();
//!     let x_flat = g.mount_height_m / a.to_radians().tan();
//!     let drop = if x_flat > 1.8 { 0.12 } else { 0.0 };
//!     d[c] = Some(((g.mount_height_m + drop) / s) as f32);
//! }
//! let f = ex.features(&d)?;
//! assert_eq!(f.step_detected, Some(true));
//! assert!((f.step_height_m.unwrap_or(0.0) - 0.12).abs() < 0.015);
//! Ok::<(), curb_igpr::Error>(())
//! ```
use curb_data::{LeddarDistances, LeddarGeometry, N_CHANNELS};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::gp::Theta;
use crate::igpr::{IgprFit, IgprParams, IgprValidParams, InitialSet, PriorMean};
use crate::robust::{huber_line, median};

/// Leddar feature parameters (heights and lengths in metres).
///
/// | Name | Default | Purpose | Range |
/// |---|---|---|---|
/// | `theta` | σf 0.05, l 1.0, σn 0.01 | fixed, pre-trained GP θ of the pavement profile: smooth over ~1 m so a curb edge cannot be absorbed | each > 0 |
/// | `ground_tol_m` | 0.05 | T₀ = points within this height of the nominal pavement (z = 0); fewer than 3 → Huber line instead | > 0 |
/// | `ssv_resolution_m` | 0.03 | SSV lattice Ls (finer than the ≈ 5–10 cm channel spacing, so each return is kept) | ≥ 0 |
/// | `test_extension_m` | 0.6 | l_e: test points up to this far beyond the support range | ≥ 0 |
/// | `t_m` | 0.0025 | max predictive variance of an inlier, m² (σ ≤ 5 cm) | > 0 |
/// | `t_d` | 3.0 | max normalised residual of an inlier | > 0 |
/// | `max_iterations` | 10 | iGPR rounds | ≥ 1 |
/// | `step_min_m` | 0.03 | smallest height change beyond the profile that counts as a step | > 0 |
/// | `step_min_points` | 2 | returns beyond the profile needed to call a step | ≥ 1 |
/// | `ground_check_m` | 0.15 | the profile at the nearest return must be within this of z = 0 (paper eq. 16), else the frame is implausible and its geometric features are missing | > 0 |
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LeddarParams {
    /// Fixed GP θ.
    pub theta: Theta,
    /// T₀ height tolerance, metres.
    pub ground_tol_m: f64,
    /// SSV lattice resolution, metres.
    pub ssv_resolution_m: f64,
    /// Test-set extension, metres.
    pub test_extension_m: f64,
    /// Variance threshold, m².
    pub t_m: f64,
    /// Normalised-residual threshold.
    pub t_d: f64,
    /// iGPR rounds.
    pub max_iterations: usize,
    /// Minimum step height, metres.
    pub step_min_m: f64,
    /// Minimum returns beyond the profile for a step.
    pub step_min_points: usize,
    /// Plausibility bound of the profile at the nearest return, metres.
    pub ground_check_m: f64,
}

impl Default for LeddarParams {
    fn default() -> Self {
        LeddarParams {
            theta: Theta::new(0.05, 1.0, 0.01),
            ground_tol_m: 0.05,
            ssv_resolution_m: 0.03,
            test_extension_m: 0.6,
            t_m: 0.0025,
            t_d: 3.0,
            max_iterations: 10,
            step_min_m: 0.03,
            step_min_points: 2,
            ground_check_m: 0.15,
        }
    }
}

/// Why a frame's geometric features are (un)defined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FeatureStatus {
    /// All geometric features computed.
    Ok,
    /// Fewer than 3 valid returns.
    TooFewPoints,
    /// The GP could not be fitted (e.g. not positive definite).
    FitFailed,
    /// The ground profile fails the plausibility check at the walker.
    Implausible,
}

/// Curb features of one Leddar frame; `None` = undefined (written as an empty CSV cell).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LeddarFeatures {
    /// A step (drop or rise) beyond the pavement profile was found.
    pub step_detected: Option<bool>,
    /// Drop from the pavement to the surface beyond, metres, positive down (negative = rise);
    /// `None` without a step.
    pub step_height_m: Option<f64>,
    /// Forward distance from the sensor to the step edge, metres; `None` without a step.
    pub step_distance_m: Option<f64>,
    /// Returns on the pavement profile.
    pub n_inliers: Option<u32>,
    /// Outlying returns below the profile.
    pub n_below: Option<u32>,
    /// Outlying returns above the profile.
    pub n_above: Option<u32>,
    /// RMS of the inliers' residuals from the profile, metres.
    pub residual_rms_m: Option<f64>,
    /// Slope dz/dx of the pavement (Huber line through the inliers), metres per metre.
    pub slope: Option<f64>,
    /// Channels without an echo (empty, or beyond the maximum range).
    pub n_no_echo: u32,
    /// Why features are missing, if they are.
    pub status: FeatureStatus,
}

impl LeddarFeatures {
    /// CSV column names of the features, in [`LeddarFeatures::csv_cells`] order.
    pub const CSV_COLUMNS: [&'static str; 9] = [
        "step_detected",
        "step_height_m",
        "step_distance_m",
        "n_inliers",
        "n_below",
        "n_above",
        "residual_rms_m",
        "slope",
        "n_no_echo",
    ];

    /// The features as CSV cells (empty string = undefined).
    pub fn csv_cells(&self) -> [String; 9] {
        fn f(v: Option<f64>) -> String {
            v.map_or(String::new(), |v| format!("{v:.5}"))
        }
        fn u(v: Option<u32>) -> String {
            v.map_or(String::new(), |v| v.to_string())
        }
        [
            self.step_detected
                .map_or(String::new(), |b| u8::from(b).to_string()),
            f(self.step_height_m),
            f(self.step_distance_m),
            u(self.n_inliers),
            u(self.n_below),
            u(self.n_above),
            f(self.residual_rms_m),
            f(self.slope),
            self.n_no_echo.to_string(),
        ]
    }

    /// Numeric feature vector for classifiers: the 9 features with `None` as NaN-free
    /// `(value, present)` pairs — missing values are 0 with `present = false`.
    pub fn as_vector(&self) -> [(f64, bool); 9] {
        let o = |v: Option<f64>| (v.unwrap_or(0.0), v.is_some());
        let ou = |v: Option<u32>| o(v.map(f64::from));
        [
            o(self.step_detected.map(|b| f64::from(u8::from(b)))),
            o(self.step_height_m),
            o(self.step_distance_m),
            ou(self.n_inliers),
            ou(self.n_below),
            ou(self.n_above),
            o(self.residual_rms_m),
            o(self.slope),
            (f64::from(self.n_no_echo), true),
        ]
    }

    fn missing(n_no_echo: u32, status: FeatureStatus) -> Self {
        LeddarFeatures {
            step_detected: None,
            step_height_m: None,
            step_distance_m: None,
            n_inliers: None,
            n_below: None,
            n_above: None,
            residual_rms_m: None,
            slope: None,
            n_no_echo,
            status,
        }
    }
}

/// One valid return in the profile plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeddarPoint {
    /// 0-based channel index.
    pub channel: usize,
    /// Forward distance, metres.
    pub x_m: f64,
    /// Height above the nominal pavement, metres.
    pub z_m: f64,
}

/// A frame's points, the iGPR fit (when there was one) and its features; for plots.
#[derive(Debug, Clone)]
pub struct LeddarAnalysis {
    /// Valid returns.
    pub points: Vec<LeddarPoint>,
    /// The iGPR fit.
    pub fit: Option<IgprFit>,
    /// Residual z − m(x) of each point (empty without a fit).
    pub residuals: Vec<f64>,
    /// The features.
    pub features: LeddarFeatures,
}

/// Convert one frame to points with the geometry; returns the points and the no-echo count.
/// A distance that is NaN, infinite or ≤ 0 is an error (it is not "no echo").
pub fn leddar_points(
    geometry: &LeddarGeometry,
    d: &LeddarDistances,
) -> Result<(Vec<LeddarPoint>, u32)> {
    let ex = FeatureExtractor::new(geometry, LeddarParams::default())?;
    let mut pts = Vec::with_capacity(N_CHANNELS);
    let n = ex.points_into(d, &mut pts)?;
    Ok((pts, n))
}

/// Precomputed geometry + validated iGPR parameters; call [`FeatureExtractor::features`] per
/// frame.
#[derive(Debug, Clone)]
pub struct FeatureExtractor {
    cos: [f64; N_CHANNELS],
    sin: [f64; N_CHANNELS],
    height: f64,
    max_range: f64,
    params: LeddarParams,
    igpr: IgprValidParams,
}

fn bad(name: &'static str, value: f64, reason: &'static str) -> Error {
    Error::InvalidHyperParameter {
        name,
        value,
        reason,
    }
}

impl FeatureExtractor {
    /// Validate the geometry and the parameters.
    pub fn new(geometry: &LeddarGeometry, params: LeddarParams) -> Result<Self> {
        if geometry.channel_depression_deg.len() != N_CHANNELS {
            return Err(bad(
                "channel_depression_deg",
                geometry.channel_depression_deg.len() as f64,
                "need exactly 16 angles",
            ));
        }
        if !(geometry.mount_height_m.is_finite() && geometry.mount_height_m > 0.0) {
            return Err(bad(
                "mount_height_m",
                geometry.mount_height_m,
                "must be finite and > 0",
            ));
        }
        if !(geometry.max_range_m.is_finite() && geometry.max_range_m > 0.0) {
            return Err(bad(
                "max_range_m",
                geometry.max_range_m,
                "must be finite and > 0",
            ));
        }
        let mut cos = [0.0; N_CHANNELS];
        let mut sin = [0.0; N_CHANNELS];
        for (c, &a) in geometry.channel_depression_deg.iter().enumerate() {
            if !(a.is_finite() && a > 0.0 && a <= 90.0) {
                return Err(bad(
                    "channel_depression_deg",
                    a,
                    "each angle must be in (0, 90] degrees",
                ));
            }
            cos[c] = a.to_radians().cos();
            sin[c] = a.to_radians().sin();
        }
        for (name, v) in [
            ("ground_tol_m", params.ground_tol_m),
            ("step_min_m", params.step_min_m),
            ("ground_check_m", params.ground_check_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(name, v, "must be finite and > 0"));
            }
        }
        if params.step_min_points == 0 {
            return Err(bad("step_min_points", 0.0, "must be >= 1"));
        }
        let igpr = IgprParams::default()
            .fixed_theta(params.theta)
            .initial(InitialSet::Huber)
            .ssv_resolution(params.ssv_resolution_m)
            .test_extension(params.test_extension_m)
            .t_m(params.t_m)
            .t_d(params.t_d)
            .max_iterations(params.max_iterations)
            // Zero mean: the mount geometry puts the pavement at z = 0, and a free line would
            // tilt to swallow a step seen by few pavement returns.
            .prior_mean(PriorMean::Zero)
            .profile_points(0)
            .check()?;
        Ok(FeatureExtractor {
            cos,
            sin,
            height: geometry.mount_height_m,
            max_range: geometry.max_range_m,
            params,
            igpr,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &LeddarParams {
        &self.params
    }

    /// The validated iGPR parameters used per frame (for callers that want the profile grid,
    /// build their own from [`LeddarParams`]).
    pub fn igpr(&self) -> &IgprValidParams {
        &self.igpr
    }

    fn points_into(&self, d: &LeddarDistances, out: &mut Vec<LeddarPoint>) -> Result<u32> {
        out.clear();
        let mut no_echo = 0;
        for (c, v) in d.iter().enumerate() {
            match v {
                None => no_echo += 1,
                Some(v) => {
                    let v = f64::from(*v);
                    if !v.is_finite() {
                        return Err(Error::NonFinite {
                            what: "Leddar distance",
                            index: c,
                        });
                    }
                    if v <= 0.0 {
                        return Err(bad(
                            "Leddar distance",
                            v,
                            "must be > 0 metres (use an empty cell for no echo)",
                        ));
                    }
                    if v > self.max_range {
                        no_echo += 1;
                        continue;
                    }
                    out.push(LeddarPoint {
                        channel: c,
                        x_m: v * self.cos[c],
                        z_m: self.height - v * self.sin[c],
                    });
                }
            }
        }
        Ok(no_echo)
    }

    /// Features of one frame. Errors only for invalid distances (non-finite, ≤ 0); a frame whose
    /// profile cannot be found gets missing features and a [`FeatureStatus`].
    pub fn features(&self, d: &LeddarDistances) -> Result<LeddarFeatures> {
        Ok(self.analyse(d)?.features)
    }

    /// Points, fit, residuals and features of one frame.
    pub fn analyse(&self, d: &LeddarDistances) -> Result<LeddarAnalysis> {
        let mut points = Vec::with_capacity(N_CHANNELS);
        let n_no_echo = self.points_into(d, &mut points)?;
        let done = |features| LeddarAnalysis {
            points: points.clone(),
            fit: None,
            residuals: Vec::new(),
            features,
        };
        if points.len() < 3 {
            return Ok(done(LeddarFeatures::missing(
                n_no_echo,
                FeatureStatus::TooFewPoints,
            )));
        }
        let n = points.len();
        let mut x = [0.0; N_CHANNELS];
        let mut z = [0.0; N_CHANNELS];
        let mut init = [false; N_CHANNELS];
        for (i, p) in points.iter().enumerate() {
            x[i] = p.x_m;
            z[i] = p.z_m;
            init[i] = p.z_m.abs() <= self.params.ground_tol_m;
        }
        let (x, z, init) = (&x[..n], &z[..n], &init[..n]);
        let fit = if init.iter().filter(|&&b| b).count() >= 3 {
            self.igpr.fit_with_initial(x, z, init)
        } else {
            self.igpr.fit(x, z)
        };
        let fit = match fit {
            Ok(f) => f,
            Err(Error::TooFewPoints { .. }) => {
                return Ok(done(LeddarFeatures::missing(
                    n_no_echo,
                    FeatureStatus::TooFewPoints,
                )));
            }
            Err(_) => {
                return Ok(done(LeddarFeatures::missing(
                    n_no_echo,
                    FeatureStatus::FitFailed,
                )));
            }
        };
        let mut scratch = Vec::with_capacity(n);
        let mut resid = vec![0.0; n];
        let mut prof = [0.0; N_CHANNELS];
        for i in 0..n {
            let (m, _) = fit.predict_one(x[i], &mut scratch);
            prof[i] = m;
            resid[i] = z[i] - m;
        }
        // Plausibility at the walker (eq. 16): the profile under the nearest return.
        let near = (0..n).min_by(|&a, &b| x[a].total_cmp(&x[b])).unwrap_or(0);
        if prof[near].abs() > self.params.ground_check_m {
            let mut a = done(LeddarFeatures::missing(
                n_no_echo,
                FeatureStatus::Implausible,
            ));
            a.fit = Some(fit);
            a.residuals = resid;
            return Ok(a);
        }
        let (mut n_in, mut n_below, mut n_above) = (0u32, 0u32, 0u32);
        let mut ss = 0.0;
        let mut x_in_max = f64::NEG_INFINITY;
        for i in 0..n {
            if fit.inliers[i] {
                n_in += 1;
                ss += resid[i] * resid[i];
                x_in_max = x_in_max.max(x[i]);
            } else if resid[i] < 0.0 {
                n_below += 1;
            } else {
                n_above += 1;
            }
        }
        let residual_rms_m = (n_in > 0).then(|| (ss / f64::from(n_in)).sqrt());
        let (xi, zi): (Vec<f64>, Vec<f64>) = (0..n)
            .filter(|&i| fit.inliers[i])
            .map(|i| (x[i], z[i]))
            .unzip();
        let slope = (xi.len() >= 2).then(|| huber_line(&xi, &zi, 1.345, 1e-3).slope);
        // Step: outlying returns beyond the last pavement return whose height differs from the
        // profile by at least step_min_m, all on the majority side.
        let p = &self.params;
        let beyond = |i: usize| !fit.inliers[i] && x[i] > x_in_max - 0.01;
        let (mut dn, mut up) = (0usize, 0usize);
        for i in 0..n {
            if beyond(i) && resid[i].abs() >= p.step_min_m {
                if resid[i] < 0.0 {
                    dn += 1;
                } else {
                    up += 1;
                }
            }
        }
        let drop = dn >= up;
        let cnt = dn.max(up);
        let (mut step_detected, mut step_height_m, mut step_distance_m) = (Some(false), None, None);
        if cnt >= p.step_min_points && x_in_max.is_finite() {
            let cand: Vec<usize> = (0..n)
                .filter(|&i| {
                    beyond(i) && resid[i].abs() >= p.step_min_m && (resid[i] < 0.0) == drop
                })
                .collect();
            let max_abs = cand.iter().map(|&i| resid[i].abs()).fold(0.0, f64::max);
            // Face returns of a rising curb sit part-way up; the surface beyond is the larger
            // residuals.
            let big: Vec<f64> = cand
                .iter()
                .filter(|&&i| resid[i].abs() >= 0.5 * max_abs)
                .map(|&i| resid[i])
                .collect();
            let h = -median(&big);
            let first = cand
                .iter()
                .copied()
                .min_by(|&a, &b| x[a].total_cmp(&x[b]))
                .unwrap_or(cand[0]);
            let dist = if drop {
                // The ray to the first lower return crossed the pavement level beyond the
                // edge; the edge lies between the last pavement return and that crossing.
                let zp = prof[first];
                let t = (self.height - zp) / (self.height - z[first]);
                let (lo, hi) = (x_in_max.min(x[first]), x_in_max.max(x[first]));
                let cross = (t * x[first]).clamp(lo, hi);
                0.5 * (x_in_max + cross)
            } else {
                // A rising face is hit where it stands.
                x[first]
            };
            step_detected = Some(true);
            step_height_m = Some(h);
            step_distance_m = Some(dist);
        }
        let features = LeddarFeatures {
            step_detected,
            step_height_m,
            step_distance_m,
            n_inliers: Some(n_in),
            n_below: Some(n_below),
            n_above: Some(n_above),
            residual_rms_m,
            slope,
            n_no_echo,
            status: FeatureStatus::Ok,
        };
        Ok(LeddarAnalysis {
            points,
            fit: Some(fit),
            residuals: resid,
            features,
        })
    }
}
