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
from ._sweep import TASKS_PER_SLOT, _slots, _wait_any, ray_session


def _run_pair(options, index, threads):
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
        if backend == "ray":
            _on_ray(options, log, todo, address, threads_per_run, progress)
        else:
            _drive(log, todo, lambda i: backend.submit(_run_pair, options, i, threads_per_run), _wait_any,
                   lambda h: h.result(), lambda h: h.cancel(), _slots(backend), progress)
    finally:
        log.close()
    return _report(options, out, True, progress, time.monotonic() - started)


def _report(options, out, resume, progress, earlier_seconds=0.0):
    table, written, wall = _native.reproduce_report(options, out, resume, progress=progress,
                                                    earlier_seconds=earlier_seconds)
    return {"table": table, "written": [str(p) for p in written], "wall_seconds": wall}


def _on_ray(options, log, todo, address, threads, progress):
    if not todo:
        return
    with ray_session(address, threads) as (ray, slots):
        task = ray.remote(num_cpus=threads, max_retries=3)(_run_pair)

        def ready(handles, timeout):
            return ray.wait(handles, num_returns=1, timeout=timeout)[0]

        # No `ray.cancel`: it races with a completing task and aborts the driver (the sweep's
        # `_RayPool.cancel` says how); the Ray this call started is shut down anyway.
        _drive(log, todo, lambda i: task.remote(options, i, threads), ready, ray.get, lambda h: None, slots,
               progress)


def _drive(log, todo, submit, ready, result, cancel, slots, progress):
    """Runs the pairs ``todo`` with at most TASKS_PER_SLOT × ``slots`` in flight, appending
    each line to ``log`` (the open runs.jsonl) as it comes back; a failed pair cancels the rest
    and raises."""
    queue = collections.deque(todo)
    pending = {}
    done = 0
    try:
        while queue or pending:
            while queue and len(pending) < TASKS_PER_SLOT * slots:
                pair = queue.popleft()
                pending[submit(pair[0])] = pair
            for handle in ready(list(pending), 0.5):
                index, _, experiment, preset, seed = pending.pop(handle)
                log.append(result(handle))
                done += 1
                if progress:
                    print(f"reproduce: [{done}/{len(todo)}] {experiment} {preset} seed {seed}", file=sys.stderr)
    except BaseException:
        for handle in pending:
            cancel(handle)
        raise
