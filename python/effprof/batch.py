"""Many runs through the pipeline, and the validation table in the layout of the paper's Table 1.

::

    results = run_batch(["road-2.56.toml", "road-3.58.toml", "road-5.41.toml"])
    rows = table1_rows(results)
    print(format_table1(rows))

Every run goes through :func:`effprof.pipeline.estimate` (and :func:`effprof.pipeline.validate`
when the run has a reference); a run that fails is recorded with its error message and the
others carry on.
"""

from __future__ import annotations

import csv
import math
import os
import sys
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from effprof._atomic import atomic_file, check_output_file
from effprof.io import Run, RunError, read_run
from effprof.tables import format_table

__all__ = [
    "BatchResult",
    "TABLE1_COLUMNS",
    "format_table",
    "format_table1",
    "run_batch",
    "table1_rows",
    "validation_pairs",
    "write_rows_csv",
]

#: keys of a Table-1 row, in display order
TABLE1_COLUMNS = (
    "run",
    "speed_kmh",
    "track",
    "against",
    "rmse_mm",
    "ef_percent",
    "ef_excluded",
    "nrmse",
    "correlation",
    "energy_ratio",
    "lag_m",
)


@dataclass
class BatchResult:
    """Outcome of one run: the estimate and its validation, or the error that stopped it."""

    path: Path
    run: Run | None = None
    estimate: Any = None
    validation: dict[str, Any] | None = None
    error: str | None = None

    @property
    def ok(self) -> bool:
        """True when the estimate (and validation, if asked for) succeeded."""
        return self.error is None

    @property
    def name(self) -> str:
        """Run name, or the file stem when the run could not be read."""
        return self.run.name if self.run is not None else self.path.stem

    @property
    def speed_kmh(self) -> float:
        """Mean speed of the run in km/h (NaN when unknown), as recorded (the estimate's
        report keeps it when the run's arrays were released to the analysis rate)."""
        recorded = ((getattr(self.estimate, "report", None) or {}).get("run") or {}).get("speed")
        if recorded and "mean_kmh" in recorded:
            return float(recorded["mean_kmh"])
        if self.run is None:
            return float("nan")
        return float(np.mean(self.run.speed_mps) * 3.6)


def run_batch(
    paths: Iterable[str | os.PathLike[str]],
    config: Any = None,
    *,
    overrides: Mapping[str, Any] | None = None,
    validate: bool = True,
    require_reference: bool = False,
    progress: bool | None = None,
    on_result: Callable[[BatchResult], None] | None = None,
) -> list[BatchResult]:
    """Estimate (and validate) every run; errors are kept per run, not raised.

    Args:
        paths: run descriptions (TOML) or data files (then ``overrides`` must describe them).
        config: an :class:`effprof.pipeline.EstimateConfig` for every run, or a mapping of
            the fields given explicitly (None: none), which override each run description's
            ``[estimate]`` section (:func:`effprof.pipeline.config_for`).
        overrides: run-description overrides applied to every run (see :func:`effprof.io.read_run`).
        validate: compare with the reference (and truth) when the run has one.
        require_reference: record an error for runs without a reference or truth profile.
        progress: progress bar over the runs on stderr (None: only on a terminal).
        on_result: called with each result as soon as it is ready.

    Returns:
        One :class:`BatchResult` per path, in order.
    """
    from effprof import pipeline

    run_paths = [Path(p) for p in paths]
    overrides = dict(overrides or {})
    results = []
    for path in _progress(run_paths, progress):
        result = BatchResult(path=path)
        try:
            result.run = read_run(path, progress=False, **overrides)
            if require_reference and result.run.reference is None and result.run.truth is None:
                raise RunError(
                    f"{result.run.name}: no reference profiles to validate against; add a "
                    "[reference] section to the run description or give --reference-left and "
                    "--reference-right"
                )
            run_config = (
                config
                if isinstance(config, pipeline.EstimateConfig)
                else pipeline.config_for(result.run, dict(config or {}))
            )
            result.estimate = pipeline.estimate(result.run, run_config)
            if validate and (result.run.reference is not None or result.run.truth is not None):
                existing = getattr(result.estimate, "validation", None)
                result.validation = existing if existing else pipeline.validate(result.estimate)
        except (RunError, ValueError, TypeError) as exc:
            result.error = str(exc)
        results.append(result)
        if on_result is not None:
            on_result(result)
    return results


def _progress(items: Sequence[Path], progress: bool | None) -> Iterable[Path]:
    show = progress if progress is not None else sys.stderr.isatty()
    if not show or len(items) < 2:
        return items
    from tqdm import tqdm

    return cast("Iterable[Path]", tqdm(items, desc="runs", unit="run", file=sys.stderr))


def validation_pairs(
    validation: Mapping[str, Any] | None,
) -> Iterator[tuple[str, str, dict[str, Any]]]:
    """Yield ``(against, track, metrics)`` from a validation dict.

    Accepts the flat layout (``{"left": {...}, "right": {...}, "truth_left": {...}}``) and the
    nested one (``{"reference": {"left": ...}, "truth": {...}}``); ``against`` is
    ``"reference"`` or ``"truth"``.
    """
    if not validation:
        return
    for key, value in validation.items():
        if not isinstance(value, Mapping):
            continue
        if key in ("left", "right"):
            yield "reference", key, dict(value)
        elif key in ("reference", "truth"):
            for track in ("left", "right"):
                if isinstance(value.get(track), Mapping):
                    yield key, track, dict(value[track])
        else:
            for prefix in ("reference", "truth"):
                for track in ("left", "right"):
                    if key == f"{prefix}_{track}":
                        yield prefix, track, dict(value)


def table1_rows(results: Iterable[BatchResult]) -> list[dict[str, Any]]:
    """Rows of the Table-1 layout: one per run, track and comparison (SI -> mm for RMSE)."""
    rows = []
    for result in results:
        if not result.ok or result.validation is None:
            continue
        for against, track, metrics in validation_pairs(result.validation):
            rmse = metrics.get("rmse_m")
            rows.append(
                {
                    "run": result.name,
                    "speed_kmh": result.speed_kmh,
                    "track": track,
                    "against": against,
                    "rmse_mm": _number(rmse) * 1e3 if rmse is not None else float("nan"),
                    "ef_percent": _number(metrics.get("ef_percent")),
                    "ef_excluded": metrics.get("ef_excluded"),
                    "nrmse": _number(metrics.get("nrmse")),
                    "correlation": _number(metrics.get("correlation")),
                    "energy_ratio": _number(metrics.get("energy_ratio")),
                    "lag_m": _number(metrics.get("lag_m")),
                }
            )
    rows.sort(key=lambda r: (r["against"] != "reference", _sort_speed(r), r["run"], r["track"]))
    return rows


def _sort_speed(row: dict[str, Any]) -> float:
    speed = row["speed_kmh"]
    return speed if math.isfinite(speed) else math.inf


def _number(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")


def _fmt(value: Any, digits: int) -> str:
    if value is None:
        return "-"
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return str(value)
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value)
    return f"{number:.{digits}f}" if math.isfinite(number) else "-"


def format_table1(rows: Sequence[dict[str, Any]]) -> str:
    """Table-1 layout: speed, track, RMSE (mm), E_f (%), plus nRMSE, correlation and lag."""
    show_against = len({r["against"] for r in rows}) > 1
    headers = ["run", "speed km/h", "track"] + (["vs"] if show_against else [])
    headers += ["RMSE mm", "E_f %", "E_f excl.", "nRMSE", "corr.", "lag m"]
    body = []
    for r in rows:
        line = [r["run"], _fmt(r["speed_kmh"], 2), r["track"]]
        if show_against:
            line.append(r["against"])
        line += [
            _fmt(r["rmse_mm"], 2),
            _fmt(r["ef_percent"], 1),
            _fmt(r["ef_excluded"], 0),
            _fmt(r["nrmse"], 3),
            _fmt(r["correlation"], 3),
            _fmt(r["lag_m"], 2),
        ]
        body.append(line)
    align = "lrl" + ("l" if show_against else "") + "rrrrrr"
    return format_table(headers, body, align=align)


def write_rows_csv(
    rows: Sequence[dict[str, Any]],
    path: str | os.PathLike[str],
    columns: Sequence[str] | None = None,
    *,
    inputs: Iterable[str | os.PathLike[str]] = (),
    signature: bytes | None = None,
) -> Path:
    """Write rows (dicts) to a CSV file atomically (temporary file, then rename).

    An existing file is replaced only when it carries ``signature`` (default: the same header
    line, i.e. an earlier table of this kind), never when it is one of ``inputs``: otherwise
    :class:`effprof._atomic.OutputRefused` (a ValueError).
    """
    path = Path(path)
    columns = list(columns or (rows[0].keys() if rows else TABLE1_COLUMNS))
    header = signature or (",".join(columns) + "\r\n").encode()
    check_output_file(path, inputs=inputs, signature=header)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path, inputs=inputs, signature=header) as out:
        writer = csv.DictWriter(out, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _csv_value(row.get(k)) for k in columns})
    return path


def _csv_value(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return ""
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return "" if value is None else value
