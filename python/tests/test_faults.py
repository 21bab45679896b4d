"""Fault injection (docs/python.md "When things fail"): a crashing process-pool worker, a
killed Ray worker, a killed raylet, a killed driver and SIGINT. After each, every run id of
the grid is in runs.jsonl exactly once, results.csv holds the same rows, and the runs that
finished carry the local sweep's numbers.

The Ray tests start their own Ray (a private one, then two raylets on this host, which
`ray stop` ends afterwards): nothing else of Ray may run meanwhile."""

import concurrent.futures as cf
import json
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

import promp_rollout as pr

pd = pytest.importorskip("pandas")

# Runs of about 0.1 s: the linear system over 1 s, 20 rollouts; the kill tests' runs take
# about 0.8 s (1 000 rollouts), so that a kill lands while runs are in flight.
SET = {"rollouts.n": 20, "system.kind": "linear", "time.duration": 1.0}
SLOW = {**SET, "rollouts.n": 1000}


def grid(seeds, settings=SET):
    return {"set": settings, "grid": {"seed": list(range(1, seeds + 1))}}


def rows(out):
    return [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]


def numbers(row):
    """A row's summary without what differs between two runs of one config."""
    s = json.loads(json.dumps(row["summary"]))
    for key in ("wall_seconds", "fit_seconds", "rollout_steps_per_second"):
        s.pop(key)
    s["config"]["output"].pop("dir")
    return s


def assert_consistent(out, seeds):
    """Every point once in runs.jsonl, results.csv its rows; returns the rows by seed."""
    got = rows(out)
    ids = [r["run_id"] for r in got]
    assert len(ids) == len(set(ids)), f"a run id twice: {sorted(ids)}"
    assert sorted(r["point"]["seed"] for r in got) == list(range(1, seeds + 1)), "a point lost or doubled"
    csv = pd.read_csv(out / "results.csv", dtype={"run_id": str, "status": str})
    assert sorted(csv["run_id"]) == sorted(ids), "results.csv is runs.jsonl's"
    assert dict(zip(csv["run_id"], csv["status"])) == {r["run_id"]: r["status"] for r in got}
    return {r["point"]["seed"]: r for r in got}


def local_numbers(tmp_path_factory, settings):
    out = tmp_path_factory.mktemp("local") / "sweep"
    pr.sweep(grid(8, settings), out=out, progress=False)
    return {r["point"]["seed"]: numbers(r) for r in rows(out)}


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    """The local sweep of 8 seeds: each seed's numbers."""
    return local_numbers(tmp_path_factory, SET)


@pytest.fixture(scope="module")
def slow(tmp_path_factory):
    """The local sweep of 8 seeds of the kill tests' runs: each seed's numbers."""
    return local_numbers(tmp_path_factory, SLOW)


def assert_local_numbers(by_seed, local, failed=()):
    for seed, row in by_seed.items():
        if seed in failed:
            assert row["status"] == "error", seed
        else:
            assert row["status"] == "ok", (seed, row["error"])
            assert numbers(row) == local[seed], f"seed {seed}: not the local sweep's numbers"


def _crash_on_seed_3():
    """A process-pool initializer: a worker given the point with seed 3 dies at once (as one
    the OOM killer ends), every other point runs as usual."""
    import promp_rollout._sweep as s

    real = s._run_chunk

    def run(points, threads):
        if any(json.loads(p)["point"]["seed"] == 3 for p in points):
            os._exit(9)
        return real(points, threads)

    s._run_chunk = run


def test_a_crashing_pool_worker_is_named_and_the_rest_runs(tmp_path, local):
    out = tmp_path / "crash"
    with cf.ProcessPoolExecutor(2, initializer=_crash_on_seed_3) as ex:
        frame = pr.sweep(grid(8), out=out, backend=ex, progress=False)
    by_seed = assert_consistent(out, 8)
    assert_local_numbers(by_seed, local, failed={3})
    assert by_seed[3]["error"].startswith("the run crashed its worker process (ProcessPoolExecutor re-created)")
    assert list(frame["status"]).count("error") == 1
    # Run again on a healthy pool: complete, with the local numbers.
    with cf.ProcessPoolExecutor(2) as ex:
        pr.sweep(grid(8), out=out, backend=ex, retry_failed=True, progress=False)
    rerun = {r["point"]["seed"]: r for r in rows(out) if r["status"] == "ok"}
    assert_local_numbers(rerun, local)


def _driver(backend, seeds, out):
    """A Python driver running a sweep in its own session (killable as a group)."""
    make = {
        "pool": "import concurrent.futures as cf\nbackend = cf.ProcessPoolExecutor(2)\n",
        "local": "backend = 'local'\n",
        "ray": "backend = 'ray'\n",
    }[backend]
    code = (
        "import sys, promp_rollout as pr\n"
        + make
        + "try:\n"
        + f"    pr.sweep({grid(seeds, SLOW)!r}, out=sys.argv[1], backend=backend, progress=False"
        + (", jobs=1" if backend == "local" else "")
        + ")\n"
        + "    print('finished', flush=True)\n"
        + "except KeyboardInterrupt:\n"
        + "    print('interrupted', flush=True)\n"
    )
    return subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, start_new_session=True)


def kill_group(p):
    """SIGKILLs the driver's process group and waits until none of it is left: a forked
    pool worker shares the driver's open runs.jsonl, and with it the lock, until it dies."""
    os.killpg(p.pid, signal.SIGKILL)
    p.wait(timeout=30)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            os.killpg(p.pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.02)
    raise AssertionError("the driver's processes outlived SIGKILL")


def wait_rows(out, n, p, limit=120):
    deadline = time.monotonic() + limit
    while not ((out / "runs.jsonl").is_file() and (out / "runs.jsonl").read_text().count("\n") >= n):
        assert time.monotonic() < deadline and p.poll() is None, "the driver ended or stalled"
        time.sleep(0.02)


@pytest.mark.parametrize("backend", ["local", "pool"])
def test_a_killed_driver_resumes_with_nothing_lost(tmp_path, slow, backend):
    out = tmp_path / backend
    p = _driver(backend, 8, out)
    wait_rows(out, 2, p)
    kill_group(p)
    kept = rows(out)
    assert 2 <= len(kept) < 8
    pr.sweep(grid(8, SLOW), out=out, progress=False)  # the lock died with the driver
    by_seed = assert_consistent(out, 8)
    assert_local_numbers(by_seed, slow)
    assert all(r in rows(out) for r in kept), "the rows before the kill are kept as they were"


def test_sigint_stops_an_executor_sweep_and_it_resumes(tmp_path, slow):
    out = tmp_path / "int"
    p = _driver("pool", 8, out)
    wait_rows(out, 2, p)
    sent = time.monotonic()
    os.killpg(p.pid, signal.SIGINT)
    stdout, _ = p.communicate(timeout=60)
    assert stdout.strip() == "interrupted" and time.monotonic() - sent < 10.0
    n = len(rows(out))
    assert 2 <= n <= 8
    csv = pd.read_csv(out / "results.csv", dtype={"run_id": str})
    assert len(csv) == n, "results.csv of the rows written before the interrupt"
    pr.sweep(grid(8, SLOW), out=out, progress=False)
    assert_local_numbers(assert_consistent(out, 8), slow)


# ---- Ray (skipped without it). ----


@pytest.fixture(scope="module")
def ray():
    ray = pytest.importorskip("ray")
    pytest.importorskip("psutil")  # Ray's own dependency: finds its processes
    assert "RAY_ADDRESS" not in os.environ, "unset RAY_ADDRESS: the tests start their own Ray"
    yield ray
    if ray.is_initialized():
        ray.shutdown()


def kill_when(find, times, stop, gap=0.3):
    """A thread that SIGKILLs `times` processes `find()` returns, one at a time, until `stop`."""
    killed = []

    def loop():
        while len(killed) < times and not stop.is_set():
            for proc in find():
                if proc.pid not in killed:
                    try:
                        proc.kill()
                        killed.append(proc.pid)
                    except Exception:
                        pass
                    break
            time.sleep(gap)

    t = threading.Thread(target=loop, daemon=True)
    t.start()
    return t, killed


def ray_workers_running_a_task():
    import psutil

    found = []
    for proc in psutil.process_iter(["cmdline"]):
        cmd = " ".join(proc.info["cmdline"] or [])
        if cmd.startswith("ray::_run_chunk"):
            found.append(proc)
    return found


def test_killed_ray_workers_are_retried(ray, tmp_path, slow):
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    out = tmp_path / "w"
    stop = threading.Event()
    try:
        t, killed = kill_when(ray_workers_running_a_task, 2, stop, gap=0.05)
        pr.sweep(grid(8, SLOW), out=out, backend="ray", progress=False)
    finally:
        stop.set()
        ray.shutdown()
    assert len(killed) == 2, "two task workers were killed mid-task"
    assert_local_numbers(assert_consistent(out, 8), slow)


def test_a_ray_driver_killed_resumes(ray, tmp_path, slow):
    out = tmp_path / "d"
    p = _driver("ray", 8, out)
    wait_rows(out, 2, p)
    kill_group(p)
    subprocess.run([shutil.which("ray", path=str(pathlib.Path(sys.executable).parent)) or "ray", "stop", "--force"],
                   capture_output=True, timeout=120)
    pr.sweep(grid(8, SLOW), out=out, progress=False)
    assert_local_numbers(assert_consistent(out, 8), slow)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_killed_raylet_s_tasks_are_retried(ray, tmp_path, slow):
    import psutil

    exe = shutil.which("ray", path=str(pathlib.Path(sys.executable).parent)) or "ray"
    port = free_port()
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    run = lambda *args: subprocess.run([exe, *args], env=env, check=True, capture_output=True, timeout=120)  # noqa: E731
    out = tmp_path / "n"
    stop = threading.Event()
    try:
        run("start", "--head", "--num-cpus=1", f"--port={port}", "--include-dashboard=false",
            "--disable-usage-stats")
        head = {p.pid for p in psutil.process_iter(["name"]) if p.info["name"] == "raylet"}
        run("start", f"--address=127.0.0.1:{port}", "--num-cpus=1", "--disable-usage-stats")
        second = [p for p in psutil.process_iter(["name"]) if p.info["name"] == "raylet" and p.pid not in head]
        assert len(second) == 1, "the second raylet"
        # Kill the second raylet once one of its workers runs a task.
        def second_busy():
            kids = {c.pid for c in second[0].children(recursive=True)}
            return second if any(w.pid in kids for w in ray_workers_running_a_task()) else []

        t, killed = kill_when(second_busy, 1, stop, gap=0.05)
        pr.sweep(grid(8, SLOW), out=out, backend="ray", address=f"127.0.0.1:{port}", progress=False)
        stop.set()
        assert killed == [second[0].pid], "the second raylet was killed mid-sweep"
    finally:
        stop.set()
        subprocess.run([exe, "stop", "--force"], env=env, capture_output=True, timeout=120)
    assert_local_numbers(assert_consistent(out, 8), slow)
