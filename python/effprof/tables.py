"""Plain-text tables: the one table formatter and the roughness table built on it.

:func:`format_table` lays out any table (header, dashes, aligned columns); :func:`roughness_table`
is the roughness statistics of an estimate's profiles in that layout, used by ``effprof
estimate``/``effprof psd`` and the summaries of :mod:`effprof.report`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["ROUGHNESS_PROFILES", "format_number", "format_table", "roughness_table"]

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


def roughness_table(
    roughness: Mapping[str, Any],
    profiles: Sequence[tuple[str, str]] = ROUGHNESS_PROFILES,
) -> str:
    """Roughness statistics (``effprof.psd.Roughness`` by key, as in ``Estimate.roughness``)
    per track and profile: RMS, C, W, R², Gd(n0), ISO 8608 class with w = 2 and with the fitted W.

    ``profiles`` lists the rows of each track as (key prefix, label): the prefix "" is the
    estimate itself (key "left"/"right"), others name keys like "reference_left"; profiles the
    estimate does not have are left out.
    """
    fmt = format_number
    rows = []
    for track in ("left", "right"):
        for prefix, label in profiles:
            key = f"{prefix}_{track}" if prefix else track
            stats = roughness.get(key)
            if stats is None:
                continue
            rows.append(
                [
                    track,
                    label,
                    fmt(stats.rms_m, 2, 1e3),
                    fmt(stats.C_m3, 1, 1e8),
                    fmt(stats.W, 2),
                    fmt(stats.r2, 3),
                    fmt(stats.Gd_n0_m3, 1, 1e6),
                    stats.iso_class,
                    stats.iso_class_free_w,
                ]
            )
    return format_table(_ROUGHNESS_HEADERS, rows, align="llrrrrrll")
