//! Hyper-parameter learning: maximise the log marginal likelihood over ln θ inside box bounds
//! with argmin's BFGS or L-BFGS (More–Thuente line search), from the given start plus seeded
//! log-uniform restarts; the best start wins.
//!
//! Bounds are kept exactly by a smooth change of variable: ln θⱼ = loⱼ + (hiⱼ − loⱼ)·s(uⱼ) with
//! s the logistic function, so the quasi-Newton method runs unconstrained in u.
//!
//! Cost: one evaluation = one Cholesky + K⁻¹ (O(n³)). argmin asks for the cost and the gradient
//! of the same point separately (the line search, then BFGS again at the accepted point), so the
//! last evaluation is cached and both come from one factorisation. The first BFGS step is scaled
//! to unit length in u (an identity inverse Hessian would step by ‖∇‖, which for hundreds of
//! points is far outside the box, where the logistic map is flat and the line search crawls), and
//! a start stops at scikit-learn-like tolerances (gradient norm, relative cost change) instead of
//! running to the iteration cap.
use std::cell::{Cell, RefCell};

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
    /// Log marginal likelihood + gradient evaluations over all starts (each one O(n³)).
    pub evaluations: u64,
}

/// Stopping rules of one optimiser run (see [`crate::GpParams`] for the defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Tolerances {
    /// Iterations per start.
    pub max_iters: u64,
    /// Stop when the gradient's L2 norm (in the optimiser's variables) is below this.
    pub grad: f64,
    /// Stop when an iteration changes −lml by less than this times max(|lml(start)|, 1).
    pub cost_rel: f64,
}

/// An evaluated point u with its cost −lml and gradient.
type Evaluated = (Vec<f64>, f64, Vec<f64>);

struct Problem<'a> {
    x: &'a [f64],
    y: &'a [f64],
    lo: [f64; 3],
    span: [f64; 3],
    max_jitter: f64,
    /// The last evaluated point, its cost and gradient (argmin asks for both separately).
    cache: RefCell<Option<Evaluated>>,
    /// Evaluations done, shared by all starts.
    evals: &'a Cell<u64>,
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
        if let Some((cu, c, g)) = &*self.cache.borrow()
            && cu.as_slice() == u
        {
            return Ok((*c, g.clone()));
        }
        self.evals.set(self.evals.get() + 1);
        let theta = self.theta_of(u);
        let (lml, g) = lml_and_grad(self.x, self.y, &theta, self.max_jitter)
            .map_err(|e| argmin::core::Error::msg(e.to_string()))?;
        // Minimise −lml; chain rule through the logistic map.
        let grad = (0..3)
            .map(|j| {
                let s = sigmoid(u[j]);
                -g[j] * self.span[j] * s * (1.0 - s)
            })
            .collect::<Vec<f64>>();
        *self.cache.borrow_mut() = Some((u.to_vec(), -lml, grad.clone()));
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
    tol: Tolerances,
    first_step: f64,
    tol_cost: f64,
) -> std::result::Result<(Vec<f64>, f64, u64), argmin::core::Error> {
    let ls = MoreThuenteLineSearch::new();
    let (best, cost, iters) = match optimizer {
        Optimizer::Bfgs => {
            let solver = BFGS::new(ls)
                .with_tolerance_grad(tol.grad)?
                .with_tolerance_cost(tol_cost)?;
            let s = first_step;
            let h0 = vec![vec![s, 0.0, 0.0], vec![0.0, s, 0.0], vec![0.0, 0.0, s]];
            let res = Executor::new(problem, solver)
                .configure(|st| st.param(u0).inv_hessian(h0).max_iters(tol.max_iters))
                .run()?;
            let st = res.state();
            (
                st.get_best_param().cloned(),
                st.get_best_cost(),
                st.get_iter(),
            )
        }
        Optimizer::Lbfgs { memory } => {
            // L-BFGS scales its own first step (γ = sᵀy / yᵀy after the first pair).
            let solver = LBFGS::new(ls, memory)
                .with_tolerance_grad(tol.grad)?
                .with_tolerance_cost(tol_cost)?;
            let res = Executor::new(problem, solver)
                .configure(|st| st.param(u0).max_iters(tol.max_iters))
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
    tol: Tolerances,
    max_jitter: f64,
) -> Result<OptimizeReport> {
    let lb = bounds.log_box();
    let lo = [lb[0].0, lb[1].0, lb[2].0];
    let span = [lb[0].1 - lb[0].0, lb[1].1 - lb[1].0, lb[2].1 - lb[2].0];
    let evals = Cell::new(0u64);
    let make = || Problem {
        x,
        y,
        lo,
        span,
        max_jitter,
        cache: RefCell::new(None),
        evals: &evals,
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
        let (first_step, tol_cost) = match p.eval(&u0) {
            Ok((c, g)) => {
                let t = p.theta_of(&u0);
                if best.as_ref().is_none_or(|b| -c > b.0) {
                    best = Some((-c, t, 0));
                }
                let gn = g.iter().map(|v| v * v).sum::<f64>().sqrt();
                (
                    if gn > 1.0 { 1.0 / gn } else { 1.0 },
                    tol.cost_rel * c.abs().max(1.0),
                )
            }
            Err(_) => (1.0, tol.cost_rel),
        };
        // The start's evaluation stays cached in `p`, so argmin's first call is free.
        match run_one(p, u0, optimizer, tol, first_step, tol_cost) {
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
            evaluations: evals.get(),
        }),
        None => Err(Error::NotConverged { reason: last_err }),
    }
}

#[cfg(test)]
mod tests {
    use crate::gp::{GpParams, Theta};

    fn problem(n: usize) -> (Vec<f64>, Vec<f64>) {
        let x: Vec<f64> = (0..n).map(|i| 10.0 * i as f64 / n as f64).collect();
        let y = x
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let k = (i + 1) as f64;
                v.sin() + 0.1 * ((12.9898 * k).sin() * 0.7 + (78.233 * k * 0.37).sin() * 0.3)
            })
            .collect();
        (x, y)
    }

    #[test]
    fn learning_converges_in_few_evaluations() -> crate::Result<()> {
        // 4 starts used to take ~250 evaluations each (cost and gradient computed separately,
        // an unscaled first step far outside the box, tolerances that never triggered).
        let (x, y) = problem(150);
        let fast = GpParams::new(Theta::new(1.0, 1.0, 0.1))
            .learn(true)
            .restarts(3)
            .check()?
            .fit(&x, &y)?;
        let r = fast.optimisation().ok_or(crate::Error::NotConverged {
            reason: "no report".into(),
        })?;
        assert_eq!(r.starts, 4);
        assert!(r.evaluations <= 4 * 40, "{} evaluations", r.evaluations);
        // The same optimum as a run to very tight tolerances.
        let tight = GpParams::new(Theta::new(1.0, 1.0, 0.1))
            .learn(true)
            .restarts(3)
            .tol_grad(1e-10)
            .tol_cost(1e-15)
            .max_iters(1000)
            .check()?
            .fit(&x, &y)?;
        let (a, b) = (
            fast.log_marginal_likelihood(),
            tight.log_marginal_likelihood(),
        );
        assert!(a >= b - 1e-6 * b.abs().max(1.0), "{a} vs {b}");
        assert!((fast.theta().length / tight.theta().length - 1.0).abs() < 1e-3);
        Ok(())
    }

    #[test]
    fn tolerances_are_validated() {
        for p in [
            GpParams::default().tol_grad(0.0),
            GpParams::default().tol_cost(f64::NAN),
        ] {
            assert!(p.check().is_err());
        }
    }
}
