"""Plain-text tables: the one table formatter and the roughness table built on it.

:func:`format_table` lays out any table (header, dashes, aligned columns). The roughness
statistics of an estimate's profiles are :func:`roughness_records` (one record per track and
profile, also what the demo writes to roughness.csv) and :func:`format_roughness` their table,
with a run column for several runs (the demo's summary); :func:`roughness_table` is both for
one estimate (``effprof estimate``/``effprof psd`` and the summaries of :mod:`effprof.report`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = [
    "ROUGHNESS_PROFILES",
    "format_number",
    "format_roughness",
    "format_table",
    "roughness_records",
    "roughness_table",
]

#: the roughness-table rows per track: (key prefix in ``Estimate.roughness``, label)
ROUGHNESS_PROFILES: tuple[tuple[str, str], ...] = (
    ("reference", "measured (original)"),
    ("truth", "true effective"),
    ("", "effective (estimated)"),
)

_ROUGHNESS_HEADERS = (
    "track",
    "profile",
    "RMS mm",
    "C 1e-8 m3",
    "W",
    "R2",
    "Gd(n0) 1e-6 m3",
    "ISO w=2",
    "ISO free W",
)


def format_table(
    headers: Sequence[str], rows: Sequence[Sequence[Any]], *, align: str | None = None
) -> str:
    """A plain-text table; ``align`` has one character per column, ``l`` or ``r``."""
    cells = [[str(h) for h in headers]] + [[str(c) for c in row] for row in rows]
    widths = [max(len(row[j]) for row in cells) for j in range(len(headers))]
    align = align or "l" + "r" * (len(headers) - 1)
    lines = []
    for index, row in enumerate(cells):
        parts = [
            cell.ljust(width) if a == "l" else cell.rjust(width)
            for cell, width, a in zip(row, widths, align, strict=True)
        ]
        lines.append("  ".join(parts).rstrip())
        if index == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def format_number(value: Any, digits: int = 2, scale: float = 1.0) -> str:
    """``value × scale`` with ``digits`` decimals; "-" for missing or non-finite values."""
    try:
        number = float(value) * scale
    except (TypeError, ValueError):
        return "-"
    return f"{number:.{digits}f}" if math.isfinite(number) else "-"


def roughness_records(
    roughness: Mapping[str, Any],
    profiles: Sequence[tuple[str, str]] = ROUGHNESS_PROFILES,
) -> list[dict[str, Any]]:
    """The roughness statistics (``effprof.psd.Roughness`` by key, as in ``Estimate.roughness``)
    as one record per track and profile, in display units: RMS in mm, C in 1e-8 m³, W, R², the
    ISO 8608 class with w = 2, Gd(n0) in 1e-6 m³ and the ISO class with the fitted W.

    ``profiles`` lists the rows of each track as (key prefix, label): the prefix "" is the
    estimate itself (key "left"/"right"), others name keys like "reference_left"; profiles the
    estimate does not have are left out.
    """
    records = []
    for track in ("left", "right"):
        for prefix, label in profiles:
            stats = roughness.get(f"{prefix}_{track}" if prefix else track)
            if stats is None:
                continue
            records.append(
                {
                    "track": track,
                    "profile": label,
                    "rms_mm": stats.rms_m * 1e3,
                    "C_1e-8_m3": stats.C_m3 * 1e8,
                    "W": stats.W,
                    "r2": stats.r2,
                    "iso_class": stats.iso_class,
                    "Gd_n0_1e-6_m3": stats.Gd_n0_m3 * 1e6,
                    "iso_class_free_w": stats.iso_class_free_w,
                }
            )
    return records


def format_roughness(records: Sequence[Mapping[str, Any]]) -> str:
    """:func:`roughness_records` as a text table; records with a "run" key get a run column."""
    fmt = format_number
    by_run = any("run" in r for r in records)
    rows = [
        ([str(r.get("run", ""))] if by_run else [])
        + [
            r["track"],
            r["profile"],
            fmt(r["rms_mm"], 2),
            fmt(r["C_1e-8_m3"], 1),
            fmt(r["W"], 2),
            fmt(r["r2"], 3),
            fmt(r["Gd_n0_1e-6_m3"], 1),
            r["iso_class"],
            r["iso_class_free_w"],
        ]
        for r in records
    ]
    headers = (("run",) if by_run else ()) + _ROUGHNESS_HEADERS
    return format_table(headers, rows, align=("l" if by_run else "") + "llrrrrrll")


def roughness_table(
    roughness: Mapping[str, Any],
    profiles: Sequence[tuple[str, str]] = ROUGHNESS_PROFILES,
) -> str:
    """The roughness statistics of one estimate as a text table (see :func:`roughness_records`)."""
    return format_roughness(roughness_records(roughness, profiles))
