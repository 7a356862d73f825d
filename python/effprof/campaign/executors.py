"""Where the runs of a campaign execute: local worker processes, or a Dask cluster.

Both yield :class:`~effprof.campaign.task.RunOutcome` objects as runs finish, in any order.

Local (:func:`run_local`): spawned worker processes (one thread each) that effprof starts and
owns, each with a pipe over which it receives one job at a time and returns its outcome. A
worker that dies (a crash, the out-of-memory killer, SIGKILL) therefore loses exactly the run it
was processing: that run is retried once in a fresh worker while the others carry on, and
recorded as an error when its worker dies again. When the caller stops (Ctrl-C, an error, the
generator closed) every worker is terminated before :func:`run_local` returns, so no process
outlives the campaign.

Dask (:func:`run_dask`): every run is a task submitted to a ``dask.distributed.Client``; the
scheduler reruns the task of a worker that dies (up to ``distributed.scheduler.allowed-failures``
times, then the run is recorded as an error). Tasks are pure functions of their job, with keys
made from the run's row and input fingerprint, so a retried task gives the same result.
"""

from __future__ import annotations

import multiprocessing
import signal
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from multiprocessing.connection import Connection, wait
from typing import Any, cast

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


class _Worker:
    """One spawned worker process that runs the jobs sent over its pipe, one at a time."""

    def __init__(self, context: Any, task: Task) -> None:
        self.connection, child = context.Pipe()
        # spawn, not fork: a forked child would inherit the parent's thread pools (rayon, BLAS)
        # in whatever state they were, and the thread limits must hold from the start
        self.process = context.Process(
            target=_serve, args=(child, task), name="effprof-campaign-worker", daemon=True
        )
        # SIGINT blocked while the process starts: the mask is inherited, so a Ctrl-C at that
        # moment reaches only this process (once unblocked), never a worker still importing
        mask = getattr(signal, "pthread_sigmask", None)
        previous = mask(signal.SIG_BLOCK, {signal.SIGINT}) if mask else None
        try:
            self.process.start()
        finally:
            if mask and previous is not None:
                mask(signal.SIG_SETMASK, previous)
        child.close()
        self.job: RunJob | None = None
        self.retry = False  # the job is a retry after a worker died on it

    def start(self, job: RunJob, retry: bool) -> None:
        self.job, self.retry = job, retry
        try:
            self.connection.send(job)
        except OSError:  # the worker died while idle: its sentinel reports it
            pass

    def outcome(self) -> RunOutcome | None:
        """The finished job's outcome, or None when the worker died before sending one."""
        try:
            if self.connection.poll():
                return cast("RunOutcome", self.connection.recv())
        except (EOFError, OSError):
            pass
        return None

    def stop(self, timeout: float = 5.0) -> None:
        """Terminate the process (if still alive) and wait for it."""
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout)
            if self.process.is_alive():
                self.process.kill()
        self.process.join()
        self.connection.close()

    def close(self) -> None:
        """Ask an idle worker to exit, then make sure it has."""
        try:
            self.connection.send(None)
        except OSError:
            pass
        self.process.join(5.0)
        self.stop()


def _serve(connection: Connection, task: Task) -> None:
    """A worker's loop: receive a job, run it, send its outcome; ``None`` ends the loop."""
    worker_initializer()
    while True:
        try:
            job = connection.recv()
        except (EOFError, OSError):  # the coordinator is gone
            return
        if job is None:
            return
        try:
            outcome = task(job)
        except Exception as exc:  # process_run records its own errors; a test task may not
            outcome = RunOutcome(job.row, "error", f"{type(exc).__name__}: {exc}")
        try:
            connection.send(outcome)
        except (EOFError, OSError):
            return
        except Exception as exc:  # e.g. a result that cannot be pickled (nothing was sent)
            connection.send(RunOutcome(job.row, "error", f"{type(exc).__name__}: {exc}"))


def run_local(
    jobs: Iterable[RunJob], workers: int, task: Task = process_run
) -> Iterator[RunOutcome]:
    """Process ``jobs`` on ``workers`` local processes; yields outcomes as runs finish."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    context = multiprocessing.get_context("spawn")
    pending = deque((job, False) for job in jobs)  # (job, is a retry)
    busy: list[_Worker] = []
    idle: list[_Worker] = []
    try:
        while pending or busy:
            while pending and len(busy) < workers:
                while idle and not idle[-1].process.is_alive():  # killed while idle: no job lost
                    idle.pop().stop()
                worker = idle.pop() if idle else _Worker(context, task)
                worker.start(*pending.popleft())
                busy.append(worker)
            ready = set(wait([w.connection for w in busy] + [w.process.sentinel for w in busy]))
            for worker in [w for w in busy if {w.connection, w.process.sentinel} & ready]:
                busy.remove(worker)
                outcome = worker.outcome()
                job = cast("RunJob", worker.job)
                if outcome is not None:
                    idle.append(worker)
                    yield outcome
                    continue
                worker.stop()
                if worker.retry:
                    yield crashed_outcome(job, "it died again when retried")
                else:
                    pending.appendleft((job, True))
        while idle:
            idle.pop().close()
    finally:
        for worker in busy + idle:
            worker.stop()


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
