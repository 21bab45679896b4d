"""pytest suite of the Python package (run by .ci/run after `cargo test --release`)."""

import json
import os
import pathlib
import subprocess

import numpy as np
import pytest

import promp_rollout as pr

REPO = pathlib.Path(__file__).resolve().parents[2]


def cli():
    """The command-line binary the test compares with (built by `cargo test --release`)."""
    path = pathlib.Path(os.environ.get("PROMP_ROLLOUT_BIN", REPO / "target" / "release" / "promp-rollout"))
    assert path.is_file(), f"{path} not built: run `cargo build --release` (or set PROMP_ROLLOUT_BIN)"
    return str(path)


def test_the_same_config_gives_the_same_numbers_as_the_cli(tmp_path):
    config = {"system": {"kind": "pendulum"}, "rollouts": {"n": 40}, "seed": 3}
    toml = tmp_path / "run.toml"
    toml.write_text('seed = 3\n[system]\nkind = "pendulum"\n[rollouts]\nn = 40\n')
    out = subprocess.run(
        [cli(), "batch-eval", "--config", str(toml), "--json", "--out", str(tmp_path / "out")],
        check=True, capture_output=True, text=True,
    )
    want = json.loads(out.stdout)
    for got in (pr.batch_eval(config), pr.batch_eval(str(toml)), pr.batch_eval(system="pendulum", rollouts=40, seed=3)):
        s = got.summary
        for key in ("dist_error", "dist_error_max", "diverged_fraction", "pd_share", "clipped", "pred_err_ydot"):
            assert s[key] == want[key], key
        assert s["reference"]["dist_error"] == want["reference"]["dist_error"]
        assert s["reproduces"] == want["reproduces"]


def test_via_points_match_the_cli(tmp_path):
    args = ["--system", "pendulum", "--rollouts", "30", "--via", "1.2:0.5:0.05", "--via", "2.0:0.3"]
    out = subprocess.run([cli(), "batch-eval", *args, "--json", "--out", str(tmp_path)], check=True,
                         capture_output=True, text=True)
    want = json.loads(out.stdout)
    got = pr.batch_eval(system="pendulum", rollouts=30, via=[(1.2, [0.5], 0.05), (2.0, [0.3])]).summary
    assert got["dist_error"] == want["dist_error"]
    assert got["config"]["promp"]["via"] == want["config"]["promp"]["via"]


def basis(promp_json, t):
    """The normalised Gaussian basis φ(t) of docs/math.md §2, written again in NumPy."""
    c = np.asarray(promp_json["centres"])
    b = np.exp(-((t - c) ** 2) / (2.0 * promp_json["width"]))
    return b / b.sum()


def test_conditioning_is_the_gaussian_conditional_of_the_weights():
    p = pr.fit(pr.demos("double-pendulum", 5, seed=2))
    t, q, std = 1.3, np.array([0.4, -0.3]), 0.02
    c = p.condition(t, q, std)
    pj = json.loads(p.to_json())
    mu, sigma = np.asarray(pj["mu_w"]), np.asarray(pj["sigma_w"])
    psi = np.kron(np.eye(2), basis(pj, t))  # position rows, joint-major weights
    s = psi @ sigma @ psi.T + std**2 * np.eye(2)
    k = sigma @ psi.T @ np.linalg.inv(s)
    mu_c = mu + k @ (q - psi @ mu)
    sigma_c = sigma - k @ psi @ sigma
    np.testing.assert_allclose(c.mu_w, mu_c, rtol=0, atol=1e-9)
    np.testing.assert_allclose(c.sigma_w, sigma_c, rtol=0, atol=1e-9)
    # The conditioned marginal at t: near q, with about std of spread.
    np.testing.assert_allclose(c.mean(t), psi @ mu_c, atol=1e-9)
    assert np.all(np.abs(c.mean(t) - q) < 3 * std) and np.all(c.std(t) < 1.5 * std)
    # The original is unchanged.
    np.testing.assert_allclose(p.mu_w, mu)


def test_arrays_have_the_documented_shapes_and_dtypes():
    d = pr.demos("double-pendulum", 3, seed=1)
    T = len(d.t)
    assert len(d) == 3 and T == 301
    for a, shape in ((d.t, (T,)), (d.q, (3, T, 2)), (d.dq, (3, T, 2)), (d.u, (3, T - 1, 2))):
        assert a.shape == shape and a.dtype == np.float64
    p = pr.fit(d, basis=30, width=0.3)
    assert p.mean(1.0).shape == (2,) and p.std(1.0).shape == (2,) and p.cov(1.0).shape == (2, 2)
    ts = np.linspace(0, 3, 7)
    assert p.mean(ts).shape == (7, 2) and p.std(ts).shape == (7, 2) and p.cov(ts).shape == (7, 2, 2)
    np.testing.assert_allclose(np.sqrt(np.diagonal(p.cov(ts), axis1=1, axis2=2)), p.std(ts))
    for bad in [float("nan"), float("inf")]:
        with pytest.raises(pr.PrompRolloutError, match="t must be finite"):
            p.mean(bad)
    assert p.sample(4, seed=5).shape == (4, T, 2)
    np.testing.assert_array_equal(p.sample(4, seed=5), p.sample(4, seed=5))
    assert p.mu_w.shape == (60,) and p.sigma_w.shape == (60, 60)
    r = pr.batch_eval(rollouts=12)
    assert r.rollouts.shape == (12, T, 4) and r.controls.shape == (12, T - 1, 2)
    assert r.rollouts.dtype == np.float64 and isinstance(r.summary, dict)
    y = pr.simulate("quad-pendulum", [0.1, 0.0] * 4, [0.0] * 4, 25, dt=0.005)
    assert y.shape == (26, 8) and y.dtype == np.float64


def test_json_round_trip_and_user_arrays():
    d = pr.demos("pendulum", 4, seed=7)
    p = pr.fit(d)
    q = pr.ProMP.from_json(p.to_json())
    np.testing.assert_array_equal(q.mu_w, p.mu_w)
    np.testing.assert_array_equal(q.mean(d.t), p.mean(d.t))
    # The same demonstrations given back as arrays run exactly as the generated ones.
    back = pr.Demos.from_arrays(d.t, d.q, d.dq, d.u)
    np.testing.assert_array_equal(back.q, d.q)
    a = pr.batch_eval(system="pendulum", n_demos=4, seed=7, rollouts=20).summary
    b = pr.batch_eval(system="pendulum", seed=7, rollouts=20, demos=back).summary
    assert a["dist_error"] == b["dist_error"]
    # Without velocities they are derived; without motor signals a learned model refuses.
    assert pr.Demos.from_arrays(d.t, d.q).dq.shape == d.dq.shape
    with pytest.raises(pr.PrompRolloutError, match="motor signals"):
        pr.batch_eval(system="pendulum", rollouts=5, demos=pr.Demos.from_arrays(d.t, d.q))
    # A given ProMP is executed instead of a fitted one.
    c = p.condition(1.5, [0.6], 0.05)
    r = pr.batch_eval(system="pendulum", seed=7, rollouts=20, promp=c, model="analytic", pd=False, clip=False)
    got = r.summary["config"]["promp"]
    assert got["basis"] == 50 and r.rollouts.shape == (20, 301, 2)


def test_dotted_settings_merge_like_the_toml():
    by_dict = pr.batch_eval({"control": {"pd_gain_scale": 0.5}}, system="pendulum", rollouts=20).summary
    by_settings = pr.batch_eval(settings={"control.pd_gain_scale": 0.5}, system="pendulum", rollouts=20).summary
    by_kwarg = pr.batch_eval(system="pendulum", rollouts=20, **{"control.pd_gain_scale": 0.5}).summary
    assert by_dict["config"] == by_settings["config"] == by_kwarg["config"]
    assert by_dict["dist_error"] == by_settings["dist_error"] == by_kwarg["dist_error"]
    assert by_dict["config"]["control"]["pd_gain_scale"] == 0.5
    # The calibrated verdict's fields reach Python.
    assert 0.0 <= by_dict["p_value"] <= 1.0 and by_dict["null"]["replicates"] == 500


def test_keywords_are_aliases_of_keys():
    # Every keyword is one key of the table (src/config/aliases.rs), set like --set.
    by_keyword = pr.batch_eval(system="pendulum", rollouts=20, pd=False, push=(1.0, [0.5])).summary
    by_keys = pr.batch_eval(
        settings={"system.kind": "pendulum", "rollouts.n": 20, "control.pd": False,
                  "control.push": {"t": 1.0, "torque": [0.5]}}
    ).summary
    assert by_keyword["config"] == by_keys["config"]
    assert by_keyword["push_deflection"] == by_keys["push_deflection"] > 0.0


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: pr.demos("triple-pendulum", 3), "system"),
        (lambda: pr.demos("pendulum", 0), "demos.n"),
        (lambda: pr.batch_eval(rollouts=0), "rollouts.n"),
        (lambda: pr.batch_eval(colour="red"), "unknown keyword \"colour\": expected one of system, n_demos"),
        (lambda: pr.batch_eval(online_batch=4), "online_batch: only applies to online runs"),
            (lambda: pr.batch_eval(push=(1.0, "x")), "push: a push is"),
        (lambda: pr.batch_eval({"rollouts": {"count": 3}}), "count"),
        (lambda: pr.batch_eval(config=42), "config must be"),
        (lambda: pr.batch_eval(config="/no/such/file.toml"), "no/such"),
        (lambda: pr.batch_eval(model="gp"), "control.clip"),
        (lambda: pr.batch_eval(via=[(9.0, [0.1, 0.2])]), "promp.via"),
        (lambda: pr.batch_eval(settings={"control.pd_gain": 1.0}), "control.pd_gain"),
        (lambda: pr.batch_eval(**{"model.b_scale": 0.0}), "model.b_scale"),
        (lambda: pr.batch_eval(settings={"seed": None}), "None"),
        (lambda: pr.simulate("pendulum", [0.1], [0.0], 5), "--state"),
        (lambda: pr.simulate("pendulum", [0.1, 0.0], [0.0], 0), "--steps"),
        (lambda: pr.Demos.from_arrays([0.0, 1.0], np.zeros((1, 3, 1))), "q\\[0\\]"),
        (lambda: pr.Demos.from_arrays([0.0, 1.0, 5.0], np.zeros((1, 3, 1))), "uniformly"),
        (lambda: pr.fit(pr.demos("pendulum", 2), basis=1), "promp.basis"),
        (lambda: pr.fit(pr.demos("pendulum", 2)).condition(1.0, [0.1, 0.2]), "one per joint"),
        (lambda: pr.fit(pr.demos("pendulum", 2)).condition(1.0, [0.1], -1.0), "std"),
        (lambda: pr.ProMP.from_json("{}"), "fit"),
        (lambda: pr.fit(pr.demos("pendulum", 2)).sample(0), "at least 1"),
        (lambda: pr.fit(pr.demos("pendulum", 2)).sample(10**12), "memory"),
        (lambda: pr.fit(pr.demos("pendulum", 2)).condition(10.0, [0.1]), "outside"),
        (lambda: pr.fit(pr.demos("pendulum", 1)), "at least 2 demonstrations"),
    ],
)
def test_bad_arguments_raise_the_cli_message(call, match):
    with pytest.raises(pr.PrompRolloutError, match=match) as e:
        call()
    assert "\n" not in str(e.value) and isinstance(e.value, ValueError)


def test_wrong_types_raise_type_errors():
    with pytest.raises(TypeError):
        pr.demos("pendulum", "three")
    with pytest.raises(TypeError):
        pr.fit("not demos")


def test_version_is_the_package_s():
    import importlib.metadata

    assert pr.__version__ == importlib.metadata.version("promp-rollout")


def test_ctrl_c_raises_keyboard_interrupt_promptly():
    import signal
    import subprocess
    import sys
    import time

    code = (
        "import promp_rollout as pr\n"
        "print('ready', flush=True)\n"
        "try:\n"
        "    pr.batch_eval(system='quad-pendulum', rollouts=20000, model='analytic')\n"
        "    print('finished', flush=True)\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted', flush=True)\n"
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    time.sleep(1.5)  # into the rollouts (about a minute of them)
    sent = time.monotonic()
    p.send_signal(signal.SIGINT)
    out, _ = p.communicate(timeout=60)
    assert out.strip() == "interrupted"
    assert time.monotonic() - sent < 2.0


def test_threads_do_not_change_the_numbers():
    run = {"system": "pendulum", "rollouts": 30, "settings": {"time.duration": 1.0}}
    a, b = pr.batch_eval(threads=1, **run), pr.batch_eval(threads=2, **run)
    sa, sb = a.summary, b.summary
    for s in (sa, sb):
        s.pop("wall_seconds"), s.pop("fit_seconds"), s.pop("rollout_steps_per_second")
    assert sa == sb
    np.testing.assert_array_equal(a.rollouts, b.rollouts)
    np.testing.assert_array_equal(a.controls, b.controls)
    with pytest.raises(pr.PrompRolloutError, match="threads must be at least 1"):
        pr.batch_eval(threads=0, **run)


def test_demos_promps_and_results_pickle():
    import pickle

    d = pr.demos("pendulum", 3, seed=2, config={"time": {"duration": 1.0}})
    back = pickle.loads(pickle.dumps(d))
    assert isinstance(back, pr.Demos) and len(back) == 3
    for name in ("t", "q", "dq", "u"):
        np.testing.assert_array_equal(getattr(back, name), getattr(d, name))
    without_u = pickle.loads(pickle.dumps(pr.Demos.from_arrays(d.t, d.q)))
    assert without_u.u is None
    p = pr.fit(d)
    for x in (p, p.condition(0.5, [0.3], 0.01)):
        y = pickle.loads(pickle.dumps(x))
        np.testing.assert_array_equal(y.mu_w, x.mu_w)
        np.testing.assert_array_equal(y.sigma_w, x.sigma_w)
        np.testing.assert_array_equal(y.t, x.t)
        assert y.to_json() == x.to_json()
    r = pr.batch_eval(system="pendulum", rollouts=20, settings={"time.duration": 1.0})
    s = pickle.loads(pickle.dumps(r))
    assert s.summary == r.summary
    np.testing.assert_array_equal(s.rollouts, r.rollouts)
    np.testing.assert_array_equal(s.controls, r.controls)
    assert pickle.loads(pickle.dumps(s)).summary == r.summary
    assert "unpickled" in repr(s) and repr(s).startswith(repr(r)[:-1])
    with pytest.raises(pr.PrompRolloutError, match="unpickled"):
        s.write("never-written")
    assert not pathlib.Path("never-written").exists()


def test_numpy_scalars_and_narrow_dtypes_are_converted():
    plain = pr.batch_eval({"rollouts": {"n": 20}, "time": {"duration": 0.5}}, system="linear", seed=3,
                          settings={"control.pd_gain_scale": 0.5}).summary
    numpy = pr.batch_eval({"rollouts": {"n": np.int64(20)}, "time": {"duration": np.float32(0.5)}}, system="linear",
                          seed=np.int64(3), settings={"control.pd_gain_scale": np.float64(0.5)}).summary
    assert numpy["config"] == plain["config"] and numpy["dist_error"] == plain["dist_error"]
    via = pr.batch_eval(system="linear", rollouts=5, settings={"time.duration": 0.5},
                        via=[(np.float32(0.25), np.array([0.5, 0.25], np.float32))]).summary
    assert via["config"]["promp"]["via"][0]["q"] == [0.5, 0.25]
    # float32 times: the uniform grid they round (they were refused as not uniformly spaced).
    d = pr.demos("pendulum", np.int64(3), seed=np.int64(7), config={"time": {"duration": 1.0}})
    narrow = pr.Demos.from_arrays(d.t.astype(np.float32), d.q, d.dq, d.u.astype(np.float32))
    np.testing.assert_array_equal(narrow.t, d.t)
    assert narrow.t.dtype == np.float64 and narrow.u.dtype == np.float64
    again = pr.Demos.from_arrays(np.arange(101) * 0.01, d.q.astype(np.float32), d.dq, d.u)
    np.testing.assert_array_equal(again.q, d.q.astype(np.float32).astype(np.float64))
    assert pr.Demos.from_arrays(np.arange(4), np.zeros((2, 4, 1))).t.tolist() == [0.0, 1.0, 2.0, 3.0]
    p = pr.fit(d)
    np.testing.assert_array_equal(p.mean(np.float32(0.5)), p.mean(float(np.float32(0.5))))
    assert p.mean(d.t.astype(np.float32)).shape == (101, 1)
    y = pr.simulate("pendulum", np.array([0.5, 0.0], np.float32), np.zeros(1, np.float32), np.int64(4),
                    dt=np.float32(0.5))
    np.testing.assert_array_equal(y, pr.simulate("pendulum", [0.5, 0.0], [0.0], 4, dt=0.5))


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: pr.Demos.from_arrays(np.array([0, 0.1, 0.3], np.float32), np.zeros((1, 3, 1))),
         r"float32 of shape \(3,\) times are up to 5.000e-2 s off"),
        (lambda: pr.Demos.from_arrays(np.arange(5), np.zeros((5, 1))),
         r"3-D array \[N, T, D\] of numbers, got float64 of shape \(5, 1\)"),
        (lambda: pr.Demos.from_arrays(np.arange(2), np.array([[["a"], ["b"]]])), r"got str32 of shape \(1, 2, 1\)"),
        (lambda: pr.Demos.from_arrays(np.arange(2), [[[1.0], [2.0]], [[1.0]]]), "inhomogeneous"),
        (lambda: pr.Demos.from_arrays([0.0, 1.0, 5.0], np.zeros((1, 3, 1))),
         r"given: t float64 of shape \(3,\), q float64"),
        (lambda: pr.fit(pr.demos("pendulum", 2)).mean(np.zeros((2, 2))),
         r"t must be a number or a 1-D array .* \(2, 2\)"),
        (lambda: pr.batch_eval({"rollouts": {"n": object()}}), "config: not a JSON-like value .*'object'"),
        (lambda: pr.batch_eval(settings={"time.duration": float("nan")}), "time.duration: .*NaN"),
        (lambda: pr.sweep({"grid": {"seed": [np.int64(1), object()]}}), "grid: not a JSON-like value"),
    ],
)
def test_refused_arrays_and_values_say_what_they_were(call, match):
    with pytest.raises(pr.PrompRolloutError, match=match) as e:
        call()
    assert "\n" not in str(e.value)


CHAIN = {"kind": "chain", "links": [{"mass": 1.0, "length": 0.5}, {"mass": 0.5, "length": 0.4, "damping": 0.1}]}


def test_a_described_chain_runs_in_demos_simulate_and_batch_eval(tmp_path):
    short = {"time": {"duration": 1.0}}
    d = pr.demos(CHAIN, 2, config=short)
    np.testing.assert_array_equal(d.q, pr.demos(None, 2, config={**short, "system": CHAIN}).q)
    assert d.q.shape == (2, 101, 2)
    y = pr.simulate(CHAIN, [0.1, 0.0, 0.0, 0.0], [0.0, 0.0], 3)
    toml = tmp_path / "chain.toml"
    toml.write_text('[system]\nkind = "chain"\nlinks = [{ mass = 1.0, length = 0.5 }, '
                    "{ mass = 0.5, length = 0.4, damping = 0.1 }]\n")
    out = subprocess.run([cli(), "simulate", "--config", str(toml), "--state", "0.1,0,0,0", "--torque", "0,0",
                          "--steps", "3"], check=True, capture_output=True, text=True).stdout
    want = np.array([[float(v) for v in line.split(",")[1:]] for line in out.splitlines()[1:]])
    np.testing.assert_array_equal(y, want)
    # The chain a config describes, named by its kind or not named at all; a bare "chain" says
    # what it needs.
    for name in ["chain", None]:
        np.testing.assert_array_equal(pr.simulate(name, [0.1, 0.0, 0.0, 0.0], [0.0, 0.0], 3, config=str(toml)), want)
    with pytest.raises(pr.PrompRolloutError, match="needs its description"):
        pr.simulate("chain", [0.1, 0.0], [0.0], 3)
    by_keyword = pr.batch_eval(system=CHAIN, rollouts=10, settings={"time.duration": 1.0}).summary
    by_config = pr.batch_eval({"system": CHAIN, "rollouts": {"n": 10}, "time": {"duration": 1.0}}).summary
    assert by_keyword["config"] == by_config["config"] and by_keyword["dist_error"] == by_config["dist_error"]
    # A preset's name still replaces the config's system.
    assert pr.simulate("pendulum", [0.1, 0.0], [0.0], 2, config={"system": CHAIN}).shape == (3, 2)
    for system, match in (({"kind": "chain"}, "needs a list of links"), ({"colour": "red"}, "unknown field `colour`"),
                          (3, "system must be a preset's name")):
        with pytest.raises(pr.PrompRolloutError, match=match):
            pr.simulate(system, [0.1, 0.0], [0.0], 2)


def test_batch_eval_draws_a_progress_line_on_stderr(monkeypatch, capsys):
    import promp_rollout._progress as progress

    run = {"system": "pendulum", "rollouts": 200}
    pr.batch_eval(**run)
    assert capsys.readouterr().err == "", "a short run off a terminal prints nothing"
    monkeypatch.setattr(progress, "PLAIN_EVERY", 0.0)
    pr.batch_eval(**run)
    lines = capsys.readouterr().err.splitlines()
    assert lines and all(line.startswith("batch_eval: ") and " rollouts |" in line for line in lines)
    # 600: the run, its baseline (the analytic model under the run's plan law) and the
    # reference (the analytic model under the discrete law), as the CLI counts them.
    assert lines[-1].startswith("batch_eval: 600/600 rollouts |" + "#" * 24 + "| 100%")
    pr.batch_eval(progress=False, **run)
    assert capsys.readouterr().err == ""


def test_signatures_show_real_defaults():
    import inspect

    assert inspect.signature(pr.ProMP.condition).parameters["std"].default == 0.001
    assert pr.ProMP.condition.__text_signature__ == "($self, t, q, std=0.001)"


def test_robot_arms_from_their_urdf(tmp_path):
    """The Panda preset by name, and the same file as a URDF path: the same demonstrations."""
    panda = pr.demos("panda", 2, seed=1)
    assert panda.q.shape == (2, 301, 7)
    urdf = REPO / "robots" / "panda" / "panda.urdf"
    from_file = pr.demos({"kind": "urdf", "urdf": str(urdf)}, 2, seed=1)
    assert from_file.q.shape == (2, 301, 7)
    # The preset starts at its ready pose; a URDF of its own starts mid-range.
    assert not np.allclose(panda.q[:, 0], from_file.q[:, 0])
    ur5 = pr.demos("ur5", 1, seed=1)
    assert ur5.q.shape == (1, 301, 6)
    with pytest.raises(pr.PrompRolloutError, match="urdf"):
        pr.demos({"kind": "urdf", "urdf": str(tmp_path / "missing.urdf")}, 1)
