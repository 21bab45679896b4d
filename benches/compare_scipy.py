#!/usr/bin/env python3
"""Side-by-side with SciPy on the weighted model's query (issue 12: learned-model speed).

Builds the data of the default run (`promp-rollout demos`: 5 double-pendulum demonstrations,
regression samples (y_k, u_k) -> (y_{k+1} - y_k)/dt), takes the states visited by 64 rollouts
of `promp-rollout batch-eval` as query points, and answers each query as the weighted model
does (src/model/local.rs): the K nearest stored states by cKDTree, tricube weights with the
(K+1)-th distance as bandwidth, the weighted MAP regression with the prior of
configs/default.toml solved by Cholesky per row group, then B, its truncated pseudo-inverse
and h = A y + c. It times that per query (one thread, as a caller would use it), and also
with all K-NN queries batched and the regressions vectorised (SciPy's best case), and
compares with `promp-rollout --threads 1 bench --model weighted`'s model_query_us.

    pip install scipy numpy
    cargo build --release
    python3 benches/compare_scipy.py [--queries 2000]   # honours CARGO_TARGET_DIR

Not needed by the tests or CI.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import tomllib

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.spatial import cKDTree

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target")), "release", "promp-rollout")


def regression_config():
    cfg = tomllib.load(open(os.path.join(ROOT, "configs", "default.toml"), "rb"))
    m = cfg["model"]
    if m.get("position_prior", "velocity") != "velocity":
        sys.exit("this peer implements the velocity prior of the position rows only")
    return m["neighbours"], m["qdot_prior_var"], m["prior_var"], m["pinv_rcond"], cfg["time"]["dt"]


def load_samples(csv, dt):
    """X = [y; u; 1] (samples x p), Ydot (samples x n) from the demonstrations' CSV."""
    rows = np.genfromtxt(csv, delimiter=",", names=True)
    names = rows.dtype.names
    d = sum(1 for c in names if c.startswith("u"))
    order = [f"{p}{i}" for i in range(1, d + 1) for p in ("q", "dq")]
    ys = np.column_stack([rows[c] for c in order])
    us = np.column_stack([rows[f"u{i}"] for i in range(1, d + 1)])
    x, ydot = [], []
    for demo in np.unique(rows["demo"]):
        sel = rows["demo"] == demo
        y, u = ys[sel], us[sel]
        ydot.append((y[1:] - y[:-1]) / dt)
        x.append(np.column_stack([y[:-1], u[:-1], np.ones(len(y) - 1)]))
    return np.vstack(x), np.vstack(ydot), d


def query_points(csv, count):
    rows = np.genfromtxt(csv, delimiter=",", names=True, dtype=None, encoding="utf-8")
    rows = rows[rows["model"] == "weighted"]
    d = sum(1 for c in rows.dtype.names if c.startswith("u"))
    q = np.column_stack([rows[f"{p}{i}"] for i in range(1, d + 1) for p in ("q", "dq")]).astype(float)
    q = q[np.all(np.isfinite(q), axis=1)]
    return q[:count]


def tricube(dist, bandwidth):
    u = dist / bandwidth
    return np.where(u < 1.0, (1.0 - u**3) ** 3, 0.0)


class Peer:
    """The weighted model's query in SciPy/NumPy."""

    def __init__(self, x, ydot, d, k, qdot_var, var, rcond):
        self.x, self.ydot, self.d, self.k, self.rcond = x, ydot, d, k, rcond
        self.n, self.p = 2 * d, x.shape[1]
        self.tree = cKDTree(x[:, : self.n])
        self.lam = (1.0 / var, 1.0 / qdot_var)  # q̈ rows (odd), q̇ rows (even)
        self.prior = np.zeros((self.p, d))  # prior mean of the q̇ rows: e_{q̇_i}
        self.prior[2 * np.arange(d) + 1, np.arange(d)] = 1.0

    def theta(self, phi, t, w):
        """MAP θ (n x p) from the weighted neighbourhood (phi: K x p, t: K x n, w: K)."""
        d = self.d
        wphi = phi * w[:, None]
        gram, moment = wphi.T @ phi, wphi.T @ t
        theta = np.empty((self.n, self.p))
        for group, lam in ((1, self.lam[0]), (0, self.lam[1])):
            rhs = moment[:, group::2] + (lam * self.prior if group == 0 else 0.0)
            theta[group::2] = cho_solve(cho_factor(gram + lam * np.eye(self.p), lower=True), rhs).T
        return theta

    def local_model(self, y):
        n, d, k = self.n, self.d, self.k
        dist, idx = self.tree.query(y, k=k + 1)
        w = tricube(dist[:k], dist[k])
        theta = self.theta(self.x[idx[:k]], self.ydot[idx[:k]], w)
        b = theta[:, n : n + d]
        h = theta[:, :n] @ y + theta[:, n + d]
        return b, np.linalg.pinv(b, rcond=self.rcond), h

    def batched(self, ys):
        """All K-NN queries at once, the regressions as stacked arrays."""
        n, d, k = self.n, self.d, self.k
        dist, idx = self.tree.query(ys, k=k + 1)
        w = tricube(dist[:, :k], dist[:, k:])
        phi, t = self.x[idx[:, :k]], self.ydot[idx[:, :k]]
        wphi = phi * w[..., None]
        gram = np.einsum("qki,qkj->qij", wphi, phi)
        moment = np.einsum("qki,qkr->qir", wphi, t)
        theta = np.empty((len(ys), n, self.p))
        eye = np.eye(self.p)
        for group, lam in ((1, self.lam[0]), (0, self.lam[1])):
            rhs = moment[:, :, group::2] + (lam * self.prior if group == 0 else 0.0)
            theta[:, group::2] = np.swapaxes(np.linalg.solve(gram + lam * eye, rhs), 1, 2)
        b = theta[:, :, n : n + d]
        h = np.einsum("qij,qj->qi", theta[:, :, :n], ys) + theta[:, :, n + d]
        return b, np.linalg.pinv(b, rcond=self.rcond), h


def check_neighbours(peer, ys):
    """cKDTree's K+1 nearest against brute force (distinct distances: the same set)."""
    for y in ys:
        dist, idx = peer.tree.query(y, k=peer.k + 1)
        brute = np.argsort(np.linalg.norm(peer.x[:, : peer.n] - y, axis=1), kind="stable")[: peer.k + 1]
        if set(idx) != set(brute):
            sys.exit("cKDTree and brute force disagree: the comparison would not be like for like")


def time_ours():
    out = subprocess.run(
        [BIN, "--threads", "1", "bench", "--system", "double-pendulum", "--model", "weighted",
         "--rollouts", "64", "--backend", "cpu", "--json"],
        check=True, capture_output=True, text=True).stdout
    row = json.loads(out)["rows"][0]
    return row["model_query_us"], row["model_samples"]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--queries", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    if not os.path.exists(BIN):
        sys.exit(f"build first: cargo build --release ({BIN} missing)")
    k, qdot_var, var, rcond, dt = regression_config()
    with tempfile.TemporaryDirectory() as tmp:
        demos = os.path.join(tmp, "demos.csv")
        subprocess.run([BIN, "demos", "--n", "5", "--out", demos], check=True, capture_output=True)
        subprocess.run([BIN, "batch-eval", "--rollouts", "64", "--out", os.path.join(tmp, "run")],
                       check=True, capture_output=True)
        x, ydot, d = load_samples(demos, dt)
        ys = query_points(os.path.join(tmp, "run", "rollouts.csv"), args.queries)
    peer = Peer(x, ydot, d, k, qdot_var, var, rcond)
    check_neighbours(peer, ys[:20])
    # The same answers both ways (one code path checks the other).
    b1, p1, h1 = peer.local_model(ys[0])
    b2, p2, h2 = peer.batched(ys[:1])
    assert np.allclose(b1, b2[0]) and np.allclose(p1, p2[0]) and np.allclose(h1, h2[0])
    loop, batch = float("inf"), float("inf")
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        for y in ys:
            peer.local_model(y)
        loop = min(loop, (time.perf_counter() - t0) / len(ys))
        t0 = time.perf_counter()
        peer.batched(ys)
        batch = min(batch, (time.perf_counter() - t0) / len(ys))
    ours = [time_ours() for _ in range(args.repeats)]
    our_us = sorted(u for u, _ in ours)[len(ours) // 2]
    print(f"data: {len(x)} samples (D = {d}), K = {k}, {len(ys)} query states of 64 rollouts")
    print(f"scipy {__import__('scipy').__version__} cKDTree + numpy, one query at a time: {loop * 1e6:8.1f} µs per query")
    print(f"scipy, K-NN batched, regressions vectorised:         {batch * 1e6:8.1f} µs per query")
    print(f"promp-rollout --threads 1 bench (model_query_us, median of {len(ours)}): {our_us:8.2f} µs per query")
    print(f"speed-up: {loop * 1e6 / our_us:.0f}x (per query), {batch * 1e6 / our_us:.0f}x (batched)")


if __name__ == "__main__":
    main()
