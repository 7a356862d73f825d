"""Tests of effprof.report: files written, JSON clean, atomic replacement, figures skipped."""

from __future__ import annotations

import json
import sys
import types

import numpy as np
import pytest
from test_pipeline import make_run

from effprof import pipeline, report
from effprof._atomic import MARKER


@pytest.fixture(scope="module")
def estimate():
    return pipeline.estimate(make_run(length_m=120.0), pipeline.EstimateConfig(method="integrate"))


def test_to_jsonable():
    value = {
        "a": np.float64(1.5),
        "b": np.array([1.0, np.nan, np.inf]),
        "c": (np.int64(2), np.bool_(True)),
        "d": float("nan"),
    }
    assert report.to_jsonable(value) == {
        "a": 1.5,
        "b": [1.0, None, None],
        "c": [2, True],
        "d": None,
    }


def test_write_outputs_files(tmp_path, estimate):
    out = tmp_path / "OUT"
    written = report.write_outputs(estimate, out, figures=False)
    assert sorted(p.name for p in out.iterdir()) == [
        MARKER,
        "profiles.csv",
        "profiles.npz",
        "report.json",
    ]
    lines = (out / "profiles.csv").read_text().splitlines()
    assert lines[0] == "distance_m,left_m,right_m"
    data = np.loadtxt(out / "profiles.csv", delimiter=",", skiprows=1)
    assert data.shape == (estimate.distance_m.size, 3)
    assert np.allclose(data[:, 1], estimate.left_m, rtol=1e-6, atol=1e-12)
    rep = json.loads((out / "report.json").read_text())
    assert rep["roughness"]["left"]["iso_class"] == estimate.roughness["left"].iso_class
    assert rep["validation"]["left"]["rmse_m"] == pytest.approx(
        estimate.validation["left"]["rmse_m"]
    )
    assert rep["figures"] == {"skipped": "figures not requested"} == written["figures"]
    npz = np.load(out / "profiles.npz")
    assert np.array_equal(npz["distance_m"], estimate.distance_m)
    assert "reference_left_m" in npz
    # no temporary siblings left behind
    assert [p.name for p in tmp_path.iterdir()] == ["OUT"]


def test_existing_output_untouched_on_failure(tmp_path, estimate, monkeypatch):
    out = tmp_path / "OUT"
    report.write_outputs(estimate, out, figures=False)
    (out / "report.json").write_text("previous result")
    before = sorted(p.name for p in out.iterdir())

    def boom(*args, **kwargs):
        raise RuntimeError("disk full (simulated)")

    monkeypatch.setattr(report, "_write_profiles_npz", boom)
    with pytest.raises(RuntimeError, match="simulated"):
        report.write_outputs(estimate, out, figures=False)
    assert sorted(p.name for p in out.iterdir()) == before
    assert (out / "report.json").read_text() == "previous result"
    assert [p.name for p in tmp_path.iterdir()] == ["OUT"]


def test_existing_output_replaced_when_complete(tmp_path, estimate):
    out = tmp_path / "OUT"
    report.write_outputs(estimate, out, figures=False)
    (out / "profiles.csv").write_text("previous result")
    report.write_outputs(estimate, out, figures=False)
    assert (out / "profiles.csv").read_text().startswith("distance_m")
    assert (out / "report.json").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["OUT"]


def test_figures_skipped_when_plots_unavailable(tmp_path, estimate, monkeypatch):
    fake = types.ModuleType("effprof.plots")

    class PlotsUnavailable(ImportError):
        pass

    def write_figures(est, fig_dir, formats=("png", "svg")):
        raise PlotsUnavailable("matplotlib missing: pip install 'effprof[plot]'")

    fake.PlotsUnavailable = PlotsUnavailable
    fake.write_figures = write_figures
    monkeypatch.setitem(sys.modules, "effprof.plots", fake)
    rep = report.write_outputs(estimate, tmp_path / "OUT")
    assert "effprof[plot]" in rep["figures"]["skipped"]
    assert not (tmp_path / "OUT" / "figures").exists()
    saved = json.loads((tmp_path / "OUT" / "report.json").read_text())
    assert saved["figures"] == rep["figures"]


def test_figures_listed_relative(tmp_path, estimate, monkeypatch):
    fake = types.ModuleType("effprof.plots")

    def write_figures(est, fig_dir, formats=("png", "svg")):
        paths = []
        for fmt in formats:
            p = fig_dir / f"profiles.{fmt}"
            p.write_text("x")
            paths.append(p)
        return paths

    fake.write_figures = write_figures
    monkeypatch.setitem(sys.modules, "effprof.plots", fake)
    rep = report.write_outputs(estimate, tmp_path / "OUT", formats=("png",))
    assert rep["figures"] == ["figures/profiles.png"]
    assert (tmp_path / "OUT" / "figures" / "profiles.png").exists()


def test_output_path_is_a_file(tmp_path, estimate):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ValueError, match="not a folder"):
        report.write_outputs(estimate, f, figures=False)


def test_summaries(estimate):
    text = report.format_summary(estimate)
    assert "RMSE mm" in text and "left" in text and estimate.roughness["left"].iso_class in text
    table = report.roughness_comparison(estimate)
    assert "original" in table and "effective" in table
