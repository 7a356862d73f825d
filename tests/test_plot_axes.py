"""Public plot functions draw on a caller's axes; the figures an engineer reads."""

from __future__ import annotations

import numpy as np
import pytest
from test_pipeline import make_run

from effprof import pipeline, plots

pytest.importorskip("matplotlib")
from matplotlib.figure import Figure  # noqa: E402


@pytest.fixture(scope="module")
def estimate():
    return pipeline.estimate(make_run(length_m=60.0), pipeline.EstimateConfig(method="integrate"))


def test_plot_functions_take_ax(estimate):
    fig = Figure()
    ax, residual = fig.subplots(2, 1)
    assert plots.plot_profile(estimate, "right", ax=ax, residual_ax=residual) is ax
    assert len(ax.lines) == 3 and len(residual.lines) == 2  # measured, truth, estimate
    np.testing.assert_allclose(
        residual.lines[0].get_ydata(),
        (estimate.right_m - estimate.reference["right"]) * 1e3,
    )
    psd_ax = plots.plot_psd(estimate, "left", ax=fig.subplots())
    assert psd_ax.get_xlim() == pytest.approx(estimate.config.band_cpm)  # the estimate's band
    labels = [line.get_label() for line in psd_ax.lines]
    iso = estimate.roughness["left"].iso_class
    assert any(f"ISO 8608 class {iso}" in label for label in labels)
    markers = [line for line in psd_ax.lines if line.get_marker() == "o"]
    assert all(line.get_xdata()[0] == pytest.approx(0.1) for line in markers) and markers
    assert [t.get_text() for t in psd_ax.get_xticklabels()][:2] == ["0.05", "0.1"]
    assert plots.plot_density(estimate, ax=fig.subplots()).get_xlabel().startswith("left")
    with pytest.raises(ValueError, match="track must be"):
        plots.plot_psd(estimate, "middle")
    assert isinstance(plots.plot_psd(estimate, "right").figure, Figure)  # a new figure


def test_figure_legends_are_off_the_data(estimate, tmp_path):
    fig = plots._draw_profiles(Figure, estimate)
    assert len(fig.axes) == 4 and fig.legends  # two tracks, two residual panels
    assert all(ax.get_legend() is None for ax in fig.axes)
    rows = [
        {"run": "r", "speed_kmh": v, "track": t, "rmse_mm": 1.0 + v, "ef_percent": -v}
        for v in (2.56, 5.41)
        for t in ("left", "right")
    ]
    paths = plots.validation_figure(rows, tmp_path / "table1")
    assert paths[0].stat().st_size > 0
