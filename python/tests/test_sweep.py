"""promp_rollout.sweep: every backend gives batch_eval's numbers and shares runs.jsonl with the
CLI. The Ray tests come last and in order: a private local Ray first, shut down, then a
two-raylet cluster on this host that the fixture starts and stops (`ray stop` ends every
raylet of the machine, so nothing else of Ray may run then)."""

import concurrent.futures as cf
import json
import os
import pathlib
import shutil
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

import promp_rollout as pr

pd = pytest.importorskip("pandas")

REPO = pathlib.Path(__file__).resolve().parents[2]

# Tiny runs: the linear system over 0.5 s, 20 rollouts (about 0.1 s each).
SET = {"rollouts.n": 20, "system.kind": "linear", "time.duration": 0.5}
GRID = {"set": SET, "grid": {"model.kind": ["analytic", "weighted"], "seed": [1, 2]}}
GRID_TOML = """[set]
"rollouts.n" = 20
"system.kind" = "linear"
"time.duration" = 0.5
[grid]
"model.kind" = ["analytic", "weighted"]
seed = [1, 2]
"""


def cli():
    path = pathlib.Path(os.environ.get("PROMP_ROLLOUT_BIN", REPO / "target" / "release" / "promp-rollout"))
    assert path.is_file(), f"{path} not built: run `cargo build --release` (or set PROMP_ROLLOUT_BIN)"
    return str(path)


def rows(out):
    """The lines of out/runs.jsonl, parsed."""
    return [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]


def strip(summary):
    """A summary without what differs between two runs of the same config: the timings and
    where it would write."""
    s = json.loads(json.dumps(summary))
    for key in ("wall_seconds", "fit_seconds", "rollout_steps_per_second"):
        s.pop(key)
    s["config"]["output"].pop("dir")
    return s


def same_results(a, b, check_dtype=True):
    """Two sweeps' DataFrames agree exactly on every column but the timings (NaN equal to NaN;
    `check_dtype=False` for a part of a frame whose other rows are errors, read as floats)."""
    timing = ["wall_seconds", "fit_seconds", "rollout_steps_per_second"]
    pd.testing.assert_frame_equal(
        a.drop(columns=timing), b.drop(columns=timing), check_exact=True, check_dtype=check_dtype
    )


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    """The local sweep of GRID: its directory and DataFrame."""
    out = tmp_path_factory.mktemp("local") / "sweep"
    return out, pr.sweep(GRID, out=out, progress=False)


def test_local_sweep_is_batch_eval_point_by_point(local):
    out, frame = local
    got = rows(out)
    assert [r["index"] for r in got] != [] and sorted(r["index"] for r in got) == [0, 1, 2, 3]
    for r in got:
        assert r["status"] == "ok" and r["error"] is None
        want = pr.batch_eval(settings={**SET, **r["point"]}).summary
        assert strip(r["summary"]) == strip(want), r["point"]
    # The DataFrame is results.csv, in plan order, with its columns.
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert list(frame.columns) == header
    assert list(frame["index"]) == [0, 1, 2, 3]
    by_index = {r["index"]: r for r in got}
    assert list(frame["dist_error"]) == [by_index[i]["summary"]["dist_error"] for i in range(4)]
    assert list(frame["model.kind"]) == ["analytic", "analytic", "weighted", "weighted"]
    assert (frame["status"] == "ok").all() and (frame["error"] == "").all()
    assert (out / "sweep.svg").is_file()
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        assert not (out / "results.parquet").exists()
    else:
        pd.testing.assert_frame_equal(pd.read_parquet(out / "results.parquet"), frame)


def test_cli_and_python_resume_each_other(tmp_path, local):
    grid = tmp_path / "g.toml"
    grid.write_text(GRID_TOML)
    dry = subprocess.run([cli(), "sweep", str(grid), "--dry-run"], check=True, capture_output=True, text=True)
    ids = [line.split()[1] for line in dry.stdout.splitlines() if "=" in line]  # "index run_id key=value ..."
    assert len(ids) == 4
    out = tmp_path / "s"
    # The CLI runs half (a shard), Python the rest: every run once.
    subprocess.run([cli(), "sweep", str(grid), "--out", str(out), "--shard", "1/2"], check=True, capture_output=True)
    assert len(rows(out)) == 2
    frame = pr.sweep(grid, out=out, progress=False)
    assert len(rows(out)) == 4 and sorted(r["run_id"] for r in rows(out)) == sorted(ids)
    assert list(frame["run_id"]) == ids
    same_results(frame, local[1])
    # Python's finished sweep, grown by a seed, is resumed by the CLI: only the new points run.
    grid.write_text(GRID_TOML.replace("seed = [1, 2]", "seed = [1, 2, 3]"))
    done = subprocess.run([cli(), "sweep", str(grid), "--out", str(out), "--resume"], check=True,
                          capture_output=True, text=True)
    assert "2 run now" in done.stdout and "4 already done" in done.stdout
    assert len(rows(out)) == 6
    # And back: nothing left to run.
    assert len(pr.sweep(grid, out=out, progress=False)) == 6 and len(rows(out)) == 6
    # resume=False starts over (the CLI's --force).
    pr.sweep(grid, out=out, resume=False, progress=False)
    assert len(rows(out)) == 6


def test_the_default_out_is_the_cli_s(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tiny.toml").write_text('[set]\n"rollouts.n" = 20\n"system.kind" = "linear"\n"time.duration" = 0.5\n')
    pr.sweep("tiny.toml", progress=False)
    assert len(rows(tmp_path / "out" / "tiny")) == 1
    pr.sweep({"set": SET}, progress=False)
    assert len(rows(tmp_path / "out" / "sweep")) == 1


def test_base_configs_and_bad_grids(tmp_path):
    base = tmp_path / "base.toml"
    base.write_text('[system]\nkind = "linear"\n[time]\nduration = 0.5\n[rollouts]\nn = 20\n')
    grid = {"grid": {"seed": [1, 2]}}
    a = pr.sweep(grid, base=base, out=tmp_path / "a", progress=False)
    b = pr.sweep(grid, base={"system": {"kind": "linear"}, "time": {"duration": 0.5}, "rollouts": {"n": 20}},
                 out=tmp_path / "b", progress=False)
    same_results(a, b)
    assert list(a["system"]) == ["linear", "linear"]
    with pytest.raises(pr.PrompRolloutError, match="must be a list of values"):
        pr.sweep({"grid": {"seed": 3}}, out=tmp_path / "c")
    with pytest.raises(pr.PrompRolloutError, match="point 1"):
        pr.sweep({"set": SET, "grid": {"demos.n": [3, 0]}}, out=tmp_path / "c")
    with pytest.raises(pr.PrompRolloutError, match="grid must be a path"):
        pr.sweep(3, out=tmp_path / "c")
    with pytest.raises(ValueError, match="backend must be"):
        pr.sweep(GRID, out=tmp_path / "c", backend="slurm")
    with pytest.raises(ValueError, match="backend must be"):
        pr.sweep(GRID, out=tmp_path / "c", backend=None)
    with pytest.raises(ValueError, match="address applies"):
        pr.sweep(GRID, out=tmp_path / "c", address="local")
    with pytest.raises(ValueError, match="threads_per_run applies"):
        pr.sweep(GRID, out=tmp_path / "c", threads_per_run=2)
    with pytest.raises(ValueError, match="jobs applies"):
        pr.sweep(GRID, out=tmp_path / "c", backend="ray", jobs=2)
    with pytest.raises(ValueError, match="threads_per_run"):
        pr.sweep(GRID, out=tmp_path / "c", threads_per_run=0)
    assert not (tmp_path / "c").exists()


def test_without_pandas_or_ray_the_error_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ImportError, match=r"pip install 'promp-rollout\[ray\]'"):
        pr.sweep(GRID, out=tmp_path / "r", backend="ray", progress=False)
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(ImportError, match="pip install pandas"):
        pr.sweep(GRID, out=tmp_path / "p", progress=False)
    assert not (tmp_path / "p").exists()


def test_executors_give_the_local_numbers(tmp_path, local):
    with cf.ProcessPoolExecutor(2) as ex:
        same_results(pr.sweep(GRID, out=tmp_path / "p", backend=ex, progress=False), local[1])
    with cf.ThreadPoolExecutor(2) as ex:
        threads = np.int64(2)  # NumPy scalars are whole numbers too
        same_results(pr.sweep(GRID, out=tmp_path / "t", backend=ex, threads_per_run=threads, progress=False), local[1])
    for out in ("p", "t"):
        assert len(rows(tmp_path / out)) == 4


class Polled:
    """A future that is not a concurrent.futures.Future (as Dask's and submitit's are not)."""

    def __init__(self, future, fail):
        self.future, self.fail = future, fail

    def done(self):
        return self.future.done()

    def result(self):
        if self.fail(self.future):
            raise RuntimeError("the worker\nwas lost")
        return self.future.result()

    def cancel(self):
        return self.future.cancel()


class Flaky:
    """An executor whose tasks holding the point with seed 2 and model weighted never come back."""

    def __init__(self, inner):
        self.inner, self.calls = inner, []

    def submit(self, fn, points, threads):
        self.calls.append(len(points))
        bad = any(json.loads(p)["point"] == {"model.kind": "weighted", "seed": 2} for p in points)
        return Polled(self.inner.submit(fn, points, threads), lambda f: bad)


def test_a_run_that_never_comes_back_is_an_error_row(tmp_path, local):
    with cf.ThreadPoolExecutor(2) as ex:
        flaky = Flaky(ex)
        frame = pr.sweep(GRID, out=tmp_path / "f", backend=flaky, progress=False)
    assert list(frame["status"]) == ["ok", "ok", "ok", "error"]
    assert frame["error"][3] == "the run did not come back from Flaky: RuntimeError: the worker was lost"
    same_results(frame.iloc[:3], local[1].iloc[:3], check_dtype=False)
    bad = [r for r in rows(tmp_path / "f") if r["status"] == "error"]
    assert len(bad) == 1 and bad[0]["summary"] is None and bad[0]["point"] == {"model.kind": "weighted", "seed": 2}
    assert bad[0]["version"] == pr.__version__
    # An error row counts as done unless retry_failed: then only it runs again.
    with cf.ThreadPoolExecutor(1) as ex:
        pr.sweep(GRID, out=tmp_path / "f", backend=Flaky(ex), progress=False)
    assert len(rows(tmp_path / "f")) == 4
    with cf.ThreadPoolExecutor(1) as ex:
        frame = pr.sweep(GRID, out=tmp_path / "f", backend=ex, retry_failed=True, progress=False)
    assert len(rows(tmp_path / "f")) == 5
    same_results(frame, local[1])


def _die():
    """A process-pool initializer whose worker dies at once: the pool breaks."""
    os._exit(1)


def test_a_broken_process_pool_gives_error_rows_and_consistent_files(tmp_path, local):
    out = tmp_path / "b"
    # An earlier sweep's derived files: a broken one must not leave them beside its rows.
    pr.sweep(GRID, out=out, progress=False)
    with cf.ProcessPoolExecutor(1, initializer=_die) as ex:
        frame = pr.sweep(GRID, out=out, backend=ex, resume=False, progress=False)
    got = rows(out)
    assert sorted(r["index"] for r in got) == [0, 1, 2, 3], "every point once, none lost"
    assert all(r["status"] == "error" for r in got)
    assert all("BrokenProcessPool" in r["error"] for r in got), [r["error"] for r in got]
    csv = (out / "results.csv").read_text().splitlines()
    assert len(csv) == 1 + 4 and all(",error," in line for line in csv[1:]), "results.csv is runs.jsonl's"
    assert list(frame["status"]) == ["error"] * 4
    # A fresh pool runs them again: the local numbers.
    with cf.ProcessPoolExecutor(2) as ex:
        frame = pr.sweep(GRID, out=out, backend=ex, retry_failed=True, progress=False)
    same_results(frame, local[1])


def test_a_directory_being_written_is_refused_before_planning(tmp_path):
    """The CLI writes `busy`: a Python sweep on an executor, locally or on Ray is refused at once (the lock
    comes before the plan and before the backend starts), and no run is written twice."""
    grid = tmp_path / "slow.toml"
    grid.write_text(GRID_TOML.replace('"rollouts.n" = 20', '"rollouts.n" = 5000'))
    busy = tmp_path / "busy"
    cli_sweep = subprocess.Popen([cli(), "sweep", str(grid), "--threads", "1", "--out", str(busy)],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not (busy / "runs.jsonl").exists() and time.monotonic() < deadline:
            time.sleep(0.02)
        for backend in [cf.ThreadPoolExecutor(1), "local", "ray"]:
            started = time.monotonic()
            with pytest.raises(pr.PrompRolloutError, match="being written by another sweep"):
                pr.sweep(grid, out=busy, backend=backend, progress=False)
            assert time.monotonic() - started < 5
            if backend == "ray" and "ray" in sys.modules:
                assert not sys.modules["ray"].is_initialized(), "refused before Ray started"
    finally:
        assert cli_sweep.wait(timeout=300) == 0
    ids = [r["run_id"] for r in rows(busy)]
    assert len(ids) == 4 and len(set(ids)) == 4


def test_a_table_valued_key_in_a_dict_grid_is_a_value(tmp_path):
    grid = {"set": {**SET, "control.pd_gains": {"q": 50.0, "qd": 5.0}}, "grid": {"seed": [1]}}
    frame = pr.sweep(grid, out=tmp_path / "t", progress=False)
    assert list(frame["status"]) == ["ok"]
    assert rows(tmp_path / "t")[0]["summary"]["config"]["control"]["pd_gains"] == {"q": 50.0, "qd": 5.0}


def test_chunks_grow_with_short_runs():
    from promp_rollout._sweep import _chunk_size, _slots

    class Dask:  # what a Dask Client says of its workers
        def nthreads(self):
            return {"tcp://a:1": 4, "tcp://b:1": 8}

    assert _slots(cf.ThreadPoolExecutor(3)) == 3 and _slots(Dask()) == 12 and _slots(object()) == os.cpu_count()

    assert _chunk_size(None, 1000, 2) == 1
    assert _chunk_size(0.01, 1000, 2) == 50  # 0.5 s a task
    assert _chunk_size(0.01, 40, 2) == 10  # at most an equal share of 2 tasks a slot
    assert _chunk_size(2.0, 1000, 2) == 1


def test_run_errors_are_error_rows_and_progress_goes_to_stderr(tmp_path, capfd):
    grid = {"set": SET, "grid": {"demos.file": ["no-such-demos.csv"], "seed": [1, 2]}}
    frame = pr.sweep(grid, out=tmp_path / "e")
    assert list(frame["status"]) == ["error", "error"]
    assert frame["error"][0].startswith("cannot read no-such-demos.csv")
    err = capfd.readouterr().err
    assert "sweep: 2 runs, 0 already in runs.jsonl, 2 to run" in err and "2/2 runs" in err and "(2 failed)" in err


def test_ctrl_c_stops_a_local_sweep_and_keeps_its_rows(tmp_path):
    import signal

    # 20 runs of about 0.1 s, one at a time: the interrupt comes after the first rows.
    grid = {"set": {**SET, "time.duration": 1.0}, "grid": {"seed": list(range(1, 21))}}
    out = tmp_path / "k"
    code = (
        "import sys, promp_rollout as pr\n"
        "try:\n"
        f"    pr.sweep({grid!r}, out=sys.argv[1], progress=False, jobs=1)\n"
        "    print('finished', flush=True)\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted', flush=True)\n"
    )
    p = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not ((out / "runs.jsonl").is_file() and (out / "runs.jsonl").read_text().count("\n") >= 2):
        assert time.monotonic() < deadline and p.poll() is None
        time.sleep(0.02)
    sent = time.monotonic()
    p.send_signal(signal.SIGINT)
    stdout, _ = p.communicate(timeout=60)
    assert stdout.strip() == "interrupted" and time.monotonic() - sent < 2.0
    kept = len(rows(out))
    assert 2 <= kept < 20 and not (out / "results.csv").exists()
    frame = pr.sweep(grid, out=out, progress=False)
    assert len(rows(out)) == 20 and len(frame) == 20


# ---- Ray (skipped without it): a private local instance, then a two-raylet cluster. ----


@pytest.fixture(scope="module")
def ray():
    ray = pytest.importorskip("ray")
    assert "RAY_ADDRESS" not in os.environ, "unset RAY_ADDRESS: the tests start their own Ray"
    yield ray
    if ray.is_initialized():
        ray.shutdown()


def test_ray_local_is_the_local_sweep(ray, tmp_path, local):
    frame = pr.sweep(GRID, out=tmp_path / "r", backend="ray", address="local", progress=False)
    same_results(frame, local[1])
    assert not ray.is_initialized(), "the call shut down the Ray it started"
    assert sorted(r["index"] for r in rows(tmp_path / "r")) == [0, 1, 2, 3]


def test_ray_error_rows_and_resume(ray, tmp_path, local):
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        # demos.n = 1 passes validation and fails in the fit; demos.n = 5 is the default.
        grid = {"set": SET, "grid": {"demos.n": [1, 5], "model.kind": ["analytic", "weighted"], "seed": [1, 2]}}
        out = tmp_path / "re"
        # Two threads a run: one task at a time on the 2 CPUs, the same numbers.
        frame = pr.sweep(grid, out=out, backend="ray", threads_per_run=2, progress=False)
        assert ray.is_initialized(), "a Ray initialised before the call is left running"
        assert len(frame) == 8 and len(rows(out)) == 8
        bad, good = frame.iloc[:4], frame.iloc[4:].reset_index(drop=True)
        assert (bad["status"] == "error").all()
        assert bad["error"].str.startswith("a ProMP needs at least 2 demonstrations").all()
        assert list(good["run_id"]) == list(local[1]["run_id"])
        want = local[1].drop(columns="index")
        same_results(good[want.columns], want, check_dtype=False)
        # Resumed: nothing runs again, the file keeps its 12 lines.
        again = pr.sweep(grid, out=out, backend="ray", progress=False)
        assert len(rows(out)) == 8
        same_results(again, frame)
    finally:
        ray.shutdown()


def test_ctrl_c_stops_a_ray_sweep_and_shuts_its_ray_down(ray, tmp_path):
    import signal

    grid = {"set": SET, "grid": {"seed": list(range(1, 201))}}
    out = tmp_path / "k"
    code = (
        "import sys, ray, promp_rollout as pr\n"
        "try:\n"
        f"    pr.sweep({grid!r}, out=sys.argv[1], backend='ray', address='local', progress=False)\n"
        "    print('finished', flush=True)\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted', ray.is_initialized(), flush=True)\n"
    )
    p = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                         text=True)
    deadline = time.monotonic() + 120
    while not ((out / "runs.jsonl").is_file() and (out / "runs.jsonl").read_text().count("\n") >= 3):
        assert time.monotonic() < deadline and p.poll() is None
        time.sleep(0.02)
    sent = time.monotonic()
    p.send_signal(signal.SIGINT)
    stdout, _ = p.communicate(timeout=60)
    assert stdout.strip() == "interrupted False" and time.monotonic() - sent < 10.0
    assert 3 <= len(rows(out)) < 200


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster(ray):
    """Two raylets on this host, one CPU each; `ray stop` afterwards."""
    exe = shutil.which("ray", path=str(pathlib.Path(sys.executable).parent)) or "ray"
    port = free_port()
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    run = lambda *args: subprocess.run([exe, *args], env=env, check=True, capture_output=True, timeout=120)  # noqa: E731
    try:
        run("start", "--head", "--num-cpus=1", f"--port={port}", "--include-dashboard=false",
            "--disable-usage-stats")
        run("start", f"--address=127.0.0.1:{port}", "--num-cpus=1", "--disable-usage-stats")
        yield f"127.0.0.1:{port}"
    finally:
        subprocess.run([exe, "stop"], env=env, capture_output=True, timeout=120)


def test_two_raylets_give_the_local_numbers(ray, cluster, tmp_path, local):
    assert not ray.is_initialized()
    ray.init(address=cluster, log_to_driver=False)
    try:
        nodes = [n for n in ray.nodes() if n["Alive"]]
        assert len(nodes) == 2 and ray.cluster_resources()["CPU"] == 2
    finally:
        ray.shutdown()
    frame = pr.sweep(GRID, out=tmp_path / "c", backend="ray", address=cluster, progress=False)
    same_results(frame, local[1])
    assert not ray.is_initialized()
