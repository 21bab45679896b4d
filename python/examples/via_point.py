"""Fit a ProMP to five double-pendulum demonstrations, condition it on a via-point, execute the
conditioned ProMP with the learned model and plot joint 1 (python/examples/via_point.py)."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import promp_rollout as pr

demos = pr.demos("double-pendulum", 5, seed=1)
promp = pr.fit(demos)
via = promp.condition(1.5, [0.65, -0.55], std=0.02)
run = pr.batch_eval(demos=demos, promp=via, rollouts=200)
print(run.summary["dist_error"], run.summary["reproduces"])

t = demos.t
for p, colour, label in ((promp, "tab:red", "learned ProMP"), (via, "tab:orange", "conditioned on q1(1.5) = 0.65")):
    m, s = p.mean(t)[:, 0], p.std(t)[:, 0]
    plt.fill_between(t, m - 2 * s, m + 2 * s, color=colour, alpha=0.2)
    plt.plot(t, m, color=colour, label=f"{label} (mean ± 2σ)")
q = run.rollouts[:, :, 0]
plt.plot(t, q[:10].T, color="tab:green", lw=0.7, alpha=0.6)
plt.plot(t, q.mean(axis=0), color="tab:green", label="rollouts, weighted LR (mean, 10 single)")
plt.plot([1.5], [0.65], "ko")
plt.xlabel("t [s]")
plt.ylabel("q1 [rad]")
plt.legend()
plt.savefig("via_point.png", dpi=120)
