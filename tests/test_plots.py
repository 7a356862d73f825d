"""Tests of effprof.plots on an Estimate-like object built from synthetic profiles."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from effprof import plots
from effprof.plots import PlotsUnavailable, validation_figure, write_figures

DX = 0.05


def power_law_profile(n_points: int, dx: float, W: float, C: float, seed: int) -> np.ndarray:
    """Random profile with PSD ~ C n^-W (one-sided, m³), by spectral synthesis."""
    rng = np.random.default_rng(seed)
    n = np.fft.rfftfreq(n_points, dx)
    amplitude = np.zeros_like(n)
    amplitude[1:] = np.sqrt(C * n[1:] ** (-W) * n_points / (2 * dx))
    spectrum = amplitude * np.exp(2j * np.pi * rng.random(n.size))
    return np.fft.irfft(spectrum, n_points)


def fake_estimate(with_reference: bool = True, with_truth: bool = False) -> SimpleNamespace:
    from effprof.checks import check_assumptions
    from effprof.psd import roughness

    n_points = 4000
    distance = np.arange(n_points) * DX
    left = power_law_profile(n_points, DX, 2.0, 4e-6, 1)
    right = power_law_profile(n_points, DX, 1.9, 5e-6, 2)
    reference = {"left": left * 1.1 + 1e-4, "right": right * 0.95} if with_reference else None
    truth = {"left": left * 1.02, "right": right * 1.01} if with_truth else None
    band = (0.05, 2.0)
    rough = {"left": roughness(left, DX, band), "right": roughness(right, DX, band)}
    if reference:
        rough.update({f"reference_{k}": roughness(v, DX, band) for k, v in reference.items()})
    noise = np.random.default_rng(3).uniform(-1, 1, n_points) * 0.002
    displacements = np.vstack([left, right, 0.5 * (left + right) + noise])
    checks = check_assumptions(displacements, ["left", "right", "noise"], n_sources=3)
    validation = None
    if reference:
        validation = {
            t: {
                "rmse_m": 0.0037,
                "ef_percent": 5.6,
                "correlation": 0.93,
                "lag_m": 0.05,
                "nrmse": 0.3,
            }
            for t in ("left", "right")
        }
    return SimpleNamespace(
        run_name="synthetic",
        method="subspace",
        config=SimpleNamespace(band_cpm=band, dx_m=DX),
        distance_m=distance,
        left_m=left,
        right_m=right,
        reference=reference,
        truth=truth,
        checks=checks,
        roughness=rough,
        validation=validation,
        separation=None,
    )


def test_write_figures_png_and_svg(tmp_path: Path):
    pytest.importorskip("matplotlib")
    paths = write_figures(fake_estimate(with_truth=True), tmp_path / "figures")
    names = sorted(p.name for p in paths)
    expected = sorted(
        f"{s}.{f}" for s in ("profiles", "psd", "density", "checks") for f in ("png", "svg")
    )
    assert names == expected
    for path in paths:
        assert path.stat().st_size > 5000, path
    # PNG files start with the PNG signature; SVG are XML with an <svg> element
    assert (tmp_path / "figures" / "psd.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    svg = (tmp_path / "figures" / "profiles.svg").read_text()
    assert "<svg" in svg and "distance [m]" in svg


def test_figures_without_reference(tmp_path: Path):
    pytest.importorskip("matplotlib")
    paths = write_figures(fake_estimate(with_reference=False), tmp_path, formats=["png"])
    assert {p.stem for p in paths} == {"profiles", "psd", "density", "checks"}


def test_psd_figure_shows_fit_and_iso_classes(tmp_path: Path):
    pytest.importorskip("matplotlib")
    from matplotlib.figure import Figure

    estimate = fake_estimate()
    fig = plots._draw_psd(Figure, estimate)
    ax = fig.axes[0]
    labels = [line.get_label() for line in ax.get_lines()]
    C = estimate.roughness["left"].C_m3
    assert any(f"C = {C * 1e8:.3g}" in label for label in labels)
    letters = {t.get_text() for t in ax.texts}
    # the synthetic profile has Gd(n0) ~ C n0^-2 = 4e-4 m³: class C/D region must be labelled
    assert letters & {"C", "D"}
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"


def test_unknown_format_rejected(tmp_path: Path):
    with pytest.raises(ValueError, match="unknown figure format"):
        write_figures(fake_estimate(), tmp_path, formats=("gif",))
    with pytest.raises(ValueError, match="empty"):
        write_figures(fake_estimate(), tmp_path, formats=())


def test_plots_unavailable_without_matplotlib(tmp_path: Path, monkeypatch):
    for name in list(sys.modules):
        if name == "matplotlib" or name.startswith("matplotlib."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(PlotsUnavailable, match=r"pip install 'effprof\[plot\]'"):
        write_figures(fake_estimate(), tmp_path / "figs")
    assert issubclass(PlotsUnavailable, ImportError)
    assert not (tmp_path / "figs").exists()


def test_validation_figure(tmp_path: Path):
    pytest.importorskip("matplotlib")
    rows = [
        {"run": f"road-{v}", "speed_kmh": v, "track": t, "rmse_mm": 4.0 + i, "ef_percent": 6.0}
        for i, v in enumerate((2.56, 3.58, 5.41))
        for t in ("left", "right")
    ]
    paths = validation_figure(rows, tmp_path / "table1", formats=("png",))
    assert [p.name for p in paths] == ["table1.png"]
    assert paths[0].stat().st_size > 5000
    with pytest.raises(ValueError, match="no rows"):
        validation_figure([{"run": "x", "track": "left"}], tmp_path / "empty")
