//! Exact 1-D Gaussian process regression with the squared-exponential kernel (paper eqs. 4–9):
//! Cholesky fit (faer), posterior mean and variance, log marginal likelihood and its gradient,
//! and hyper-parameter learning on ln θ (see [`crate::optimize`]).
//!
//! The kernel is k(x, x') = σf² exp(−(x − x')² / 2l²) + σn² δ(x, x') with a zero prior mean —
//! scikit-learn's `ConstantKernel(σf²) * RBF(l) + WhiteKernel(σn²)` with `alpha = 0`,
//! `normalize_y = False`; the parity tests compare against exactly that.
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{cholesky_in_place, cholesky_in_place_scratch};
use faer::{Mat, Par};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::optimize::{self, OptimizeReport, Optimizer};

/// Squared-exponential kernel hyper-parameters θ = {σf, l, σn}, all in the units of y (σf, σn)
/// and x (l).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Theta {
    /// Signal standard deviation σf (> 0), units of y.
    pub sigma_f: f64,
    /// Characteristic length l (> 0), units of x.
    pub length: f64,
    /// Noise standard deviation σn (> 0), units of y.
    pub sigma_n: f64,
}

impl Theta {
    /// θ from its three components (not validated; see [`Theta::validate`]).
    pub const fn new(sigma_f: f64, length: f64, sigma_n: f64) -> Self {
        Theta {
            sigma_f,
            length,
            sigma_n,
        }
    }

    /// Reject zero, negative or non-finite components.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("sigma_f", self.sigma_f),
            ("length", self.length),
            ("sigma_n", self.sigma_n),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::InvalidHyperParameter {
                    name,
                    value: v,
                    reason: "must be finite and > 0",
                });
            }
        }
        Ok(())
    }

    /// [ln σf, ln l, ln σn], the space the optimiser works in.
    pub fn to_log(&self) -> [f64; 3] {
        [self.sigma_f.ln(), self.length.ln(), self.sigma_n.ln()]
    }

    /// Inverse of [`Theta::to_log`].
    pub fn from_log(v: [f64; 3]) -> Self {
        Theta::new(v[0].exp(), v[1].exp(), v[2].exp())
    }

    /// The noise-free part σf² exp(−(a − b)² / 2l²).
    #[inline]
    pub fn k(&self, a: f64, b: f64) -> f64 {
        let d = a - b;
        self.sigma_f * self.sigma_f * (-0.5 * d * d / (self.length * self.length)).exp()
    }
}

impl Default for Theta {
    /// σf = 1, l = 1, σn = 0.1 (a neutral start for learning).
    fn default() -> Self {
        Theta::new(1.0, 1.0, 0.1)
    }
}

/// Box bounds on θ for learning (applied to each component, inclusive).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ThetaBounds {
    /// (min, max) of σf.
    pub sigma_f: (f64, f64),
    /// (min, max) of l.
    pub length: (f64, f64),
    /// (min, max) of σn.
    pub sigma_n: (f64, f64),
}

impl Default for ThetaBounds {
    /// σf ∈ [1e-3, 1e3], l ∈ [1e-3, 1e3], σn ∈ [1e-4, 1e2].
    fn default() -> Self {
        ThetaBounds {
            sigma_f: (1e-3, 1e3),
            length: (1e-3, 1e3),
            sigma_n: (1e-4, 1e2),
        }
    }
}

impl ThetaBounds {
    /// Bounds in ln space, [lo, hi] per component (σf, l, σn).
    pub fn log_box(&self) -> [(f64, f64); 3] {
        [
            (self.sigma_f.0.ln(), self.sigma_f.1.ln()),
            (self.length.0.ln(), self.length.1.ln()),
            (self.sigma_n.0.ln(), self.sigma_n.1.ln()),
        ]
    }

    fn validate(&self) -> Result<()> {
        for (name, (lo, hi)) in [
            ("bounds.sigma_f", self.sigma_f),
            ("bounds.length", self.length),
            ("bounds.sigma_n", self.sigma_n),
        ] {
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo) {
                return Err(Error::InvalidHyperParameter {
                    name,
                    value: lo,
                    reason: "need finite 0 < min < max",
                });
            }
        }
        Ok(())
    }
}

/// Unvalidated GP parameters; [`GpParams::check`] turns them into [`GpValidParams`].
///
/// | Name | Default | Purpose | Range |
/// |---|---|---|---|
/// | `theta` | σf 1, l 1, σn 0.1 | kernel θ; the fixed value, or the first start when learning | each > 0, finite |
/// | `learn` | false | learn θ by maximising the log marginal likelihood | — |
/// | `bounds` | σf, l ∈ [1e-3, 1e3], σn ∈ [1e-4, 1e2] | box on θ while learning | 0 < min < max |
/// | `optimizer` | BFGS | quasi-Newton method (argmin) on ln θ | BFGS or L-BFGS(m ≥ 1) |
/// | `restarts` | 3 | extra random (log-uniform, seeded) starts inside the bounds | 0..=100 |
/// | `seed` | 0 | seed of the restart draws | any |
/// | `max_iters` | 200 | iterations per start (a cap; the tolerances below normally stop a start after 10–30) | ≥ 1 |
/// | `tol_grad` | 1e-5 | a start has converged when the L2 norm of the −lml gradient (optimiser variables) is below this (scikit-learn's L-BFGS-B: `pgtol` 1e-5) | > 0 |
/// | `tol_cost` | 1e-9 | …or when an iteration changes −lml by less than this times max(\|lml(start)\|, 1) (L-BFGS-B: `factr`·ε ≈ 2.2e-9) | > 0 |
/// | `max_jitter` | 1e-6 | largest jitter added to the diagonal, relative to σf² + σn², when the Cholesky fails | [0, 1) |
/// | `allow_duplicate_x` | false | accept repeated x values (otherwise [`Error::DuplicateX`]) | — |
#[derive(Debug, Clone, PartialEq)]
pub struct GpParams {
    theta: Theta,
    learn: bool,
    bounds: ThetaBounds,
    optimizer: Optimizer,
    restarts: usize,
    seed: u64,
    max_iters: u64,
    tol_grad: f64,
    tol_cost: f64,
    max_jitter: f64,
    allow_duplicate_x: bool,
}

impl Default for GpParams {
    fn default() -> Self {
        GpParams {
            theta: Theta::default(),
            learn: false,
            bounds: ThetaBounds::default(),
            optimizer: Optimizer::Bfgs,
            restarts: 3,
            seed: 0,
            max_iters: 200,
            tol_grad: 1e-5,
            tol_cost: 1e-9,
            max_jitter: 1e-6,
            allow_duplicate_x: false,
        }
    }
}

impl GpParams {
    /// Defaults with the given θ (fixed unless [`GpParams::learn`] is set).
    pub fn new(theta: Theta) -> Self {
        GpParams {
            theta,
            ..Default::default()
        }
    }
    /// Set θ (fixed value or first start).
    pub fn theta(mut self, theta: Theta) -> Self {
        self.theta = theta;
        self
    }
    /// Learn θ (true) or keep it fixed (false).
    pub fn learn(mut self, learn: bool) -> Self {
        self.learn = learn;
        self
    }
    /// Bounds on θ while learning.
    pub fn bounds(mut self, bounds: ThetaBounds) -> Self {
        self.bounds = bounds;
        self
    }
    /// The quasi-Newton method.
    pub fn optimizer(mut self, optimizer: Optimizer) -> Self {
        self.optimizer = optimizer;
        self
    }
    /// Extra random starts.
    pub fn restarts(mut self, restarts: usize) -> Self {
        self.restarts = restarts;
        self
    }
    /// Seed of the restart draws.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
    /// Iterations per start.
    pub fn max_iters(mut self, max_iters: u64) -> Self {
        self.max_iters = max_iters;
        self
    }
    /// Gradient-norm tolerance of one start.
    pub fn tol_grad(mut self, tol: f64) -> Self {
        self.tol_grad = tol;
        self
    }
    /// Relative cost-change tolerance of one start.
    pub fn tol_cost(mut self, tol: f64) -> Self {
        self.tol_cost = tol;
        self
    }
    /// Largest relative diagonal jitter.
    pub fn max_jitter(mut self, max_jitter: f64) -> Self {
        self.max_jitter = max_jitter;
        self
    }
    /// Accept repeated x values.
    pub fn allow_duplicate_x(mut self, allow: bool) -> Self {
        self.allow_duplicate_x = allow;
        self
    }

    /// Validate every parameter.
    pub fn check(self) -> Result<GpValidParams> {
        self.theta.validate()?;
        self.bounds.validate()?;
        if let Optimizer::Lbfgs { memory: 0 } = self.optimizer {
            return Err(Error::InvalidHyperParameter {
                name: "optimizer.memory",
                value: 0.0,
                reason: "L-BFGS memory must be >= 1",
            });
        }
        if self.restarts > 100 {
            return Err(Error::InvalidHyperParameter {
                name: "restarts",
                value: self.restarts as f64,
                reason: "must be in 0..=100",
            });
        }
        if self.max_iters == 0 {
            return Err(Error::InvalidHyperParameter {
                name: "max_iters",
                value: 0.0,
                reason: "must be >= 1",
            });
        }
        for (name, v) in [("tol_grad", self.tol_grad), ("tol_cost", self.tol_cost)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::InvalidHyperParameter {
                    name,
                    value: v,
                    reason: "must be finite and > 0",
                });
            }
        }
        if !(self.max_jitter.is_finite() && (0.0..1.0).contains(&self.max_jitter)) {
            return Err(Error::InvalidHyperParameter {
                name: "max_jitter",
                value: self.max_jitter,
                reason: "must be in [0, 1)",
            });
        }
        Ok(GpValidParams(self))
    }
}

/// Validated GP parameters, ready to [`GpValidParams::fit`].
#[derive(Debug, Clone, PartialEq)]
pub struct GpValidParams(GpParams);

impl GpValidParams {
    /// The (first) θ.
    pub fn theta(&self) -> Theta {
        self.0.theta
    }
    /// Whether θ is learned.
    pub fn learns(&self) -> bool {
        self.0.learn
    }

    /// Fit the GP to training data `(x, y)`; learns θ first when asked.
    pub fn fit(&self, x: &[f64], y: &[f64]) -> Result<GpFit> {
        check_data(x, y, 1, self.0.allow_duplicate_x)?;
        let p = &self.0;
        let (theta, report) = if p.learn {
            let r = optimize::learn_theta(
                x,
                y,
                p.theta,
                &p.bounds,
                p.optimizer,
                p.restarts,
                p.seed,
                optimize::Tolerances {
                    max_iters: p.max_iters,
                    grad: p.tol_grad,
                    cost_rel: p.tol_cost,
                },
                p.max_jitter,
            )?;
            (r.theta, Some(r))
        } else {
            (p.theta, None)
        };
        let mut fit = GpFit::factor(x, y, theta, p.max_jitter)?;
        fit.optimisation = report;
        Ok(fit)
    }

    /// [`GpValidParams::fit`] at the fixed θ with the kernel values between training points
    /// given by `k(i, j)` (= θ.k(x[i], x[j]), e.g. from a Gram matrix computed once for many
    /// fits on subsets of the same points): the same fit, bit for bit. `None` when θ is
    /// learned.
    pub(crate) fn fit_with_kernel(
        &self,
        x: &[f64],
        y: &[f64],
        k: impl Fn(usize, usize) -> f64,
    ) -> Option<Result<GpFit>> {
        let p = &self.0;
        if p.learn {
            return None;
        }
        Some(
            check_data(x, y, 1, p.allow_duplicate_x)
                .and_then(|()| GpFit::factor_with(x, y, p.theta, p.max_jitter, k)),
        )
    }
}

/// Validate training data: equal lengths, at least `need` points, finite, no duplicate x.
pub(crate) fn check_data(x: &[f64], y: &[f64], need: usize, allow_dup: bool) -> Result<()> {
    if x.len() != y.len() {
        return Err(Error::LengthMismatch {
            what: "x and y",
            left: x.len(),
            right: y.len(),
        });
    }
    if x.len() < need {
        return Err(Error::TooFewPoints { got: x.len(), need });
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite {
            what: "x",
            index: i,
        });
    }
    if let Some(i) = y.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite {
            what: "y",
            index: i,
        });
    }
    if !allow_dup {
        let mut idx: Vec<usize> = (0..x.len()).collect();
        idx.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
        for w in idx.windows(2) {
            if x[w[0]] == x[w[1]] {
                let (first, second) = (w[0].min(w[1]), w[0].max(w[1]));
                return Err(Error::DuplicateX {
                    x: x[first],
                    first,
                    second,
                });
            }
        }
    }
    Ok(())
}

/// Lower Cholesky factor of K(x, x) + (σn² + jitter) I, written into `a` (column-major,
/// n × n; only the lower triangle is meaningful). Returns the jitter that was needed.
pub(crate) fn factor_kernel(
    a: &mut Mat<f64>,
    x: &[f64],
    theta: &Theta,
    max_jitter: f64,
    stack: &mut MemStack,
) -> Result<f64> {
    factor_kernel_with(a, x.len(), theta, max_jitter, stack, |i, j| {
        theta.k(x[i], x[j])
    })
}

/// [`factor_kernel`] for `n` points whose kernel values `k(i, j)` (i > j) come from elsewhere.
pub(crate) fn factor_kernel_with(
    a: &mut Mat<f64>,
    n: usize,
    theta: &Theta,
    max_jitter: f64,
    stack: &mut MemStack,
    k: impl Fn(usize, usize) -> f64,
) -> Result<f64> {
    let diag = theta.sigma_f * theta.sigma_f + theta.sigma_n * theta.sigma_n;
    let mut jitter = 0.0;
    loop {
        for j in 0..n {
            let col = a.col_as_slice_mut(j);
            col[j] = diag + jitter;
            for (i, c) in col.iter_mut().enumerate().take(n).skip(j + 1) {
                *c = k(i, j);
            }
        }
        match cholesky_in_place(
            a.as_mut(),
            Default::default(),
            Par::Seq,
            stack,
            Default::default(),
        ) {
            Ok(_) => return Ok(jitter),
            Err(faer::linalg::cholesky::llt::factor::LltError::NonPositivePivot { index }) => {
                let next = if jitter == 0.0 {
                    1e-12 * diag
                } else {
                    jitter * 10.0
                };
                if next > max_jitter * diag || max_jitter == 0.0 {
                    return Err(Error::NotPositiveDefinite {
                        pivot: index,
                        jitter,
                    });
                }
                jitter = next;
            }
        }
    }
}

/// Solve L v = b in place (forward substitution, L lower, column-major).
#[inline]
pub(crate) fn forward_solve(l: &Mat<f64>, b: &mut [f64]) {
    let n = b.len();
    for j in 0..n {
        let col = l.col_as_slice(j);
        let vj = b[j] / col[j];
        b[j] = vj;
        for i in (j + 1)..n {
            b[i] -= col[i] * vj;
        }
    }
}

/// Solve Lᵀ v = b in place (backward substitution).
#[inline]
pub(crate) fn backward_solve(l: &Mat<f64>, b: &mut [f64]) {
    let n = b.len();
    for j in (0..n).rev() {
        let col = l.col_as_slice(j);
        let mut s = b[j];
        for i in (j + 1)..n {
            s -= col[i] * b[i];
        }
        b[j] = s / col[j];
    }
}

/// A fitted GP: the training inputs, θ, the Cholesky factor and α = K⁻¹y.
#[derive(Debug, Clone)]
pub struct GpFit {
    x: Vec<f64>,
    theta: Theta,
    l: Mat<f64>,
    alpha: Vec<f64>,
    lml: f64,
    jitter: f64,
    optimisation: Option<OptimizeReport>,
}

impl GpFit {
    /// Factor the kernel at a fixed θ (data assumed validated).
    pub(crate) fn factor(x: &[f64], y: &[f64], theta: Theta, max_jitter: f64) -> Result<GpFit> {
        GpFit::factor_with(x, y, theta, max_jitter, |i, j| theta.k(x[i], x[j]))
    }

    /// [`GpFit::factor`] with the kernel values `k(i, j)` between training points given.
    pub(crate) fn factor_with(
        x: &[f64],
        y: &[f64],
        theta: Theta,
        max_jitter: f64,
        k: impl Fn(usize, usize) -> f64,
    ) -> Result<GpFit> {
        let n = x.len();
        let mut buf = MemBuffer::new(cholesky_in_place_scratch::<f64>(
            n,
            Par::Seq,
            Default::default(),
        ));
        let mut l = Mat::<f64>::zeros(n, n);
        let jitter = factor_kernel_with(&mut l, n, &theta, max_jitter, MemStack::new(&mut buf), k)?;
        let mut alpha = y.to_vec();
        forward_solve(&l, &mut alpha);
        // lml = -½ yᵀK⁻¹y − Σ ln Lᵢᵢ − n/2 ln 2π, with ‖L⁻¹y‖² = yᵀK⁻¹y.
        let quad: f64 = alpha.iter().map(|v| v * v).sum();
        let logdet: f64 = (0..n).map(|i| l[(i, i)].ln()).sum();
        let lml = -0.5 * quad - logdet - 0.5 * n as f64 * (2.0 * std::f64::consts::PI).ln();
        backward_solve(&l, &mut alpha);
        Ok(GpFit {
            x: x.to_vec(),
            theta,
            l,
            alpha,
            lml,
            jitter,
            optimisation: None,
        })
    }

    /// θ used by the fit (learned or fixed).
    pub fn theta(&self) -> Theta {
        self.theta
    }
    /// Training inputs.
    pub fn x_train(&self) -> &[f64] {
        &self.x
    }
    /// Log marginal likelihood ln p(y | x, θ) at the fitted θ (including −n/2 ln 2π).
    pub fn log_marginal_likelihood(&self) -> f64 {
        self.lml
    }
    /// Jitter added to the diagonal to make the Cholesky succeed (0 when none was needed).
    pub fn jitter(&self) -> f64 {
        self.jitter
    }
    /// What the optimiser did, when θ was learned.
    pub fn optimisation(&self) -> Option<&OptimizeReport> {
        self.optimisation.as_ref()
    }

    /// Posterior mean and latent variance Var[f(x*)] (without σn²) at one point.
    pub fn predict_one(&self, xs: f64, scratch: &mut Vec<f64>) -> (f64, f64) {
        self.predict_one_with(|j| self.theta.k(xs, self.x[j]), scratch)
    }

    /// [`GpFit::predict_one`] with the test point's kernel values against the training points
    /// given by `kstar(j)` (= θ.k(x*, x[j])).
    pub(crate) fn predict_one_with(
        &self,
        kstar: impl Fn(usize) -> f64,
        scratch: &mut Vec<f64>,
    ) -> (f64, f64) {
        scratch.clear();
        scratch.extend((0..self.x.len()).map(kstar));
        let mean: f64 = scratch.iter().zip(&self.alpha).map(|(k, a)| k * a).sum();
        forward_solve(&self.l, scratch);
        let v2: f64 = scratch.iter().map(|v| v * v).sum();
        let var = (self.theta.sigma_f * self.theta.sigma_f - v2).max(0.0);
        (mean, var)
    }

    /// Posterior mean and latent variance Var[f(x*)] (eqs. 6–7 without the noise term) at each
    /// test point.
    pub fn predict(&self, xs: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let n = self.x.len();
        let m = xs.len();
        let mut mean = vec![0.0; m];
        let mut var = vec![0.0; m];
        if n <= 64 || m <= 4 {
            let mut scratch = Vec::with_capacity(n);
            for (j, &x) in xs.iter().enumerate() {
                let (mu, v) = self.predict_one(x, &mut scratch);
                mean[j] = mu;
                var[j] = v;
            }
            return (mean, var);
        }
        // Large problems: one blocked triangular solve for all test points.
        let mut kst = Mat::<f64>::from_fn(n, m, |i, j| self.theta.k(xs[j], self.x[i]));
        for (j, mu) in mean.iter_mut().enumerate() {
            *mu = kst
                .col_as_slice(j)
                .iter()
                .zip(&self.alpha)
                .map(|(k, a)| k * a)
                .sum();
        }
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(
            self.l.as_ref(),
            kst.as_mut(),
            Par::Seq,
        );
        let sf2 = self.theta.sigma_f * self.theta.sigma_f;
        for (j, v) in var.iter_mut().enumerate() {
            let s: f64 = kst.col_as_slice(j).iter().map(|v| v * v).sum();
            *v = (sf2 - s).max(0.0);
        }
        (mean, var)
    }

    /// Posterior mean at each test point: the first half of [`GpFit::predict`], bit for bit,
    /// without the triangular solves its variance needs (O(n) a point instead of O(n²)).
    pub fn predict_mean(&self, xs: &[f64]) -> Vec<f64> {
        xs.iter()
            .map(|&x| {
                self.x
                    .iter()
                    .zip(&self.alpha)
                    .map(|(&xj, a)| self.theta.k(x, xj) * a)
                    .sum()
            })
            .collect()
    }

    /// Posterior mean and predictive variance Var\[y*\] = Var\[f(x*)\] + σn² (what scikit-learn's
    /// `predict(return_std=True)` squares, and what the iGPR tests use).
    pub fn predict_noisy(&self, xs: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let (m, mut v) = self.predict(xs);
        let sn2 = self.theta.sigma_n * self.theta.sigma_n;
        for vi in &mut v {
            *vi += sn2;
        }
        (m, v)
    }
}

/// Log marginal likelihood ln p(y | x, θ) (eq. 9 plus −n/2 ln 2π) and its gradient with
/// respect to [ln σf, ln l, ln σn]. Data must be finite and of equal length.
pub fn log_marginal_likelihood(
    x: &[f64],
    y: &[f64],
    theta: &Theta,
    max_jitter: f64,
) -> Result<(f64, [f64; 3])> {
    check_data(x, y, 1, true)?;
    theta.validate()?;
    lml_and_grad(x, y, theta, max_jitter)
}

/// Unchecked [`log_marginal_likelihood`] (the optimiser's inner loop).
pub(crate) fn lml_and_grad(
    x: &[f64],
    y: &[f64],
    theta: &Theta,
    max_jitter: f64,
) -> Result<(f64, [f64; 3])> {
    let n = x.len();
    let fit = GpFit::factor(x, y, *theta, max_jitter)?;
    // K⁻¹ = L⁻ᵀ L⁻¹ (lower triangle only): a triangular inverse plus a triangular product,
    // ≈ ⅔ n³ flops instead of 2 n³ for two dense triangular solves against the identity.
    let mut kinv = Mat::<f64>::zeros(n, n);
    let mut buf =
        MemBuffer::new(faer::linalg::cholesky::llt::inverse::inverse_scratch::<f64>(n, Par::Seq));
    faer::linalg::cholesky::llt::inverse::inverse(
        kinv.as_mut(),
        fit.l.as_ref(),
        Par::Seq,
        MemStack::new(&mut buf),
    );
    // ∂lml/∂θj = ½ tr((ααᵀ − K⁻¹) ∂K/∂θj); the matrices are symmetric, so sum the lower
    // triangle twice and the diagonal once.
    let a = &fit.alpha;
    let l2 = theta.length * theta.length;
    let sn2 = theta.sigma_n * theta.sigma_n;
    let (mut g_f, mut g_l, mut g_n) = (0.0, 0.0, 0.0);
    for j in 0..n {
        let col = kinv.col_as_slice(j);
        // Diagonal: ∂K/∂ln σf = 2σf², ∂K/∂ln l = 0, ∂K/∂ln σn = 2σn².
        let w = a[j] * a[j] - col[j];
        g_f += w * 2.0 * theta.sigma_f * theta.sigma_f;
        g_n += w * 2.0 * sn2;
        for i in (j + 1)..n {
            let w = 2.0 * (a[i] * a[j] - col[i]);
            let d = x[i] - x[j];
            let kf = theta.k(x[i], x[j]);
            g_f += w * 2.0 * kf;
            g_l += w * kf * d * d / l2;
        }
    }
    Ok((fit.lml, [0.5 * g_f, 0.5 * g_l, 0.5 * g_n]))
}

/// Timing support for `curbfuse bench igpr`: nanoseconds per factorisation of an n × n SE
/// kernel matrix with faer's in-place Cholesky and with a plain textbook loop, median of
/// `reps` batches of 1000 (answers "is faer fast enough at Leddar size?").
#[doc(hidden)]
pub fn bench_small_cholesky(n: usize, reps: usize) -> (f64, f64) {
    let x: Vec<f64> = (0..n).map(|i| 0.5 + 0.07 * i as f64).collect();
    let theta = Theta::new(0.05, 1.0, 0.01);
    let mut buf = MemBuffer::new(cholesky_in_place_scratch::<f64>(
        n,
        Par::Seq,
        Default::default(),
    ));
    let mut a = Mat::<f64>::zeros(n, n);
    let mut plain = vec![0.0; n * n];
    let mut t_faer = Vec::with_capacity(reps);
    let mut t_plain = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t0 = std::time::Instant::now();
        for _ in 0..1000 {
            let r = factor_kernel(&mut a, &x, &theta, 1e-6, MemStack::new(&mut buf));
            std::hint::black_box(&r);
        }
        t_faer.push(t0.elapsed().as_secs_f64() * 1e6);
        let t0 = std::time::Instant::now();
        for _ in 0..1000 {
            let diag = theta.sigma_f * theta.sigma_f + theta.sigma_n * theta.sigma_n;
            for j in 0..n {
                plain[j * n + j] = diag;
                for i in (j + 1)..n {
                    plain[j * n + i] = theta.k(x[i], x[j]);
                }
            }
            // Column-major left-looking Cholesky.
            for j in 0..n {
                let mut d = plain[j * n + j];
                for k in 0..j {
                    d -= plain[k * n + j] * plain[k * n + j];
                }
                let d = d.max(1e-300).sqrt();
                plain[j * n + j] = d;
                for i in (j + 1)..n {
                    let mut s = plain[j * n + i];
                    for k in 0..j {
                        s -= plain[k * n + i] * plain[k * n + j];
                    }
                    plain[j * n + i] = s / d;
                }
            }
            std::hint::black_box(&plain);
        }
        t_plain.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    t_faer.sort_by(f64::total_cmp);
    t_plain.sort_by(f64::total_cmp);
    (t_faer[reps / 2], t_plain[reps / 2])
}
