//! Leddar M16 curb features: the 16 channel distances become (forward distance, height) points
//! with the mounting geometry, a ground model (the pavement line, and a parallel lower line
//! beyond a drop) is fitted, iGPR (fixed, pre-trained θ) finds the profile of the heights above
//! that model and flags the outliers, and the two lines refitted on the inliers give the step.
//!
//! Why a ground model first: the walker's pitch (±2°) tilts flat pavement by up to ±12 cm at
//! the far end of the fan, and a GP with a 1 m length scale bends across a drop and swallows
//! the surface beyond it. Both surfaces are tilted alike, so the drop is the offset between two
//! parallel lines whatever the pitch. Two physical facts make the fit robust: a spurious echo
//! (leaf, dust, rain) is always nearer than the surface its beam meets, so it lies *above* the
//! ground and never below; and the curb face is hidden from the walker, so beyond the edge
//! every beam meets the lower surface.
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
use curb_config::{ConfigError, Source};
use curb_data::{LeddarDistances, LeddarGeometry, N_CHANNELS};
use serde::{Deserialize, Serialize};

use curb_gp::Theta;
use curb_gp::igpr::{IgprFit, IgprParams, IgprValidParams, InitialSet, PriorMean};
use curb_gp::robust::{huber_line, median};

use crate::error::{Error, Result};

/// Leddar feature parameters (heights and lengths in metres).
///
/// | Name | Default | Purpose | Range |
/// |---|---|---|---|
/// | `theta` | σf 0.05, l 1.0, σn 0.01 | fixed, pre-trained GP θ of the pavement profile: smooth over ~1 m so a curb edge cannot be absorbed | each > 0 |
/// | `ground_tol_m` | 0.05 | spread of the prior on the pavement height at the walker (z = 0) in the ground model, and T₀ = points within this height of the ground model; fewer than 3 → Huber line instead | > 0 |
/// | `ssv_resolution_m` | 0.03 | SSV lattice Ls (finer than the ≈ 5–10 cm channel spacing, so each return is kept) | ≥ 0 |
/// | `test_extension_m` | 0.6 | l_e: test points up to this far beyond the support range | ≥ 0 |
/// | `t_m` | 0.0025 | max predictive variance of an inlier, m² (σ ≤ 5 cm) | > 0 |
/// | `t_d` | 3.0 | max normalised residual of an inlier | > 0 |
/// | `t_d_above` | 2.3 | max normalised residual of an inlier above the profile (final test after iGPR; spurious echoes are always above the ground, so this side may be stricter than `t_d`) | > 0 |
/// | `max_iterations` | 10 | iGPR rounds | ≥ 1 |
/// | `step_min_m` | 0.03 | smallest height change beyond the profile that counts as a step | > 0 |
/// | `step_min_points` | 2 | returns beyond the edge (on the lower line, or above the profile for a rise) needed to call a step | ≥ 1 |
/// | `single_return_drop_m` | 0.06 | a drop seen by a single return counts when it is at least this deep (edges near the far end of the fan) | > 0 |
/// | `step_gain` | 1.0 | a drop must lower the ground model's truncated cost by this many capped residuals (t_d·σn)² over a single pavement line | ≥ 0 |
/// | `pitch_sd_deg` | 2.0 | spread of the walker's pitch: prior on the common slope of the ground-model lines (regularises frames with few returns on one side) | > 0 |
/// | `ground_check_m` | 0.15 | the profile at the nearest return must be within this of z = 0 (paper eq. 16), else the frame is implausible and its geometric features are missing | > 0 |
/// | `range_noise_m` | 0.01 | range noise std of an echo at 0 m (the heteroscedastic noise model: a return at range d has height std √(σn² + (σr(d)·sin a)²), σr(d) = `range_noise_m` + `range_noise_per_m`·d) | ≥ 0 |
/// | `range_noise_per_m` | 0.006 | growth of the range noise std per metre of range | ≥ 0 |
/// | `weak_amplitude` | 10 | amplitude (sensor units) below which an echo's range noise grows as √(`weak_amplitude` / a); used when amplitudes are given ([`FeatureExtractor::analyse_with_amplitudes`]) | ≥ 0 |
/// | `step_z` | 3.0 | a drop must be this many standard deviations deep: h ≥ `step_z`·σh, σh from the parallel-line fit with the per-return noise model (plus `step_sd_floor_m`) | ≥ 0 |
/// | `step_sd_floor_m` | 0.005 | systematic part of σh (range bias of ±5 cm bends the ground by a few mm over the fan; litter) | ≥ 0 |
/// | `walker_height_sd_m` | 0.02 | spread of the sensor's height above the pavement the walker stands on (the handle bar's bounce while walking): prior on a drop's pavement line at x = 0, which keeps the walker's pitch from being read as a shallow drop or hiding one | > 0 |
/// | `step_min_pavement` | 1 | pavement returns (iGPR inliers before the edge) a drop needs | ≥ 1 |
/// | `step_walker_points` | 3 | with fewer pavement returns, a drop's pavement line must also be the nearer one to the walker's ground: c ≤ h/3 at x = 0 | ≥ 0 |
/// | `noise_scale_min` | 0.5 | the frame's residuals may shrink the noise model's σ to this fraction of it, no further | > 0 |
/// | `noise_prior_dof` | 4 | pseudo-degrees of freedom of the noise model when the frame's own residuals rescale σh (conjugate prior on the noise variance) | > 0 |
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
    /// Normalised-residual threshold above the profile.
    pub t_d_above: f64,
    /// iGPR rounds.
    pub max_iterations: usize,
    /// Minimum step height, metres.
    pub step_min_m: f64,
    /// Minimum returns beyond the edge for a step.
    pub step_min_points: usize,
    /// Depth from which one lower return is enough for a drop, metres.
    pub single_return_drop_m: f64,
    /// Cost reduction a drop needs over a single pavement line, in capped residuals.
    pub step_gain: f64,
    /// Prior spread of the walker's pitch, degrees.
    pub pitch_sd_deg: f64,
    /// Plausibility bound of the profile at the nearest return, metres.
    pub ground_check_m: f64,
    /// Range noise std at 0 m, metres.
    pub range_noise_m: f64,
    /// Range noise std growth per metre of range.
    pub range_noise_per_m: f64,
    /// Amplitude below which range noise grows as sqrt(weak / amplitude), sensor units.
    pub weak_amplitude: f64,
    /// Significance a drop needs, in standard deviations of its height.
    pub step_z: f64,
    /// Systematic floor of the drop height's standard deviation, metres.
    pub step_sd_floor_m: f64,
    /// Spread of the sensor's height above the walker's pavement, metres.
    pub walker_height_sd_m: f64,
    /// Pavement returns a drop needs.
    pub step_min_pavement: usize,
    /// Pavement returns from which a drop needs no walker-level check.
    pub step_walker_points: usize,
    /// Pseudo-degrees of freedom of the noise model against the frame's residuals.
    pub noise_prior_dof: f64,
    /// Smallest fraction of the noise model's σ the frame's residuals may scale it to.
    pub noise_scale_min: f64,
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
            t_d_above: 2.3,
            max_iterations: 10,
            step_min_m: 0.03,
            step_min_points: 2,
            single_return_drop_m: 0.06,
            step_gain: 1.0,
            pitch_sd_deg: 2.0,
            ground_check_m: 0.15,
            range_noise_m: 0.01,
            range_noise_per_m: 0.006,
            weak_amplitude: 10.0,
            step_z: 3.0,
            step_sd_floor_m: 0.005,
            walker_height_sd_m: 0.02,
            step_min_pavement: 1,
            step_walker_points: 3,
            noise_prior_dof: 4.0,
            noise_scale_min: 0.5,
        }
    }
}

impl LeddarParams {
    /// Parse a parameter file's TOML (missing keys take their defaults) and range-check it;
    /// `origin` names the file. Unknown keys, wrong types and values out of range are errors
    /// naming the file, the line and the key.
    pub fn from_toml_str(text: &str, origin: &str) -> std::result::Result<Self, ConfigError> {
        let src = Source::new(origin, text);
        let params: LeddarParams = src.parse()?;
        // The range checks are the extractor's; any mounting serves to run them.
        match FeatureExtractor::new(&LeddarGeometry::default(), params.clone()) {
            Ok(_) => Ok(params),
            Err(Error::Gp(curb_gp::Error::InvalidHyperParameter {
                name,
                value,
                reason,
            })) => Err(src.locate(ConfigError::new(name, format!("{value}: {reason}")))),
            Err(e) => Err(src.locate(ConfigError::new("", e.to_string()))),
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
    /// Returns below the pavement profile: on the lower surface beyond a drop, or outlying
    /// below.
    pub n_below: Option<u32>,
    /// Outlying returns above the profile.
    pub n_above: Option<u32>,
    /// RMS of the ground returns' residuals from the profile (pavement and lower surface),
    /// metres.
    pub residual_rms_m: Option<f64>,
    /// Slope dz/dx of the pavement in the sensor frame (the common slope of the ground-model
    /// lines through the inliers; ≈ tan of the walker's pitch on flat ground), metres per metre.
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
    /// The iGPR fit, on the heights above the ground model; its `inliers` are the final
    /// classification (after the stricter test above the profile, `t_d_above`).
    pub fit: Option<IgprFit>,
    /// Residual of each point from the profile: its height above the ground model minus the
    /// iGPR mean there (empty without a fit).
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
    Error::invalid(name, value, reason)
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
            ("pitch_sd_deg", params.pitch_sd_deg),
            ("single_return_drop_m", params.single_return_drop_m),
            ("t_d_above", params.t_d_above),
            ("walker_height_sd_m", params.walker_height_sd_m),
            ("noise_prior_dof", params.noise_prior_dof),
            ("noise_scale_min", params.noise_scale_min),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(name, v, "must be finite and > 0"));
            }
        }
        for (name, v) in [
            ("range_noise_m", params.range_noise_m),
            ("range_noise_per_m", params.range_noise_per_m),
            ("step_z", params.step_z),
            ("weak_amplitude", params.weak_amplitude),
            ("step_sd_floor_m", params.step_sd_floor_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(name, v, "must be finite and >= 0"));
            }
        }
        if params.step_min_pavement == 0 {
            return Err(bad("step_min_pavement", 0.0, "must be >= 1"));
        }
        if !(params.step_gain.is_finite() && params.step_gain >= 0.0) {
            return Err(bad(
                "step_gain",
                params.step_gain,
                "must be finite and >= 0",
            ));
        }
        if !(params.theta.sigma_n.is_finite() && params.theta.sigma_n > 0.0) {
            return Err(bad(
                "theta.sigma_n",
                params.theta.sigma_n,
                "must be finite and > 0",
            ));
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
            // Zero mean: the GP sees heights above the ground model (≈ 0 on the ground), and a
            // free line would tilt to swallow a step seen by few pavement returns.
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
                        return Err(curb_gp::Error::NonFinite {
                            what: "Leddar distance",
                            index: c,
                        }
                        .into());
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
        self.analyse_with_amplitudes(d, None)
    }

    /// [`FeatureExtractor::analyse`] with the echoes' amplitudes (a01..a16, sensor units) when
    /// the recording has them: a weak echo's range noise grows as √(`weak_amplitude` / a), the
    /// timing jitter of a time-of-flight echo scaling with 1/√SNR.
    pub fn analyse_with_amplitudes(
        &self,
        d: &LeddarDistances,
        amplitudes: Option<&[f32; N_CHANNELS]>,
    ) -> Result<LeddarAnalysis> {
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
        let mut xa = [0.0; N_CHANNELS];
        let mut za = [0.0; N_CHANNELS];
        for (i, p) in points.iter().enumerate() {
            xa[i] = p.x_m;
            za[i] = p.z_m;
        }
        let (x, z) = (&xa[..n], &za[..n]);
        let p = &self.params;
        let mut sd = [0.0; N_CHANNELS];
        for (i, pt) in points.iter().enumerate() {
            let amp = amplitudes.map(|a| f64::from(a[pt.channel]));
            sd[i] = self.height_sd(pt.channel, pt.x_m, amp);
        }
        let sd = &sd[..n];
        // 1. Ground model: the pavement line, and a parallel lower line beyond a drop.
        let ground = self.ground_model(x, z);
        // 2. iGPR on the heights above that model: the GP follows what the lines miss and
        //    the inlier test flags the spurious echoes (which always lie above the ground).
        let mut zf = [0.0; N_CHANNELS];
        let mut init = [false; N_CHANNELS];
        for i in 0..n {
            zf[i] = z[i] - ground.level(x[i]);
            init[i] = zf[i].abs() <= p.ground_tol_m;
        }
        let (zf, init) = (&zf[..n], &init[..n]);
        let fit = if init.iter().filter(|&&b| b).count() >= 3 {
            self.igpr.fit_with_initial(x, zf, init)
        } else {
            self.igpr.fit(x, zf)
        };
        let fit = match fit {
            Ok(f) => f,
            Err(curb_gp::Error::TooFewPoints { .. }) => {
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
        let mut gp_near = 0.0;
        let near = (0..n).min_by(|&a, &b| x[a].total_cmp(&x[b])).unwrap_or(0);
        let mut fit = fit;
        for i in 0..n {
            let (m, c) = fit.predict_at_point(i, &mut scratch);
            resid[i] = zf[i] - m;
            if i == near {
                gp_near = m;
            }
            // Spurious echoes lie above the ground only, so the test above the profile may be
            // stricter than the symmetric iGPR test (which also guards the fit below).
            if fit.inliers[i] && resid[i] > p.t_d_above * c.sqrt() {
                fit.inliers[i] = false;
            }
        }
        // Plausibility at the walker (eq. 16): the profile under the nearest return.
        if (ground.level(x[near]) + gp_near).abs() > p.ground_check_m {
            let mut a = done(LeddarFeatures::missing(
                n_no_echo,
                FeatureStatus::Implausible,
            ));
            a.fit = Some(fit);
            a.residuals = resid;
            return Ok(a);
        }
        let inl = &fit.inliers;
        // Counts as before the ground model: returns on the pavement profile, below it (on
        // the lower line beyond a drop, or outlying below) and above it.
        let (mut n_in, mut n_below, mut n_above) = (0u32, 0u32, 0u32);
        let mut ss = 0.0;
        let mut n_ss = 0u32;
        let mut x_in_max = f64::NEG_INFINITY;
        for i in 0..n {
            if inl[i] {
                ss += resid[i] * resid[i];
                n_ss += 1;
                x_in_max = x_in_max.max(x[i]);
                if x[i] >= ground.split {
                    n_below += 1;
                } else {
                    n_in += 1;
                }
            } else if resid[i] < 0.0 {
                n_below += 1;
            } else {
                n_above += 1;
            }
        }
        let residual_rms_m = (n_ss > 0).then(|| (ss / f64::from(n_ss)).sqrt());
        let (mut step_detected, mut step_height_m, mut step_distance_m) = (Some(false), None, None);
        let mut slope = (n_ss >= 2).then_some(ground.s);
        // 3. A drop: refit the two lines on the iGPR inliers of each side.
        let pave: Vec<usize> = (0..n).filter(|&i| inl[i] && x[i] < ground.split).collect();
        let low: Vec<usize> = (0..n).filter(|&i| inl[i] && x[i] >= ground.split).collect();
        let mut drop = false;
        if ground.split.is_finite()
            && !pave.is_empty()
            && !low.is_empty()
            && pave.len() >= p.step_min_pavement
            && let Some(d) = self.drop_geometry(x, z, sd, &pave, &low)
            && d.height_m >= p.step_min_m
            && self.enough_low(low.len(), d.height_m)
            && self.significant(&d, pave.len())
        {
            drop = true;
            step_detected = Some(true);
            step_height_m = Some(d.height_m);
            step_distance_m = Some(d.distance_m);
            slope = Some(d.slope);
        }
        if !drop && x_in_max.is_finite() {
            // A rise: outlying returns beyond the last pavement return, at least step_min_m
            // above the profile (a rising face is seen, so its returns sit part-way up).
            let up: Vec<usize> = (0..n)
                .filter(|&i| !inl[i] && x[i] > x_in_max - 0.01 && resid[i] >= p.step_min_m)
                .collect();
            let n_down = (0..n)
                .filter(|&i| !inl[i] && x[i] > x_in_max - 0.01 && resid[i] <= -p.step_min_m)
                .count();
            if up.len() >= p.step_min_points && up.len() > n_down {
                let max_up = up.iter().map(|&i| resid[i]).fold(0.0, f64::max);
                // The surface beyond is the larger residuals.
                let big: Vec<f64> = up
                    .iter()
                    .filter(|&&i| resid[i] >= 0.5 * max_up)
                    .map(|&i| resid[i])
                    .collect();
                let first = up
                    .iter()
                    .copied()
                    .min_by(|&a, &b| x[a].total_cmp(&x[b]))
                    .unwrap_or(up[0]);
                step_detected = Some(true);
                step_height_m = Some(-median(&big));
                // A rising face is hit where it stands.
                step_distance_m = Some(x[first]);
            }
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

    /// The ground model of a frame (see [`GroundModel`]): every split of the returns, ordered
    /// by forward distance, into a near pavement part and a far lower part is fitted by
    /// one-sided truncated least squares (residuals above the line capped at t_d·σn, so
    /// spurious echoes and obstacles cost a constant; a return below the line is never
    /// spurious — an echo is never farther than the surface — so its cost is not capped), with
    /// priors on the slope (`pitch_sd_deg`) and on the pavement height
    /// at the walker (`ground_tol_m`). A drop wins over the single pavement line when it lowers
    /// the cost by `step_gain` capped residuals, is at least `step_min_m` deep and has
    /// `step_min_points` returns on the lower line.
    pub fn ground_model(&self, x: &[f64], z: &[f64]) -> GroundModel {
        let p = &self.params;
        let n = x.len().min(z.len()).min(N_CHANNELS);
        let mut ord = [0usize; N_CHANNELS];
        for (i, o) in ord.iter_mut().enumerate().take(n) {
            *o = i;
        }
        let ord = &mut ord[..n];
        ord.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
        let mut rank = [0usize; N_CHANNELS];
        for (r, &i) in ord.iter().enumerate() {
            rank[i] = r;
        }
        let sn2 = p.theta.sigma_n * p.theta.sigma_n;
        let ct = p.t_d * p.theta.sigma_n;
        let ct2 = ct * ct;
        let lam_s = self.slope_ridge();
        let lam_c = sn2 / (p.ground_tol_m * p.ground_tol_m);
        let s_max = 3.0 * p.pitch_sd_deg.to_radians().tan();
        let flat_start = huber_line(&x[..n], &z[..n], 1.345, p.theta.sigma_n);
        // Fit with the first k returns (by x) on the pavement and the rest lower (k = n: flat).
        let fit = |k: usize| -> Option<(f64, [f64; 3])> {
            let right = |i: usize| rank[i] >= k;
            let (mut c, mut s, mut h) = (flat_start.intercept, flat_start.slope, 0.0);
            if k < n {
                // Start: a line through the near part (slope prior as ridge, returns well
                // above its median level left out as likely spurious), the far part's median
                // offset below it.
                let zl: Vec<f64> = ord[..k].iter().map(|&i| z[i]).collect();
                let top = median(&zl) + 2.0 * ct;
                let (mut sw, mut sx, mut sz) = (0.0f64, 0.0, 0.0);
                for &i in &ord[..k] {
                    if z[i] <= top {
                        sw += 1.0;
                        sx += x[i];
                        sz += z[i];
                    }
                }
                let (mx, mz) = (sx / sw.max(1.0), sz / sw.max(1.0));
                let (mut sxx, mut sxz) = (lam_s, 0.0);
                for &i in &ord[..k] {
                    if z[i] <= top {
                        sxx += (x[i] - mx) * (x[i] - mx);
                        sxz += (x[i] - mx) * (z[i] - mz);
                    }
                }
                s = (sxz / sxx).clamp(-s_max, s_max);
                c = mz - s * mx;
                let off: Vec<f64> = ord[k..].iter().map(|&i| c + s * x[i] - z[i]).collect();
                h = median(&off);
                if h < 0.5 * p.step_min_m {
                    return None;
                }
            }
            let mut used = [false; N_CHANNELS];
            for _ in 0..6 {
                let mut a = [[0.0; 3]; 3];
                let mut b = [0.0; 3];
                let mut changed = false;
                let (mut nl, mut nr) = (0usize, 0usize);
                for i in 0..n {
                    let ri = right(i);
                    let r = z[i] - (c + s * x[i] - if ri { h } else { 0.0 });
                    // One-sided: a return below the ground cannot be spurious (those are
                    // always nearer than the surface), so it always counts.
                    let u = r <= ct;
                    changed |= u != used[i];
                    used[i] = u;
                    if !u {
                        continue;
                    }
                    let row = [1.0, x[i], if ri { -1.0 } else { 0.0 }];
                    if ri {
                        nr += 1;
                    } else {
                        nl += 1;
                    }
                    add_normal_row(&mut a, &mut b, row, z[i]);
                }
                if nl == 0 || (k < n && nr == 0) {
                    return None;
                }
                if !changed {
                    break;
                }
                if k == n {
                    a[2][2] = 1.0;
                }
                a[0][0] += lam_c;
                a[1][1] += lam_s;
                [c, s, h] = solve3(a, b)?;
            }
            let mut cost = lam_c * c * c + lam_s * s * s;
            let mut n_low = 0;
            for i in 0..n {
                let ri = right(i);
                let r = z[i] - (c + s * x[i] - if ri { h } else { 0.0 });
                cost += if r < 0.0 { r * r } else { (r * r).min(ct2) };
                n_low += usize::from(ri && r.abs() <= ct);
            }
            if k < n && (h < p.step_min_m || !self.enough_low(n_low, h)) {
                return None;
            }
            Some((cost, [c, s, h]))
        };
        let flat = fit(n);
        let mut best = GroundModel {
            c: flat.map_or(0.0, |f| f.1[0]),
            s: flat.map_or(0.0, |f| f.1[1]),
            h: 0.0,
            split: f64::INFINITY,
        };
        let mut best_cost = flat.map_or(f64::INFINITY, |f| f.0 - p.step_gain * ct2);
        for k in 1..n {
            if let Some((cost, [c, s, h])) = fit(k)
                && cost < best_cost
            {
                best_cost = cost;
                best = GroundModel {
                    c,
                    s,
                    h,
                    split: x[ord[k]],
                };
            }
        }
        best
    }

    /// The ridge on the ground-model slope: the pitch prior `pitch_sd_deg` against σn,
    /// σn² / tan²(pitch_sd).
    fn slope_ridge(&self) -> f64 {
        let p = &self.params;
        let sn2 = p.theta.sigma_n * p.theta.sigma_n;
        sn2 / p.pitch_sd_deg.to_radians().tan().powi(2).max(1e-18)
    }

    /// The significance test of a drop: at least `step_z` standard deviations deep (σh from the
    /// fit, `step_sd_floor_m` added in quadrature); and, seen by fewer than
    /// `step_walker_points` pavement returns, its pavement line must be the one nearer the
    /// walker's own ground (z = 0 at x = 0): c ≤ h/3. Vegetation, litter or a spurious echo in
    /// front of flat pavement otherwise passes for a short pavement with a drop behind it.
    fn significant(&self, d: &DropFit, n_pave: usize) -> bool {
        let p = &self.params;
        d.height_m >= p.step_z * d.height_sd_m.hypot(p.step_sd_floor_m)
            && (n_pave >= p.step_walker_points || d.pavement_at_walker_m <= d.height_m / 3.0)
    }

    /// Height standard deviation of a return of channel `c` at forward distance `x`, metres:
    /// the GP's σn and the range noise σr(d) = `range_noise_m` + `range_noise_per_m`·d along
    /// the beam (times √(`weak_amplitude` / a) for a weak echo of known amplitude a), whose
    /// vertical part is σr·sin a.
    fn height_sd(&self, c: usize, x: f64, amplitude: Option<f64>) -> f64 {
        let p = &self.params;
        let d = x / self.cos[c].max(1e-9);
        let weak = amplitude
            .filter(|a| a.is_finite() && *a > 0.0)
            .map_or(1.0, |a| (p.weak_amplitude / a).sqrt().max(1.0));
        let sr = (p.range_noise_m + p.range_noise_per_m * d) * weak * self.sin[c];
        p.theta.sigma_n.hypot(sr)
    }

    /// Whether `n_low` returns on the lower line of a drop `h` deep make a step:
    /// `step_min_points` of them, or a single one at least `single_return_drop_m` deep (nothing
    /// puts a real return that far below the pavement but lower ground: spurious echoes are
    /// always above it, and range noise is ~1 cm).
    fn enough_low(&self, n_low: usize, h: f64) -> bool {
        let p = &self.params;
        n_low >= p.step_min_points || (n_low >= 1 && h >= p.single_return_drop_m)
    }

    /// Height, edge distance and common slope of a drop, from the pavement returns `pave` and
    /// the lower returns `low` (both inliers): the walker's pitch tilts the pavement and the
    /// surface beyond alike, so they are fitted as parallel lines z = c + s·x and
    /// z = c + s·x − h by least squares weighted with the per-return noise `sd`, with priors
    /// on the slope (`pitch_sd_deg`) and on the pavement height at the walker (c ≈ 0 within
    /// `walker_height_sd_m`: without it a pitch of 1–2° and a shallow drop seen at the far end
    /// of the fan explain the returns alike). The drop is the perpendicular offset h·cos δ,
    /// δ = atan s; the edge lies midway between the last pavement return and where the ray to
    /// the first lower return crossed the pavement line, both measured along the
    /// pitch-corrected ground. The standard deviation of h comes from the same normal
    /// equations, scaled by the frame's own residual noise level. `None` for degenerate normal
    /// equations.
    fn drop_geometry(
        &self,
        x: &[f64],
        z: &[f64],
        sd: &[f64],
        pave: &[usize],
        low: &[usize],
    ) -> Option<DropFit> {
        let mut aw = [[0.0; 3]; 3];
        let mut bw = [0.0; 3];
        for (set, lower) in [(pave, 0.0), (low, -1.0)] {
            for &i in set {
                let w = 1.0 / sd[i].max(1e-6);
                add_normal_row(&mut aw, &mut bw, [w, w * x[i], w * lower], w * z[i]);
            }
        }
        // The priors in the same units: the slope's ridge is σn² / tan²(pitch_sd) against
        // residuals of std σn, and c ~ N(0, walker_height_sd²).
        let sn2 = self.params.theta.sigma_n.powi(2);
        aw[1][1] += self.slope_ridge() / sn2;
        aw[0][0] += 1.0 / self.params.walker_height_sd_m.powi(2);
        let [c, s, h] = solve3(aw, bw)?;
        let var_h = solve3(aw, [0.0, 0.0, 1.0])?[2];
        // Noise scale of this frame relative to the model: the normalised residuals' variance,
        // with `noise_prior_dof` pseudo-observations at 1 (few returns say little about it),
        // shrinking the model's σ to `noise_scale_min` of it at most (strong near echoes must
        // not vouch for weak far ones).
        let mut chi2 = 0.0;
        for (set, lower) in [(pave, 0.0), (low, 1.0)] {
            for &i in set {
                let r = z[i] - (c + s * x[i] - lower * h);
                chi2 += (r / sd[i].max(1e-6)).powi(2);
            }
        }
        let nu0 = self.params.noise_prior_dof;
        let dof = (pave.len() + low.len()).saturating_sub(3) as f64;
        let scale2 =
            ((nu0 + chi2) / (nu0 + dof).max(1e-9)).max(self.params.noise_scale_min.powi(2));
        let first = low.iter().copied().min_by(|&a, &b| x[a].total_cmp(&x[b]))?;
        let (sd, cd) = s.atan().sin_cos();
        let h0 = self.height;
        // Forward distance along the true ground of a point given in the nominal frame.
        let fwd = |xv: f64, zv: f64| xv * cd - (h0 - zv) * sd;
        let x_last = pave
            .iter()
            .map(|&i| fwd(x[i], z[i]))
            .fold(f64::NEG_INFINITY, f64::max);
        let x_low = fwd(x[first], z[first]);
        // The ray sensor → first lower return crosses the pavement line at t ∈ (0, 1].
        let den = h0 - z[first] + s * x[first];
        let cross = if den > 1e-9 {
            let t = ((h0 - c) / den).clamp(0.0, 1.0);
            fwd(t * x[first], h0 + t * (z[first] - h0))
        } else {
            x_low
        };
        let (lo, hi) = (x_last.min(x_low), x_last.max(x_low));
        Some(DropFit {
            height_m: h * cd,
            distance_m: 0.5 * (x_last + cross.clamp(lo, hi)),
            slope: s,
            pavement_at_walker_m: c,
            height_sd_m: (var_h.max(0.0) * scale2).sqrt() * cd,
        })
    }
}

/// The two parallel lines of a drop, as [`FeatureExtractor`] measures it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct DropFit {
    /// Drop, metres (perpendicular to the pitched ground).
    height_m: f64,
    /// Forward distance of the edge, metres.
    distance_m: f64,
    /// Common slope dz/dx.
    slope: f64,
    /// Height of the pavement line at the walker (x = 0), metres.
    pavement_at_walker_m: f64,
    /// Standard deviation of `height_m`, metres.
    height_sd_m: f64,
}

/// A frame's ground model in the nominal sensor frame (x forward, z above the nominal
/// pavement, metres): the pavement z = c + s·x up to `split`, and z = c + s·x − h from `split`
/// on (a drop; `split` = +∞ and h = 0 without one). The common slope s is the walker's pitch
/// (plus any real slope of the ground); c is the bounce of the sensor head.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundModel {
    /// Pavement height at x = 0, metres.
    pub c: f64,
    /// Common slope dz/dx.
    pub s: f64,
    /// Drop beyond `split`, metres (≥ `step_min_m` when there is one, else 0).
    pub h: f64,
    /// Forward distance of the first return on the lower line, metres (+∞ = no drop).
    pub split: f64,
}

impl GroundModel {
    /// Ground height of the model at forward distance `x`.
    #[inline]
    pub fn level(&self, x: f64) -> f64 {
        self.c + self.s * x - if x >= self.split { self.h } else { 0.0 }
    }
}

/// Add one least-squares row (`row`·v ≈ `z`) to the normal equations `a`·v = `b`.
fn add_normal_row(a: &mut [[f64; 3]; 3], b: &mut [f64; 3], row: [f64; 3], z: f64) {
    for r in 0..3 {
        for q in 0..3 {
            a[r][q] += row[r] * row[q];
        }
        b[r] += row[r] * z;
    }
}

/// Solve the 3 × 3 system a·v = b by Gaussian elimination with partial pivoting; `None` when
/// it is (numerically) singular.
fn solve3(mut a: [[f64; 3]; 3], mut b: [f64; 3]) -> Option<[f64; 3]> {
    let scale = a.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    for col in 0..3 {
        let piv = (col..3).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() <= 1e-12 * scale {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        for r in (col + 1)..3 {
            let f = a[r][col] / a[col][col];
            for c in col..3 {
                a[r][c] -= f * a[col][c];
            }
            b[r] -= f * b[col];
        }
    }
    let mut v = [0.0; 3];
    for r in (0..3).rev() {
        let mut s = b[r];
        for c in (r + 1)..3 {
            s -= a[r][c] * v[c];
        }
        v[r] = s / a[r][r];
    }
    v.iter().all(|t| t.is_finite()).then_some(v)
}
