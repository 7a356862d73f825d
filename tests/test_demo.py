"""The demo end to end on a short setting: simulate, write, read back, estimate, validate."""

from __future__ import annotations

import json

import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from effprof import demo


@pytest.fixture(scope="module")
def demo_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    result = demo.run_demo(out, length_m=40.0, figures=False, progress=False)
    return out, result


def test_demo_writes_every_run_and_table(demo_out):
    out, result = demo_out
    names = [r.name for r in demo.DEMO_RUNS]
    assert result["runs"] == names
    for name in names:
        report = json.loads((out / name / "report.json").read_text())
        assert report["method"] == result["method"]
        assert report["run"]["file"] == str(out.resolve() / "runs" / f"{name}.npz")
        for track in ("left", "right"):
            assert report["roughness"][track]["iso_class"] in "ABCDEFGH"
            assert report["validation"][track]["rmse_m"] > 0
        # the run went through files: TOML description + data file, readable as a run
        description = tomllib.loads((out / "runs" / f"{name}.toml").read_text())
        assert (out / "runs" / description["run"]["file"]).is_file()
    assert (out / "table1.csv").read_text().startswith("run,speed_kmh,track")
    assert json.loads((out / "summary.json").read_text())["length_m"] == 40.0
    assert not list(out.parent.glob(".out.tmp-*")), "staging folder left behind"


def test_demo_table1_has_both_tracks_at_every_speed(demo_out):
    _, result = demo_out
    rows = [r for r in result["table1"] if r["against"] == "reference"]
    speeds = sorted({round(r["speed_kmh"], 2) for r in rows})
    assert speeds == [2.56, 3.58, 5.41]
    assert {(r["run"], r["track"]) for r in rows} == {
        (run.name, track) for run in demo.DEMO_RUNS for track in ("left", "right")
    }
    # a working pipeline recovers the profile: millimetres, not centimetres, of error
    truth = [r for r in result["table1"] if r["against"] == "truth"]
    assert truth and all(0 < r["rmse_mm"] < 6 for r in truth)
    assert all(r["correlation"] > 0.8 for r in truth)


def test_demo_summary_text_names_tables(demo_out):
    _, result = demo_out
    text = result["summary"]
    assert "Table-1" in text and "RMSE mm" in text and "ISO" in text
    assert any(r["profile"] == "original (profiler)" for r in result["roughness"])


def test_demo_rejects_nonsense_length(tmp_path):
    with pytest.raises(ValueError, match="length_m"):
        demo.run_demo(tmp_path / "x", length_m=-1, progress=False)
    assert not (tmp_path / "x").exists()
