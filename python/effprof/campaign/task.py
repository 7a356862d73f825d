"""One run of a campaign, as a worker process (local or on a Dask cluster) executes it.

:func:`process_run` is a pure function of its :class:`RunJob`: it reads the run, estimates and
validates it, renders the files ``effprof estimate -o`` writes into a private temporary folder
and returns them as bytes in a :class:`RunOutcome`, so only the coordinating process writes the
campaign folder. Running a job twice (a Dask retry after a lost worker) gives the same outcome.
Any error is returned in the outcome, never raised; interruptions (KeyboardInterrupt) pass.
"""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["RunJob", "RunOutcome", "limit_threads", "process_run", "worker_initializer"]

# native thread pools: OpenMP/OpenBLAS/MKL (BLAS under NumPy/SciPy) and rayon (effprof's core)
_THREAD_VARIABLES = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "BLIS_NUM_THREADS",
    "RAYON_NUM_THREADS",
)


@dataclass(frozen=True)
class RunJob:
    """What a worker needs to process one run (plain data: it travels to other processes)."""

    row: int
    location: str  # absolute local path or URL of the run description / data file
    overrides: Mapping[str, Any] = field(default_factory=dict)
    # EstimateConfig fields given explicitly; the rest from the run's [estimate] and defaults
    config: Mapping[str, Any] = field(default_factory=dict)
    figures: bool = True
    formats: tuple[str, ...] = ("png", "svg")


@dataclass
class RunOutcome:
    """The result of one run: status, error text, table values and its output files."""

    row: int
    status: str  # "ok" or "error"
    error: str = ""
    values: dict[str, Any] = field(default_factory=dict)
    files: dict[str, bytes] = field(default_factory=dict)  # path relative to the run folder
    warnings: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0


def limit_threads() -> None:
    """One thread per run: BLAS through threadpoolctl, everything else through the
    environment (rayon reads RAYON_NUM_THREADS when its pool starts, at the first parallel
    pass, so this holds for effprof's core when it runs before any estimate)."""
    for name in _THREAD_VARIABLES:
        os.environ[name] = "1"
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # only the environment variables then
        return
    threadpool_limits(1)


def worker_initializer() -> None:
    """Start of a local worker process: Ctrl-C is the coordinator's to handle; one thread."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):  # blocked by the coordinator while it started us
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    limit_threads()


def crashed_outcome(job: RunJob, detail: str) -> RunOutcome:
    """The outcome of a run whose worker process died while processing it."""
    return RunOutcome(
        job.row,
        "error",
        "the worker process died while processing this run (killed by a signal, out of "
        f"memory, or a crash in compiled code); {detail}",
    )


def process_run(job: RunJob) -> RunOutcome:
    """Read, estimate and validate one run; never raises for a problem with the run."""
    started = time.perf_counter()
    limit_threads()
    try:
        outcome = _process(job)
    except Exception as exc:  # a bug or an unexpected library error: recorded, not fatal
        outcome = RunOutcome(job.row, "error", f"{type(exc).__name__}: {exc}")
    outcome.elapsed_s = time.perf_counter() - started
    return outcome


def _process(job: RunJob) -> RunOutcome:
    from effprof.batch import run_batch
    from effprof.campaign.inputs import data_location, is_url, local_copy
    from effprof.campaign.table import result_values

    config = dict(job.config)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with local_copy(job.location, job.overrides) as (path, overrides):
            (result,) = run_batch(
                [path], config, overrides=overrides, validate=True, progress=False
            )
            if not result.ok:
                return RunOutcome(job.row, "error", str(result.error))
            if is_url(job.location):  # the report names the run's data, not the download
                data = data_location(job.location, job.overrides)
                result.estimate.report["run"]["file"] = data or job.location
            values = result_values(result)
            files = _estimate_files(result.estimate, job.figures, job.formats)
    report_warnings = list(result.estimate.report.get("warnings", []))
    others = [str(w.message) for w in caught if str(w.message) not in report_warnings]
    return RunOutcome(
        job.row, "ok", "", values, files, list(dict.fromkeys(report_warnings + others))
    )


def _estimate_files(estimate: Any, figures: bool, formats: tuple[str, ...]) -> dict[str, bytes]:
    """The files ``effprof estimate -o`` writes, rendered in a temporary folder, as bytes."""
    from effprof.report import write_outputs

    folder = Path(tempfile.mkdtemp(prefix="effprof-estimate-"))
    try:
        out = folder / "out"
        write_outputs(estimate, out, figures=figures, formats=formats)
        return {
            str(path.relative_to(out)): path.read_bytes()
            for path in sorted(out.rglob("*"))
            if path.is_file()
        }
    finally:
        shutil.rmtree(folder, ignore_errors=True)
