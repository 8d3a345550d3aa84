#!/usr/bin/env python3
"""Write scikit-learn GaussianProcessRegressor reference values for curb-igpr's parity tests.

Usage:  python3 bench/gp_fixtures.py [OUT_DIR]   (default crates/igpr/tests/fixtures)

The kernel is sklearn's  ConstantKernel(sf^2) * RBF(l) + WhiteKernel(sn^2), i.e. the paper's
k = sf^2 exp(-(x-x')^2 / 2 l^2) + sn^2 delta, with a zero prior mean (normalize_y=False) and
alpha = 0 (the noise lives in the WhiteKernel only). Data are deterministic formulas (no RNG),
so the Rust side could regenerate them; the JSON carries them anyway.

Each fixture holds:  x, y (training), xs (test), theta = {sigma_f, length, sigma_n} (fixed),
mean, std (sklearn's predictive std, which includes the white noise), lml and lml_grad
(gradient w.r.t. [ln sigma_f, ln length, ln sigma_n]) at the fixed theta, and for the
optimised case: the bounds on sigma_f, length, sigma_n, sklearn's optimised theta and lml.
The committed JSON is what the tests read; re-run this script only to refresh it.
"""
import json
import math
import os
import sys

import numpy as np
import sklearn
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel


def pseudo_noise(i):
    """Deterministic, noise-like values in about [-1, 1]."""
    return math.sin(12.9898 * (i + 1) * 1.0) * 0.7 + math.sin(78.233 * (i + 1) * 0.37) * 0.3


def kernel(sf, l, sn, bounds=None):
    if bounds is None:
        return (ConstantKernel(sf**2, "fixed") * RBF(l, "fixed") + WhiteKernel(sn**2, "fixed"))
    (sf_lo, sf_hi), (l_lo, l_hi), (sn_lo, sn_hi) = bounds
    return (ConstantKernel(sf**2, (sf_lo**2, sf_hi**2)) * RBF(l, (l_lo, l_hi))
            + WhiteKernel(sn**2, (sn_lo**2, sn_hi**2)))


def fixed_case(name, x, y, xs, sf, l, sn):
    X = np.asarray(x)[:, None]
    gp = GaussianProcessRegressor(kernel(sf, l, sn), alpha=0.0, optimizer=None, normalize_y=False)
    gp.fit(X, np.asarray(y))
    mean, std = gp.predict(np.asarray(xs)[:, None], return_std=True)
    # sklearn theta = [ln sf^2, ln l, ln sn^2]; convert the gradient to [ln sf, ln l, ln sn].
    k = kernel(sf, l, sn, bounds=((1e-3, 1e3), (1e-3, 1e3), (1e-6, 1e3)))
    gp2 = GaussianProcessRegressor(k, alpha=0.0, optimizer=None, normalize_y=False).fit(X, np.asarray(y))
    lml, grad = gp2.log_marginal_likelihood(gp2.kernel_.theta, eval_gradient=True)
    grad = [2.0 * grad[0], grad[1], 2.0 * grad[2]]
    return {
        "name": name, "x": list(x), "y": list(y), "xs": list(xs),
        "theta": {"sigma_f": sf, "length": l, "sigma_n": sn},
        "mean": mean.tolist(), "std": std.tolist(), "lml": float(lml), "lml_grad": grad,
    }


def optimised_case(name, x, y, start, bounds, restarts):
    X = np.asarray(x)[:, None]
    sf, l, sn = start
    gp = GaussianProcessRegressor(kernel(sf, l, sn, bounds), alpha=0.0, normalize_y=False,
                                  n_restarts_optimizer=restarts, random_state=0)
    gp.fit(X, np.asarray(y))
    p = gp.kernel_.get_params()
    theta = {"sigma_f": math.sqrt(p["k1__k1__constant_value"]), "length": p["k1__k2__length_scale"],
             "sigma_n": math.sqrt(p["k2__noise_level"])}
    (sf_lo, sf_hi), (l_lo, l_hi), (sn_lo, sn_hi) = bounds
    return {
        "name": name, "x": list(x), "y": list(y),
        "start": {"sigma_f": sf, "length": l, "sigma_n": sn},
        "bounds": {"sigma_f": [sf_lo, sf_hi], "length": [l_lo, l_hi], "sigma_n": [sn_lo, sn_hi]},
        "restarts": restarts,
        "theta": theta, "lml": float(gp.log_marginal_likelihood_value_),
    }


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else os.path.join(
        os.path.dirname(os.path.abspath(__file__)), "..", "crates", "igpr", "tests", "fixtures")
    os.makedirs(out, exist_ok=True)

    # 1. A wiggly curve, 20 points, test points inside and outside the training range.
    x1 = [0.25 * i for i in range(20)]
    y1 = [math.sin(v) + 0.3 * math.cos(2.3 * v) + 0.05 * pseudo_noise(i) for i, v in enumerate(x1)]
    xs1 = [-1.0 + 0.2 * i for i in range(36)]
    # 2. A Leddar-like ground profile: 16 points 0.5..1.6 m, 12 cm drop after 1.05 m.
    x2 = [0.5 + 0.07 * i for i in range(16)]
    y2 = [(0.0 if v < 1.05 else -0.12) + 0.004 * pseudo_noise(i + 100) for i, v in enumerate(x2)]
    xs2 = [0.3 + 0.05 * i for i in range(30)]
    # 3. Unsorted, unevenly spaced inputs with a tiny noise (ill-conditioned kernel).
    x3 = [3.0 * abs(math.sin(1.7 * i + 0.3)) + 0.001 * i for i in range(25)]
    y3 = [math.exp(-v) * math.cos(3.0 * v) for v in x3]
    xs3 = [0.1 * i for i in range(32)]

    fixed = [
        fixed_case("wiggly", x1, y1, xs1, 1.2, 0.7, 0.1),
        fixed_case("leddar_step", x2, y2, xs2, 0.08, 0.3, 0.01),
        fixed_case("uneven_small_noise", x3, y3, xs3, 0.9, 0.5, 1e-3),
    ]
    # Optimised cases: sklearn's L-BFGS-B on ln theta with restarts.
    x4 = [0.1 * i for i in range(40)]
    y4 = [math.sin(1.5 * v) + 0.15 * pseudo_noise(i + 7) for i, v in enumerate(x4)]
    bounds = ((1e-2, 1e2), (1e-2, 1e2), (1e-4, 1e1))
    optimised = [
        optimised_case("sine40", x4, y4, (1.0, 1.0, 0.1), bounds, 5),
        optimised_case("wiggly20", x1, y1, (1.0, 1.0, 0.1), bounds, 5),
        optimised_case("leddar_step16", x2, y2, (0.1, 0.5, 0.01), ((1e-3, 1.0), (0.05, 10.0), (1e-4, 0.1)), 5),
    ]
    doc = {"generator": "bench/gp_fixtures.py", "sklearn": sklearn.__version__, "numpy": np.__version__,
           "fixed": fixed, "optimised": optimised}
    path = os.path.join(out, "sklearn_gp.json")
    with open(path, "w") as f:
        json.dump(doc, f, indent=1)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
