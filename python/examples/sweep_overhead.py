"""Ray's overhead per run of promp_rollout.sweep (the figures in docs/python.md, "Sweeps").

A grid of RUNS very short runs (the linear system over 0.5 s, 10 rollouts) runs locally (the
Rust sweep), then on a private local Ray: once while its workers start (cold), once on the
same workers (warm), and once as `sweep(backend="ray", address="local")` does it alone
(ray.init, the runs, ray.shutdown). Needs `pip install 'promp-rollout[ray]'`; unset
RAY_ADDRESS. Run: `python python/examples/sweep_overhead.py`.
"""

import pathlib
import tempfile
import time

import pandas  # noqa: F401  (imported once, outside the timings)
import ray

import promp_rollout as pr

RUNS = 32
GRID = {
    "set": {"rollouts.n": 10, "system.kind": "linear", "time.duration": 0.5, "model.kind": "analytic"},
    "grid": {"seed": list(range(1, RUNS + 1))},
}


def timed(f):
    started = time.perf_counter()
    value = f()
    return time.perf_counter() - started, value


def main():
    with tempfile.TemporaryDirectory() as tmp:
        d = pathlib.Path(tmp)
        local, frame = timed(lambda: pr.sweep(GRID, out=d / "local", progress=False))
        init, _ = timed(
            lambda: ray.init(
                address="local",
                include_dashboard=False,
                log_to_driver=False,
                runtime_env={"env_vars": {"RAYON_NUM_THREADS": "1"}},
            )
        )
        cpus = ray.cluster_resources()["CPU"]
        cold, _ = timed(lambda: pr.sweep(GRID, out=d / "cold", backend="ray", progress=False))
        warm, again = timed(lambda: pr.sweep(GRID, out=d / "warm", backend="ray", progress=False))
        ray.shutdown()
        owned, _ = timed(lambda: pr.sweep(GRID, out=d / "owned", backend="ray", address="local", progress=False))
    assert (frame["status"] == "ok").all(), frame["error"][0]
    same = list(again["dist_error"]) == list(frame["dist_error"])
    run = frame["wall_seconds"].mean()
    print(f"{RUNS} runs of {run * 1e3:.0f} ms each (mean wall_seconds), Ray with {cpus:g} CPUs; same numbers: {same}")
    print(f"local sweep:                 {local:6.2f} s")
    print(f"ray.init(address='local'):   {init:6.2f} s")
    print(f"Ray, workers starting:       {cold:6.2f} s  ({(cold - local) / RUNS * 1e3:6.1f} ms a run over local)")
    print(f"Ray, warm workers:           {warm:6.2f} s  ({(warm - local) / RUNS * 1e3:6.1f} ms a run over local)")
    print(f"sweep(backend='ray') alone:  {owned:6.2f} s  (init, runs, shutdown)")


if __name__ == "__main__":
    main()
