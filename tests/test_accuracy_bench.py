"""Smoke test of benches/accuracy.py's machinery on tiny settings (the full sweep is a script)."""

from __future__ import annotations

import importlib.util
import io
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "benches" / "accuracy.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("accuracy_bench", BENCH)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop(spec.name, None)


def test_run_aggregate_rank_print(bench, tmp_path):
    sc = bench.Scenario(
        "presets",
        "hard_field_road",
        5.41,
        label="hard_field_road",
        methods=("kinematic", "integrate"),
        filters=("none", "auto"),
    )
    records = bench.run_scenario(sc, seed=0, length_m=30.0, fs_hz=300.0, tmp=tmp_path)
    assert {(r["method"], r["inverse_filter"]) for r in records} == {
        ("kinematic", "none"),
        ("kinematic", "auto"),
        ("integrate", "none"),
        ("integrate", "auto"),
    }
    for r in records:
        assert 0 < r["truth"]["rmse_m"] < 0.05 and -1 <= r["truth"]["correlation"] <= 1
        assert np.isfinite(r["profiler"]["rmse_m"])
    base = next(r for r in records if (r["method"], r["inverse_filter"]) == bench.BASELINE)
    # the ceiling is fitted to the truth: it cannot be worse than the baseline's plain channels
    assert 0 < base["ceiling_rmse_m"] < base["truth"]["rmse_m"]
    agg = bench.aggregate(records)
    ranking = sorted(
        (bench.evaluate_targets(agg, c) for c in bench.candidates(agg)),
        key=lambda r: (-r["targets_met"], r["mean_rmse_mm"]),
    )
    baseline = next(r for r in ranking if (r["method"], r["inverse_filter"]) == bench.BASELINE)
    beat = [c for c in baseline["checks"] if c["target"].startswith("better than integrate")]
    assert beat and not any(c["met"] for c in beat)  # the baseline cannot beat itself
    out = io.StringIO()
    bench.print_tables(agg, ranking, out=out)
    text = out.getvalue()
    assert "winner: method=" in text and "ceiling" in text and "pipeline default" in text


def test_scenarios_cover_the_sweeps(bench):
    full = bench.scenarios(quick=False)
    assert {s.section for s in full} == {"presets", "roughness", "noise", "coherence"}
    speeds = {s.speed_kmh for s in full if s.section == "presets"}
    assert {2.56, 3.58, 5.41} <= speeds and min(speeds) >= 2 and max(speeds) <= 10
    assert {s.label for s in full if s.section == "roughness"} == {f"ISO {c}" for c in "BCDE"}
    assert len(bench.scenarios(quick=True)) < len(full)
