"""``promp_rollout.reproduce`` and ``python -m promp_rollout reproduce``: chapter 4 of the
thesis (``promp-rollout reproduce``) on this machine, on a Ray cluster, or on any executor;
docs/python.md "Chapter 4 on many machines".

Every (preset, seed) pair, both controllers, is one task; its checkpoint line is appended to
``out/runs.jsonl`` as it comes back (the file ``promp-rollout reproduce --resume`` and
``--collect`` read), and the report is then written from the lines: the same report.md,
report.json and SVGs as one ``promp-rollout reproduce``, up to wall times.
"""

import collections
import pathlib
import sys
import time

from . import _native
from ._sweep import TASKS_PER_SLOT, backend_pool


def _run_pair(index, options, threads):
    """What a Ray task or an executor runs: pair ``index``'s checkpoint line."""
    return _native.reproduce_run_pair(options, index, threads)


def reproduce(
    *,
    quick=False,
    seeds=None,
    set=(),
    only=(),
    out="out/reproduce",
    backend="local",
    address=None,
    threads_per_run=1,
    resume=True,
    progress=True,
):
    """Runs the chapter's experiments (``promp-rollout reproduce [--quick] [--seeds N] [--set
    K=V]... [--only ID,..]``) and writes its report into ``out``; returns ``{"table": [...],
    "written": [...], "wall_seconds": ...}``.

    ``backend``: ``"local"`` (the Rust chapter on this machine's cores), ``"ray"`` (one Ray
    task a pair, ``ray.init(address=address or "local")`` unless Ray is initialised), or a
    ``concurrent.futures.Executor``. ``resume=True`` takes the pairs ``out/runs.jsonl``
    already holds; ``False`` starts it over. A pair that fails raises (the report needs every
    pair); the pairs finished stay in ``runs.jsonl``.
    """
    started = time.monotonic()
    options = _native.reproduce_options(quick, seeds, list(set), list(only))
    out = pathlib.Path(out)
    if isinstance(backend, str) and backend == "local":
        if threads_per_run != 1:
            raise ValueError("threads_per_run applies to backend='ray' or an executor; 'local' uses every core")
        return _report(options, out, resume, progress)
    if not (backend == "ray" or hasattr(backend, "submit")):
        raise ValueError(f"backend must be 'local', 'ray' or an executor with submit(), got {backend!r}")
    # The lock first, then the plan, then Ray or the executor (as the sweep's).
    log = _native.ReproduceLog(out, not resume)
    try:
        done = frozenset(_native.reproduce_done(out))
        todo = [p for p in _native.reproduce_pairs(options) if p[1] not in done]
        if todo:
            with backend_pool(backend, address, threads_per_run, _run_pair, options, threads_per_run) as (pool, slots):
                _drive(log, todo, pool, slots, progress)
    finally:
        log.close()
    return _report(options, out, True, progress, time.monotonic() - started)


def _report(options, out, resume, progress, earlier_seconds=0.0):
    table, written, wall = _native.reproduce_report(options, out, resume, progress=progress,
                                                    earlier_seconds=earlier_seconds)
    return {"table": table, "written": [str(p) for p in written], "wall_seconds": wall}


def _drive(log, todo, pool, slots, progress):
    """Runs the pairs ``todo`` on ``pool`` (``_sweep.backend_pool``) with at most
    TASKS_PER_SLOT × ``slots`` in flight, appending each line to ``log`` (the open runs.jsonl)
    as it comes back. A process pool that breaks is re-created (at most once per pair) and
    the pairs in flight run again; any other failure cancels the rest and raises."""
    queue = collections.deque(todo)
    pending = {}
    done = 0
    renewals_left = len(todo)
    try:
        while queue or pending:
            while queue and len(pending) < TASKS_PER_SLOT * slots:
                pair = queue.popleft()
                pending[pool.submit(pair[0])] = pair
            for handle in pool.ready(list(pending), 0.5):
                pair = pending.pop(handle)
                try:
                    line = pool.result(handle)
                except Exception as e:
                    if renewals_left <= 0 or not pool.renew(e):
                        raise
                    renewals_left -= 1
                    lost = [pair]
                    for other, p in pending.items():
                        try:
                            log.append(pool.result(other))
                            done += 1
                        except Exception:
                            lost.append(p)
                    pending.clear()
                    queue.extendleft(reversed(lost))
                    break
                log.append(line)
                done += 1
                _, experiment, preset, seed = pair[1:]
                if progress:
                    print(f"reproduce: [{done}/{len(todo)}] {experiment} {preset} seed {seed}", file=sys.stderr)
    except BaseException:
        pool.cancel(list(pending))
        raise
