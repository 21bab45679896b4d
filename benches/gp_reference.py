#!/usr/bin/env python3
"""scikit-learn reference for the GP of src/model/gp (squared-exponential ARD + white noise).

Both sides standardise the same way: each input to zero mean and unit population sd (ddof 0)
over the training set, done here by hand; the target by `normalize_y=True` (also ddof 0).
The kernel `ConstantKernel * RBF(length_scale=[1]*d) + WhiteKernel` is the Rust kernel with
`c = sigma_f^2`, `noise_level = sigma_n^2`, and its bounds are the Rust default box
(sigma_f in [1e-2, 1e2], l in [1e-2, 1e3], sigma_n in [1e-3, 1e1]). `alpha = 0`: the white
kernel is the only diagonal term, as in Rust.

    python3 benches/gp_reference.py fixture [--out tests/data/gp_reference.json]
        Writes the fixture of the Rust test `model::gp::tests_reference`: 300 samples of the
        1-link pendulum's inverse dynamics u = m l^2/3 qdd + b qd + m g l/2 sin q (thin rod of
        the `pendulum` preset, m = 0.2 kg, l = 0.5 m, with b = 0.05 N m s so that every input
        matters) plus N(0, 0.01^2) noise, 20 query points, and sklearn's optimum (10 restarts).

    python3 benches/gp_reference.py timing FILE.json [--joints K] [--restarts R]
        Fits every joint (or the first K) of a data set dumped by `cargo run --release --example
        gp_fit_time -- ... --dump FILE.json` with the same number of starts, and prints the time,
        evaluations and LML of each.

Needs numpy and scikit-learn (pip install scikit-learn numpy).
"""

import argparse
import json
import sys
import time

import numpy as np
import scipy
import sklearn
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

LENGTH_BOUNDS = (1e-2, 1e3)
SIGNAL_SD_BOUNDS = (1e-2, 1e2)
NOISE_SD_BOUNDS = (1e-3, 1e1)


def kernel(dim):
    """The Rust kernel at the Rust neutral start (l = 1, sigma_f = 1, sigma_n = 0.1)."""
    sq = lambda b: (b[0] ** 2, b[1] ** 2)
    return ConstantKernel(1.0, sq(SIGNAL_SD_BOUNDS)) * RBF([1.0] * dim, LENGTH_BOUNDS) + WhiteKernel(
        0.01, sq(NOISE_SD_BOUNDS)
    )


class CountingOptimizer:
    """sklearn's default optimiser (scipy L-BFGS-B), counting LML evaluations."""

    def __init__(self):
        self.evaluations = 0

    def __call__(self, obj_func, initial_theta, bounds):
        def counted(theta):
            self.evaluations += 1
            return obj_func(theta, eval_gradient=True)

        res = scipy.optimize.minimize(counted, initial_theta, method="L-BFGS-B", jac=True, bounds=bounds)
        return res.x, res.fun


def standardise(x, queries=None):
    mean, sd = x.mean(axis=0), x.std(axis=0)
    sd = np.where(sd > 1e-12 * np.maximum(1.0, np.abs(mean)), sd, 1.0)
    xs = (x - mean) / sd
    return (xs, None) if queries is None else (xs, (queries - mean) / sd)


def fit(x, y, restarts, seed=0):
    opt = CountingOptimizer()
    gp = GaussianProcessRegressor(
        kernel(x.shape[1]), alpha=0.0, optimizer=opt, n_restarts_optimizer=restarts, normalize_y=True, random_state=seed
    )
    t0 = time.perf_counter()
    gp.fit(x, y)
    return gp, time.perf_counter() - t0, opt.evaluations


def hyper(gp):
    k = gp.kernel_
    return {
        "length_scales": [float(v) for v in np.atleast_1d(k.k1.k2.length_scale)],
        "signal_sd": float(np.sqrt(k.k1.k1.constant_value)),
        "noise_sd": float(np.sqrt(k.k2.noise_level)),
        "lml": float(gp.log_marginal_likelihood_value_),
    }


def fixture(out):
    rng = np.random.default_rng(20161)
    m, l, b, g = 0.2, 0.5, 0.05, 9.81
    inverse = lambda q, qd, qdd: m * l * l / 3.0 * qdd + b * qd + m * g * l / 2.0 * np.sin(q)
    lo, hi = np.array([-1.5, -3.0, -20.0]), np.array([1.5, 3.0, 20.0])
    x = rng.uniform(lo, hi, size=(300, 3))
    y = inverse(x[:, 0], x[:, 1], x[:, 2]) + 0.01 * rng.standard_normal(300)
    queries = rng.uniform(0.8 * lo, 0.8 * hi, size=(20, 3))
    xs, qs = standardise(x, queries)
    gp, seconds, evaluations = fit(xs, y, restarts=10)
    mean, std = gp.predict(qs, return_std=True)
    result = hyper(gp)
    result.update(
        {
            "mean": [float(v) for v in mean],
            # sklearn's WhiteKernel.diag adds sigma_n^2 at every query: this sd includes the noise.
            "std_with_noise": [float(v) for v in std],
            "truth": [float(v) for v in inverse(queries[:, 0], queries[:, 1], queries[:, 2])],
            "restarts": 10,
            "seconds": seconds,
            "evaluations": evaluations,
            "versions": {"sklearn": sklearn.__version__, "numpy": np.__version__, "scipy": scipy.__version__},
        }
    )
    data = {
        "description": "1-link pendulum inverse dynamics u(q, qd, qdd) + N(0, 0.01^2); benches/gp_reference.py fixture",
        "dim": 3,
        "x": x.tolist(),
        "y": y.tolist(),
        "queries": queries.tolist(),
        "sklearn": result,
    }
    with open(out, "w") as f:
        json.dump(data, f, indent=1)
        f.write("\n")
    print(f"wrote {out}: sklearn lml {result['lml']:.6f}, {evaluations} evaluations, {seconds:.2f} s")


def timing(path, joints=None, evaluations=None, restarts=None):
    with open(path) as f:
        data = json.load(f)
    dof = data["dof"]
    restarts = data["restarts"] if restarts is None else restarts
    x = np.array(data["x"]).reshape(-1, 3 * dof)
    u = np.array(data["u"]).reshape(-1, dof)
    xs, _ = standardise(x)
    if evaluations:
        gp = GaussianProcessRegressor(kernel(3 * dof), alpha=0.0, optimizer=None, normalize_y=True).fit(xs, u[:, 0])
        theta = gp.kernel_.theta
        t0 = time.perf_counter()
        for _ in range(evaluations):
            lml, _ = gp.log_marginal_likelihood(theta, eval_gradient=True)
        seconds = (time.perf_counter() - t0) / evaluations
        print(f"sklearn {sklearn.__version__}: n = {len(u)}, d = {3 * dof}: {seconds:.3f} s per LML + gradient (lml {lml:.4f})")
        return
    print(f"sklearn {sklearn.__version__}: n = {len(u)}, d = {3 * dof}, {1 + restarts} starts per joint")
    total = 0.0
    for i in range(dof if joints is None else min(joints, dof)):
        gp, seconds, evaluations = fit(xs, u[:, i], restarts)
        total += seconds
        h = hyper(gp)
        ell = " ".join(f"{v:.3g}" for v in h["length_scales"])
        print(
            f"joint {i}: {seconds:8.1f} s, {evaluations:4d} evaluations ({seconds / evaluations:.3f} s each), "
            f"lml {h['lml']:.4f}, sigma_f {h['signal_sd']:.4g}, sigma_n {h['noise_sd']:.4g}, l [{ell}]"
        )
    print(f"total {total:.1f} s")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    f = sub.add_parser("fixture")
    f.add_argument("--out", default="tests/data/gp_reference.json")
    t = sub.add_parser("timing")
    t.add_argument("file")
    t.add_argument("--joints", type=int, default=None)
    t.add_argument("--evaluations", type=int, default=None)
    t.add_argument("--restarts", type=int, default=None)
    a = p.parse_args()
    if a.command == "fixture":
        fixture(a.out)
    else:
        timing(a.file, a.joints, a.evaluations, a.restarts)


if __name__ == "__main__":
    sys.exit(main())
