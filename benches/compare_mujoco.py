#!/usr/bin/env python3
"""Side-by-side with MuJoCo on the same quad pendulum, Panda or UR5 (issue: throughput benchmarks).

`--system quad-pendulum` (the default) builds the chain of docs/math.md §1 in MuJoCo (4 uniform
thin rods, 1 kg, 1 m, hinge joints, q = 0 hanging down, no damping, no contacts, RK4 with 1 ms
steps), checks that MuJoCo and `promp-rollout simulate` agree on a trajectory under the same
torques, then times MuJoCo's multi-threaded `rollout` module against `promp-rollout bench
--controller off` (the same open-loop torques, RK4, 10 substeps of 1 ms per 10 ms control
step) on the same number of threads.

`--system panda` / `--system ur5` loads the vendored URDF (robots/panda/panda.urdf,
robots/ur5/ur5.urdf) in MuJoCo set up as benches/urdf_reference.py does (no geoms, armature,
damping, friction loss, stiffness, joint limits or contacts; gravity 0 0 -9.81; RK4, 1 ms), plus
one <motor> per joint (gear 1, ctrllimited false) so that `rollout` takes the torques as
controls. It checks
  - that a motor's torque acts like qfrc_applied: q̈ with ctrl = tau against q̈ of the plain
    URDF model (MjModel.from_xml_path, as urdf_reference.py loads it) with qfrc_applied = tau,
    at a random state;
  - agreement of `promp-rollout simulate --system S --steps 100 --dt 0.01 --substeps 10` with
    1000 MuJoCo steps of 1 ms from the preset's start (the Panda's ready pose
    [0, -0.785, 0, -2.356, 0, 1.571, 0.785], the UR5's [0, -1.57, 1.57, -1.57, -1.57, 0]),
    qd = 0, under the constant torque gravity(q0) (mj_inverse at qd = q̈ = 0) + offset_acc ·
    M_ii(q0) · (+1, -1, ...), which stays inside the joint ranges for the 1 s (printed);
then times `rollout` (the quad mode's batch: --rollouts rollouts x 300 steps of 10 ms, RK4 at
1 ms, --threads threads; start q0 + N(0, 0.05) rad, torque gravity(q0) + N(0, 0.1 M_ii) per
10 ms step) against `promp-rollout bench --system S --model analytic --controller off
--backend cpu`, best of --repeats on both sides. bench's open loop applies the torques the
controller applied to its rollout 0 (the same for every rollout, from the preset's initial
distribution); it reports most rollouts "diverged" (outside the ProMP's mu ± 5 max sigma),
but in open loop it integrates and counts every step of every rollout whatever the state
(src/engine/cpu.rs), and neither engine's cost per step depends on the state here (no
contacts, no limits). The MuJoCo "diverged" column is the fraction of rollouts that leave a
joint range or turn non-finite (a different criterion, for orientation only).

Both rates are rollout-steps/s of 10 ms control steps (10 RK4 steps of 1 ms each).

    pip install mujoco numpy
    cargo build --release
    python3 benches/compare_mujoco.py [--rollouts 2000] [--threads 2]
    python3 benches/compare_mujoco.py --system panda --rollouts 2000 --threads 2 [--bin PATH]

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
CONTROL_STEPS = 300  # 3 s of 10 ms control steps, bench's default
# The robot arms: URDF, the preset's start (docs/robots.md), the agreement check's torque offset
# offset_acc x M_ii(q0) x (+1, -1, ...) on top of gravity compensation.
ARMS = {
    "panda": {"urdf": "robots/panda/panda.urdf", "q0": [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785],
              "offset_acc": 0.1},
    "ur5": {"urdf": "robots/ur5/ur5.urdf", "q0": [0.0, -1.57, 1.57, -1.57, -1.57, 0.0], "offset_acc": 0.1},
}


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


def strip_to_rigid_body(m):
    """benches/urdf_reference.py's setup: the URDF's rigid bodies and nothing else."""
    m.opt.gravity[:] = (0.0, 0.0, -9.81)
    m.dof_armature[:] = 0.0
    m.dof_damping[:] = 0.0  # the Panda's URDF has <dynamics damping="0.003">
    m.dof_frictionloss[:] = 0.0
    m.jnt_stiffness[:] = 0.0
    m.jnt_limited[:] = 0
    m.opt.disableflags |= (mujoco.mjtDisableBit.mjDSBL_LIMIT | mujoco.mjtDisableBit.mjDSBL_CONTACT
                           | mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS)
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    m.opt.timestep = 0.001
    return m


def arm_models(urdf):
    """(the URDF with one motor per joint, the plain URDF as urdf_reference.py loads it)."""
    path = os.path.join(ROOT, urdf)
    plain = strip_to_rigid_body(mujoco.MjModel.from_xml_path(path))
    spec = mujoco.MjSpec.from_file(path)
    for j in spec.joints:
        a = spec.add_actuator()
        a.name = f"motor_{j.name}"
        a.target = j.name
        a.trntype = mujoco.mjtTrn.mjTRN_JOINT
        a.gear[0] = 1.0
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
    m = strip_to_rigid_body(spec.compile())
    # no meshes or geoms in the vendored files (urdf_reference.py asserts the same)
    assert m.ngeom == 0 and plain.ngeom == 0 and plain.nu == 0, "expected no geoms"
    assert m.nu == m.nv == m.njnt == plain.nv, "expected one motor per revolute joint"
    assert np.all(m.actuator_gainprm[:, 0] == 1.0) and np.all(m.actuator_biasprm == 0.0)
    return m, plain


def check_motors(m, plain, seed=7):
    """max |q̈(ctrl = tau) - q̈(qfrc_applied = tau)| at a random state (motors vs plain URDF)."""
    rng = np.random.default_rng(seed)
    q, qd, tau = rng.uniform(-1, 1, m.nv), rng.uniform(-2, 2, m.nv), rng.uniform(-5, 5, m.nv)
    d, dp = mujoco.MjData(m), mujoco.MjData(plain)
    d.qpos[:], d.qvel[:], d.ctrl[:] = q, qd, tau
    dp.qpos[:], dp.qvel[:], dp.qfrc_applied[:] = q, qd, tau
    mujoco.mj_forward(m, d)
    mujoco.mj_forward(plain, dp)
    assert np.max(np.abs(d.qfrc_actuator - tau)) < 1e-12
    return float(np.max(np.abs(d.qacc - dp.qacc)))


def gravity_and_mass(m, q0):
    """gravity(q0) (mj_inverse at qd = q̈ = 0) and diag M(q0)."""
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    mujoco.mj_inverse(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return d.qfrc_inverse.copy(), np.diag(M).copy()


def check_agreement(model, q0, dq0, tau, system="quad-pendulum", bin_path=BIN, steps=100):
    """MuJoCo vs `promp-rollout simulate` under constant torques; (max |Δstate|, MuJoCo samples)."""
    data = mujoco.MjData(model)
    data.qpos[:] = q0
    data.qvel[:] = dq0
    data.ctrl[:] = tau
    ours = subprocess.run(
        [bin_path, "simulate", "--system", system,
         "--state", ",".join(repr(float(v)) for pair in zip(q0, dq0) for v in pair),
         "--torque", ",".join(repr(float(v)) for v in tau), "--steps", str(steps), "--dt", "0.01",
         "--substeps", "10"],
        check=True, capture_output=True, text=True).stdout.strip().splitlines()[1:]
    assert len(ours) == steps + 1, f"expected {steps + 1} rows, got {len(ours)}"
    worst, samples = 0.0, []
    for k, line in enumerate(ours):
        vals = np.array([float(x) for x in line.split(",")[1:]])
        if k > 0:
            for _ in range(10):
                mujoco.mj_step(model, data)
        mj = np.ravel(np.column_stack([data.qpos, data.qvel]))
        samples.append(mj)
        worst = max(worst, float(np.max(np.abs(mj - vals))))
    return worst, np.array(samples)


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


def time_mujoco_arm(model, q0, g0, m_diag, rollouts, control_steps, threads, repeats=3):
    """time_mujoco for an arm: q0 + N(0, 0.05) rad, qd = 0, torque g0 + N(0, 0.1 M_ii) per 10 ms
    step. Also the fraction of rollouts that leave a joint range or turn non-finite."""
    nstep = control_steps * 10
    nv = model.nv
    data = [mujoco.MjData(model) for _ in range(threads)]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    size = mujoco.mj_stateSize(model, spec)
    state0 = np.zeros(size)
    mujoco.mj_getState(model, data[0], state0, spec)
    rng = np.random.default_rng(0)
    init = np.tile(state0, (rollouts, 1))
    init[:, 1:1 + nv] = np.asarray(q0) + rng.normal(0.0, 0.05, size=(rollouts, nv))  # qpos after time
    tau = g0 + rng.normal(0.0, 1.0, size=(rollouts, control_steps, nv)) * (0.1 * m_diag)
    control = np.repeat(tau, 10, axis=1)
    # outputs allocated once, outside the timing (bench does not store trajectories either)
    state = np.empty((rollouts, nstep, size))
    sensordata = np.empty((rollouts, nstep, model.nsensordata))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        rollout.rollout(model, data, init, control, nstep=nstep, state=state, sensordata=sensordata)
        best = min(best, time.perf_counter() - t0)
    qs = state[:, :, 1:1 + nv]
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    bad = ~np.isfinite(state).all(axis=(1, 2)) | ((qs < lo) | (qs > hi)).any(axis=(1, 2))
    return rollouts * control_steps / best, best, float(np.mean(bad))


def time_ours(rollouts, threads, system="quad-pendulum", bin_path=BIN, repeats=1):
    """bench --controller off: (rate, wall, diverged fraction, steps) of the best of `repeats`."""
    out = subprocess.run(
        [bin_path, "--threads", str(threads), "bench", "--system", system, "--model", "analytic",
         "--controller", "off", "--rollouts", ",".join([str(rollouts)] * repeats), "--backend", "cpu",
         "--json"],
        check=True, capture_output=True, text=True).stdout
    row = max(json.loads(out)["rows"], key=lambda r: r["rollout_steps_per_second"])
    return row["rollout_steps_per_second"], row["wall_seconds"], row["diverged_fraction"], row["steps"]


def main_quad(args):
    model = mujoco.MjModel.from_xml_string(quad_pendulum_xml())
    q0 = np.array([0.4, -0.3, 0.2, 0.1])
    dq0 = np.array([0.5, 0.0, -0.5, 1.0])
    tau = np.array([3.0, -1.0, 0.5, 0.2])
    worst, _ = check_agreement(model, q0, dq0, tau, bin_path=args.bin)
    print(f"trajectory agreement (1 s, 4 links, constant torques): max |Δstate| = {worst:.3e}")
    if worst > 1e-6:
        sys.exit("MuJoCo and promp-rollout disagree: the comparison would not be like for like")
    control_steps = CONTROL_STEPS
    mj_rate, mj_wall = time_mujoco(model, args.rollouts, control_steps, args.threads)
    our_rate, our_wall, _, _ = time_ours(args.rollouts, args.threads, bin_path=args.bin)
    print(f"mujoco {mujoco.__version__} rollout: {args.rollouts} rollouts x {control_steps} steps of 10 ms "
          f"(RK4, 1 ms), {args.threads} threads: {mj_wall:.3f} s, {mj_rate:,.0f} rollout-steps/s")
    print(f"promp-rollout bench --controller off:  {our_wall:.3f} s, {our_rate:,.0f} rollout-steps/s")
    print(f"ratio promp-rollout / mujoco: {our_rate / mj_rate:.2f}x")


def main_arm(args):
    cfg = ARMS[args.system]
    model, plain = arm_models(cfg["urdf"])
    n = model.nv
    d_motor = check_motors(model, plain)
    print(f"{args.system}: {n} joints; motor (ctrl) vs qfrc_applied on the plain URDF model: "
          f"max |Δq̈| = {d_motor:.3e}")
    if d_motor > 1e-10:
        sys.exit("the motors do not apply the torques as qfrc_applied does")
    q0 = np.array(cfg["q0"], dtype=float)
    dq0 = np.zeros(n)
    g0, m_diag = gravity_and_mass(model, q0)
    signs = np.array([1.0 if i % 2 == 0 else -1.0 for i in range(n)])
    tau = g0 + cfg["offset_acc"] * signs * m_diag
    worst, samples = check_agreement(model, q0, dq0, tau, system=args.system, bin_path=args.bin)
    qs = samples[:, 0::2]
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    margin = float(np.min(np.minimum(qs - lo, hi - qs)))
    print(f"trajectory agreement (1 s, q0 = preset start, qd = 0, tau = gravity(q0) + {cfg['offset_acc']} M_ii "
          f"(+-)): max |Δstate| = {worst:.3e}; max |q - q0| {np.max(np.abs(qs - q0)):.3f} rad, "
          f"max |qd| {np.max(np.abs(samples[:, 1::2])):.3f} rad/s, min margin to limits {margin:.3f} rad")
    if worst > 1e-6:
        sys.exit("MuJoCo and promp-rollout disagree: the comparison would not be like for like")
    if margin <= 0.0:
        sys.exit("the agreement trajectory leaves the joint ranges")
    control_steps = CONTROL_STEPS
    mj_rate, mj_wall, mj_out = time_mujoco_arm(model, q0, g0, m_diag, args.rollouts, control_steps,
                                               args.threads, args.repeats)
    our_rate, our_wall, our_div, our_steps = time_ours(args.rollouts, args.threads, args.system, args.bin,
                                                       args.repeats)
    assert our_steps == control_steps, f"bench ran {our_steps} steps, not {control_steps}"
    print(f"mujoco {mujoco.__version__} rollout: {args.rollouts} rollouts x {control_steps} steps of 10 ms "
          f"(RK4, 1 ms), {args.threads} threads, best of {args.repeats}: {mj_wall:.3f} s, "
          f"{mj_rate:,.0f} rollout-steps/s (left a joint range: {mj_out:.3f})")
    print(f"promp-rollout bench --system {args.system} --controller off, best of {args.repeats}: "
          f"{our_wall:.3f} s, {our_rate:,.0f} rollout-steps/s (diverged: {our_div:.3f}, all steps integrated)")
    print(f"ratio promp-rollout / mujoco: {our_rate / mj_rate:.2f}x")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--system", choices=["quad-pendulum", *ARMS], default="quad-pendulum")
    ap.add_argument("--rollouts", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--repeats", type=int, default=3,
                    help="arms: best of this many timed runs on both sides (the quad mode: MuJoCo best of 3, "
                         "bench once)")
    ap.add_argument("--bin", default=BIN, help="promp-rollout binary (default: target/release/promp-rollout)")
    args = ap.parse_args()
    if not os.path.exists(args.bin):
        sys.exit(f"build first: cargo build --release ({args.bin} missing)")
    if args.system == "quad-pendulum":
        main_quad(args)
    else:
        main_arm(args)


if __name__ == "__main__":
    main()
