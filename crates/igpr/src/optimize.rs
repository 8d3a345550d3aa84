//! Hyper-parameter learning: maximise the log marginal likelihood over ln θ inside box bounds
//! with argmin's BFGS or L-BFGS (More–Thuente line search), from the given start plus seeded
//! log-uniform restarts; the best start wins.
//!
//! Bounds are kept exactly by a smooth change of variable: ln θⱼ = loⱼ + (hiⱼ − loⱼ)·s(uⱼ) with
//! s the logistic function, so the quasi-Newton method runs unconstrained in u.
use argmin::core::{CostFunction, Executor, Gradient, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::{BFGS, LBFGS};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::gp::{Theta, ThetaBounds, lml_and_grad};

/// The quasi-Newton method used to learn θ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Optimizer {
    /// Full BFGS (3 × 3 inverse Hessian; the natural choice for three parameters).
    Bfgs,
    /// Limited-memory BFGS with `memory` correction pairs.
    Lbfgs {
        /// Number of stored correction pairs (≥ 1).
        memory: usize,
    },
}

/// What hyper-parameter learning did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptimizeReport {
    /// The best θ found.
    pub theta: Theta,
    /// Its log marginal likelihood.
    pub lml: f64,
    /// Starts tried (1 + restarts).
    pub starts: usize,
    /// Starts whose optimiser run failed (the start point itself still counted).
    pub failed_starts: usize,
    /// Iterations of the winning start.
    pub iterations: u64,
}

struct Problem<'a> {
    x: &'a [f64],
    y: &'a [f64],
    lo: [f64; 3],
    span: [f64; 3],
    max_jitter: f64,
}

fn sigmoid(u: f64) -> f64 {
    1.0 / (1.0 + (-u).exp())
}

fn logit(p: f64) -> f64 {
    let p = p.clamp(1e-6, 1.0 - 1e-6);
    (p / (1.0 - p)).ln()
}

impl Problem<'_> {
    fn theta_of(&self, u: &[f64]) -> Theta {
        let mut l = [0.0; 3];
        for j in 0..3 {
            l[j] = self.lo[j] + self.span[j] * sigmoid(u[j]);
        }
        Theta::from_log(l)
    }
    fn u_of(&self, theta: &Theta) -> Vec<f64> {
        let l = theta.to_log();
        (0..3)
            .map(|j| logit((l[j] - self.lo[j]) / self.span[j]))
            .collect()
    }
    fn eval(&self, u: &[f64]) -> std::result::Result<(f64, Vec<f64>), argmin::core::Error> {
        let theta = self.theta_of(u);
        let (lml, g) = lml_and_grad(self.x, self.y, &theta, self.max_jitter)
            .map_err(|e| argmin::core::Error::msg(e.to_string()))?;
        // Minimise −lml; chain rule through the logistic map.
        let grad = (0..3)
            .map(|j| {
                let s = sigmoid(u[j]);
                -g[j] * self.span[j] * s * (1.0 - s)
            })
            .collect();
        Ok((-lml, grad))
    }
}

impl CostFunction for Problem<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, u: &Self::Param) -> std::result::Result<f64, argmin::core::Error> {
        Ok(self.eval(u)?.0)
    }
}

impl Gradient for Problem<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, u: &Self::Param) -> std::result::Result<Vec<f64>, argmin::core::Error> {
        Ok(self.eval(u)?.1)
    }
}

fn run_one(
    problem: Problem<'_>,
    u0: Vec<f64>,
    optimizer: Optimizer,
    max_iters: u64,
) -> std::result::Result<(Vec<f64>, f64, u64), argmin::core::Error> {
    let ls = MoreThuenteLineSearch::new();
    let (best, cost, iters) = match optimizer {
        Optimizer::Bfgs => {
            let solver = BFGS::new(ls)
                .with_tolerance_grad(1e-9)?
                .with_tolerance_cost(1e-12)?;
            let eye = vec![
                vec![1.0, 0.0, 0.0],
                vec![0.0, 1.0, 0.0],
                vec![0.0, 0.0, 1.0],
            ];
            let res = Executor::new(problem, solver)
                .configure(|s| s.param(u0).inv_hessian(eye).max_iters(max_iters))
                .run()?;
            let st = res.state();
            (
                st.get_best_param().cloned(),
                st.get_best_cost(),
                st.get_iter(),
            )
        }
        Optimizer::Lbfgs { memory } => {
            let solver = LBFGS::new(ls, memory)
                .with_tolerance_grad(1e-9)?
                .with_tolerance_cost(1e-12)?;
            let res = Executor::new(problem, solver)
                .configure(|s| s.param(u0).max_iters(max_iters))
                .run()?;
            let st = res.state();
            (
                st.get_best_param().cloned(),
                st.get_best_cost(),
                st.get_iter(),
            )
        }
    };
    match best {
        Some(b) => Ok((b, cost, iters)),
        None => Err(argmin::core::Error::msg("optimiser returned no parameter")),
    }
}

/// Learn θ by maximising the log marginal likelihood (see the module doc). Data must already be
/// validated.
#[allow(clippy::too_many_arguments)]
pub(crate) fn learn_theta(
    x: &[f64],
    y: &[f64],
    start: Theta,
    bounds: &ThetaBounds,
    optimizer: Optimizer,
    restarts: usize,
    seed: u64,
    max_iters: u64,
    max_jitter: f64,
) -> Result<OptimizeReport> {
    let lb = bounds.log_box();
    let lo = [lb[0].0, lb[1].0, lb[2].0];
    let span = [lb[0].1 - lb[0].0, lb[1].1 - lb[1].0, lb[2].1 - lb[2].0];
    let make = || Problem {
        x,
        y,
        lo,
        span,
        max_jitter,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut starts = vec![make().u_of(&start)];
    for _ in 0..restarts {
        starts.push((0..3).map(|_| logit(rng.random::<f64>())).collect());
    }
    let mut best: Option<(f64, Theta, u64)> = None;
    let mut failed = 0;
    let mut last_err = String::new();
    let n_starts = starts.len();
    for u0 in starts {
        // The start itself is a candidate, so a failed run still leaves a usable θ.
        let p = make();
        if let Ok((c, _)) = p.eval(&u0) {
            let t = p.theta_of(&u0);
            if best.as_ref().is_none_or(|b| -c > b.0) {
                best = Some((-c, t, 0));
            }
        }
        match run_one(make(), u0, optimizer, max_iters) {
            Ok((u, c, it)) if c.is_finite() => {
                let t = make().theta_of(&u);
                if best.as_ref().is_none_or(|b| -c > b.0) {
                    best = Some((-c, t, it));
                }
            }
            Ok(_) => {
                failed += 1;
                last_err = "non-finite cost".into();
            }
            Err(e) => {
                failed += 1;
                last_err = e.to_string();
            }
        }
    }
    match best {
        Some((lml, theta, iterations)) => Ok(OptimizeReport {
            theta,
            lml,
            starts: n_starts,
            failed_starts: failed,
            iterations,
        }),
        None => Err(Error::NotConverged { reason: last_err }),
    }
}
