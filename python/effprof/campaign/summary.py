"""Grouped summaries of a campaign, in the layout of the paper's Table 1, and their figures.

Runs that succeeded are grouped by the metadata columns the user names (``--group-by
field,speed_kmh``; none: one group of all runs). Per group and track the summary gives the
number of runs and the mean (and standard deviation over runs) of the validation errors against
the profiler (RMSE in mm, E_f in %, correlation) and of the effective profile's roughness (RMS
in mm, C in 1e-8 m³, W). Figures (``effprof[plot]``): ``figures/roughness_by_group`` (RMS and
C per group and track) and ``figures/rmse_by_speed`` (each run's RMSE over its speed).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["columns", "format_grouped", "grouped", "title", "write_figures"]

#: what every summary table holds (checked before one is rewritten)
SIGNATURE = b"track,runs,rmse_mm,"
SIGNATURE_TEXT = b"effprof campaign summary"

TRACKS = ("left", "right")
# summary field -> (table column suffix, scale to the display unit)
_MEASURES = {
    "rmse_mm": ("rmse_m", 1e3),
    "ef_percent": ("ef_percent", 1.0),
    "correlation": ("correlation", 1.0),
    "rms_mm": ("rms_m", 1e3),
    "C_1e-8_m3": ("C_m3", 1e8),
    "W": ("W", 1.0),
}


def columns(group_by: Sequence[str]) -> list[str]:
    """Columns of the summary table."""
    out = [*group_by, "track", "runs"]
    for key in _MEASURES:
        out += [key, f"{key}_sd"]
    return out


def title(source: str, group_by: Sequence[str], counts: Mapping[str, int]) -> str:
    """First line of the text summary."""
    grouping = f"grouped by {', '.join(group_by)}" if group_by else "all runs together"
    done = ", ".join(f"{n} {status}" for status, n in sorted(counts.items()))
    return (
        f"{SIGNATURE_TEXT.decode()} of {source} ({done}), {grouping}; mean ± standard "
        "deviation over runs"
    )


def _number(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def _sort_key(values: tuple[str, ...]) -> tuple[Any, ...]:
    """Numbers in numeric order, text after them alphabetically."""
    key = []
    for value in values:
        number = _number(value)
        key.append((0, number, "") if math.isfinite(number) else (1, 0.0, str(value)))
    return tuple(key)


def grouped(rows: Sequence[Mapping[str, Any]], group_by: Sequence[str]) -> list[dict[str, Any]]:
    """One summary row per group and track (successful runs only)."""
    groups: dict[tuple[str, ...], list[Mapping[str, Any]]] = {}
    for row in rows:
        if row.get("status") == "ok":
            groups.setdefault(tuple(str(row.get(c, "")) for c in group_by), []).append(row)
    out = []
    for values in sorted(groups, key=_sort_key):
        members = groups[values]
        for track in TRACKS:
            entry: dict[str, Any] = dict(zip(group_by, values, strict=True))
            entry.update(track=track, runs=len(members))
            for key, (suffix, scale) in _MEASURES.items():
                data = np.array([_number(m.get(f"{track}_{suffix}")) for m in members]) * scale
                data = data[np.isfinite(data)]
                entry[key] = float(np.mean(data)) if data.size else math.nan
                entry[f"{key}_sd"] = float(np.std(data, ddof=1)) if data.size > 1 else math.nan
            out.append(entry)
    return out


def _fmt(value: Any, sd: Any, digits: int) -> str:
    number = _number(value)
    if not math.isfinite(number):
        return "-"
    text = f"{number:.{digits}f}"
    spread = _number(sd)
    return text + (f" ± {spread:.{digits}f}" if math.isfinite(spread) else "")


def format_grouped(summary: Sequence[Mapping[str, Any]], group_by: Sequence[str]) -> str:
    """The summary as a text table (mean ± standard deviation over the runs of a group)."""
    from effprof.tables import format_table

    if not summary:
        return "no successful runs to summarise"
    headers = [*group_by, "track", "runs", "RMSE mm", "E_f %", "corr.", "RMS mm", "C 1e-8 m3", "W"]
    digits = {"rmse_mm": 2, "ef_percent": 1, "correlation": 3, "rms_mm": 2, "C_1e-8_m3": 1, "W": 2}
    body = [
        [str(r.get(c, "")) for c in group_by]
        + [r["track"], str(r["runs"])]
        + [_fmt(r[k], r[f"{k}_sd"], d) for k, d in digits.items()]
        for r in summary
    ]
    align = "l" * (len(group_by) + 1) + "r" * 7
    return format_table(headers, body, align=align)


def _label(row: Mapping[str, Any], group_by: Sequence[str]) -> str:
    return ", ".join(str(row.get(c, "")) for c in group_by) or "all runs"


def write_figures(
    root: Path,
    rows: Sequence[Mapping[str, Any]],
    summary: Sequence[Mapping[str, Any]],
    group_by: Sequence[str],
    formats: Sequence[str],
) -> list[str]:
    """Draw the summary figures into ``root/figures`` (atomically); paths relative to root.

    Without matplotlib nothing is drawn and an empty list is returned.
    """
    from effprof._atomic import atomic_directory

    try:
        from effprof.plots import _figure_class, _save
    except ImportError:
        return []
    try:
        figure = _figure_class()
    except ImportError:
        return []
    if not summary:
        return []
    written: list[Path] = []
    with atomic_directory(root / "figures", kind="figures") as staging:
        written += _save(
            _roughness_figure(figure, summary, group_by),
            staging,
            "roughness_by_group",
            formats,
            150,
        )
        speed_figure = _rmse_figure(figure, rows)
        if speed_figure is not None:
            written += _save(speed_figure, staging, "rmse_by_speed", formats, 150)
    return [f"figures/{p.name}" for p in written]


def _roughness_figure(
    figure: Any, summary: Sequence[Mapping[str, Any]], group_by: Sequence[str]
) -> Any:
    labels = list(dict.fromkeys(_label(r, group_by) for r in summary))
    fig = figure(figsize=(max(6.0, 0.9 * len(labels) + 3), 6.5), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    x = np.arange(len(labels))
    for ax, key, title in (
        (axes[0], "rms_mm", "RMS of the effective profile (mm)"),
        (axes[1], "C_1e-8_m3", "roughness index C (1e-8 m³)"),
    ):
        for offset, track, color in ((-0.2, "left", "#1f5fa8"), (0.2, "right", "#d1495b")):
            values = {_label(r, group_by): r for r in summary if r["track"] == track}
            mean = [_number(values[g][key]) if g in values else math.nan for g in labels]
            sd = [_number(values[g][f"{key}_sd"]) if g in values else math.nan for g in labels]
            sd = [s if math.isfinite(s) else 0.0 for s in sd]
            ax.bar(x + offset, mean, width=0.4, yerr=sd, capsize=3, color=color, label=track)
        ax.set_ylabel(title)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend()
    axes[1].set_xticks(
        x,
        labels,
        rotation=30 if len(labels) > 4 else 0,
        ha="right" if len(labels) > 4 else "center",
    )
    axes[1].set_xlabel(", ".join(group_by) or "campaign")
    fig.suptitle("Roughness by group (mean ± sd over runs)")
    return fig


def _rmse_figure(figure: Any, rows: Sequence[Mapping[str, Any]]) -> Any:
    ok = [r for r in rows if r.get("status") == "ok"]
    speed_key = (
        "speed_kmh"
        if any(math.isfinite(_number(r.get("speed_kmh"))) for r in ok)
        else "mean_speed_kmh"
    )
    points = {
        track: [(_number(r.get(speed_key)), _number(r.get(f"{track}_rmse_m")) * 1e3) for r in ok]
        for track in TRACKS
    }
    points = {t: [p for p in v if all(map(math.isfinite, p))] for t, v in points.items()}
    if not any(points.values()):
        return None
    fig = figure(figsize=(6.5, 4.5), layout="constrained")
    ax = fig.subplots()
    for track, marker, color in (("left", "o", "#1f5fa8"), ("right", "s", "#d1495b")):
        if points[track]:
            xs, ys = zip(*points[track], strict=True)
            ax.scatter(xs, ys, marker=marker, color=color, alpha=0.75, label=track)
    ax.set_xlabel("speed (km/h)" + (" (mean, measured)" if speed_key == "mean_speed_kmh" else ""))
    ax.set_ylabel("RMSE vs profiler (mm)")
    ax.set_title("Validation error by speed (one point per run and track)")
    ax.grid(alpha=0.3)
    ax.legend()
    return fig
