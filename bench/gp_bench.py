#!/usr/bin/env python3
"""Time exact GP fit + predict at N points with scikit-learn and with plain numpy/scipy, on the
same deterministic problem as `curbfuse bench igpr` (crates/cli/commands/bench/igpr.rs,
`gp_problem`): x = 10 i / N, y = sin x + 0.1 noise(i), theta = (sigma_f 1, l 1, sigma_n 0.1),
N test points offset by half a step; mean and std are predicted.

Usage:  python3 bench/gp_bench.py [--n 500] [--reps 7] [--threads 1]
Thread count of BLAS is pinned with threadpoolctl when available (default 1, like the Rust side).
"""
import argparse
import json
import math
import time

import numpy as np
import scipy.linalg as sla
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel


def pseudo_noise(i):
    k = float(i + 1)
    return math.sin(12.9898 * k) * 0.7 + math.sin(78.233 * k * 0.37) * 0.3


def problem(n):
    x = np.array([10.0 * i / n for i in range(n)])
    y = np.array([math.sin(v) + 0.1 * pseudo_noise(i) for i, v in enumerate(x)])
    xs = np.array([10.0 * (i + 0.5) / n for i in range(n)])
    return x, y, xs


def median_ms(f, reps):
    t = []
    for _ in range(reps):
        t0 = time.perf_counter()
        f()
        t.append((time.perf_counter() - t0) * 1e3)
    t.sort()
    return t[len(t) // 2]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    try:
        from threadpoolctl import threadpool_limits
        limiter = threadpool_limits(limits=a.threads)
    except ImportError:  # pragma: no cover
        limiter = None
    x, y, xs = problem(a.n)
    X, XS = x[:, None], xs[:, None]
    sf, l, sn = 1.0, 1.0, 0.1
    kern = ConstantKernel(sf**2, "fixed") * RBF(l, "fixed") + WhiteKernel(sn**2, "fixed")

    def sk_fixed():
        gp = GaussianProcessRegressor(kern, alpha=0.0, optimizer=None).fit(X, y)
        return gp.predict(XS, return_std=True)

    def np_fixed():
        d = x[:, None] - x[None, :]
        K = sf**2 * np.exp(-0.5 * d * d / l**2) + sn**2 * np.eye(a.n)
        L = np.linalg.cholesky(K)
        alpha = sla.cho_solve((L, True), y)
        ks = sf**2 * np.exp(-0.5 * (xs[:, None] - x[None, :]) ** 2 / l**2)
        mean = ks @ alpha
        v = sla.solve_triangular(L, ks.T, lower=True)
        std = np.sqrt(np.maximum(sf**2 - np.sum(v * v, axis=0), 0) + sn**2)
        return mean, std

    def sk_learn():
        k = (ConstantKernel(1.0, (1e-3, 1e3)) * RBF(1.0, (1e-3, 1e3))
             + WhiteKernel(0.01, (1e-8, 1e4)))
        gp = GaussianProcessRegressor(k, alpha=0.0, n_restarts_optimizer=3, random_state=0).fit(X, y)
        return gp.log_marginal_likelihood_value_

    gp = GaussianProcessRegressor(kern, alpha=0.0, optimizer=None).fit(X, y)
    lml_grad = lambda: gp.log_marginal_likelihood(gp.kernel_.theta, eval_gradient=True, clone_kernel=False)

    r = {
        "n": a.n,
        "threads": a.threads,
        "sklearn_fit_predict_ms": median_ms(sk_fixed, a.reps),
        "numpy_fit_predict_ms": median_ms(np_fixed, a.reps),
        "sklearn_lml_grad_ms": median_ms(lml_grad, a.reps),
        "sklearn_learn_ms": median_ms(sk_learn, 1),
    }
    m1, s1 = sk_fixed()
    m2, s2 = np_fixed()
    r["numpy_vs_sklearn_max_abs_diff"] = float(max(np.max(np.abs(m1 - m2)), np.max(np.abs(s1 - s2))))
    print(json.dumps(r, indent=1))
    if limiter is not None:
        limiter.unregister() if hasattr(limiter, "unregister") else None


if __name__ == "__main__":
    main()
