"""Run a task list: serially, in a local process pool (default), or on a Ray or Dask cluster.

Every executor returns the task functions' outputs **in task order**, whatever order the workers
finish in, and a task's output depends only on the task (its seed included), so tables are the
same for any executor and any number of workers.

A task function must be a module-level callable ``fn(task) -> TaskOutput`` so that it pickles to a
worker. An exception inside a task does not stop the study: the task's output becomes one row with
``error`` set (type and message), which the reports list as a failed run.

Ray and Dask are optional: ``executor='ray'`` / ``'dask'`` raise :class:`StudyError` with an install
hint when the package is not importable. ``address`` (or ``RAY_ADDRESS`` /
``DASK_SCHEDULER_ADDRESS``) selects an existing cluster; without one a local cluster with ``jobs``
workers is started for the duration of the call.
"""
from __future__ import annotations

import concurrent.futures as cf
import importlib
import multiprocessing
import os
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from jackknife_ros.studies.tasks import StudyError, Task, TaskOutput

EXECUTORS = ('pool', 'ray', 'dask')
#: Package to import and pip name for each optional executor.
_OPTIONAL = {'ray': ('ray', 'ray'), 'dask': ('dask.distributed', '"dask[distributed]"')}


def executor_available(name: str) -> bool:
    """True if the executor ``name`` can be used in this environment."""
    if name == 'pool':
        return True
    if name not in _OPTIONAL:
        return False
    try:
        importlib.import_module(_OPTIONAL[name][0])
    except Exception:  # an installed but broken package counts as missing
        return False
    return True


def _require(name: str) -> Any:
    if name not in EXECUTORS:
        raise StudyError(f'unknown executor {name!r} (choose from {", ".join(EXECUTORS)})')
    module, pip = _OPTIONAL[name]
    try:
        return importlib.import_module(module)
    except Exception as exc:
        raise StudyError(
            f'--executor {name} needs the optional package {module.split(".")[0]!r}, which is not importable '
            f'here ({type(exc).__name__}: {exc}). Install it into the venv (pip install {pip}) or use '
            f'--executor pool; docs/studies.md explains running on a cluster.') from None


def safe_call(fn: Callable[[Task], TaskOutput], task: Task) -> TaskOutput:
    """``fn(task)``, with any exception turned into an error row (the study goes on)."""
    try:
        out = fn(task)
    except Exception as exc:  # noqa: BLE001 - reported per run, never swallowed silently
        tb = traceback.format_exc(limit=3).strip().splitlines()
        return TaskOutput(rows=[{**task.as_dict(), 'error': f'{type(exc).__name__}: {exc}',
                                 'error_where': tb[-3] if len(tb) >= 3 else ''}])
    if not isinstance(out, TaskOutput):
        return TaskOutput(rows=[{**task.as_dict(), 'error': f'task function returned {type(out).__name__}'}])
    return out


def _progress(total: int, desc: str, enabled: bool):
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit='run', disable=not enabled, leave=False, dynamic_ncols=True)


@dataclass
class StudyRun:
    """A study's task outputs in task order, and how long running them took."""

    outputs: list[TaskOutput]
    started: float      #: ``time.perf_counter()`` when the study began to run its tasks
    run_wall_s: float   #: wall time of the task runs, s

    @property
    def rows(self) -> list[dict[str, Any]]:
        return [r for o in self.outputs for r in o.rows]

    @property
    def traces(self) -> list[dict[str, Any] | None]:
        return [o.traces for o in self.outputs]

    @property
    def simulated_s(self) -> float:
        """Simulated time of all runs, s (each task's ``extra['sim_s']``)."""
        return sum(o.extra.get('sim_s', 0.0) for o in self.outputs)

    @property
    def real_time_factor(self) -> float | None:
        """Simulated seconds per wall second of the task runs."""
        return self.simulated_s / self.run_wall_s if self.run_wall_s > 0 else None

    def wall_s(self) -> float:
        """Wall time since the tasks began to run (reports and figures included), s."""
        return time.perf_counter() - self.started


def run_study_tasks(fn: Callable[[Task], TaskOutput], tasks: Sequence[Task], out: Path, desc: str, *,
                    jobs: int, executor: str, progress: bool, address: str | None) -> StudyRun:
    """Create the study's output directory ``out``, then run its tasks (:func:`run_tasks`), timed."""
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    outputs = run_tasks(fn, tasks, jobs=jobs, executor=executor, progress=progress, desc=desc,
                        address=address)
    return StudyRun(outputs, t0, time.perf_counter() - t0)


def run_tasks(fn: Callable[[Task], TaskOutput], tasks: Sequence[Task], jobs: int = 1,
              executor: str = 'pool', progress: bool = True, desc: str = 'study',
              address: str | None = None) -> list[TaskOutput]:
    """Run ``fn`` over ``tasks`` and return the outputs in task order.

    ``jobs``: worker processes (``pool``: 1 runs in this process; ``ray``/``dask``: workers of the
    local cluster, ignored with ``address``). ``progress``: show a tqdm bar on stderr.
    """
    if executor not in EXECUTORS:
        raise StudyError(f'unknown executor {executor!r} (choose from {", ".join(EXECUTORS)})')
    if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
        raise StudyError(f'--jobs must be a positive integer, got {jobs!r}')
    ids = [t.run_id for t in tasks]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})[:5]
        raise StudyError(f'task run ids must be unique; repeated: {", ".join(dup)}')
    if executor == 'ray':
        return _run_ray(fn, tasks, jobs, progress, desc, address or os.environ.get('RAY_ADDRESS'))
    if executor == 'dask':
        return _run_dask(fn, tasks, jobs, progress, desc, address or os.environ.get('DASK_SCHEDULER_ADDRESS'))
    if address:
        raise StudyError('--address only applies to --executor ray or dask')
    return _run_pool(fn, tasks, jobs, progress, desc)


#: Modules the fork server imports before it forks workers (the studies and their compiled kernels).
WORKER_PRELOAD = ('jackknife_ros.studies.worker_start',)


def mp_context() -> multiprocessing.context.BaseContext:
    """Start method for local worker processes: 'forkserver' where available, else 'spawn'.

    Not 'fork': the caller is often a multi-threaded process (DDS threads that rclpy leaves behind
    after a shutdown, python-can receive threads, a test runner), and a child forked from one can
    crash inside a lock or an allocator another thread held at the fork (seen: a segmentation fault
    in the garbage collector of a study worker forked from the test process). The fork server is a
    fresh single-threaded interpreter that imports :data:`WORKER_PRELOAD` once (the studies with
    their kernels loaded, so workers start warm) and forks every worker from itself. The server
    lives as long as the calling process and serves every pool it opens; a task function must be
    importable by module name (as :func:`run_tasks` requires anyway).
    """
    methods = multiprocessing.get_all_start_methods()
    if 'forkserver' not in methods:
        return multiprocessing.get_context('spawn')
    ctx = multiprocessing.get_context('forkserver')
    ctx.set_forkserver_preload(list(WORKER_PRELOAD))
    return ctx


def _run_pool(fn: Callable[[Task], TaskOutput], tasks: Sequence[Task], jobs: int, progress: bool,
              desc: str) -> list[TaskOutput]:
    out: list[TaskOutput | None] = [None] * len(tasks)
    if jobs == 1 or len(tasks) <= 1:
        with _progress(len(tasks), desc, progress) as bar:
            for i, t in enumerate(tasks):
                out[i] = safe_call(fn, t)
                bar.update(1)
        return out  # type: ignore[return-value]
    with cf.ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=mp_context()) as pool:
        futs = {pool.submit(safe_call, fn, t): i for i, t in enumerate(tasks)}
        with _progress(len(tasks), desc, progress) as bar:
            for fut in cf.as_completed(futs):
                i = futs[fut]
                try:
                    out[i] = fut.result()
                except Exception as exc:  # a worker died (e.g. killed): report, keep the others
                    out[i] = TaskOutput(rows=[{**tasks[i].as_dict(),
                                               'error': f'worker failed: {type(exc).__name__}: {exc}'}])
                bar.update(1)
    return out  # type: ignore[return-value]


def _run_ray(fn: Callable[[Task], TaskOutput], tasks: Sequence[Task], jobs: int, progress: bool, desc: str,
             address: str | None) -> list[TaskOutput]:
    ray = _require('ray')
    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address)
        else:
            ray.init(num_cpus=jobs, include_dashboard=False)
    try:
        remote = ray.remote(safe_call)
        refs = [remote.remote(fn, t) for t in tasks]
        index = {r: i for i, r in enumerate(refs)}
        out: list[TaskOutput | None] = [None] * len(tasks)
        pending = list(refs)
        with _progress(len(tasks), desc, progress) as bar:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for r in done:
                    out[index[r]] = ray.get(r)
                    bar.update(1)
        return out  # type: ignore[return-value]
    finally:
        if started:
            ray.shutdown()


def _run_dask(fn: Callable[[Task], TaskOutput], tasks: Sequence[Task], jobs: int, progress: bool, desc: str,
              address: str | None) -> list[TaskOutput]:
    distributed = _require('dask')
    cluster = None
    if address:
        client = distributed.Client(address)
    else:
        cluster = distributed.LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                           dashboard_address=None)
        client = distributed.Client(cluster)
    try:
        futs = [client.submit(safe_call, fn, t, pure=False) for t in tasks]
        index = {f.key: i for i, f in enumerate(futs)}
        out: list[TaskOutput | None] = [None] * len(tasks)
        with _progress(len(tasks), desc, progress) as bar:
            for f in distributed.as_completed(futs):
                out[index[f.key]] = f.result()
                bar.update(1)
        return out  # type: ignore[return-value]
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
