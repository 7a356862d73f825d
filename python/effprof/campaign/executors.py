"""Where the runs of a campaign execute: local worker processes, or a Dask cluster.

Both yield :class:`~effprof.campaign.task.RunOutcome` objects as runs finish, in any order.

Local (:func:`run_local`): a ``concurrent.futures.ProcessPoolExecutor`` (spawned processes,
one thread each). At most one run per worker is outstanding, so when a worker process dies (a
crash, the out-of-memory killer, SIGKILL) the runs that were in flight are known: they are
retried one at a time in a separate single-process pool while the others carry on; a run whose
worker dies again there is recorded as an error.

Dask (:func:`run_dask`): every run is a task submitted to a ``dask.distributed.Client``; the
scheduler reruns the task of a worker that dies (up to ``distributed.scheduler.allowed-failures``
times, then the run is recorded as an error). Tasks are pure functions of their job, with keys
made from the run's row and input fingerprint, so a retried task gives the same result.
"""

from __future__ import annotations

import multiprocessing
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, CancelledError, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from effprof.campaign.task import (
    RunJob,
    RunOutcome,
    crashed_outcome,
    process_run,
    worker_initializer,
)

__all__ = ["MissingDask", "SchedulerUnavailable", "connect", "run_dask", "run_local"]

Task = Callable[[RunJob], RunOutcome]


class MissingDask(ImportError):
    """``--scheduler`` without Dask distributed installed."""


class SchedulerUnavailable(ConnectionError):
    """The Dask scheduler cannot be reached."""


def _pool(workers: int) -> ProcessPoolExecutor:
    # spawn, not fork: a forked child would inherit the parent's thread pools (rayon, BLAS) in
    # whatever state they were, and the environment limits below must hold from the start
    return ProcessPoolExecutor(
        workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=worker_initializer,
    )


def _stop(pool: ProcessPoolExecutor | None) -> None:
    """Stop a pool now: queued runs cancelled, running ones killed (they are rerun later)."""
    if pool is None:
        return
    pool.shutdown(wait=False, cancel_futures=True)
    # ProcessPoolExecutor has no public way to stop running workers before Python 3.14
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        if process.is_alive():
            process.terminate()


def run_local(
    jobs: Iterable[RunJob], workers: int, task: Task = process_run
) -> Iterator[RunOutcome]:
    """Process ``jobs`` on ``workers`` local processes; yields outcomes as runs finish."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    pending = deque(jobs)
    suspects: deque[RunJob] = deque()  # in flight when a worker died: rerun one at a time
    running: dict[Future[Any], tuple[RunJob, ProcessPoolExecutor]] = {}
    main: ProcessPoolExecutor | None = None
    alone: ProcessPoolExecutor | None = None
    try:
        while pending or suspects or running:
            isolating = bool(suspects) or any(p is alone for _, p in running.values())
            limit = max(1, workers - 1) if isolating else workers
            in_main = sum(1 for _, p in running.values() if p is main)
            while pending and in_main < limit:
                main = main or _pool(workers)
                job = pending.popleft()
                running[main.submit(task, job)] = (job, main)
                in_main += 1
            if suspects and not any(p is alone for _, p in running.values()):
                alone = alone or _pool(1)
                job = suspects.popleft()
                running[alone.submit(task, job)] = (job, alone)
            done, _ = wait(list(running), return_when=FIRST_COMPLETED)
            for future in done:
                job, pool = running.pop(future)
                outcome = None
                try:
                    outcome = future.result()
                except CancelledError:  # queued in a pool stopped after a worker died
                    (suspects if pool is alone else pending).appendleft(job)
                except BrokenProcessPool:
                    if pool is alone:
                        outcome = crashed_outcome(job, "it died again when retried alone")
                        _stop(alone)
                        alone = None
                    else:
                        suspects.append(job)
                        if pool is main:
                            _stop(main)
                            main = None
                except Exception as exc:  # e.g. a result that cannot be pickled
                    outcome = RunOutcome(job.row, "error", f"{type(exc).__name__}: {exc}")
                if outcome is not None:
                    yield outcome
        for leftover in (main, alone):
            if leftover is not None:
                leftover.shutdown(wait=True)
        main = alone = None
    finally:
        _stop(main)
        _stop(alone)


def connect(address: str) -> Any:
    """A ``distributed.Client`` of the scheduler at ``address`` (close it when done)."""
    try:
        from distributed import Client
    except ImportError as exc:
        raise MissingDask(
            "--scheduler needs Dask distributed, which is not installed: "
            "pip install 'effprof[dask]'"
        ) from exc
    try:
        return Client(address, set_as_default=False, timeout="30s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise SchedulerUnavailable(
            f"cannot connect to the Dask scheduler at {address}: {exc}"
        ) from exc


def run_dask(
    jobs: Iterable[RunJob],
    address: str | Any,
    keys: Callable[[RunJob], str] | None = None,
    task: Task = process_run,
) -> Iterator[RunOutcome]:
    """Process ``jobs`` as tasks on the Dask cluster at ``address`` (or on a ``Client``);
    yields outcomes as tasks finish."""
    from_address = isinstance(address, str)
    client: Any = connect(address) if from_address else address
    from distributed import as_completed

    futures: dict[Any, RunJob] = {}
    try:
        for job in jobs:
            key = keys(job) if keys is not None else None
            futures[client.submit(task, job, key=key, pure=False)] = job
        for future in as_completed(list(futures), loop=client.loop):
            job = futures.pop(future)
            try:
                outcome = future.result()
            except Exception as exc:  # KilledWorker: the task's workers kept dying
                if type(exc).__name__ == "KilledWorker":
                    outcome = crashed_outcome(job, f"Dask gave up after retries ({exc})")
                else:
                    outcome = RunOutcome(job.row, "error", f"{type(exc).__name__}: {exc}")
            future.release()
            yield outcome
    finally:
        if futures:
            client.cancel(list(futures))
        if from_address:
            client.close()
