"""The campaign table: one row per manifest row, its columns, and the values of a finished run.

Columns, in order: ``run`` (as the manifest or command line gave it), ``status`` (``ok``,
``error``, or ``pending`` in the table of an interrupted batch), ``error``, the manifest's
metadata columns, ``output`` (the run's folder, ``runs/<name>``), ``mean_speed_kmh`` and
``{left,right}_{rms_m,C_m3,W,iso_class}``; when some run has a profiler reference also
``{left,right}_{rmse_m,ef_percent,correlation}`` (empty for runs without one). SI units.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

__all__ = [
    "FIXED_COLUMNS",
    "RESERVED_COLUMNS",
    "ROUGHNESS_COLUMNS",
    "VALIDATION_COLUMNS",
    "columns",
    "result_values",
]

TRACKS = ("left", "right")
FIXED_COLUMNS = ("run", "status", "error")
ROUGHNESS_COLUMNS = tuple(
    f"{track}_{key}" for track in TRACKS for key in ("rms_m", "C_m3", "W", "iso_class")
)
VALIDATION_COLUMNS = tuple(
    f"{track}_{key}" for track in TRACKS for key in ("rmse_m", "ef_percent", "correlation")
)
RESULT_COLUMNS = ("output", "mean_speed_kmh", *ROUGHNESS_COLUMNS)
#: the start of every campaign table (what effprof checks before it rewrites one)
SIGNATURE = b"run,status,error"
#: names a manifest's metadata columns may not take
RESERVED_COLUMNS = frozenset(FIXED_COLUMNS + RESULT_COLUMNS + VALIDATION_COLUMNS)


def _number(value: Any) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        return math.nan
    return number


def result_values(result: Any) -> dict[str, Any]:
    """Table values of a successful :class:`effprof.batch.BatchResult` (SI units)."""
    estimate = result.estimate
    values: dict[str, Any] = {"mean_speed_kmh": float(result.speed_kmh)}
    for track in TRACKS:
        stats = estimate.roughness[track]
        values[f"{track}_rms_m"] = _number(stats.rms_m)
        values[f"{track}_C_m3"] = _number(stats.C_m3)
        values[f"{track}_W"] = _number(stats.W)
        values[f"{track}_iso_class"] = str(stats.iso_class)
    validation = result.validation or {}
    for track in TRACKS:
        metrics = validation.get(track)
        if isinstance(metrics, Mapping):
            for key in ("rmse_m", "ef_percent", "correlation"):
                values[f"{track}_{key}"] = _number(metrics.get(key))
    return values


def columns(metadata: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> list[str]:
    """The table's columns for these metadata columns and rows."""
    rows = list(rows)
    out = [*FIXED_COLUMNS, *metadata, *RESULT_COLUMNS]
    if any(row.get(VALIDATION_COLUMNS[0]) is not None for row in rows):
        out += VALIDATION_COLUMNS
    return out
