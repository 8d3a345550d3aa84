//! The ground-profile seam: [`GroundFit`] fits z(r) along one azimuth segment. [`LocalIgpr`] is a
//! small self-contained iGPR (SE-kernel GP via Cholesky, sparse support vectors, test set near
//! the support range, inlier rule Cᵢᵢ ≤ t_m and |y − m|/√Cᵢᵢ ≤ t_d) with fixed, pre-trained θ,
//! as the paper runs it on LiDAR segments; curb-igpr's implementation plugs in through the same
//! trait.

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

/// Squared-exponential kernel hyper-parameters θ = (σf, l, σn).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Theta {
    /// Signal standard deviation σf, metres.
    pub sigma_f: f64,
    /// Characteristic length l, metres.
    pub length: f64,
    /// Noise standard deviation σn, metres.
    pub sigma_n: f64,
}

impl Default for Theta {
    /// Pre-trained for road profiles of synthetic HDL-64E scans (see the crate note).
    fn default() -> Self {
        Theta {
            sigma_f: 0.1,
            length: 10.0,
            sigma_n: 0.012,
        }
    }
}

/// A fitted GP posterior on a training set.
#[derive(Debug, Clone)]
pub struct GpFit {
    theta: Theta,
    x: Vec<f64>,
    alpha: Vec<f64>,
    chol: Vec<f64>,
}

impl GpFit {
    fn k(&self, a: f64, b: f64) -> f64 {
        let d = a - b;
        self.theta.sigma_f.powi(2) * (-d * d / (2.0 * self.theta.length.powi(2))).exp()
    }

    /// Fit on (x, y) with fixed θ; `None` when the kernel matrix is not positive definite or empty.
    pub fn fit(theta: Theta, x: &[f64], y: &[f64]) -> Option<Self> {
        let n = x.len();
        if n == 0 || y.len() != n {
            return None;
        }
        let mut g = GpFit {
            theta,
            x: x.to_vec(),
            alpha: vec![0.0; n],
            chol: vec![0.0; n * n],
        };
        let noise = theta.sigma_n.powi(2);
        let l = &mut g.chol;
        for i in 0..n {
            for j in 0..=i {
                let mut s = {
                    let d = x[i] - x[j];
                    theta.sigma_f.powi(2) * (-d * d / (2.0 * theta.length.powi(2))).exp()
                } + if i == j { noise } else { 0.0 };
                for k in 0..j {
                    s -= l[i * n + k] * l[j * n + k];
                }
                if i == j {
                    if s <= 0.0 {
                        return None;
                    }
                    l[i * n + i] = s.sqrt();
                } else {
                    l[i * n + j] = s / l[j * n + j];
                }
            }
        }
        // alpha = K⁻¹ y by two triangular solves.
        let mut a = y.to_vec();
        for i in 0..n {
            let mut s = a[i];
            for k in 0..i {
                s -= l[i * n + k] * a[k];
            }
            a[i] = s / l[i * n + i];
        }
        for i in (0..n).rev() {
            let mut s = a[i];
            for k in i + 1..n {
                s -= l[k * n + i] * a[k];
            }
            a[i] = s / l[i * n + i];
        }
        g.alpha = a;
        Some(g)
    }

    /// Posterior mean at `xs`.
    pub fn mean(&self, xs: f64) -> f64 {
        self.x
            .iter()
            .zip(&self.alpha)
            .map(|(&xi, &a)| self.k(xs, xi) * a)
            .sum()
    }

    /// Posterior mean and predictive variance of an observation y* (noise included) at `xs`.
    pub fn predict(&self, xs: f64, scratch: &mut Vec<f64>) -> (f64, f64) {
        let n = self.x.len();
        scratch.clear();
        scratch.extend(self.x.iter().map(|&xi| self.k(xs, xi)));
        let m = scratch.iter().zip(&self.alpha).map(|(k, a)| k * a).sum();
        // v = L⁻¹ k*, var = k** − vᵀv.
        let l = &self.chol;
        let mut vv = 0.0;
        for i in 0..n {
            let mut s = scratch[i];
            for k in 0..i {
                s -= l[i * n + k] * scratch[k];
            }
            let v = s / l[i * n + i];
            scratch[i] = v;
            vv += v * v;
        }
        let var = self.theta.sigma_f.powi(2) + self.theta.sigma_n.powi(2) - vv;
        (m, var.max(self.theta.sigma_n.powi(2)))
    }
}

/// iGPR settings with a fixed (pre-trained) θ.
///
/// | Name | Default | Purpose | Range |
/// |---|---|---|---|
/// | `theta` | σf 0.1 m, l 10 m, σn 0.012 m | SE kernel | > 0 |
/// | `t_m` | 0.01 m² | max predictive variance of an inlier | > 0 |
/// | `t_d` | 2.0 | max normalised residual of an inlier | > 0 |
/// | `l_e` | 4.0 m | test set reaches this far beyond the support range | ≥ 0 |
/// | `ls` | 1.0 m | sparse-support-vector lattice | > 0 |
/// | `max_iter` | 12 | iteration cap | ≥ 1 |
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LocalIgpr {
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

impl Default for LocalIgpr {
    fn default() -> Self {
        LocalIgpr {
            theta: Theta::default(),
            t_m: 0.01,
            t_d: 2.0,
            l_e: 4.0,
            ls: 1.0,
            max_iter: 12,
        }
    }
}

impl LocalIgpr {
    /// Sparse support vectors of the points where `mask` is set: per lattice cell of width `ls`,
    /// the real point nearest the cell centroid. `x` must be ascending.
    fn ssv(&self, x: &[f64], y: &[f64], mask: &[bool], sx: &mut Vec<f64>, sy: &mut Vec<f64>) {
        sx.clear();
        sy.clear();
        let mut i = 0;
        let n = x.len();
        while i < n {
            if !mask[i] {
                i += 1;
                continue;
            }
            let cell = (x[i] / self.ls).floor();
            let mut j = i;
            let (mut cx, mut cy, mut c) = (0.0, 0.0, 0.0);
            while j < n && (x[j] / self.ls).floor() == cell {
                if mask[j] {
                    cx += x[j];
                    cy += y[j];
                    c += 1.0;
                }
                j += 1;
            }
            let (cx, cy) = (cx / c, cy / c);
            let mut best = i;
            let mut bd = f64::MAX;
            for k in i..j {
                if mask[k] {
                    let d = (x[k] - cx).powi(2) + (y[k] - cy).powi(2);
                    if d < bd {
                        bd = d;
                        best = k;
                    }
                }
            }
            sx.push(x[best]);
            sy.push(y[best]);
            i = j;
        }
    }
}

impl GroundFit for LocalIgpr {
    fn fit_predict(
        &self,
        r: &[f64],
        z: &[f64],
        init: &[bool],
        query: &[f64],
        out: &mut [f64],
    ) -> Option<Vec<bool>> {
        let n = r.len();
        let mut mask = init.to_vec();
        let (mut sx, mut sy) = (Vec::new(), Vec::new());
        let mut scratch = Vec::new();
        let mut fit = None;
        for _ in 0..self.max_iter {
            self.ssv(r, z, &mask, &mut sx, &mut sy);
            if sx.len() < 2 {
                return None;
            }
            let g = GpFit::fit(self.theta, &sx, &sy)?;
            let (t0, t1) = (sx[0] - self.l_e, sx[sx.len() - 1] + self.l_e);
            let mut next = vec![false; n];
            for i in 0..n {
                if r[i] < t0 || r[i] > t1 {
                    continue;
                }
                let (m, c) = g.predict(r[i], &mut scratch);
                next[i] = c <= self.t_m && (z[i] - m).abs() / c.sqrt() <= self.t_d;
            }
            let done = next == mask;
            mask = next;
            fit = Some(g);
            if done {
                break;
            }
        }
        let g = fit?;
        for (o, &q) in out.iter_mut().zip(query) {
            *o = g.mean(q);
        }
        Some(mask)
    }
}

/// curb-igpr's iGPR behind the [`GroundFit`] seam, configured like [`LocalIgpr`] (fixed θ, zero
/// prior mean on the detrended profile, the same SSV lattice, l_e, t_m, t_d).
#[derive(Debug, Clone)]
pub struct CoreIgpr {
    params: curb_igpr::IgprValidParams,
}

impl CoreIgpr {
    /// Build from the local settings; fails when curb-igpr rejects a value.
    pub fn new(s: &LocalIgpr) -> crate::Result<Self> {
        let t = s.theta;
        let params = curb_igpr::IgprParams::default()
            .fixed_theta(curb_igpr::Theta::new(t.sigma_f, t.length, t.sigma_n))
            .ssv_resolution(s.ls)
            .test_extension(s.l_e)
            .t_m(s.t_m)
            .t_d(s.t_d)
            .max_iterations(s.max_iter)
            .min_points(2)
            .prior_mean(curb_igpr::PriorMean::Zero)
            .profile_points(0)
            .check()
            .map_err(|e| crate::Error::Param {
                name: "igpr",
                reason: e.to_string(),
            })?;
        Ok(CoreIgpr { params })
    }
}

impl GroundFit for CoreIgpr {
    fn fit_predict(
        &self,
        r: &[f64],
        z: &[f64],
        init: &[bool],
        query: &[f64],
        out: &mut [f64],
    ) -> Option<Vec<bool>> {
        let fit = self.params.fit_with_initial(r, z, init).ok()?;
        let (m, _) = fit.predict(query);
        out.iter_mut().zip(m).for_each(|(o, v)| *o = v);
        Some(fit.inliers)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn gp_interpolates_a_smooth_curve() {
        let x: Vec<f64> = (0..20).map(|i| i as f64 * 0.5).collect();
        let y: Vec<f64> = x.iter().map(|v| 0.1 * (v / 3.0).sin()).collect();
        let g = GpFit::fit(
            Theta {
                sigma_f: 0.3,
                length: 4.0,
                sigma_n: 0.005,
            },
            &x,
            &y,
        )
        .unwrap();
        let mut s = Vec::new();
        let (m, v) = g.predict(4.25, &mut s);
        assert!((m - 0.1 * (4.25f64 / 3.0).sin()).abs() < 0.005, "{m}");
        assert!(v < 0.001);
    }

    #[test]
    fn igpr_rejects_a_step_outlier_run() {
        // Road (flat, zero) to 8 m, then a 0.15 m raised sidewalk.
        let r: Vec<f64> = (0..30).map(|i| 4.0 + i as f64 * 0.5).collect();
        let z: Vec<f64> = r
            .iter()
            .map(|&v| if v > 8.0 { 0.15 } else { 0.0 })
            .collect();
        let init: Vec<bool> = r.iter().map(|&v| v < 6.0).collect();
        let q = [5.0, 7.0];
        let mut out = [9.0; 2];
        let m = LocalIgpr::default()
            .fit_predict(&r, &z, &init, &q, &mut out)
            .unwrap();
        assert!(m.iter().zip(&r).all(|(&i, &v)| i == (v <= 8.0)), "{m:?}");
        assert!(out.iter().all(|v| v.abs() < 0.01), "{out:?}");
    }
}
