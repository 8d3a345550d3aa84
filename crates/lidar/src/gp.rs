//! The ground-profile seam: [`GroundFit`] fits z(r) along one azimuth segment. [`Igpr`] puts
//! curb-gp's iGPR behind it with fixed, pre-trained θ, as the paper runs it on LiDAR segments
//! (zero prior mean on the detrended profile, sparse support vectors, test set near the support
//! range, inlier rule Cᵢᵢ ≤ t_m and |y − m|/√Cᵢᵢ ≤ t_d); [`IgprSettings`] are its user settings.

pub use curb_gp::Theta;

/// Fits a 1-D ground profile z(r) to a segment's lowest points.
///
/// `r` (metres, ascending) and `z` (metres, detrended by the caller's robust line, so a zero-mean
/// prior is right) are the segment's points, `init` the initial training set. On success the
/// profile is written at `query` radii into `out` and the final inlier mask is returned.
pub trait GroundFit: Sync {
    /// Fit and predict; `None` when no profile can be fitted (too few inliers).
    fn fit_predict(
        &self,
        r: &[f64],
        z: &[f64],
        init: &[bool],
        query: &[f64],
        out: &mut [f64],
    ) -> Option<Vec<bool>>;
}

/// The θ pre-trained for road profiles of synthetic HDL-64E scans: σf 0.1 m, l 10 m, σn 0.012 m.
pub const ROAD_THETA: Theta = Theta::new(0.1, 10.0, 0.012);

/// iGPR settings with a fixed (pre-trained) θ.
///
/// | Name | Default | Purpose | Range |
/// |---|---|---|---|
/// | `theta` | σf 0.1 m, l 10 m, σn 0.012 m ([`ROAD_THETA`]) | SE kernel | > 0 |
/// | `t_m` | 0.01 m² | max predictive variance of an inlier | > 0 |
/// | `t_d` | 2.0 | max normalised residual of an inlier | > 0 |
/// | `l_e` | 4.0 m | test set reaches this far beyond the support range | ≥ 0 |
/// | `ls` | 1.0 m | sparse-support-vector lattice | > 0 |
/// | `max_iter` | 12 | iteration cap | ≥ 1 |
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IgprSettings {
    /// Kernel hyper-parameters.
    pub theta: Theta,
    /// Variance threshold t_m, m².
    pub t_m: f64,
    /// Normalised-residual threshold t_d.
    pub t_d: f64,
    /// Test-set reach l_e, metres.
    pub l_e: f64,
    /// SSV lattice resolution L_s, metres.
    pub ls: f64,
    /// Maximum iterations.
    pub max_iter: usize,
}

impl Default for IgprSettings {
    fn default() -> Self {
        IgprSettings {
            theta: ROAD_THETA,
            t_m: 0.01,
            t_d: 2.0,
            l_e: 4.0,
            ls: 1.0,
            max_iter: 12,
        }
    }
}

/// curb-gp's iGPR behind the [`GroundFit`] seam, configured from [`IgprSettings`].
#[derive(Debug, Clone)]
pub struct Igpr {
    params: curb_gp::IgprValidParams,
}

impl Igpr {
    /// Build from the settings; fails when curb-gp rejects a value.
    pub fn new(s: &IgprSettings) -> crate::Result<Self> {
        let params = curb_gp::IgprParams::default()
            .fixed_theta(s.theta)
            .ssv_resolution(s.ls)
            .test_extension(s.l_e)
            .t_m(s.t_m)
            .t_d(s.t_d)
            .max_iterations(s.max_iter)
            .min_points(2)
            .prior_mean(curb_gp::PriorMean::Zero)
            .profile_points(0)
            .check()
            .map_err(|e| curb_config::ConfigError::new("igpr", e.to_string()))?;
        Ok(Igpr { params })
    }
}

impl GroundFit for Igpr {
    fn fit_predict(
        &self,
        r: &[f64],
        z: &[f64],
        init: &[bool],
        query: &[f64],
        out: &mut [f64],
    ) -> Option<Vec<bool>> {
        let fit = self.params.fit_with_initial(r, z, init).ok()?;
        let m = fit.predict_mean(query);
        out.iter_mut().zip(m).for_each(|(o, v)| *o = v);
        Some(fit.inliers)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    /// Road (flat, zero) from 4 m to 8 m, then a 0.15 m raised sidewalk to 18.5 m, every 0.5 m;
    /// the initial training set is the road below 6 m.
    fn step_profile() -> (Vec<f64>, Vec<f64>, Vec<bool>) {
        let r: Vec<f64> = (0..30).map(|i| 4.0 + i as f64 * 0.5).collect();
        let z = r
            .iter()
            .map(|&v| if v > 8.0 { 0.15 } else { 0.0 })
            .collect();
        let init = r.iter().map(|&v| v < 6.0).collect();
        (r, z, init)
    }

    #[test]
    fn igpr_rejects_a_step_outlier_run() {
        let (r, z, init) = step_profile();
        let q = [5.0, 7.0];
        let mut out = [9.0; 2];
        let m = Igpr::new(&IgprSettings::default())
            .unwrap()
            .fit_predict(&r, &z, &init, &q, &mut out)
            .unwrap();
        assert!(m.iter().zip(&r).all(|(&i, &v)| i == (v <= 8.0)), "{m:?}");
        assert!(out.iter().all(|v| v.abs() < 0.01), "{out:?}");
    }

    #[test]
    fn settings_reach_the_fit() {
        // σn far above the 0.15 m step makes the sidewalk look like noise: every point an inlier.
        let (r, z, init) = step_profile();
        let mut out = [0.0; 1];
        let s = IgprSettings {
            theta: Theta::new(0.1, 10.0, 0.3),
            t_m: 1.0,
            ..IgprSettings::default()
        };
        let m = Igpr::new(&s)
            .unwrap()
            .fit_predict(&r, &z, &init, &[5.0], &mut out)
            .unwrap();
        assert!(m.iter().all(|&i| i), "{m:?}");
    }

    #[test]
    fn bad_settings_are_rejected() {
        let s = IgprSettings {
            t_d: -1.0,
            ..IgprSettings::default()
        };
        assert!(Igpr::new(&s).is_err());
    }
}
