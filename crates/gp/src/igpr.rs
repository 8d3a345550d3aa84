//! The iterative GPR loop (paper §2, Fig. 2): initial training set → sparse support vectors →
//! GP fit → test set near the SSV range → inlier test → repeat until the inlier set is stable.
//!
//! ```
//! use curb_gp::{IgprParams, Theta};
//! // 30 points on a gentle slope, three of them spurious returns 0.3 above it.
//! let x: Vec<f64> = (0..30).map(|i| i as f64 * 0.1).collect();
//! let mut y: Vec<f64> = x.iter().map(|v| 0.05 * v).collect();
//! for i in [4, 15, 22] { y[i] += 0.3; }
//! let fit = IgprParams::default()
//!     .fixed_theta(Theta::new(0.05, 1.0, 0.01))
//!     .check()?
//!     .fit(&x, &y)?;
//! assert_eq!(fit.inliers.iter().filter(|&&b| !b).count(), 3);
//! Ok::<(), curb_gp::Error>(())
//! ```
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::gp::{GpFit, GpParams, GpValidParams, Theta, ThetaBounds, check_data};
use crate::optimize::Optimizer;
use crate::robust::{Line, Rotation2, dbscan, huber_line};

/// How the initial training set T₀ is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum InitialSet {
    /// Huber-loss line fit (eq. 15, IRLS); T₀ = points within `init_threshold` robust scales
    /// of the line.
    Huber,
    /// DBSCAN on (x, y); T₀ = the largest cluster.
    Dbscan {
        /// Neighbourhood radius, units of x and y (> 0).
        eps: f64,
        /// Points within `eps` (itself included) that make a core point (≥ 1).
        min_pts: usize,
    },
    /// Every point.
    All,
}

/// The prior mean the GP is fitted around.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum PriorMean {
    /// Zero mean (the paper's choice; the GP reverts to 0 far from the data).
    Zero,
    /// A Huber line through the current support vectors, refitted each iteration: far from the
    /// data the profile follows the ground's trend instead of dropping to 0.
    Line,
}

/// iGPR parameters; [`IgprParams::check`] validates them into [`IgprValidParams`]. Lengths are
/// in the units of x, heights in the units of y (metres for ground profiles).
///
/// | Name | Default | Purpose | Range |
/// |---|---|---|---|
/// | `theta` | σf 0.1, l 1, σn 0.02 | kernel θ: the fixed value ([`IgprParams::fixed_theta`]) or the first start of learning | each > 0, finite |
/// | `learn` | true | re-learn θ on the support vectors every iteration (off with `fixed_theta`) | — |
/// | `bounds` | σf [1e-3, 10], l [0.05, 100], σn [5e-3, 1] | box on θ while learning; the σn floor stops the inlier test from shrinking onto the training set | 0 < min < max |
/// | `optimizer` | BFGS | quasi-Newton method on ln θ | BFGS, L-BFGS |
/// | `restarts` | 1 | extra seeded random starts per learning | 0..=100 |
/// | `seed` | 0 | seed of the restarts | any |
/// | `initial` | Huber | how T₀ is chosen | Huber, DBSCAN, All |
/// | `huber_k` | 1.345 | Huber threshold in robust scales (IRLS) | > 0 |
/// | `init_threshold` | 2.5 | T₀ = points within this many robust scales of the Huber line | > 0 |
/// | `init_min_scale` | 0.01 | floor of the robust scale (units of y), so a perfect line keeps its noisy neighbours | > 0 |
/// | `ssv_resolution` (Ls) | 0.1 | lattice cell size for sparse support vectors; 0 = use every training point | ≥ 0 |
/// | `test_extension` (l_e) | 0.5 | test set = points within l_e (units of x) of the SSV x-range; others are outliers this round | ≥ 0 |
/// | `t_m` | 0.01 | max predictive variance Cᵢᵢ (units of y²) of an inlier (eq. 11) | > 0 |
/// | `t_d` | 3.0 | max normalised residual \|y − m\|/√Cᵢᵢ of an inlier (eq. 12) | > 0 |
/// | `max_iterations` | 20 | stop after this many rounds even if the inlier set still changes | ≥ 1 |
/// | `min_points` | 3 | fewest points (and inliers) the fit accepts | ≥ 1 |
/// | `prior_mean` | Line | mean function under the GP | Zero, Line |
/// | `pca` | false | rotate the points to their principal-axis frame first (near-vertical shapes) | — |
/// | `profile_points` | 64 | grid size of [`IgprFit::profile`] over the x-range of the data; 0 = none | 0..=100000 |
/// | `max_jitter` | 1e-6 | largest relative diagonal jitter when the Cholesky fails | [0, 1) |
#[derive(Debug, Clone, PartialEq)]
pub struct IgprParams {
    theta: Theta,
    learn: bool,
    bounds: ThetaBounds,
    optimizer: Optimizer,
    restarts: usize,
    seed: u64,
    initial: InitialSet,
    huber_k: f64,
    init_threshold: f64,
    init_min_scale: f64,
    ssv_resolution: f64,
    test_extension: f64,
    t_m: f64,
    t_d: f64,
    max_iterations: usize,
    min_points: usize,
    prior_mean: PriorMean,
    pca: bool,
    profile_points: usize,
    max_jitter: f64,
}

impl Default for IgprParams {
    fn default() -> Self {
        IgprParams {
            theta: Theta::new(0.1, 1.0, 0.02),
            learn: true,
            bounds: ThetaBounds {
                sigma_f: (1e-3, 10.0),
                length: (0.05, 100.0),
                sigma_n: (5e-3, 1.0),
            },
            optimizer: Optimizer::Bfgs,
            restarts: 1,
            seed: 0,
            initial: InitialSet::Huber,
            huber_k: 1.345,
            init_threshold: 2.5,
            init_min_scale: 0.01,
            ssv_resolution: 0.1,
            test_extension: 0.5,
            t_m: 0.01,
            t_d: 3.0,
            max_iterations: 20,
            min_points: 3,
            prior_mean: PriorMean::Line,
            pca: false,
            profile_points: 64,
            max_jitter: 1e-6,
        }
    }
}

macro_rules! setter {
    ($(#[$doc:meta] $name:ident: $ty:ty),* $(,)?) => {
        $(#[$doc] pub fn $name(mut self, v: $ty) -> Self { self.$name = v; self })*
    };
}

impl IgprParams {
    /// Use a fixed, pre-trained θ (no learning: the fast path, paper §3.2.5).
    pub fn fixed_theta(mut self, theta: Theta) -> Self {
        self.theta = theta;
        self.learn = false;
        self
    }
    /// Learn θ every iteration, starting from `start`.
    pub fn learn_theta(mut self, start: Theta) -> Self {
        self.theta = start;
        self.learn = true;
        self
    }
    setter! {
        /// Bounds on θ while learning.
        bounds: ThetaBounds,
        /// Quasi-Newton method.
        optimizer: Optimizer,
        /// Extra random starts per learning.
        restarts: usize,
        /// Seed of the restarts.
        seed: u64,
        /// How T₀ is chosen.
        initial: InitialSet,
        /// Huber threshold in robust scales.
        huber_k: f64,
        /// T₀ threshold in robust scales.
        init_threshold: f64,
        /// Floor of the robust scale, units of y.
        init_min_scale: f64,
        /// SSV lattice resolution Ls (0 = off).
        ssv_resolution: f64,
        /// Test-set extension l_e beyond the SSV range.
        test_extension: f64,
        /// Variance threshold t_m (eq. 11).
        t_m: f64,
        /// Normalised-residual threshold t_d (eq. 12).
        t_d: f64,
        /// Most iterations.
        max_iterations: usize,
        /// Fewest points and inliers.
        min_points: usize,
        /// Prior mean function.
        prior_mean: PriorMean,
        /// PCA rotation to a horizontal frame.
        pca: bool,
        /// Profile grid size.
        profile_points: usize,
        /// Largest relative diagonal jitter.
        max_jitter: f64,
    }

    /// Validate every parameter (typed error naming the first bad one).
    pub fn check(self) -> Result<IgprValidParams> {
        let pos = |name: &'static str, v: f64| -> Result<()> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::InvalidHyperParameter {
                    name,
                    value: v,
                    reason: "must be finite and > 0",
                })
            }
        };
        let nonneg = |name: &'static str, v: f64| -> Result<()> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(Error::InvalidHyperParameter {
                    name,
                    value: v,
                    reason: "must be finite and >= 0",
                })
            }
        };
        pos("huber_k", self.huber_k)?;
        pos("init_threshold", self.init_threshold)?;
        pos("init_min_scale", self.init_min_scale)?;
        nonneg("ssv_resolution", self.ssv_resolution)?;
        nonneg("test_extension", self.test_extension)?;
        pos("t_m", self.t_m)?;
        pos("t_d", self.t_d)?;
        if let InitialSet::Dbscan { eps, min_pts } = self.initial {
            pos("initial.eps", eps)?;
            if min_pts == 0 {
                return Err(Error::InvalidHyperParameter {
                    name: "initial.min_pts",
                    value: 0.0,
                    reason: "must be >= 1",
                });
            }
        }
        for (name, v) in [
            ("max_iterations", self.max_iterations),
            ("min_points", self.min_points),
        ] {
            if v == 0 {
                return Err(Error::InvalidHyperParameter {
                    name,
                    value: 0.0,
                    reason: "must be >= 1",
                });
            }
        }
        if self.profile_points > 100_000 {
            return Err(Error::InvalidHyperParameter {
                name: "profile_points",
                value: self.profile_points as f64,
                reason: "must be <= 100000",
            });
        }
        let gp = GpParams::new(self.theta)
            .learn(self.learn)
            .bounds(self.bounds)
            .optimizer(self.optimizer)
            .restarts(self.restarts)
            .seed(self.seed)
            .max_jitter(self.max_jitter)
            .allow_duplicate_x(true)
            .check()?;
        Ok(IgprValidParams { p: self, gp })
    }
}

/// The iGPR profile sampled on a regular grid (in the fit frame: rotated when PCA is on).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Profile {
    /// Grid abscissae, ascending.
    pub x: Vec<f64>,
    /// Posterior mean (prior mean included).
    pub mean: Vec<f64>,
    /// Posterior latent variance Var\[f\] (add σn² for a new observation's variance).
    pub var: Vec<f64>,
}

/// Result of an iGPR fit.
#[derive(Debug, Clone)]
pub struct IgprFit {
    /// Inlier flag per input point (the ground / road points).
    pub inliers: Vec<bool>,
    /// Whether each point was in the last test set (near the SSV range); untested points are
    /// outliers.
    pub tested: Vec<bool>,
    /// θ of the final GP.
    pub theta: Theta,
    /// Rounds run (1 = the first inlier test already matched T₀... or max reached).
    pub iterations: usize,
    /// True when the inlier set stopped changing before `max_iterations`.
    pub converged: bool,
    /// Number of sparse support vectors in the final GP.
    pub n_support: usize,
    /// Profile on a grid over the data's x-range (empty when `profile_points` = 0).
    pub profile: Profile,
    /// PCA frame, when it was asked for; `predict` then takes rotated abscissae u.
    pub rotation: Option<Rotation2>,
    gp: GpFit,
    mean_line: Option<Line>,
    t_m: f64,
    t_d: f64,
    /// Abscissae of the points fitted (in the fit's frame).
    x_fit: Vec<f64>,
    /// Indices (into `x_fit`) of the final GP's support vectors.
    support: Vec<usize>,
    /// Kernel values between the points fitted, row-major, when θ was fixed.
    gram: Option<Vec<f64>>,
}

impl IgprFit {
    #[inline]
    fn prior(&self, x: f64) -> f64 {
        self.mean_line.map_or(0.0, |l| l.at(x))
    }

    /// Posterior mean (prior mean included) and latent variance Var\[f\] at each abscissa (units
    /// of y and y²; rotated frame when PCA is on).
    pub fn predict(&self, xs: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let (mut m, v) = self.gp.predict(xs);
        for (mi, &x) in m.iter_mut().zip(xs) {
            *mi += self.prior(x);
        }
        (m, v)
    }

    /// Posterior mean (prior mean included) at each abscissa: the first half of
    /// [`IgprFit::predict`], bit for bit, without computing the variance.
    pub fn predict_mean(&self, xs: &[f64]) -> Vec<f64> {
        let mut m = self.gp.predict_mean(xs);
        for (mi, &x) in m.iter_mut().zip(xs) {
            *mi += self.prior(x);
        }
        m
    }

    /// Mean and predictive variance Var\[f\] + σn² at one abscissa; `scratch` avoids allocation.
    pub fn predict_one(&self, x: f64, scratch: &mut Vec<f64>) -> (f64, f64) {
        let (m, v) = self.gp.predict_one(x, scratch);
        let sn = self.theta.sigma_n;
        (m + self.prior(x), v + sn * sn)
    }

    /// [`IgprFit::predict_one`] at the `i`-th of the points the fit was given (its abscissa in
    /// the fit's frame), bit for bit, from the kernel values the fit already computed when θ
    /// was fixed. Panics when `i` is not below the number of points fitted.
    pub fn predict_at_point(&self, i: usize, scratch: &mut Vec<f64>) -> (f64, f64) {
        let x = self.x_fit[i];
        let (m, v) = predict_point(&self.gp, self.gram.as_deref(), &self.support, i, x, scratch);
        let sn = self.theta.sigma_n;
        (m + self.prior(x), v + sn * sn)
    }

    /// Whether a new point (x, y) passes the inlier test (eqs. 11–12) against this profile.
    pub fn is_inlier_at(&self, x: f64, y: f64, scratch: &mut Vec<f64>) -> bool {
        let (m, c) = self.predict_one(x, scratch);
        c <= self.t_m && (y - m).abs() <= self.t_d * c.sqrt()
    }

    /// The underlying GP (fitted on the support vectors, around the prior mean).
    pub fn gp(&self) -> &GpFit {
        &self.gp
    }

    /// The prior-mean line, when [`PriorMean::Line`] was used.
    pub fn mean_line(&self) -> Option<Line> {
        self.mean_line
    }
}

/// Validated iGPR parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct IgprValidParams {
    p: IgprParams,
    gp: GpValidParams,
}

impl IgprValidParams {
    /// The (first) θ.
    pub fn theta(&self) -> Theta {
        self.p.theta
    }

    /// Run iGPR on the points (x, y); the initial set comes from the `initial` parameter.
    pub fn fit(&self, x: &[f64], y: &[f64]) -> Result<IgprFit> {
        self.fit_inner(x, y, None)
    }

    /// Run iGPR from a caller-chosen initial training set (`initial[i]` = point i is in T₀),
    /// e.g. points near the expected ground height.
    pub fn fit_with_initial(&self, x: &[f64], y: &[f64], initial: &[bool]) -> Result<IgprFit> {
        if initial.len() != x.len() {
            return Err(Error::LengthMismatch {
                what: "points and initial mask",
                left: x.len(),
                right: initial.len(),
            });
        }
        self.fit_inner(x, y, Some(initial))
    }

    fn initial_mask(&self, x: &[f64], y: &[f64]) -> Vec<bool> {
        let p = &self.p;
        match p.initial {
            InitialSet::All => vec![true; x.len()],
            InitialSet::Huber => {
                let line = huber_line(x, y, p.huber_k, p.init_min_scale);
                let thr = p.init_threshold * line.scale.max(p.init_min_scale);
                x.iter()
                    .zip(y)
                    .map(|(&xi, &yi)| (yi - line.at(xi)).abs() <= thr)
                    .collect()
            }
            InitialSet::Dbscan { eps, min_pts } => {
                let labels = dbscan(x, y, eps, min_pts);
                let n_clusters = labels.iter().flatten().max().map_or(0, |m| m + 1);
                let mut counts = vec![0usize; n_clusters];
                for c in labels.iter().flatten() {
                    counts[*c] += 1;
                }
                let best = (0..n_clusters).max_by_key(|&c| (counts[c], usize::MAX - c));
                labels.iter().map(|l| l.is_some() && *l == best).collect()
            }
        }
    }

    /// Sparse support vectors of the training indices `train` (paper §2.2.3): lattice cells of
    /// size Ls, centroid per non-empty cell, nearest training point to each centroid.
    fn support(&self, x: &[f64], y: &[f64], train: &[usize], out: &mut Vec<usize>) {
        out.clear();
        let ls = self.p.ssv_resolution;
        if ls == 0.0 || train.len() <= 1 {
            out.extend_from_slice(train);
            return;
        }
        let cell = |i: usize| ((x[i] / ls).floor() as i64, (y[i] / ls).floor() as i64);
        // Each point's cell computed once; the stable sort keeps the points of a cell in
        // `train` order.
        let mut cells: Vec<((i64, i64), usize)> = train.iter().map(|&i| (cell(i), i)).collect();
        cells.sort_by_key(|&(c, _)| c);
        let order: Vec<usize> = cells.iter().map(|&(_, i)| i).collect();
        let mut s = 0;
        while s < order.len() {
            let c = cells[s].0;
            let mut e = s + 1;
            while e < order.len() && cells[e].0 == c {
                e += 1;
            }
            let k = (e - s) as f64;
            let gx = order[s..e].iter().map(|&i| x[i]).sum::<f64>() / k;
            let gy = order[s..e].iter().map(|&i| y[i]).sum::<f64>() / k;
            let mut best = order[s];
            let mut bd = f64::INFINITY;
            for &i in train {
                let d = (x[i] - gx).powi(2) + (y[i] - gy).powi(2);
                if d < bd {
                    bd = d;
                    best = i;
                }
            }
            out.push(best);
            s = e;
        }
        out.sort_unstable();
        out.dedup();
    }

    fn fit_inner(&self, x0: &[f64], y0: &[f64], initial: Option<&[bool]>) -> Result<IgprFit> {
        let p = &self.p;
        check_data(x0, y0, p.min_points, true)?;
        let n = x0.len();
        let rotation = p.pca.then(|| Rotation2::pca(x0, y0));
        let (xr, yr): (Vec<f64>, Vec<f64>) = match rotation {
            Some(r) => (0..n).map(|i| r.forward(x0[i], y0[i])).unzip(),
            None => (x0.to_vec(), y0.to_vec()),
        };
        let (x, y) = (&xr[..], &yr[..]);
        let mut mask = match initial {
            Some(m) => m.to_vec(),
            None => self.initial_mask(x, y),
        };
        let n0 = mask.iter().filter(|&&b| b).count();
        if n0 < p.min_points {
            return Err(Error::TooFewPoints {
                got: n0,
                need: p.min_points,
            });
        }
        let mut train = Vec::with_capacity(n);
        let mut ssv = Vec::with_capacity(n);
        let mut xs = Vec::with_capacity(n);
        let mut ys = Vec::with_capacity(n);
        let mut scratch = Vec::with_capacity(n);
        let mut tested = vec![false; n];
        let mut next = vec![false; n];
        let mut gp_params = self.gp.clone();
        // At a fixed θ every round fits and tests on the same points: their kernel values are
        // computed once (k is symmetric bit for bit, so the fits are the same).
        let gram: Option<Vec<f64>> = (!self.gp.learns()).then(|| {
            let theta = self.gp.theta();
            let mut g = vec![0.0; n * n];
            for i in 0..n {
                for j in 0..i {
                    let v = theta.k(x[i], x[j]);
                    g[i * n + j] = v;
                    g[j * n + i] = v;
                }
                g[i * n + i] = theta.k(x[i], x[i]);
            }
            g
        });
        let mut best: Option<(GpFit, Option<Line>, Vec<usize>)> = None;
        let mut iterations = 0;
        let mut converged = false;
        for it in 1..=p.max_iterations {
            iterations = it;
            train.clear();
            train.extend((0..n).filter(|&i| mask[i]));
            self.support(x, y, &train, &mut ssv);
            xs.clear();
            ys.clear();
            xs.extend(ssv.iter().map(|&i| x[i]));
            ys.extend(ssv.iter().map(|&i| y[i]));
            let line = match p.prior_mean {
                PriorMean::Zero => None,
                PriorMean::Line => Some(huber_line(&xs, &ys, p.huber_k, p.init_min_scale)),
            };
            if let Some(l) = line {
                for (yv, &xv) in ys.iter_mut().zip(&xs) {
                    *yv -= l.at(xv);
                }
            }
            let gp = match &gram {
                Some(g) => gp_params
                    .fit_with_kernel(&xs, &ys, |i, j| g[ssv[i] * n + ssv[j]])
                    .unwrap_or_else(|| gp_params.fit(&xs, &ys))?,
                None => gp_params.fit(&xs, &ys)?,
            };
            if p.learn {
                // Warm-start the next round's learning at this round's optimum.
                gp_params = GpParams::new(gp.theta())
                    .learn(true)
                    .bounds(p.bounds)
                    .optimizer(p.optimizer)
                    .restarts(p.restarts)
                    .seed(p.seed)
                    .max_jitter(p.max_jitter)
                    .allow_duplicate_x(true)
                    .check()?;
            }
            let (lo, hi) = xs
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                    (a.min(v), b.max(v))
                });
            let sn2 = gp.theta().sigma_n * gp.theta().sigma_n;
            for i in 0..n {
                let t = x[i] >= lo - p.test_extension && x[i] <= hi + p.test_extension;
                tested[i] = t;
                next[i] = if t {
                    let (m, v) = predict_point(&gp, gram.as_deref(), &ssv, i, x[i], &mut scratch);
                    let m = m + line.map_or(0.0, |l| l.at(x[i]));
                    let c = v + sn2;
                    c <= p.t_m && (y[i] - m).abs() <= p.t_d * c.sqrt()
                } else {
                    false
                };
            }
            let n_in = next.iter().filter(|&&b| b).count();
            if n_in < p.min_points {
                // Too few survivors: keep the last model and its inlier set.
                if best.is_none() {
                    best = Some((gp, line, ssv.clone()));
                    mask.copy_from_slice(&next);
                }
                break;
            }
            let same = next == mask;
            mask.copy_from_slice(&next);
            best = Some((gp, line, ssv.clone()));
            if same {
                converged = true;
                break;
            }
        }
        let Some((gp, mean_line, support)) = best else {
            return Err(Error::TooFewPoints {
                got: 0,
                need: p.min_points,
            });
        };
        let mut fit = IgprFit {
            inliers: mask,
            tested,
            theta: gp.theta(),
            iterations,
            converged,
            n_support: support.len(),
            profile: Profile::default(),
            rotation,
            gp,
            mean_line,
            t_m: p.t_m,
            t_d: p.t_d,
            x_fit: x.to_vec(),
            support,
            gram,
        };
        if p.profile_points > 0 {
            let (lo, hi) = x
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                    (a.min(v), b.max(v))
                });
            let k = p.profile_points;
            let grid: Vec<f64> = (0..k)
                .map(|j| {
                    if k == 1 {
                        0.5 * (lo + hi)
                    } else {
                        lo + (hi - lo) * j as f64 / (k - 1) as f64
                    }
                })
                .collect();
            let (mean, var) = fit.predict(&grid);
            fit.profile = Profile { x: grid, mean, var };
        }
        Ok(fit)
    }
}

/// Posterior mean and latent variance of `gp`, fitted on the points `support`, at point `i`
/// (abscissa `x`) of the points whose kernel values `gram` holds (row-major, n × n); from θ at
/// `x` without them. The same values either way, bit for bit.
fn predict_point(
    gp: &GpFit,
    gram: Option<&[f64]>,
    support: &[usize],
    i: usize,
    x: f64,
    scratch: &mut Vec<f64>,
) -> (f64, f64) {
    match gram {
        Some(g) => {
            let n = g.len().isqrt();
            gp.predict_one_with(|j| g[i * n + support[j]], scratch)
        }
        None => gp.predict_one(x, scratch),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ground(n: usize) -> (Vec<f64>, Vec<f64>) {
        let x: Vec<f64> = (0..n).map(|i| i as f64 * 0.1).collect();
        let y = x
            .iter()
            .enumerate()
            .map(|(i, v)| 0.02 * v + 0.003 * ((i * 7 % 5) as f64 - 2.0))
            .collect();
        (x, y)
    }

    #[test]
    fn removes_spikes_with_learned_theta() -> Result<()> {
        let (x, mut y) = ground(60);
        let bad = [3, 17, 18, 40, 55];
        for &i in &bad {
            y[i] += if i % 2 == 0 { 0.4 } else { -0.3 };
        }
        let fit = IgprParams::default().check()?.fit(&x, &y)?;
        for i in 0..60 {
            assert_eq!(fit.inliers[i], !bad.contains(&i), "point {i}");
        }
        assert!(fit.converged);
        assert_eq!(fit.profile.x.len(), 64);
        Ok(())
    }

    #[test]
    fn a_fixed_theta_fit_reuses_its_kernel_values_bit_for_bit() -> Result<()> {
        // Fixed θ: the rounds' fits and tests read one Gram matrix of the points; the same
        // predictions computed from θ directly must match it to the bit.
        let (x, mut y) = ground(40);
        for &i in &[5, 6, 21, 33] {
            y[i] += 0.3;
        }
        let fit = IgprParams::default()
            .fixed_theta(Theta::new(0.05, 1.0, 0.01))
            .ssv_resolution(0.25)
            .check()?
            .fit(&x, &y)?;
        assert!(fit.n_support < x.len(), "the support set is a subset");
        let mut scratch = Vec::new();
        for i in 0..x.len() {
            let (m, c) = fit.predict_at_point(i, &mut scratch);
            let (m0, c0) = fit.predict_one(x[i], &mut scratch);
            assert_eq!(
                (m.to_bits(), c.to_bits()),
                (m0.to_bits(), c0.to_bits()),
                "point {i}"
            );
            if fit.converged && fit.tested[i] {
                assert_eq!(fit.inliers[i], fit.is_inlier_at(x[i], y[i], &mut scratch));
            }
        }
        assert!(fit.converged);
        for i in [5, 6, 21, 33] {
            assert!(!fit.inliers[i], "spike {i} is an outlier");
        }
        Ok(())
    }

    #[test]
    fn predict_mean_equals_the_mean_of_predict_bit_for_bit() -> Result<()> {
        // Both of predict's paths: per point (n ≤ 64 or few queries) and the blocked solve.
        for (n, queries) in [(40, 30), (40, 3), (150, 200)] {
            let (x, mut y) = ground(n);
            y[7] += 0.3;
            for learn in [false, true] {
                let p = IgprParams::default().ssv_resolution(0.25);
                let p = if learn {
                    p
                } else {
                    p.fixed_theta(Theta::new(0.05, 1.0, 0.01))
                };
                let fit = p.check()?.fit(&x, &y)?;
                let xs: Vec<f64> = (0..queries).map(|i| -1.0 + 0.11 * i as f64).collect();
                let (m, _) = fit.predict(&xs);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    bits(&fit.predict_mean(&xs)),
                    bits(&m),
                    "n {n}, {queries} queries"
                );
            }
        }
        Ok(())
    }

    #[test]
    fn dbscan_and_pca_options_run() -> Result<()> {
        // A vertical wall of points: PCA turns it horizontal so y = f(x) works.
        let y: Vec<f64> = (0..20).map(|i| i as f64 * 0.05).collect();
        let mut x: Vec<f64> = y.iter().map(|_| 2.0).collect();
        x[10] = 2.5;
        let fit = IgprParams::default()
            .fixed_theta(Theta::new(0.05, 1.0, 0.01))
            .pca(true)
            .initial(InitialSet::Dbscan {
                eps: 0.12,
                min_pts: 3,
            })
            .check()?
            .fit(&x, &y)?;
        assert!(fit.rotation.is_some());
        assert!(!fit.inliers[10]);
        assert_eq!(fit.inliers.iter().filter(|&&b| b).count(), 19);
        Ok(())
    }

    #[test]
    fn rejects_bad_parameters_and_data() {
        let e = IgprParams::default().t_d(0.0).check();
        assert!(matches!(
            e,
            Err(Error::InvalidHyperParameter { name: "t_d", .. })
        ));
        let e = IgprParams::default()
            .fixed_theta(Theta::new(-1.0, 1.0, 0.1))
            .check();
        assert!(matches!(
            e,
            Err(Error::InvalidHyperParameter {
                name: "sigma_f",
                ..
            })
        ));
        let p = IgprParams::default()
            .check()
            .expect("defaults must validate");
        assert!(matches!(
            p.fit(&[0.0, 1.0], &[0.0, 1.0]),
            Err(Error::TooFewPoints { got: 2, need: 3 })
        ));
        assert!(matches!(
            p.fit(&[0.0, 1.0, f64::NAN], &[0.0, 1.0, 2.0]),
            Err(Error::NonFinite { what: "x", .. })
        ));
        assert!(matches!(
            p.fit(&[0.0, 1.0, 2.0], &[0.0, 1.0]),
            Err(Error::LengthMismatch { .. })
        ));
    }
}
