"""A campaign from start to finish: plan (what is current, what to run), execute, record.

::

    from effprof.campaign import run_campaign
    result = run_campaign("campaign.csv", "results/", workers=2, group_by=["field"])
    result.exit_code  # 0 all ok, 1 some runs failed

Every finished run is recorded at once: its folder (atomic), a journal line (fsynced) and the
rewritten table. A run is *current*, and skipped, when the journal holds a successful result
for the same input bytes (:func:`effprof.campaign.inputs.fingerprint`), the same parameters
(estimation options, run overrides, figure options) and the same effprof version, and its
folder is complete. Everything else, failed runs included, is (re)processed, so rerunning the
command after an interruption resumes where it stopped.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Generator, Iterator, Mapping, Sequence
from contextlib import closing, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from effprof.campaign import inputs, summary
from effprof.campaign import table as table_mod
from effprof.campaign.executors import connect, run_dask, run_local
from effprof.campaign.manifest import (
    Manifest,
    ManifestError,
    RunSpec,
    is_manifest,
    manifest_from_paths,
    read_manifest,
)
from effprof.campaign.store import CampaignFolder
from effprof.campaign.task import RunJob, RunOutcome

__all__ = ["CampaignResult", "default_workers", "run_campaign"]


def default_workers() -> int:
    """The number of cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


@dataclass
class CampaignResult:
    """What a campaign produced (the files under ``out`` say the same)."""

    out: Path
    columns: list[str]
    rows: list[dict[str, Any]]
    counts: dict[str, int]
    skipped: int
    processed: int
    summary_rows: list[dict[str, Any]] = field(default_factory=list)
    summary_text: str = ""
    figures: list[str] = field(default_factory=list)
    interrupted: bool = False
    elapsed_s: float = 0.0

    @property
    def exit_code(self) -> int:
        """0 when every run is ok, 1 otherwise."""
        return 0 if self.counts.get("ok", 0) == len(self.rows) else 1


def _safe_name(name: str) -> str:
    cleaned = "".join(c if c.isalnum() or c in "-_.+" else "_" for c in name).strip(".")
    return cleaned or "run"


def _unique_names(manifest: Manifest, overrides: Mapping[str, Any]) -> list[str]:
    used: set[str] = set()
    names = []
    for spec in manifest.runs:
        base = _safe_name(inputs.run_name(spec.location, overrides))
        name, k = base, 2
        while name.lower() in used:  # case-insensitive file systems too
            name, k = f"{base}-{k}", k + 1
        used.add(name.lower())
        names.append(name)
    return names


def _keys(manifest: Manifest) -> list[str]:
    seen: Counter[str] = Counter()
    keys = []
    for spec in manifest.runs:
        keys.append(f"{spec.location}#{seen[spec.location]}")
        seen[spec.location] += 1
    return keys


def _parameters_fingerprint(
    config: Mapping[str, Any], overrides: Mapping[str, Any], figures: bool, formats: Sequence[str]
) -> str:
    from effprof import __version__

    text = json.dumps(
        {
            "config": config,
            "overrides": dict(overrides),
            "figures": bool(figures),
            "formats": list(formats) if figures else [],
            "effprof": __version__,
        },
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(text.encode()).hexdigest()


def _as_manifest(runs: Manifest | str | os.PathLike[str] | Sequence[str]) -> Manifest:
    if isinstance(runs, Manifest):
        return runs
    if isinstance(runs, (str, os.PathLike)):
        return read_manifest(runs)
    runs = [os.fspath(r) for r in runs]
    if len(runs) == 1 and is_manifest(runs[0]):
        return read_manifest(runs[0])
    return manifest_from_paths(runs)


def run_campaign(
    runs: Manifest | str | os.PathLike[str] | Sequence[str],
    out: str | os.PathLike[str],
    *,
    config: Any = None,
    overrides: Mapping[str, Any] | None = None,
    workers: int | None = None,
    scheduler: Any = None,
    group_by: Sequence[str] = (),
    figures: bool = True,
    formats: Sequence[str] = ("png", "svg"),
    progress: bool | None = None,
    on_outcome: Callable[[RunOutcome], None] | None = None,
    task: Callable[[RunJob], RunOutcome] | None = None,
) -> CampaignResult:
    """Process a campaign into ``out``; see the module docstring.

    Args:
        runs: a manifest (path, or :class:`Manifest`) or run paths (a single ``.csv`` with a
            ``run`` column is read as a manifest).
        out: the campaign folder (new, empty, or an earlier campaign's: resumed).
        config: estimation parameters for every run: an
            :class:`effprof.pipeline.EstimateConfig` (all fields fixed), or a mapping of the
            fields to fix (the others come from each run description's ``[estimate]`` section,
            else the defaults); None: ``{}``.
        overrides: run-description overrides for every run (see :func:`effprof.io.read_run`).
        workers: local worker processes (None: the number of cores); ignored with ``scheduler``.
        scheduler: a Dask scheduler address (or a ``distributed.Client``): run there instead.
        group_by: metadata columns of the grouped summary (none: one group of all runs).
        figures: per-run figures and the summary figures (needs ``effprof[plot]``).
        formats: figure formats.
        progress: progress bar over runs on stderr (None: only on a terminal).
        on_outcome: called with each finished run's outcome (after it was recorded).
        task: the function a worker runs per job (tests replace it).

    Raises:
        ManifestError, FolderError: the campaign cannot start (nothing was written).
        KeyboardInterrupt: after recording everything finished so far.
    """
    from effprof.pipeline import EstimateConfig

    started = time.perf_counter()
    manifest = _as_manifest(runs)
    group_by = [str(c) for c in group_by]
    unknown = [c for c in group_by if c not in manifest.metadata_columns]
    if unknown:
        raise ManifestError(
            f"--group-by {', '.join(unknown)}: not a metadata column of the manifest (columns: "
            f"{', '.join(manifest.metadata_columns) or 'none'})"
        )
    if isinstance(config, EstimateConfig):
        config = config.to_dict()
    config = dict(config or {})
    EstimateConfig.from_dict(config)  # invalid fields: ValueError before anything starts
    overrides = {k: v for k, v in dict(overrides or {}).items() if v is not None}
    if overrides.get("file") and not inputs.is_url(str(overrides["file"])):
        overrides["file"] = os.path.abspath(os.path.expanduser(str(overrides["file"])))
    formats = tuple(formats)

    plan = _Plan(
        manifest=manifest,
        config=config,
        overrides=overrides,
        figures=figures,
        formats=formats,
        group_by=group_by,
        params=_parameters_fingerprint(config, overrides, figures, formats),
        names=_unique_names(manifest, overrides),
        keys=_keys(manifest),
    )
    # connect first: an unreachable cluster must not leave a half-started campaign folder
    client = connect(scheduler) if isinstance(scheduler, str) else scheduler
    try:
        folder = CampaignFolder.open(out, _local_inputs(manifest, overrides))
        try:
            result = _run(plan, folder, client, workers, progress, on_outcome, task)
        finally:
            folder.close()
    finally:
        if isinstance(scheduler, str):
            client.close()
    result.out = Path(out)
    result.elapsed_s = time.perf_counter() - started
    return result


@dataclass
class _Plan:
    """Everything decided before the first run starts."""

    manifest: Manifest
    config: dict[str, Any]  # the EstimateConfig fields fixed for every run
    overrides: dict[str, Any]
    figures: bool
    formats: tuple[str, ...]
    group_by: list[str]
    params: str  # fingerprint of the parameters
    names: list[str]  # unique run folder names, by manifest row
    keys: list[str]  # journal keys, by manifest row
    fingerprints: list[str] = field(default_factory=list)  # input fingerprints, by row

    def job(self, spec: RunSpec) -> RunJob:
        return RunJob(
            spec.row,
            spec.location,
            self.overrides,
            self.config,
            self.figures,
            self.formats,
        )

    def task_key(self, job: RunJob) -> str:
        """Dask key: the same run with the same inputs and parameters, the same key."""
        return f"effprof-run-{job.row}-{self.fingerprints[job.row][:12]}-{self.params[:8]}"


def _run(
    plan: _Plan,
    folder: CampaignFolder,
    scheduler: Any,
    workers: int | None,
    progress: bool | None,
    on_outcome: Callable[[RunOutcome], None] | None,
    task: Callable[[RunJob], RunOutcome] | None,
) -> CampaignResult:
    manifest = plan.manifest
    journal = folder.journal()
    plan.fingerprints = [inputs.fingerprint(s.location, plan.overrides) for s in manifest.runs]
    results: dict[int, dict[str, Any]] = {}
    jobs = []
    for spec in manifest.runs:
        entry = journal.get(plan.keys[spec.row])
        name = plan.names[spec.row]
        current = (
            entry is not None
            and entry.get("status") == "ok"
            and entry.get("input") == plan.fingerprints[spec.row]
            and entry.get("params") == plan.params
            and entry.get("name") == name
            and folder.has_run(name)
        )
        if current and entry is not None:
            results[spec.row] = entry
        else:
            jobs.append(plan.job(spec))
    skipped = len(results)

    def outcomes() -> Iterator[RunOutcome]:
        if not jobs:
            return iter(())
        extra = {"task": task} if task else {}
        if scheduler is not None:
            return run_dask(jobs, scheduler, keys=plan.task_key, **extra)
        return run_local(jobs, min(workers or default_workers(), len(jobs)), **extra)

    def write_table() -> tuple[list[str], list[dict[str, Any]]]:
        columns, rows = _table(manifest, plan.names, results)
        folder.write_csv("campaign.csv", rows, columns, table_mod.SIGNATURE)
        return columns, rows

    write_table()
    completed = False
    try:
        with closing(_with_progress(outcomes(), len(manifest.runs), skipped, progress)) as done:
            for outcome in done:
                with _interrupt_deferred():  # the journal line and the table agree
                    entry = _record(folder, outcome, plan)
                    journal[entry["key"]] = results[outcome.row] = entry
                write_table()
                if on_outcome is not None:
                    on_outcome(outcome)
        completed = True
    finally:
        columns, rows = write_table()
        folder.compact(journal.values())
        result = CampaignResult(
            out=folder.root,
            columns=columns,
            rows=rows,
            counts=dict(Counter(r["status"] for r in rows)),
            skipped=skipped,
            processed=len(results) - skipped,
            interrupted=not completed,
        )
        _finish(folder, result, plan)
    return result


@contextmanager
def _interrupt_deferred() -> Iterator[None]:
    """Ctrl-C (SIGINT) during the block takes effect when the block ends, so recording a run
    (its folder, its journal line, its row) is never cut half-way. Main thread only: signal
    handlers cannot be set elsewhere, and a KeyboardInterrupt only arrives there."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[tuple[int, Any]] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: received.append((signum, frame)))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.SIG_DFL if previous is None else previous)
        if received:
            if callable(previous):
                previous(*received[0])  # Python's default handler raises KeyboardInterrupt
            elif previous == signal.SIG_DFL:
                raise KeyboardInterrupt


def _record(folder: CampaignFolder, outcome: RunOutcome, plan: _Plan) -> dict[str, Any]:
    """Write a finished run's folder and its journal entry (durable when this returns)."""
    row = outcome.row
    name = plan.names[row]
    if outcome.status == "ok":
        try:
            own = _local_inputs(plan.manifest, plan.overrides, row)
            folder.write_run(name, outcome.files, own)
        except (OSError, ValueError) as exc:
            outcome = RunOutcome(row, "error", f"writing runs/{name}: {exc}")
    entry = {
        "key": plan.keys[row],
        "row": row,
        "run": plan.manifest.runs[row].run,
        "name": name,
        "input": plan.fingerprints[row],
        "params": plan.params,
        "status": outcome.status,
        "error": outcome.error,
        "values": outcome.values,
        "warnings": outcome.warnings,
        "elapsed_s": outcome.elapsed_s,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    folder.record(entry)
    return entry


def _local_inputs(
    manifest: Manifest, overrides: Mapping[str, Any], row: int | None = None
) -> list[str]:
    """The local files the campaign (or one of its runs) reads: never inside an output."""
    found = [] if row is not None or inputs.is_url(manifest.source) else [manifest.source]
    specs = manifest.runs if row is None else [manifest.runs[row]]
    for spec in specs:
        found.append(spec.location)
        try:
            found.append(inputs.data_location(spec.location, overrides) or "")
        except (OSError, ValueError):
            pass
    return [p for p in dict.fromkeys(found) if p and not inputs.is_url(p) and p != "command line"]


def _table(
    manifest: Manifest, names: list[str], results: Mapping[int, dict[str, Any]]
) -> tuple[list[str], list[dict[str, Any]]]:
    rows = []
    for spec, name in zip(manifest.runs, names, strict=True):
        entry = results.get(spec.row)
        row: dict[str, Any] = {"run": spec.run, **spec.metadata}
        if entry is None:
            row.update(status="pending", error="")
        else:
            row.update(status=entry["status"], error=entry.get("error") or "")
            if entry["status"] == "ok":
                row["output"] = f"runs/{name}"
                row.update(entry.get("values") or {})
        rows.append(row)
    return table_mod.columns(manifest.metadata_columns, rows), rows


def _finish(folder: CampaignFolder, result: CampaignResult, plan: _Plan) -> None:
    """campaign.json, the grouped summary and (complete campaigns only) its figures."""
    from effprof import __version__
    from effprof.serialize import dumps

    group_by = plan.group_by
    result.summary_rows = summary.grouped(result.rows, group_by)
    result.summary_text = summary.format_grouped(result.summary_rows, group_by)
    folder.write_csv(
        "campaign-summary.csv", result.summary_rows, summary.columns(group_by), summary.SIGNATURE
    )
    title = summary.title(plan.manifest.source, group_by, result.counts)
    folder.write_text(
        "campaign-summary.txt", f"{title}\n\n{result.summary_text}\n", summary.SIGNATURE_TEXT
    )
    if plan.figures and not result.interrupted:
        result.figures = summary.write_figures(
            folder.root, result.rows, result.summary_rows, group_by, plan.formats
        )
    document = {
        "effprof_campaign": 1,
        "effprof_version": __version__,
        "manifest": plan.manifest.source,
        "group_by": group_by,
        "parameters": plan.config,
        "parameters_note": "EstimateConfig fields fixed for every run; the others come from "
        "each run description's [estimate] section, else the defaults (each run's report.json "
        "has its full parameters)",
        "overrides": dict(plan.overrides),
        "counts": result.counts,
        "complete": not result.interrupted and "pending" not in result.counts,
        "columns": result.columns,
        "runs": result.rows,
        "summary": result.summary_rows,
        "figures": result.figures,
    }
    folder.write_text(
        "campaign.json",
        dumps(document),
        b'"effprof_campaign"',
    )


def _with_progress(
    outcomes: Iterator[RunOutcome], total: int, done: int, progress: bool | None
) -> Generator[RunOutcome, None, None]:
    """``outcomes`` with a progress bar; closing this closes ``outcomes`` (stops the workers)."""
    show = progress if progress is not None else sys.stderr.isatty()
    try:
        if not show:
            yield from outcomes
            return
        from tqdm import tqdm

        with tqdm(total=total, initial=done, desc="runs", unit="run", file=sys.stderr) as bar:
            failed = 0
            for outcome in outcomes:
                failed += outcome.status != "ok"
                if failed:
                    bar.set_postfix_str(f"{failed} failed")
                bar.update()
                yield outcome
    finally:
        close = getattr(outcomes, "close", None)
        if close is not None:
            close()
