"""Short text and HTML summaries of runs, estimates and roughness results.

What ``repr()``, ``summary()`` and a notebook's rich display show: a few lines with what people
look at first (record length, speed range, method, RMS, C, W, ISO class, errors), never the
arrays. Every value is also in the object's attributes and in ``report.json``.
"""

from __future__ import annotations

import html
import math
from typing import Any

import numpy as np

from effprof.tables import format_number as _fixed

__all__ = [
    "estimate_html",
    "estimate_repr",
    "estimate_summary",
    "roughness_html",
    "roughness_repr",
    "roughness_summary",
    "run_html",
    "run_repr",
    "run_summary",
]


def _num(value: Any, digits: int = 3, scale: float = 1.0) -> str:
    try:
        number = float(value) * scale
    except (TypeError, ValueError):
        return "-"
    if not math.isfinite(number):
        return "-"
    return f"{number:.{digits}g}" if abs(number) >= 1e-3 or number == 0 else f"{number:.2e}"


def _table_html(title: str, headers: list[str], rows: list[list[str]], notes: list[str]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in rows
    )
    extra = "".join(f"<div>{html.escape(n)}</div>" for n in notes)
    return (
        f"<div><strong>{html.escape(title)}</strong>"
        f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>{extra}</div>"
    )


# ------------------------------------------------------------------------------------ runs


def _speed_text(speed_mps: np.ndarray) -> str:
    kmh = np.asarray(speed_mps, dtype=float) * 3.6
    if kmh.size == 0:
        return "-"
    if np.ptp(kmh) < 1e-9:
        return f"{kmh[0]:.2f} km/h"
    return f"{kmh.mean():.2f} km/h mean ({kmh.min():.2f}-{kmh.max():.2f})"


def run_repr(run: Any) -> str:
    return (
        f"<Run {run.name!r}: {run.n_samples} samples at {run.fs_hz:g} Hz, "
        f"{run.duration_s:.1f} s, {_speed_text(run.speed_mps)}, {run.distance_m:.1f} m, "
        f"channels {', '.join(run.accel)}>"
    )


def _run_rows(run: Any) -> list[tuple[str, str]]:
    meta = getattr(run, "meta", {}) or {}
    channels = meta.get("channels") or {role: role for role in run.accel}
    units = meta.get("units") or {}
    rows = [
        ("record", f"{run.n_samples} samples at {run.fs_hz:g} Hz, {run.duration_s:.1f} s"),
        ("speed", _speed_text(run.speed_mps)),
        ("distance", f"{run.distance_m:.1f} m"),
        (
            "channels",
            ", ".join(
                f"{role}={column}" + (f" [{units[role]}]" if role in units else "")
                for role, column in channels.items()
            ),
        ),
    ]
    if run.reference:
        rows.append(("reference", ", ".join(run.reference)))
    if run.truth:
        rows.append(("truth", ", ".join(run.truth)))
    if meta.get("file"):
        rows.append(("file", str(meta["file"])))
    warnings = list(meta.get("warnings") or [])
    if warnings:
        rows.append(("warnings", f"{len(warnings)}: " + "; ".join(warnings[:3])))
    return rows


def run_summary(run: Any) -> str:
    rows = _run_rows(run)
    width = max(len(k) for k, _ in rows)
    return "\n".join([f"run {run.name}"] + [f"  {k:<{width}}  {v}" for k, v in rows])


def run_html(run: Any) -> str:
    return _table_html(f"run {run.name}", ["", ""], [list(r) for r in _run_rows(run)], [])


# ------------------------------------------------------------------------------- roughness

_ROUGHNESS_HEADERS = ["profile", "RMS mm", "C 1e-8 m3", "W", "R2", "Gd(n0) 1e-6 m3", "ISO"]


def _roughness_row(name: str, r: Any) -> list[str]:
    return [
        name,
        _fixed(r.rms_m, 2, 1e3),
        _fixed(r.C_m3, 1, 1e8),
        _fixed(r.W, 2),
        _fixed(r.r2, 3),
        _fixed(r.Gd_n0_m3, 1, 1e6),
        str(r.iso_class),
    ]


def roughness_repr(r: Any) -> str:
    return (
        f"<Roughness RMS {_fixed(r.rms_m, 2, 1e3)} mm, C {_num(r.C_m3)} m3, W "
        f"{_fixed(r.W, 2)}, R2 {_fixed(r.r2, 3)}, ISO 8608 class {r.iso_class} "
        f"(fit {r.band_cpm[0]:g}-{r.band_cpm[1]:g} cycles/m)>"
    )


def roughness_summary(r: Any) -> str:
    return "\n".join(
        [
            f"RMS {_fixed(r.rms_m, 2, 1e3)} mm in {r.rms_band_cpm[0]:g}-"
            f"{r.rms_band_cpm[1]:g} cycles/m",
            f"fit G(n) = C n^-W over {r.band_cpm[0]:g}-{r.band_cpm[1]:g} cycles/m: C = "
            f"{_num(r.C_m3)} m3, W = {_fixed(r.W, 2)}, R2 = {_fixed(r.r2, 3)}",
            f"ISO 8608 (w = 2): Gd(n0 = {r.n0_cpm:g}) = {_num(r.Gd_n0_m3)} m3, class "
            f"{r.iso_class} (with the fitted W: class {r.iso_class_free_w})",
        ]
        + [f"warning: {w}" for w in r.warnings]
    )


def roughness_html(r: Any) -> str:
    notes = [f"fit band {r.band_cpm[0]:g}-{r.band_cpm[1]:g} cycles/m"]
    notes += [f"warning: {w}" for w in r.warnings]
    return _table_html("roughness", _ROUGHNESS_HEADERS, [_roughness_row("", r)], notes)


# ------------------------------------------------------------------------------- estimates


def estimate_repr(est: Any) -> str:
    parts = [
        f"<Estimate {est.run_name!r}: method {est.method}, {np.asarray(est.distance_m).size} "
        f"points over {float(est.distance_m[-1]):.1f} m (dx {est.config.dx_m:g} m)"
    ]
    for track in ("left", "right"):
        r = est.roughness.get(track)
        if r is not None:
            parts.append(f"{track} RMS {_fixed(r.rms_m, 2, 1e3)} mm ISO {r.iso_class}")
    for track in ("left", "right"):
        v = (est.validation or {}).get(track)
        if v:
            parts.append(f"{track} RMSE {_fixed(v.get('rmse_m'), 2, 1e3)} mm")
    return ", ".join(parts) + ">"


def _validation_rows(est: Any) -> list[list[str]]:
    val = est.validation or {}
    rows = [(k, v) for k, v in val.items() if k in ("left", "right")]
    rows += [(f"truth {k}", v) for k, v in (val.get("truth") or {}).items()]
    return [
        [
            name,
            _fixed(v.get("rmse_m"), 2, 1e3),
            _fixed(v.get("ef_percent"), 1),
            _fixed(v.get("correlation"), 3),
            _fixed(v.get("lag_m"), 2),
        ]
        for name, v in rows
    ]


_VALIDATION_HEADERS = ["vs", "RMSE mm", "E_f %", "r", "lag m"]


def _estimate_notes(est: Any) -> list[str]:
    band = est.config.band_cpm
    run = est.report.get("run") or {}
    speed = run.get("speed") or {}
    notes = [
        f"method {est.method}; band {band[0]:g}-{band[1]:g} cycles/m; grid {est.config.dx_m:g} m, "
        f"{np.asarray(est.distance_m).size} points, {float(est.distance_m[-1]):.1f} m",
    ]
    if run.get("duration_s") is not None and speed:
        notes.append(
            f"record {float(run['duration_s']):.1f} s at {float(run['fs_hz']):g} Hz; speed "
            f"{float(speed['min_mps']) * 3.6:.2f}-{float(speed['max_mps']) * 3.6:.2f} km/h"
        )
    warnings = list(est.report.get("warnings") or [])
    if warnings:
        notes.append(f"{len(warnings)} warning(s), first: {warnings[0]}")
    return notes


def estimate_summary(est: Any) -> str:
    from effprof.tables import format_table

    lines = [f"estimate {est.run_name}"] + [f"  {n}" for n in _estimate_notes(est)]
    rows = [_roughness_row(k, r) for k, r in est.roughness.items()]
    lines.append(format_table(_ROUGHNESS_HEADERS, rows, align="lrrrrrl"))
    validation = _validation_rows(est)
    if validation:
        lines.append(format_table(_VALIDATION_HEADERS, validation, align="lrrrr"))
    return "\n".join(lines)


def estimate_html(est: Any) -> str:
    parts = [
        _table_html(
            f"estimate {est.run_name}",
            _ROUGHNESS_HEADERS,
            [_roughness_row(k, r) for k, r in est.roughness.items()],
            _estimate_notes(est),
        )
    ]
    validation = _validation_rows(est)
    if validation:
        parts.append(_table_html("validation", _VALIDATION_HEADERS, validation, []))
    return "".join(parts)
