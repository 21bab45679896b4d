#!/usr/bin/env python3
"""MuJoCo and Pinocchio reference dynamics for the vendored robot arms (robots/*/*.urdf).

Loads robots/panda/panda.urdf (Franka Panda, 7 revolute joints, hand removed) and
robots/ur5/ur5.urdf (UR5, 6 revolute joints) in MuJoCo and in Pinocchio, set up so that the two
describe the same rigid-body model: no meshes or geoms (the files have none), armature,
damping (MuJoCo imports the URDF's <dynamics damping>: the Panda's 0.003 is zeroed), friction
loss, stiffness, joint limits (jnt_limited = 0 and mjDSBL_LIMIT) and contacts switched off, no
actuators, torques through qfrc_applied, gravity (0, 0, -9.81) along the root's -z. It checks
that they agree and (re)writes tests/data/urdf_reference/<robot>.json with

  - metadata: joint names (serial chain from the root), types, axes, position/effort/velocity
    limits, versions, and the largest MuJoCo-vs-Pinocchio differences found;
  - states: 12 states drawn with numpy default_rng(2026) (q uniform in the joint limits,
    qd uniform in [-2, 2] rad/s, tau uniform in [-0.5, 0.5] x effort limit; the last state puts
    some q outside [-pi, pi], on Panda joint 1 outside its limits), each with qdd (Pinocchio
    ABA, the reference), qdd_mujoco, the full mass matrix M (CRBA, row-major) and the bias
    b = rnea(q, qd, 0), so that M qdd + b = tau;
  - armature_damping: 3 states with armature 0.1 and viscous damping 0.5 N m s/rad on every
    joint, qdd = (M + diag(armature))^-1 (tau - damping qd - b), from both MuJoCo
    (dof_armature, dof_damping) and Pinocchio (model.armature, tau - d qd);
  - trajectory: MuJoCo RK4, dt = 1 ms, 1 s, constant tau = rnea(q0, 0, 0) + a small offset from
    q0 and qd0 = 0, the state [q, qd] every 10 ms (101 samples);
    checked against a plain RK4 over Pinocchio's ABA in numpy. q0 is a fixed pose inside the
    ranges (see ROBOTS: the mid-range Panda pose is too unstable for 1 s of constant torque).

    pip install mujoco==4.2.0 pin==4.1.0 numpy==2.4.6     # e.g. into a venv outside the repo
    python3 benches/urdf_reference.py

Rewrites tests/data/urdf_reference/panda.json and ur5.json every run (checked in; the script
is not needed by the tests or CI). example-robot-data==6.0.0 is only needed to re-derive the
URDFs themselves, see robots/LICENSES.md.
"""
import json
import os
import sys
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pinocchio as pin

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT_DIR = os.path.join(ROOT, "tests", "data", "urdf_reference")
GRAVITY = (0.0, 0.0, -9.81)
SEED = 2026
N_STATES = 12
ARMATURE = 0.1
DAMPING = 0.5
DT = 0.001
STEPS = 1000
SAMPLE_EVERY = 10
ROBOTS = {
    # wide: joint index -> q for the last state, outside [-pi, pi] (trig range reduction).
    # Panda joint 6 allows 3.7 > pi; joint 1 at -4.0 is outside its limits (dynamics do not care).
    # q0 / offset_acc: the trajectory's start and its torque offset, offset_acc x M_ii(q0) x
    # (+1, -1, +1, ...) on top of gravity compensation rnea(q0, 0, 0). The middle of the Panda's
    # ranges is an unstable equilibrium (linearised e-folding rate 6.2 /s): any constant torque
    # leaves the joint ranges within 1 s there. This q0 has the rate 2.2 /s, about the lowest the
    # Panda's ranges allow (its base points up); the UR5 pose is a stable one (rate 0).
    "panda": {"urdf": "robots/panda/panda.urdf", "wide": {5: 3.7, 0: -4.0},
              "q0": [-0.25, 1.2, -0.05, -1.45, -0.8, 1.2, 0.65], "offset_acc": 0.1},
    # UR5: shoulder_pan and wrist_1 allow +-2 pi.
    "ur5": {"urdf": "robots/ur5/ur5.urdf", "wide": {0: 4.0, 3: -5.0},
            "q0": [0.4, 0.3, 0.9, -0.3, 0.5, 0.2], "offset_acc": 0.5},
}


def urdf_joints(path):
    """Joint types and axes as written in the URDF (moving joints in chain order, fixed ones)."""
    root = ET.parse(path).getroot()
    info = {}
    for j in root.findall("joint"):
        axis = j.find("axis")
        xyz = [float(v) for v in axis.get("xyz").split()] if axis is not None else None
        info[j.get("name")] = {"type": j.get("type"), "axis": xyz,
                               "parent": j.find("parent").get("link"), "child": j.find("child").get("link")}
    return info


def mujoco_model(path):
    m = mujoco.MjModel.from_xml_path(path)
    assert m.nu == 0 and m.ngeom == 0, "expected no actuators and no geoms"
    m.opt.gravity[:] = GRAVITY
    m.dof_armature[:] = 0.0
    m.dof_damping[:] = 0.0
    m.dof_frictionloss[:] = 0.0
    m.jnt_stiffness[:] = 0.0
    m.jnt_limited[:] = 0
    m.opt.disableflags |= (mujoco.mjtDisableBit.mjDSBL_LIMIT | mujoco.mjtDisableBit.mjDSBL_CONTACT
                           | mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS)
    return m


def pinocchio_model(path):
    m = pin.buildModelFromUrdf(path)
    m.gravity.linear = np.array(GRAVITY)
    m.armature[:] = 0.0
    assert m.nq == m.nv, "continuous joints (nq != nv) are not handled"
    return m


def mj_eval(m, d, q, qd, tau):
    d.qpos[:] = q
    d.qvel[:] = qd
    d.qfrc_applied[:] = tau
    d.ctrl[:] = 0.0
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return d.qacc.copy(), M, d.qfrc_bias.copy()


def pin_mass(m, d, q):
    M = pin.crba(m, d, q).copy()
    return np.triu(M) + np.triu(M, 1).T


def pin_eval(m, d, q, qd, tau):
    qdd = pin.aba(m, d, q, qd, tau).copy()
    M = pin_mass(m, d, q)
    b = pin.rnea(m, d, q, qd, np.zeros(m.nv)).copy()
    return qdd, M, b


def rk4_pinocchio(m, d, q0, qd0, tau, dt, steps):
    def f(q, v):
        return v, pin.aba(m, d, q, v, tau).copy()

    q, v = q0.copy(), qd0.copy()
    out = [np.concatenate([q, v])]
    for k in range(1, steps + 1):
        k1q, k1v = f(q, v)
        k2q, k2v = f(q + 0.5 * dt * k1q, v + 0.5 * dt * k1v)
        k3q, k3v = f(q + 0.5 * dt * k2q, v + 0.5 * dt * k2v)
        k4q, k4v = f(q + dt * k3q, v + dt * k3v)
        q = q + dt / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q)
        v = v + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        if k % SAMPLE_EVERY == 0:
            out.append(np.concatenate([q, v]))
    return np.array(out)


def fl(x):
    """numpy array / scalar -> plain Python floats (json writes their full repr)."""
    return np.asarray(x, dtype=float).tolist()


def build(name, cfg):
    path = os.path.join(ROOT, cfg["urdf"])
    mm = mujoco_model(path)
    md = mujoco.MjData(mm)
    pm = pinocchio_model(path)
    pd = pm.createData()
    n = pm.nv
    names = list(pm.names)[1:]
    mj_names = [mm.joint(i).name for i in range(mm.njnt)]
    assert names == mj_names, (names, mj_names)
    joints = urdf_joints(path)
    lo, hi = pm.lowerPositionLimit.copy(), pm.upperPositionLimit.copy()
    effort, vel = pm.effortLimit.copy(), pm.velocityLimit.copy()
    for i, jn in enumerate(names):
        if joints[jn]["type"] == "continuous" or not (np.isfinite(lo[i]) and np.isfinite(hi[i])):
            lo[i], hi[i] = -np.pi, np.pi
    fixed = [k for k, v in joints.items() if v["type"] == "fixed"]
    axes = [joints[jn]["axis"] for jn in names]

    # --- random states -------------------------------------------------------------------
    rng = np.random.default_rng(SEED)
    states, dq, dM, db = [], 0.0, 0.0, 0.0
    for s in range(N_STATES):
        q = rng.uniform(lo, hi)
        qd = rng.uniform(-2.0, 2.0, n)
        tau = rng.uniform(-0.5, 0.5, n) * effort
        note = None
        if s == N_STATES - 1:
            for i, v in cfg["wide"].items():
                q[i] = v
            note = "q outside [-pi, pi] on joints " + ", ".join(
                f"{names[i]} = {v}" for i, v in cfg["wide"].items())
        qdd, M, b = pin_eval(pm, pd, q, qd, tau)
        qdd_mj, M_mj, b_mj = mj_eval(mm, md, q, qd, tau)
        assert np.max(np.abs(M @ qdd + b - tau)) < 1e-9
        dq, dM, db = max(dq, np.max(np.abs(qdd - qdd_mj))), max(dM, np.max(np.abs(M - M_mj))), \
            max(db, np.max(np.abs(b - b_mj)))
        st = {"q": fl(q), "qd": fl(qd), "tau": fl(tau), "qdd": fl(qdd), "qdd_mujoco": fl(qdd_mj),
              "M": fl(M), "b": fl(b), "within_limits": bool(np.all((q >= lo) & (q <= hi)))}
        if note:
            st["note"] = note
        states.append(st)

    # --- armature and damping ------------------------------------------------------------
    mm.dof_armature[:] = ARMATURE
    mm.dof_damping[:] = DAMPING
    pm.armature[:] = ARMATURE
    arm_states, d_arm = [], 0.0
    for _ in range(3):
        q = rng.uniform(lo, hi)
        qd = rng.uniform(-2.0, 2.0, n)
        tau = rng.uniform(-0.5, 0.5, n) * effort
        qdd = pin.aba(pm, pd, q, qd, tau - DAMPING * qd).copy()
        pm.armature[:] = 0.0
        M = pin_mass(pm, pd, q)  # without armature
        pm.armature[:] = ARMATURE
        b = pin.rnea(pm, pd, q, qd, np.zeros(n)).copy()  # armature does not enter at qdd = 0
        by_formula = np.linalg.solve(M + ARMATURE * np.eye(n), tau - DAMPING * qd - b)
        qdd_mj, M_mj, _ = mj_eval(mm, md, q, qd, tau)
        assert np.max(np.abs(by_formula - qdd)) < 1e-9, "Pinocchio armature convention changed"
        d_arm = max(d_arm, np.max(np.abs(qdd - qdd_mj)), np.max(np.abs(M + ARMATURE * np.eye(n) - M_mj)))
        arm_states.append({"q": fl(q), "qd": fl(qd), "tau": fl(tau), "qdd": fl(qdd), "qdd_mujoco": fl(qdd_mj),
                           "M": fl(M), "M_eff": fl(M + ARMATURE * np.eye(n)), "b": fl(b)})
    mm.dof_armature[:] = 0.0
    mm.dof_damping[:] = 0.0
    pm.armature[:] = 0.0

    # --- trajectory ----------------------------------------------------------------------
    q0 = np.array(cfg["q0"], dtype=float)
    assert np.all((q0 > lo) & (q0 < hi))
    qd0 = np.zeros(n)
    signs = np.array([1.0 if i % 2 == 0 else -1.0 for i in range(n)])
    g0 = pin.rnea(pm, pd, q0, qd0, np.zeros(n)).copy()
    M0 = pin_mass(pm, pd, q0)
    offset = cfg["offset_acc"] * signs * np.diag(M0)
    tau_traj = g0 + offset
    # linearisation about the equilibrium q0: qdd = -M^-1 dg/dq (q - q0); largest real growth rate
    lam = np.linalg.eigvals(-np.linalg.solve(M0, pin.computeGeneralizedGravityDerivatives(pm, pd, q0)))
    rate = float(np.sqrt(max(np.max(lam.real), 0.0)))
    mm.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    mm.opt.timestep = DT
    md = mujoco.MjData(mm)
    md.qpos[:] = q0
    md.qvel[:] = qd0
    md.qfrc_applied[:] = tau_traj
    samples = [np.concatenate([md.qpos, md.qvel])]
    for k in range(1, STEPS + 1):
        mujoco.mj_step(mm, md)
        if k % SAMPLE_EVERY == 0:
            samples.append(np.concatenate([md.qpos, md.qvel]))
    samples = np.array(samples)
    ours = rk4_pinocchio(pm, pd, q0, qd0, tau_traj, DT, STEPS)
    d_traj = float(np.max(np.abs(ours - samples)))
    qs = samples[:, :n]
    margin = float(np.min(np.minimum(qs - lo, hi - qs)))
    max_qd = float(np.max(np.abs(samples[:, n:])))

    meta = {
        "robot": name,
        "urdf": cfg["urdf"],
        "generator": "benches/urdf_reference.py",
        "mujoco_version": mujoco.__version__,
        "pinocchio_version": pin.__version__,
        "numpy_version": np.__version__,
        "gravity": list(GRAVITY),
        "nq": n,
        "joint_names": names,
        "joint_types": [joints[jn]["type"] for jn in names],
        "joint_axes": axes,
        "fixed_joints": fixed,
        "lower": fl(lo),
        "upper": fl(hi),
        "effort": fl(effort),
        "velocity": fl(vel),
        "urdf_damping_ignored": fl(pm.damping),
        "conventions": "q1..qN along the URDF serial chain from the root; M row-major; b = rnea(q, qd, 0); "
                       "M qdd + b = tau; no armature, damping, friction, limits or contacts in 'states'",
        "seed": SEED,
        "max_abs_diff_qdd": float(dq),
        "max_abs_diff_M": float(dM),
        "max_abs_diff_b": float(db),
        "max_abs_diff_armature_damping": float(d_arm),
        "max_abs_diff_trajectory_rk4_vs_mujoco": d_traj,
    }
    doc = {
        "metadata": meta,
        "states": states,
        "armature_damping": {
            "armature": ARMATURE, "damping": DAMPING,
            "convention": "M_eff = M + diag(armature); qdd = M_eff^-1 (tau - damping qd - b); "
                          "MuJoCo dof_armature/dof_damping, Pinocchio model.armature with tau - damping qd",
            "states": arm_states,
        },
        "trajectory": {
            "integrator": "MuJoCo RK4 (mj_step), torque through qfrc_applied, held constant",
            "q0": fl(q0), "qd0": fl(qd0), "tau": fl(tau_traj), "gravity_torque_q0": fl(g0),
            "offset": fl(offset),
            "offset_rule": f"{cfg['offset_acc']} rad/s^2 x M_ii(q0) x (+1, -1, +1, ...)",
            "unstable_rate_q0": rate,
            "dt": DT, "steps": STEPS, "sample_every": SAMPLE_EVERY,
            "t": fl(np.arange(0, STEPS + 1, SAMPLE_EVERY) * DT),
            "state": fl(samples),
            "max_abs_qd": max_qd,
            "min_margin_to_limits": margin,
        },
    }
    return doc


def dumps(obj, indent=0):
    """JSON with one line per vector (lists of numbers), full float repr."""
    pad, inner = " " * indent, " " * (indent + 1)
    if isinstance(obj, dict):
        items = [f"{inner}{json.dumps(k)}: {dumps(v, indent + 1)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, list) and obj and all(isinstance(x, (list, dict)) for x in obj):
        return "[\n" + ",\n".join(inner + dumps(x, indent + 1) for x in obj) + "\n" + pad + "]"
    return json.dumps(obj)


def main():
    os.makedirs(OUT_DIR, exist_ok=True)
    worst = 0.0
    for name, cfg in ROBOTS.items():
        doc = build(name, cfg)
        out = os.path.join(OUT_DIR, f"{name}.json")
        with open(out, "w") as f:
            f.write(dumps(doc) + "\n")
        m, t = doc["metadata"], doc["trajectory"]
        print(f"{name}: {m['nq']} joints {m['joint_names']}")
        print(f"  max |MuJoCo - Pinocchio|: qdd {m['max_abs_diff_qdd']:.2e}, M {m['max_abs_diff_M']:.2e}, "
              f"b {m['max_abs_diff_b']:.2e}; armature+damping {m['max_abs_diff_armature_damping']:.2e}")
        print(f"  trajectory: own RK4 over ABA vs MuJoCo RK4 {m['max_abs_diff_trajectory_rk4_vs_mujoco']:.2e}, "
              f"max |qd| {t['max_abs_qd']:.3f} rad/s, min margin to limits {t['min_margin_to_limits']:.3f} rad")
        print(f"  wrote {os.path.relpath(out, ROOT)} ({os.path.getsize(out) / 1024:.1f} KiB)")
        worst = max(worst, m["max_abs_diff_qdd"], m["max_abs_diff_armature_damping"],
                    m["max_abs_diff_trajectory_rk4_vs_mujoco"])
    if worst > 1e-8:
        sys.exit(f"MuJoCo and Pinocchio disagree ({worst:.2e}): the references would not be trustworthy")


if __name__ == "__main__":
    main()
