#!/usr/bin/env python3
"""Side-by-side with MuJoCo on the same quad pendulum (issue: throughput benchmarks).

Builds the chain of docs/math.md §1 in MuJoCo (4 uniform thin rods, 1 kg, 1 m, hinge joints,
q = 0 hanging down, no damping, no contacts, RK4 with 1 ms steps), checks that MuJoCo and
`promp-rollout simulate` agree on a trajectory under the same torques, then times MuJoCo's
multi-threaded `rollout` module against `promp-rollout bench --controller off` (the same
open-loop torques, RK4, 10 substeps of 1 ms per 10 ms control step) on the same number of
threads.

    pip install mujoco numpy
    cargo build --release
    python3 benches/compare_mujoco.py [--rollouts 2000] [--threads 2]

Not needed by the tests or CI.
"""
import argparse
import json
import os
import subprocess
import sys
import time

import mujoco
import numpy as np
from mujoco import rollout

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.join(ROOT, "target", "release", "promp-rollout")


def quad_pendulum_xml(links=4, mass=1.0, length=1.0):
    # Thin uniform rod along the body's -z axis: COM at l/2, inertia m l²/12 about the two
    # perpendicular axes (a tiny axial inertia keeps MuJoCo's inertia check satisfied).
    i_perp = mass * length**2 / 12.0
    body = ""
    for k in reversed(range(links)):
        child = body
        pos = "0 0 0" if k == 0 else f"0 0 {-length}"
        body = f"""
        <body name="link{k + 1}" pos="{pos}">
          <joint name="j{k + 1}" type="hinge" axis="0 -1 0"/>
          <inertial pos="0 0 {-length / 2}" mass="{mass}" diaginertia="{i_perp} {i_perp} 1e-9"/>
          {child}
        </body>"""
    motors = "\n".join(f'<motor joint="j{k + 1}" gear="1" ctrllimited="false"/>' for k in range(links))
    return f"""
<mujoco model="quad-pendulum">
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <worldbody>{body}
  </worldbody>
  <actuator>{motors}</actuator>
</mujoco>"""


def check_agreement(model, steps=100):
    """MuJoCo vs `promp-rollout simulate` under constant torques from a non-trivial state."""
    q0 = np.array([0.4, -0.3, 0.2, 0.1])
    dq0 = np.array([0.5, 0.0, -0.5, 1.0])
    tau = np.array([3.0, -1.0, 0.5, 0.2])
    data = mujoco.MjData(model)
    data.qpos[:] = q0
    data.qvel[:] = dq0
    data.ctrl[:] = tau
    ours = subprocess.run(
        [BIN, "simulate", "--system", "quad-pendulum",
         "--state", ",".join(f"{v}" for pair in zip(q0, dq0) for v in pair),
         "--torque", ",".join(map(str, tau)), "--steps", str(steps), "--dt", "0.01", "--substeps", "10"],
        check=True, capture_output=True, text=True).stdout.strip().splitlines()[1:]
    worst = 0.0
    for k, line in enumerate(ours):
        vals = np.array([float(x) for x in line.split(",")[1:]])
        if k > 0:
            for _ in range(10):
                mujoco.mj_step(model, data)
        mj = np.ravel(np.column_stack([data.qpos, data.qvel]))
        worst = max(worst, float(np.max(np.abs(mj - vals))))
    return worst


def time_mujoco(model, rollouts, control_steps, threads, repeats=3):
    nstep = control_steps * 10  # 1 ms MuJoCo steps per 10 ms control step
    data = [mujoco.MjData(model) for _ in range(threads)]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.zeros(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data[0], state0, spec)
    rng = np.random.default_rng(0)
    init = np.tile(state0, (rollouts, 1))
    init[:, 1:5] = rng.normal(0.0, 0.05, size=(rollouts, 4))  # qpos after time
    # The same open-loop torque for every 1 ms step of a 10 ms control step.
    tau = rng.normal(0.0, 2.0, size=(rollouts, control_steps, 4))
    control = np.repeat(tau, 10, axis=1)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        rollout.rollout(model, data, init, control, nstep=nstep)
        best = min(best, time.perf_counter() - t0)
    return rollouts * control_steps / best, best


def time_ours(rollouts, threads):
    out = subprocess.run(
        [BIN, "--threads", str(threads), "bench", "--system", "quad-pendulum", "--model", "analytic",
         "--controller", "off", "--rollouts", str(rollouts), "--backend", "cpu", "--json"],
        check=True, capture_output=True, text=True).stdout
    row = json.loads(out)["rows"][0]
    return row["rollout_steps_per_second"], row["wall_seconds"]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rollouts", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    args = ap.parse_args()
    if not os.path.exists(BIN):
        sys.exit(f"build first: cargo build --release ({BIN} missing)")
    model = mujoco.MjModel.from_xml_string(quad_pendulum_xml())
    worst = check_agreement(model)
    print(f"trajectory agreement (1 s, 4 links, constant torques): max |Δstate| = {worst:.3e}")
    if worst > 1e-6:
        sys.exit("MuJoCo and promp-rollout disagree: the comparison would not be like for like")
    control_steps = 300
    mj_rate, mj_wall = time_mujoco(model, args.rollouts, control_steps, args.threads)
    our_rate, our_wall = time_ours(args.rollouts, args.threads)
    print(f"mujoco {mujoco.__version__} rollout: {args.rollouts} rollouts x {control_steps} steps of 10 ms "
          f"(RK4, 1 ms), {args.threads} threads: {mj_wall:.3f} s, {mj_rate:,.0f} rollout-steps/s")
    print(f"promp-rollout bench --controller off:  {our_wall:.3f} s, {our_rate:,.0f} rollout-steps/s")
    print(f"ratio promp-rollout / mujoco: {our_rate / mj_rate:.2f}x")


if __name__ == "__main__":
    main()
