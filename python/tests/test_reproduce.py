"""Chapter 4 from Python (`promp_rollout.reproduce`, `python -m promp_rollout reproduce`):
the report of the CLI, locally and as Ray tasks, resumable from the same runs.jsonl."""

import json
import os
import pathlib
import subprocess
import sys

import pytest

import promp_rollout as pr

REPO = pathlib.Path(__file__).resolve().parents[2]
# The smoke scale on two experiments: three (preset, seed) pairs, a few seconds.
SCALE = {"quick": True, "only": ["fig4.2", "fig4.3"]}


def cli():
    path = pathlib.Path(os.environ.get("PROMP_ROLLOUT_BIN", REPO / "target" / "release" / "promp-rollout"))
    assert path.is_file(), f"{path} not built: run `cargo build --release` (or set PROMP_ROLLOUT_BIN)"
    return str(path)


def report(out):
    """report.json without wall and run times (the only things a machine's load changes)."""

    def strip(v):
        if isinstance(v, dict):
            return {k: strip(x) for k, x in v.items() if not k.endswith(("wall_seconds", "run_seconds"))}
        if isinstance(v, list):
            return [strip(x) for x in v]
        return v

    return strip(json.loads((pathlib.Path(out) / "report.json").read_text()))


def lines(out):
    return (pathlib.Path(out) / "runs.jsonl").read_text().count("\n")


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    result = pr.reproduce(out=out, **SCALE)
    return out, result


def test_local_is_the_cli_and_resumes(local, tmp_path):
    out, result = local
    assert [line.split(" | ")[0] for line in result["table"]] == ["| fig4.2", "| fig4.3"]
    assert {pathlib.Path(p).name for p in result["written"]} == {"report.md", "report.json", "fig4.2.svg", "fig4.3.svg"}
    assert lines(out) == 3
    subprocess.run([cli(), "reproduce", "--quick", "--only", "fig4.2,fig4.3", "--out", str(tmp_path)], check=True,
                   capture_output=True)
    assert report(tmp_path) == report(out)
    # Resumed: nothing runs again, the report is the same.
    again = pr.reproduce(out=out, **SCALE)
    assert lines(out) == 3 and report(out) == report(tmp_path)
    assert again["table"] == result["table"]


def test_executor_and_ray_give_the_local_report(local, tmp_path):
    import concurrent.futures as cf

    out, _ = local
    with cf.ThreadPoolExecutor(2) as pool:
        pr.reproduce(out=tmp_path / "threads", backend=pool, **SCALE)
    assert report(tmp_path / "threads") == report(out) and lines(tmp_path / "threads") == 3
    ray = pytest.importorskip("ray")
    assert not ray.is_initialized()
    pr.reproduce(out=tmp_path / "ray", backend="ray", address="local", **SCALE)
    assert not ray.is_initialized(), "the call shuts down the Ray it started"
    assert report(tmp_path / "ray") == report(out)
    for svg in ("fig4.2.svg", "fig4.3.svg"):
        assert (tmp_path / "ray" / svg).read_text() == (out / svg).read_text()


def test_dask_and_submitit_give_the_local_report(local, tmp_path):
    """The executor layer the sweep uses: Dask's futures and submitit's jobs are polled, their
    slots read per backend (a Dask client's worker threads)."""
    out, _ = local
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as c:
        with distributed.Client(c) as client:
            from promp_rollout._sweep import _slots

            assert _slots(client) == 2
            pr.reproduce(out=tmp_path / "dask", backend=client, **SCALE)
    assert report(tmp_path / "dask") == report(out) and lines(tmp_path / "dask") == 3
    submitit = pytest.importorskip("submitit")
    pr.reproduce(out=tmp_path / "submitit", backend=submitit.DebugExecutor(tmp_path / "jobs"), **SCALE)
    assert report(tmp_path / "submitit") == report(out)
    # The report's wall time is the command's, the runs' summed seconds beside it.
    doc = json.loads((tmp_path / "submitit" / "report.json").read_text())
    assert doc["wall_seconds"] > 0 and doc["run_seconds"] > 0


def test_bad_options_are_one_line(tmp_path):
    with pytest.raises(pr.PrompRolloutError, match="no experiment"):
        pr.reproduce(out=tmp_path, quick=True, only=["fig9.9"])
    with pytest.raises(ValueError, match="backend"):
        pr.reproduce(out=tmp_path, backend="slurm", **SCALE)
    run = subprocess.run([sys.executable, "-m", "promp_rollout", "reproduce", "--seeds", "0", "--out", str(tmp_path)],
                         capture_output=True, text=True)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "--seeds" in run.stderr, run.stderr
    assert not (tmp_path / "runs.jsonl").exists()
