"""``promp_rollout.sweep``: a grid of ``batch_eval`` runs on this machine (the Rust sweep of
``promp-rollout sweep``), on a Ray cluster, or on any executor; docs/python.md "Sweeps".

Every backend reads and writes the same ``runs.jsonl`` as the command line, one line per
finished run, appended as runs finish: a sweep started by one resumes under another.
"""

import collections
import concurrent.futures as cf
import contextlib
import math
import operator
import os
import pathlib
import sys
import time

from . import _native
from ._progress import Bar

RAY_VERSION = "2.61.0"
# A task runs points until about this long: Ray's per-task overhead (1-2 ms, docs) stays
# under 1 %, and the last tasks are still short enough to balance the nodes.
TASK_SECONDS = 0.5
# The in-flight window: tasks queued per free slot, so that a slot finds its next task ready.
TASKS_PER_SLOT = 2


def _pandas():
    try:
        import pandas
    except ImportError as e:
        raise ImportError(
            "promp_rollout.sweep returns a pandas DataFrame: pip install pandas "
            "(or pip install 'promp-rollout[ray]' for Ray, pandas and pyarrow)"
        ) from e
    return pandas


def sweep(
    grid,
    *,
    base=None,
    out=None,
    backend="local",
    address=None,
    threads_per_run=1,
    resume=True,
    retry_failed=False,
    jobs=None,
    progress=True,
):
    """Runs every point of ``grid`` that ``out/runs.jsonl`` does not hold yet; returns
    ``results.csv`` as a pandas DataFrame (and writes ``results.parquet`` beside it when
    pyarrow is installed).

    grid: a grid TOML file's path, or a dict shaped like one (``{"set": {...}, "grid":
    {...}, "zip": [{...}]}``). base: None (the grid's ``base``, else the embedded default), a
    config TOML's path, or a config dict. out: the sweep directory (default ``out/<grid
    file's stem>``, ``out/sweep`` for a dict, as the CLI). backend: ``"local"`` (this machine,
    ``jobs`` runs at a time in rayon's pool), ``"ray"`` (tasks on the Ray cluster at
    ``address``: None or ``"local"`` starts a private one; an initialised Ray is used as it is)
    or an executor (anything with ``submit``, e.g. ``ProcessPoolExecutor``). threads_per_run:
    the threads of each Ray or executor run (a Ray task's ``num_cpus``). resume: skip the runs
    ``runs.jsonl`` holds (False: empty it and start over, the CLI's ``--force``); retry_failed:
    run its error rows again. progress: a progress line on stderr.
    """
    pd = _pandas()
    try:
        threads = operator.index(threads_per_run)  # an int, np.int64, ...
    except TypeError:
        threads = 0
    if isinstance(threads_per_run, bool) or threads < 1:
        raise ValueError(f"threads_per_run must be a whole number >= 1, got {threads_per_run!r}")
    threads_per_run = threads
    is_ray = isinstance(backend, str) and backend == "ray"
    is_local = isinstance(backend, str) and backend == "local"
    is_executor = not isinstance(backend, str) and callable(getattr(backend, "submit", None))
    if not (is_ray or is_local or is_executor):
        raise ValueError(f"backend must be 'local', 'ray' or an executor (with submit), got {backend!r}")
    if address is not None and not is_ray:
        raise ValueError("address applies to backend='ray' only")
    if threads_per_run != 1 and is_local:
        raise ValueError("threads_per_run applies to Ray and executors (the local sweep runs jobs at a time in one pool)")
    if jobs is not None and not is_local:
        raise ValueError("jobs applies to backend='local' only (Ray and executors run as many as they have slots)")
    plan = _native.SweepPlan(grid, base)
    out = pathlib.Path(plan.default_out if out is None else out)
    bar = Bar("sweep", "runs", enabled=progress)
    if is_local:
        # The native sweep locks runs.jsonl before it plans, as the CLI's.
        if progress:
            todo, skipped = plan.todo(out, resume, retry_failed)
            print(f"sweep: {len(plan)} runs, {skipped} already in runs.jsonl, {len(todo)} to run", file=sys.stderr)
        try:
            plan.run_local(out, resume, retry_failed, jobs, bar)
        finally:
            bar.close()
        return _frame(pd, out)
    # The lock first, then the plan, then Ray or the executor: a directory another sweep
    # writes is refused before anything starts, and no run is planned twice.
    log = plan.open_log(out, resume)
    try:
        todo, skipped = plan.todo(out, True, retry_failed)
        if progress:
            print(f"sweep: {len(plan)} runs, {skipped} already in runs.jsonl, {len(todo)} to run", file=sys.stderr)
        if is_ray:
            _import_ray()  # missing Ray is said even when nothing is left to run
        if not todo:
            _drive(plan, out, log, todo, None, 1, bar)  # nothing to run: no cluster to start
        else:
            with backend_pool(backend, address, threads_per_run, _run_chunk, threads_per_run) as (pool, slots):
                _drive(plan, out, log, todo, pool, slots, bar)
    finally:
        log.close()
        bar.close()
    return _frame(pd, out)


def _slots(executor):
    """Runs an executor runs at a time: concurrent.futures' ``_max_workers``, the threads of a
    Dask ``Client``'s workers (``nthreads()``), else this machine's cores."""
    workers = getattr(executor, "_max_workers", None)
    if isinstance(workers, int) and workers > 0:
        return workers
    nthreads = getattr(executor, "nthreads", None)
    if callable(nthreads):
        try:
            return max(1, sum(nthreads().values()))
        except (AttributeError, TypeError, ValueError):
            pass
    return os.cpu_count() or 1


def _frame(pd, out):
    """results.csv as a DataFrame; results.parquet beside it when pyarrow is importable."""
    frame = pd.read_csv(out / "results.csv", dtype={"run_id": str, "status": str, "error": str})
    frame["error"] = frame["error"].fillna("")
    # A verdict that is null where it does not apply (`model_accurate` of the analytic model)
    # reads as booleans mixed with NaN: pandas' nullable boolean keeps it one type, so that
    # the parquet file reads back equal.
    for name in frame.columns:
        column = frame[name]
        if column.dtype == object and column.isna().any():
            present = column.dropna()
            if len(present) and present.map(lambda v: isinstance(v, bool)).all():
                frame[name] = column.astype("boolean")
    parquet = out / "results.parquet"
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        parquet.unlink(missing_ok=True)  # never a stale one beside a newer results.csv
        return frame
    staged = out / "results.parquet.tmp"
    frame.to_parquet(staged, index=False)
    os.replace(staged, parquet)
    return frame


def _run_chunk(points, threads):
    """What a Ray task or an executor runs: the ``runs.jsonl`` lines of ``points`` (planned
    points' JSON) and the seconds they took."""
    started = time.perf_counter()
    lines = [_native.run_point(p, threads) for p in points]
    return lines, time.perf_counter() - started


def _import_ray():
    try:
        import ray
    except ImportError as e:
        raise ImportError(
            f"backend='ray' needs Ray: pip install 'promp-rollout[ray]' (ray[default]=={RAY_VERSION}, pandas, pyarrow)"
        ) from e
    return ray


@contextlib.contextmanager
def ray_session(address, threads):
    """Ray, initialised for runs of ``threads`` threads unless it already is (then used as
    is), and the number of such runs the cluster holds at once; shut down at the end only if
    initialised here."""
    ray = _import_ray()
    owned = not ray.is_initialized()
    if owned:
        ray.init(
            address=address or "local",
            include_dashboard=False,
            runtime_env={"env_vars": {"RAYON_NUM_THREADS": str(threads)}},
        )
    try:
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        widest = max((n.get("Resources", {}).get("CPU", 0) for n in nodes), default=0)
        if widest < threads:
            raise ValueError(f"threads_per_run={threads}, but the widest node of the Ray cluster has {widest:g} CPUs")
        yield ray, max(1, int(ray.cluster_resources().get("CPU", 1)) // threads)
    finally:
        if owned:
            ray.shutdown()


@contextlib.contextmanager
def backend_pool(backend, address, threads, fn, *args):
    """The one executor layer of ``sweep`` and ``reproduce``: ``(pool, slots)`` for ``backend``
    (``"ray"`` or an executor), whose ``submit(item)`` runs ``fn(item, *args)`` as a Ray task
    of ``threads`` CPUs or on the executor, and how many such tasks run at once."""
    if isinstance(backend, str):
        with ray_session(address, threads) as (ray, slots):
            yield _RayPool(ray, threads, fn, args), slots
        return
    pool = _ExecutorPool(backend, fn, args)
    try:
        yield pool, _slots(backend)
    finally:
        pool.close()


class _RayPool:
    name = "Ray"

    def __init__(self, ray, threads, fn, args):
        self.ray, self.args = ray, args
        self.task = ray.remote(num_cpus=threads, max_retries=3)(fn)
        # Ray retries a lost worker's task itself (max_retries): nothing to renew.
        self.renewals = 0

    def submit(self, item):
        return self.task.remote(item, *self.args)

    def ready(self, handles, timeout):
        done, _ = self.ray.wait(handles, num_returns=1, timeout=timeout)
        return done

    def result(self, handle):
        return self.ray.get(handle)

    def renew(self, error):
        return False

    def cancel(self, handles):
        """Nothing: Ray 2.61's `ray.cancel` races with a task that is completing and then
        aborts the driver ("Check failed: ... Tried to complete task that was not pending",
        task_manager.cc; 5 of 20 interrupted sweeps here). A private Ray's `shutdown` ends
        the tasks anyway; on a caller's cluster the tasks in flight (at most 2 per slot)
        finish and their results are dropped."""

    def close(self):
        pass


class _ExecutorPool:
    def __init__(self, executor, fn, args):
        self.executor, self.fn, self.args = executor, fn, args
        self.name = type(executor).__name__
        # Process pools created here in place of a broken one (shut down by close()).
        self.renewals = 0
        self._owned = []

    def submit(self, item):
        return self.executor.submit(self.fn, item, *self.args)

    def ready(self, handles, timeout):
        return _wait_any(handles, timeout)

    def result(self, handle):
        return handle.result()

    def renew(self, error):
        """After ``error``: a fresh ProcessPoolExecutor like the broken one (its workers,
        start method and initializer), if ``error`` says the pool broke (a worker process
        died: a crash, the OOM killer) and it was a ProcessPoolExecutor. Other executors
        are not re-created (whatever broke them is theirs to mend)."""
        if not isinstance(error, cf.process.BrokenProcessPool) or not isinstance(self.executor, cf.ProcessPoolExecutor):
            return False
        old = self.executor
        try:
            fresh = cf.ProcessPoolExecutor(
                max_workers=old._max_workers,
                mp_context=getattr(old, "_mp_context", None),
                initializer=getattr(old, "_initializer", None),
                initargs=getattr(old, "_initargs", ()),
            )
        except Exception:
            return False
        if old in self._owned:
            old.shutdown(wait=False, cancel_futures=True)
        self.executor = fresh
        self._owned.append(fresh)
        self.renewals += 1
        return True

    def cancel(self, handles):
        for h in handles:
            h.cancel()

    def close(self):
        for ex in self._owned:
            ex.shutdown(wait=True, cancel_futures=True)


def _wait_any(handles, timeout):
    """The handles among ``handles`` that are done, waiting up to ``timeout`` s for one:
    concurrent.futures' own wait for its futures; others (Dask's futures, submitit's jobs)
    polled through their ``done()``."""
    if all(isinstance(h, cf.Future) for h in handles):
        done, _ = cf.wait(handles, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return list(done)
    deadline = time.monotonic() + timeout
    while True:
        done = [h for h in handles if h.done()]
        if done or time.monotonic() >= deadline:
            return done
        time.sleep(0.02)


def _describe(e):
    """An exception that stood for a run's result, as one line."""
    cause = getattr(e, "cause", None)  # Ray's RayTaskError wraps the worker's exception
    inner = cause if isinstance(cause, BaseException) else e
    text = " ".join(str(inner).split()) or "no message"
    if len(text) > 400:
        text = text[:400] + "..."
    return f"{type(inner).__name__}: {text}"


def _chunk_size(per_run, remaining, slots):
    """Points per task: until a task takes about TASK_SECONDS at the mean run time seen so
    far (one point while none is known), but at most an equal share of what remains among
    TASKS_PER_SLOT tasks per slot, so that the last tasks spread over every slot."""
    if per_run is None:
        return 1
    want = math.ceil(TASK_SECONDS / max(per_run, 1e-6))
    share = max(1, remaining // (TASKS_PER_SLOT * slots))
    return max(1, min(want, share))


def _drive(plan, out, log, todo, pool, slots, bar):
    """Runs ``todo`` on ``pool`` with at most TASKS_PER_SLOT × ``slots`` tasks in flight,
    appending each row to ``log`` (the open runs.jsonl) as its task comes back (in completion
    order); a task that fails is split into single points, and a single point whose task fails
    (an exhausted retry, a crashed worker) gets an error row.

    A process pool that breaks (a worker process died) is re-created and the points that were
    in flight run again one at a time, so that a point which kills its worker is named by its
    own error row and the healthy points beside it keep their results (at most two
    re-creations per point, which a crash in its initializer exhausts). An executor that refuses new work and cannot be
    re-created gives every point not yet back an error row that says so. Then, whatever
    happened, results.csv and sweep.svg of what runs.jsonl holds."""
    queue = collections.deque(todo)
    alone = collections.deque()  # points of failed tasks, to run one per task
    suspects = collections.deque()  # points in flight when a pool broke: one at a time
    pending = {}
    done = failed = 0
    ran = seconds = 0.0
    renewals_left = 2 * len(todo)

    def book(line):
        nonlocal done, failed
        _, ok = log.append(line)
        done += 1
        failed += not ok

    def broke(chunk, error, ran):
        """A pool that broke: re-created, or False. ``chunk`` ran on it (its result raised
        ``error``) or did not (``submit`` raised). Every point that was in flight becomes a
        suspect (tasks that finished before the break keep their rows); when a single point
        was running, it broke the pool and gets its error row. A chunk never submitted is
        queued again."""
        nonlocal renewals_left
        if renewals_left <= 0 or not pool.renew(error):
            return False
        renewals_left -= 1
        running = list(chunk) if ran else []
        for handle, (other, _) in pending.items():
            try:
                lines, _ = pool.result(handle)
            except Exception:
                running.extend(other)
            else:
                for line in lines:
                    book(line)
        pending.clear()
        if not ran:
            suspects.extend(chunk)
        if len(running) == 1:
            why = f"the run crashed its worker process ({pool.name} re-created): {_describe(error)}"
            book(plan.error_row(running[0], why))
        else:
            suspects.extend(running)
        return True

    bar.update(0, len(todo), 0)
    try:
        while queue or alone or suspects or pending:
            isolating = bool(suspects) or any(c[1] for c in pending.values())
            limit = 1 if isolating else TASKS_PER_SLOT * slots
            while (queue or alone or suspects) and len(pending) < limit:
                if suspects:
                    chunk, suspect = [suspects.popleft()], True
                elif alone:
                    chunk, suspect = [alone.popleft()], False
                else:
                    n = _chunk_size(seconds / ran if ran else None, len(queue), slots)
                    chunk, suspect = [queue.popleft() for _ in range(min(n, len(queue)))], False
                try:
                    handle = pool.submit(chunk)
                except Exception as e:
                    if broke(chunk, e, ran=False):
                        break
                    # Broken for good (BrokenProcessPool of an executor not re-created here, a
                    # shut-down pool): what has not come back will not; say so in its rows
                    # rather than lose it.
                    why = f"{pool.name} refused new work: {_describe(e)}"
                    lost = list(chunk) + list(suspects) + list(alone) + list(queue)
                    lost += [p for c, _ in pending.values() for p in c]
                    for q in (queue, alone, suspects):
                        q.clear()
                    pending.clear()
                    for point in lost:
                        book(plan.error_row(point, why))
                    break
                pending[handle] = (chunk, suspect)
            for handle in pool.ready(list(pending), 0.5) if pending else []:
                chunk, _ = pending.pop(handle)
                try:
                    lines, took = pool.result(handle)
                except Exception as e:
                    if broke(chunk, e, ran=True):
                        break
                    if len(chunk) > 1:
                        alone.extend(chunk)
                        continue
                    lines = [plan.error_row(chunk[0], f"the run did not come back from {pool.name}: {_describe(e)}")]
                else:
                    ran, seconds = ran + len(lines), seconds + took
                for line in lines:
                    book(line)
            bar.update(done, len(todo), failed)
    except BaseException:
        if pool is not None:
            pool.cancel(list(pending))
        raise
    finally:
        # Never a results.csv that disagrees with runs.jsonl (an old one beside an emptied log).
        plan.write_results(out)
