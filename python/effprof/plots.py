"""Figures of an estimate (optional extra ``effprof[plot]``: matplotlib).

:func:`write_figures` draws, for one :class:`effprof.pipeline.Estimate`:

* ``profiles``: left and right effective profiles over distance in mm, with the profiler
  measurement (and the simulator's truth) overlaid (paper Figs 7-9, 13);
* ``psd``: log-log displacement PSD of the estimate and the reference with the fitted
  ``C n^-W`` lines, the fit band shaded and the ISO 8608 class limits (Figs 10-12, 14);
* ``density``: probability densities of each profile with a Gaussian of equal mean and
  variance (Figs 5-6);
* ``checks``: the assumption checks: correlation matrix and normalised kurtosis (Figs 3-4).

Matplotlib is imported only when a figure is drawn, through ``matplotlib.figure.Figure`` (no
pyplot, so no global backend is changed; files are rendered by Agg). Without matplotlib,
:class:`PlotsUnavailable` is raised and everything else in effprof keeps working.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "FORMATS",
    "PlotsUnavailable",
    "plot_density",
    "plot_profile",
    "plot_psd",
    "validation_figure",
    "write_figures",
]

#: file formats write_figures accepts
FORMATS = ("png", "svg", "pdf")

# ISO 8608: class geometric means of Gd(n0) in m³ at n0 = 0.1 cycles/m (limits at x0.5 and x2)
_ISO_N0_CPM = 0.1
_ISO_MEANS_M3 = {c: 16e-6 * 4**i for i, c in enumerate("ABCDEFGH")}

_TRACKS = ("left", "right")
_COLORS = {"estimate": "#1f5fa8", "reference": "#d1495b", "truth": "#2a9d55", "fit": "#222222"}


def _label_color(label: str) -> str:
    """Bar colour of a kurtosis label ("sub-Gaussian", "super-Gaussian", "Gaussian", ...)."""
    text = str(label).lower()
    if text.startswith("sub"):
        return "#1f5fa8"
    if text.startswith("super"):
        return "#d1495b"
    return "#888888"


class PlotsUnavailable(ImportError):
    """matplotlib is not installed: ``pip install 'effprof[plot]'``."""


def _figure_class() -> Any:
    try:
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise PlotsUnavailable(
            "figures need matplotlib, which is not installed: pip install 'effprof[plot]'"
        ) from exc
    return Figure


def _check_formats(formats: Iterable[str]) -> tuple[str, ...]:
    if isinstance(formats, str):
        formats = (formats,)
    out = tuple(str(f).lower().lstrip(".") for f in formats)
    if not out:
        raise ValueError("formats is empty; give at least one of " + ", ".join(FORMATS))
    unknown = [f for f in out if f not in FORMATS]
    if unknown:
        raise ValueError(
            f"unknown figure format(s) {', '.join(map(repr, unknown))}; use {', '.join(FORMATS)}"
        )
    return out


#: found in every figure file effprof writes (its metadata): marks files effprof may replace
FIGURE_SIGNATURE = b"effprof"


def _save(
    fig: Any, fig_dir: Path, stem: str, formats: Sequence[str], dpi: int, inputs: Any = ()
) -> list[Path]:
    from effprof._atomic import atomic_file, check_output_file

    paths = [fig_dir / f"{stem}.{fmt}" for fmt in formats]
    for path in paths:  # all refused before any is written
        check_output_file(path, inputs=inputs, signature=FIGURE_SIGNATURE)
    for fmt, path in zip(formats, paths, strict=True):
        with atomic_file(path, binary=True, inputs=inputs, signature=FIGURE_SIGNATURE) as fh:
            fig.savefig(fh, format=fmt, dpi=dpi, metadata=_metadata(fmt))
    return paths


def _metadata(fmt: str) -> dict[str, Any]:
    # reproducible files: no creation date in SVG/PDF; the creator names effprof
    from effprof import __version__

    creator = f"effprof {__version__} (matplotlib)"
    if fmt == "svg":
        return {"Date": None, "Creator": creator}
    if fmt == "pdf":
        return {"CreationDate": None, "Creator": creator}
    return {"Software": creator}


def write_figures(
    estimate: Any,
    fig_dir: str | os.PathLike[str],
    formats: Iterable[str] = ("png", "svg"),
    *,
    dpi: int = 150,
) -> list[Path]:
    """Draw the figures of ``estimate`` into ``fig_dir`` (created if needed).

    Args:
        estimate: an :class:`effprof.pipeline.Estimate`.
        fig_dir: output directory.
        formats: any of ``"png"``, ``"svg"``, ``"pdf"``.
        dpi: resolution of raster formats.

    Returns:
        The paths written, figure by figure and format by format.

    Raises:
        PlotsUnavailable: matplotlib is not installed.
        ValueError: unknown format.
    """
    formats = _check_formats(formats)
    Figure = _figure_class()
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    for stem, draw in (
        ("profiles", _draw_profiles),
        ("psd", _draw_psd),
        ("density", _draw_density),
        ("checks", _draw_checks),
        ("roughness_segments", _draw_segments),
        ("effective_vs_original", _draw_effective_vs_original),
    ):
        fig = draw(Figure, estimate)
        if fig is not None:
            paths += _save(fig, fig_dir, stem, formats, dpi)
    return paths


# ------------------------------------------------------------------------------------ helpers


def _title(estimate: Any, what: str) -> str:
    name = getattr(estimate, "run_name", "") or "run"
    method = getattr(estimate, "method", None)
    return f"{name}: {what}" + (f" (method: {method})" if method else "")


def _band(estimate: Any) -> tuple[float, float] | None:
    config = getattr(estimate, "config", None)
    band = getattr(config, "band_cpm", None)
    if band is None:
        return None
    return float(band[0]), float(band[1])


def _others(estimate: Any, track: str) -> list[tuple[str, str, np.ndarray]]:
    """(kind, legend label, profile) of the comparison profiles present for ``track``."""
    out = []
    reference = getattr(estimate, "reference", None)
    if reference and track in reference:
        out.append(("reference", "measured (profiler)", np.asarray(reference[track])))
    truth = getattr(estimate, "truth", None)
    if truth and track in truth:
        out.append(("truth", "true effective (simulation)", np.asarray(truth[track])))
    return out


def _excess_kurtosis(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    x = x - x.mean()
    m2 = float(np.mean(x**2))
    return float(np.mean(x**4) / m2**2 - 3.0) if m2 > 0 else float("nan")


# ------------------------------------------------------------------------------------ figures


def _new_axes(ax: Any, figsize: tuple[float, float]) -> Any:
    """``ax`` itself, or the axes of a new Figure (no pyplot: nothing global changes)."""
    if ax is not None:
        return ax
    return _figure_class()(figsize=figsize, layout="constrained").subplots()


def _check_track(track: str) -> str:
    if track not in _TRACKS:
        raise ValueError(f"track must be 'left' or 'right', got {track!r}")
    return track


def plot_profile(
    estimate: Any, track: str = "left", *, ax: Any = None, residual_ax: Any = None
) -> Any:
    """Effective profile of one track over distance in mm, with the measured (profiler) and
    true profiles when the run has them; returns ``ax``.

    Args:
        estimate: an :class:`effprof.pipeline.Estimate`.
        track: ``"left"`` or ``"right"``.
        ax: matplotlib Axes to draw on (default: a new Figure's).
        residual_ax: optional second Axes for the residual, estimate minus the measured profile
            (minus the true one when there is no measurement): at a 200 m scale the curves
            hide the error, the residual shows it.
    """
    track = _check_track(track)
    ax = _new_axes(ax, (10, 3.2))
    distance = np.asarray(estimate.distance_m)
    profile = np.asarray(getattr(estimate, f"{track}_m"))
    others = _others(estimate, track)
    for kind, label, other in others:
        style = "--" if kind == "truth" else "-"
        ax.plot(
            distance, other[: distance.size] * 1e3, style, color=_COLORS[kind], lw=1.0, label=label
        )
    ax.plot(
        distance, profile * 1e3, color=_COLORS["estimate"], lw=1.2, label="effective (estimated)"
    )
    ax.set_ylabel(f"{track} height [mm]")
    ax.set_xlim(distance[0], distance[-1])
    ax.grid(True, alpha=0.3)
    metrics = (getattr(estimate, "validation", None) or {}).get(track)
    title = f"{track} wheel track"
    if metrics and _metrics_text(metrics):
        title += f": {_metrics_text(metrics)}"
    ax.set_title(title, fontsize=10, loc="left")
    if residual_ax is not None and others:
        kind, label, other = others[0]
        residual = (profile - other[: distance.size]) * 1e3
        residual_ax.plot(distance, residual, color="#555555", lw=0.8)
        residual_ax.axhline(0.0, color="black", lw=0.6)
        rms = float(np.sqrt(np.mean(residual**2)))
        residual_ax.set_ylabel("residual [mm]")
        residual_ax.set_title(
            f"estimated − {label.split(' (')[0]}: RMS {rms:.2f} mm", fontsize=9, loc="left"
        )
        residual_ax.grid(True, alpha=0.3)
        residual_ax.set_xlim(distance[0], distance[-1])
    return ax


def _draw_profiles(Figure: Any, estimate: Any) -> Any:
    has_other = any(_others(estimate, track) for track in _TRACKS)
    fig = Figure(figsize=(10, 8.0 if has_other else 6.2), layout="constrained")
    if has_other:
        axes = fig.subplots(4, 1, sharex=True, height_ratios=[3, 1.2, 3, 1.2])
        pairs = [(axes[0], axes[1]), (axes[2], axes[3])]
    else:
        axes = fig.subplots(2, 1, sharex=True)
        pairs = [(axes[0], None), (axes[1], None)]
    for (ax, residual_ax), track in zip(pairs, _TRACKS, strict=True):
        plot_profile(estimate, track, ax=ax, residual_ax=residual_ax)
    axes[-1].set_xlabel("distance [m]")
    handles, labels = pairs[0][0].get_legend_handles_labels()
    # one legend for the figure, below the plots: never on the data
    fig.legend(
        handles, labels, loc="outside lower center", ncols=len(labels), fontsize=9, frameon=False
    )
    band = _band(estimate)
    band_text = f", band {band[0]:g}–{band[1]:g} cycles/m" if band else ""
    fig.suptitle(_title(estimate, f"effective profiles{band_text}"), fontsize=11)
    return fig


def _metrics_text(metrics: dict[str, Any]) -> str:
    parts = []
    if _finite(metrics.get("rmse_m")):
        parts.append(f"RMSE {metrics['rmse_m'] * 1e3:.2f} mm")
    if _finite(metrics.get("ef_percent")):
        parts.append(f"E_f {metrics['ef_percent']:+.1f} %")
    if _finite(metrics.get("correlation")):
        parts.append(f"r = {metrics['correlation']:.3f}")
    if _finite(metrics.get("lag_m")):
        parts.append(f"lag {metrics['lag_m']:.2f} m")
    return ", ".join(parts)


def _finite(value: Any) -> bool:
    try:
        return value is not None and math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def _plain_log_ticks(axis: Any, lo: float, hi: float) -> None:
    """Ticks 0.05, 0.1, 0.2, 0.5, 1, 2 ... written as plain numbers on a log axis."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter, NullLocator

    ticks = [m * 10.0**e for e in range(-4, 4) for m in (1, 2, 5)]
    ticks = [t for t in ticks if lo * 0.999 <= t <= hi * 1.001]
    axis.set_major_locator(FixedLocator(ticks))
    axis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    axis.set_minor_locator(NullLocator())
    axis.set_minor_formatter(NullFormatter())


def plot_psd(estimate: Any, track: str = "left", *, ax: Any = None) -> Any:
    """Log-log displacement PSD of one track: the estimate (and the measured/true profiles),
    each with its power-law fit, the ISO 8608 class limits, and the ISO value Gd(n0) marked at
    n0 = 0.1 cycles/m; the x-axis is the estimate's band. Returns ``ax``."""
    track = _check_track(track)
    ax = _new_axes(ax, (6, 5))
    roughness = getattr(estimate, "roughness", None) or {}
    candidates = [
        ("estimate", "effective (estimated)", roughness.get(track)),
        ("reference", "measured (profiler)", roughness.get(f"reference_{track}")),
        ("truth", "true effective", roughness.get(f"truth_{track}")),
    ]
    curves = [(key, label, stats) for key, label, stats in candidates if stats is not None]
    if not curves:
        raise ValueError(f"the estimate has no roughness statistics for the {track} track")
    bands = [tuple(stats.band_cpm) for _, _, stats in curves]
    analysis = _band(estimate) or bands[0]
    x_lo = min([analysis[0]] + [b[0] for b in bands])
    x_hi = max([analysis[1]] + [b[1] for b in bands])
    lows, highs = [], []
    for kind, label, stats in curves:
        n = np.asarray(stats.n_cpm)
        g = np.asarray(stats.psd_m3)
        keep = (n >= x_lo) & (n <= x_hi) & (g > 0)
        if not keep.any():
            continue
        ax.loglog(n[keep], g[keep], color=_COLORS[kind], lw=0.9, alpha=0.75, label=label)
        lows.append(g[keep].min())
        highs.append(g[keep].max())
        band = tuple(stats.band_cpm)
        fit_n = np.geomspace(band[0], band[1], 50)
        ax.loglog(
            fit_n,
            stats.C_m3 * fit_n ** (-stats.W),
            "--",
            color=_COLORS[kind],
            lw=1.8,
            label=f"  fit: C = {stats.C_m3 * 1e8:.3g}×10⁻⁸ m³, W = {stats.W:.2f}, "
            f"R² = {stats.r2:.2f}",
        )
        n0 = float(getattr(stats, "n0_cpm", _ISO_N0_CPM))
        ax.plot(
            [n0],
            [stats.Gd_n0_m3],
            "o",
            color=_COLORS[kind],
            mec="black",
            mew=0.6,
            ms=6,
            label=f"  ISO 8608 class {stats.iso_class}: Gd(n0) = "
            f"{stats.Gd_n0_m3 * 1e6:.3g}×10⁻⁶ m³ (w = 2)",
        )
    if not lows:
        return ax
    y_lo, y_hi = min(lows) / 5, max(highs) * 5
    ax.set_xlim(x_lo, x_hi)
    ax.set_ylim(y_lo, y_hi)
    ax.axvline(_ISO_N0_CPM, color="#444444", lw=0.8, ls="-.")
    ax.text(_ISO_N0_CPM * 1.04, y_lo * 1.6, "n0 = 0.1", fontsize=8, color="#444444")
    _draw_iso_lines(ax, x_lo, x_hi, y_lo, y_hi)
    _plain_log_ticks(ax.xaxis, x_lo, x_hi)
    ax.set_xlabel("spatial frequency n [cycles/m]")
    ax.set_ylabel("displacement PSD G(n) [m³]")
    fit_band = bands[0]
    ax.set_title(
        f"{track} wheel track (fit {fit_band[0]:g}–{fit_band[1]:g} cycles/m)",
        fontsize=10,
        loc="left",
    )
    ax.grid(True, which="major", alpha=0.3)
    return ax


def _draw_psd(Figure: Any, estimate: Any) -> Any:
    roughness = getattr(estimate, "roughness", None) or {}
    if not any(track in roughness for track in _TRACKS):
        return None
    fig = Figure(figsize=(11, 6.6), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, track in zip(axes, _TRACKS, strict=True):
        if track in roughness:
            plot_psd(estimate, track, ax=ax)
            # below the plot, not on the spectra
            ax.legend(
                loc="upper center",
                bbox_to_anchor=(0.5, -0.13),
                fontsize=7.5,
                frameon=False,
                ncols=1,
            )
    fig.suptitle(
        _title(estimate, "PSD, power-law fit, ISO 8608 classes (dotted: class limits, w = 2)"),
        fontsize=11,
    )
    return fig


def _draw_iso_lines(ax: Any, x_lo: float, x_hi: float, y_lo: float, y_hi: float) -> None:
    """ISO 8608 class limits Gd(n) = limit (n/n0)^-2 and class letters between them."""
    n = np.geomspace(x_lo, x_hi, 20)
    letters = list(_ISO_MEANS_M3)
    for letter in letters[:-1]:
        limit = 2.0 * _ISO_MEANS_M3[letter]  # upper limit of this class = lower of the next
        ax.loglog(n, limit * (n / _ISO_N0_CPM) ** -2.0, color="#777777", lw=0.6, ls=":")
    # letters on the class means at n0, where ISO 8608 defines the classes: the Gd(n0)
    # markers then sit in the band of the class the legend names
    for letter in letters:
        mean = _ISO_MEANS_M3[letter]
        if y_lo * 1.3 < mean < y_hi / 1.3 and x_lo < _ISO_N0_CPM < x_hi:
            ax.text(
                _ISO_N0_CPM * 0.9,
                mean,
                letter,
                color="#555555",
                fontsize=8.5,
                ha="right",
                va="center",
                bbox={"boxstyle": "circle,pad=0.15", "fc": "white", "ec": "#999999", "lw": 0.5},
            )


def _draw_segments(Figure: Any, estimate: Any) -> Any:
    """Gd(n0) and W per stretch along the track (report's roughness_segments), with intervals."""
    seg = (getattr(estimate, "report", None) or {}).get("roughness_segments")
    if not seg or not any(r for t in _TRACKS for r in seg.get(t, []) if "error" not in r):
        return None
    fig = Figure(figsize=(9.0, 5.6), layout="constrained")
    ax_gd, ax_w = fig.subplots(2, 1, sharex=True)
    offsets = {"left": -0.12, "right": 0.12}
    colors = {"left": _COLORS["estimate"], "right": "#e07b00"}
    gd_all = []
    for track in _TRACKS:
        rows = [r for r in seg.get(track, []) if "error" not in r]
        if not rows:
            continue
        mid = np.array([0.5 * (r["start_m"] + r["end_m"]) for r in rows])
        width = float(seg["segment_m"])
        x = mid + offsets[track] * width
        gd = np.array([r["Gd_n0_m3"] for r in rows])
        gd_ci = np.array([r["Gd_n0_m3_ci"] for r in rows])
        gd_all += list(gd_ci.ravel())
        ax_gd.errorbar(
            x,
            gd,
            yerr=[gd - gd_ci[:, 0], gd_ci[:, 1] - gd],
            fmt="o",
            color=colors[track],
            capsize=3,
            label=track,
        )
        w = np.array([r["W"] for r in rows])
        w_ci = np.array([r["W_ci"] for r in rows])
        ax_w.errorbar(
            x,
            w,
            yerr=[w - w_ci[:, 0], w_ci[:, 1] - w],
            fmt="s",
            color=colors[track],
            capsize=3,
            label=track,
        )
    ax_gd.set_yscale("log")
    finite = [g for g in gd_all if _finite(g) and g > 0]
    if finite:
        lo, hi = min(finite) / 2, max(finite) * 2
        ax_gd.set_ylim(lo, hi)
        for letter, mean in _ISO_MEANS_M3.items():
            if lo < 2 * mean < hi:
                ax_gd.axhline(2 * mean, color="#999999", lw=0.6, ls=":")
            if lo < mean < hi:
                ax_gd.text(
                    1.005,
                    mean,
                    letter,
                    transform=ax_gd.get_yaxis_transform(),
                    va="center",
                    fontsize=9,
                    color="#555555",
                )
    ax_gd.set_ylabel("Gd(n0 = 0.1 c/m)  [m³]\n(ISO 8608 class limits dotted)")
    ax_gd.legend(loc="upper left", fontsize=8)
    ax_w.set_ylabel("waviness W")
    ax_w.set_xlabel("distance [m]")
    ax_gd.set_title(
        _title(estimate, f"roughness per {seg['segment_m']:g} m (90 % intervals)"), fontsize=11
    )
    return fig


def _draw_effective_vs_original(Figure: Any, estimate: Any) -> Any:
    """Spectra of the effective (estimated) and original (profiler) profiles and their ratio."""
    evo: dict[str, Any] = (getattr(estimate, "report", None) or {}).get(
        "effective_vs_original"
    ) or {}
    tracks = [t for t in _TRACKS if evo and "spectra" in evo.get(t, {})]
    if not tracks:
        return None
    fig = Figure(figsize=(9.0, 4.2), layout="constrained")
    axes = fig.subplots(1, len(tracks), squeeze=False)[0]
    for ax, track in zip(axes, tracks, strict=True):
        e = evo[track]
        sp = e["spectra"]
        n = np.asarray(sp["n_cpm"])
        ax.loglog(
            n,
            sp["original_psd_m3"],
            "o-",
            color=_COLORS["reference"],
            ms=3,
            label=f"original (profiler): C {e['original']['C_m3'] * 1e8:.0f}e-8, "
            f"W {e['original']['W']:.2f}",
        )
        ax.loglog(
            n,
            sp["effective_psd_m3"],
            "s-",
            color=_COLORS["estimate"],
            ms=3,
            label=f"effective (estimate): C {e['effective']['C_m3'] * 1e8:.0f}e-8, "
            f"W {e['effective']['W']:.2f}",
        )
        ax.set_xlabel("spatial frequency n [cycles/m]")
        ax.set_ylabel("G(n) [m³]")
        ax.legend(fontsize=7, loc="lower left")
        twin = ax.twinx()
        twin.semilogx(n, sp["transfer"], "--", color="#444444", lw=1)
        twin.set_ylim(0, 1.5)
        twin.set_ylabel("transfer |H| = sqrt(G_eff / G_orig)", fontsize=8)
        ax.set_title(f"{track}: RMS ratio {e['change']['rms_ratio']:.2f}", fontsize=10)
    fig.suptitle(_title(estimate, "effective vs original profile"), fontsize=11)
    return fig


def plot_density(estimate: Any, track: str = "left", *, ax: Any = None) -> Any:
    """Probability density of the profile heights of one track (and of the measured/true
    profiles), each with a dashed Gaussian of equal mean and variance; returns ``ax``."""
    track = _check_track(track)
    ax = _new_axes(ax, (6, 4.6))
    series = [("estimate", "effective (estimated)", np.asarray(getattr(estimate, f"{track}_m")))]
    series += _others(estimate, track)
    for index, (kind, label, profile) in enumerate(series):
        mm = profile[np.isfinite(profile)] * 1e3
        if mm.size < 2 or np.std(mm) == 0:
            continue
        mu, sigma = float(np.mean(mm)), float(np.std(mm))
        kurt = _excess_kurtosis(mm)
        bins = int(np.clip(np.sqrt(mm.size), 20, 80))
        ax.hist(
            mm,
            bins=bins,
            density=True,
            histtype="stepfilled" if index == 0 else "step",
            alpha=0.35 if index == 0 else 1.0,
            color=_COLORS[kind],
            lw=1.2,
            label=f"{label}: σ = {sigma:.2f} mm, excess kurtosis {kurt:+.2f}",
        )
        x = np.linspace(mu - 4 * sigma, mu + 4 * sigma, 300)
        gauss = np.exp(-0.5 * ((x - mu) / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi))
        ax.plot(
            x,
            gauss,
            "--",
            color=_COLORS[kind],
            lw=1.3,
            label="dashed: Gaussian of equal mean and variance" if index == 0 else None,
        )
    ax.set_xlabel(f"{track} track height [mm]")
    ax.set_ylabel("probability density [1/mm]")
    ax.set_title(f"{track} wheel track", fontsize=10, loc="left")
    ax.grid(True, alpha=0.3)
    return ax


def _draw_density(Figure: Any, estimate: Any) -> Any:
    fig = Figure(figsize=(11, 5.4), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, track in zip(axes, _TRACKS, strict=True):
        plot_density(estimate, track, ax=ax)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), fontsize=7.5, frameon=False)
    fig.suptitle(_title(estimate, "probability densities of the profiles"), fontsize=11)
    return fig


def _draw_checks(Figure: Any, estimate: Any) -> Any:
    checks = getattr(estimate, "checks", None)
    if checks is None:
        return None
    names = list(checks.names)
    corr = np.asarray(checks.correlation, dtype=float)
    kurt = np.asarray(checks.normalized_kurtosis, dtype=float)
    labels = list(checks.labels)
    fig = Figure(figsize=(11, 4.6), layout="constrained")
    ax_corr, ax_kurt = fig.subplots(1, 2, width_ratios=[1, 1.2])
    image = ax_corr.imshow(corr, cmap="RdBu_r", vmin=-1, vmax=1)
    ax_corr.set_xticks(range(len(names)), names)
    ax_corr.set_yticks(range(len(names)), names)
    for i in range(len(names)):
        for j in range(len(names)):
            value = corr[i, j]
            ax_corr.text(
                j,
                i,
                f"{value:.2f}",
                ha="center",
                va="center",
                fontsize=10,
                color="white" if abs(value) > 0.6 else "black",
            )
    fig.colorbar(image, ax=ax_corr, shrink=0.85, label="correlation coefficient")
    cond = getattr(checks, "condition_number", float("nan"))
    ax_corr.set_title(
        f"correlation of the displacements (cond = {cond:.3g})", fontsize=10, loc="left"
    )

    x = np.arange(len(names))
    colors = [_label_color(label) for label in labels]
    se = np.asarray(getattr(checks, "kurtosis_se", []), dtype=float)
    yerr = se if se.shape == kurt.shape and np.all(np.isfinite(se)) else None
    ax_kurt.bar(
        x,
        kurt,
        color=colors,
        yerr=yerr,
        capsize=4,
        width=0.6,
        error_kw={"lw": 1, "ecolor": "#444444"},
    )
    ax_kurt.axhline(0.0, color="black", lw=0.8)
    ax_kurt.set_xticks(x, names)
    ax_kurt.set_ylabel("normalised excess kurtosis  E{s⁴}/E{s²}² − 3")
    span = max(float(np.nanmax(np.abs(kurt))) if kurt.size else 1.0, 0.1)
    if yerr is not None:
        span = max(span, float(np.max(np.abs(kurt) + yerr)))
    ax_kurt.set_ylim(-1.35 * span, 1.35 * span)
    # value and label in a row along the top, clear of bars and error bars
    for xi, value, label in zip(x, kurt, labels, strict=True):
        ax_kurt.text(
            xi,
            1.3 * span,
            f"{value:+.2f}\n{label}",
            ha="center",
            va="top",
            fontsize=8.5,
            color=_label_color(label),
        )
    ax_kurt.grid(True, axis="y", alpha=0.3)
    ax_kurt.set_title("non-Gaussianity (< 0 sub-, > 0 super-Gaussian)", fontsize=10, loc="left")
    fig.suptitle(_title(estimate, "assumption checks"), fontsize=11)
    return fig


def validation_figure(
    rows: Sequence[dict[str, Any]],
    path: str | os.PathLike[str],
    formats: Iterable[str] = ("png",),
    *,
    dpi: int = 150,
    inputs: Iterable[str | os.PathLike[str]] = (),
) -> list[Path]:
    """Bar chart of RMSE (mm) and E_f (%) per run and track, from Table-1 rows.

    ``rows`` are dicts with keys ``run``, ``speed_kmh``, ``track``, ``rmse_mm`` and
    ``ef_percent`` (as built by :func:`effprof.batch.table1_rows`). ``path`` is the file path
    without extension; one file per format is written. An existing file is replaced only when
    effprof wrote it (its metadata names effprof) and never when it is one of ``inputs``.
    """
    formats = _check_formats(formats)
    Figure = _figure_class()
    rows = [r for r in rows if _finite(r.get("rmse_mm"))]
    if not rows:
        raise ValueError("no rows with an RMSE to plot")
    groups: list[str] = []
    speeds = [r.get("speed_kmh") for r in rows]
    by_speed = len({(r.get("run"), r.get("speed_kmh")) for r in rows}) == len(set(speeds))
    for r in rows:
        key = _group_label(r, by_speed)
        if key not in groups:
            groups.append(key)
    fig = Figure(figsize=(max(10.0, 1.6 * len(groups) + 5), 5.0), layout="constrained")
    ax_rmse, ax_ef = fig.subplots(1, 2)
    width = 0.38
    for k, track in enumerate(_TRACKS):
        rmse = [_lookup(rows, g, track, "rmse_mm") for g in groups]
        ef = [_lookup(rows, g, track, "ef_percent") for g in groups]
        pos = np.arange(len(groups)) + (k - 0.5) * width
        color = ["#1f5fa8", "#d1495b"][k]
        for ax, values, digits in ((ax_rmse, rmse, 2), (ax_ef, ef, 1)):
            bars = ax.bar(pos, values, width, label=f"{track} track", color=color)
            ax.bar_label(bars, fmt=f"%.{digits}f", fontsize=7.5, padding=2)
    for ax, key in ((ax_rmse, "rmse_mm"), (ax_ef, "ef_percent")):
        lo, hi = _PAPER_TABLE1[key]
        ax.axhspan(lo, hi, color="#999999", alpha=0.25, lw=0, label="paper's range (Table 1)")
        ax.set_xticks(np.arange(len(groups)), groups, fontsize=8.5)
        ax.grid(True, axis="y", alpha=0.3)
        ax.axhline(0.0, color="black", lw=0.6)
        ax.margins(y=0.15)
    ax_rmse.set_ylabel("RMSE [mm]")
    ax_ef.set_ylabel("E_f [%]   (> 0: estimate above the measurement)")
    ax_rmse.set_title("RMSE (Eq. 9); paper 3.7–5.4 mm", fontsize=10, loc="left")
    ax_ef.set_title("E_f (Eq. 10); paper 5.6–8.9 %", fontsize=10, loc="left")
    handles, labels = ax_rmse.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=3, fontsize=8.5, frameon=False)
    fig.suptitle(
        "validation against the profiler, per run and track (Wang et al. 2021, Table 1 layout)",
        fontsize=11,
    )
    base = Path(path)
    base.parent.mkdir(parents=True, exist_ok=True)
    return _save(fig, base.parent, base.name, formats, dpi, inputs)


#: the paper's Table 1 (hard field road, 2.56-5.41 km/h, both tracks; docs/domain.md)
_PAPER_TABLE1 = {"rmse_mm": (3.7, 5.4), "ef_percent": (5.6, 8.9)}


def _group_label(row: dict[str, Any], by_speed: bool = False) -> str:
    """The speed (what Table 1 compares) when it tells the runs apart, else the run name with
    its speed below."""
    speed: Any = row.get("speed_kmh")
    name = str(row.get("run", ""))
    if not _finite(speed):
        return name
    if by_speed:
        return f"{float(speed):.2f} km/h"
    return f"{name}\n{float(speed):.2f} km/h"


def _lookup(rows: Sequence[dict[str, Any]], group: str, track: str, key: str) -> float:
    for r in rows:
        label = (_group_label(r, True), _group_label(r, False))
        if group in label and r.get("track") == track and _finite(r.get(key)):
            return float(r[key])
    return float("nan")
