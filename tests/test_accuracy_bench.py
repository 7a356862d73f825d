"""Smoke test of benches/accuracy.py's machinery on tiny settings (the full sweep is a script)."""

from __future__ import annotations

import importlib.util
import io
import sys
from pathlib import Path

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
    default = bench.default_variant()
    variants = (default, bench.BASELINE)
    families = [f for f in bench.FAMILIES if f.name.startswith(("C", "E"))]  # E: profile file
    records = []
    for family in families:
        records += bench.run_cell(family, 5.41, 0, 40.0, 300.0, tmp_path, variants, default)
    assert {r["variant"] for r in records} == set(variants)
    for r in records:
        assert 0 < r["rmse_m"] < 0.05 and -1 <= r["correlation"] <= 1
    base = [r for r in records if r["variant"] == bench.BASELINE]
    # the ceiling is fitted to the truth: it cannot be worse than the baseline's plain channels
    assert all(0 < r["ceiling_rmse_m"] < r["rmse_m"] for r in base)
    rough = next(r["roughness"] for r in records if r["variant"] == default)
    assert set(rough) == {"left", "right"} and rough["left"]["C_factor"] >= 1
    agg = bench.aggregate(records)
    ranking = bench.rank(agg)
    assert {r["variant"] for r in ranking} == set(variants)
    baseline = next(r for r in ranking if r["variant"] == bench.BASELINE)
    assert baseline["worst_vs_integrate"] == pytest.approx(1.0)
    out = io.StringIO()
    summary = bench.print_tables(agg, default, out=out)
    text = out.getvalue()
    assert "ceiling" in text and "targets of the default" in text and "untuned" in text
    assert "never worse than integrate on any cell" in summary["targets"]


def test_families_cover_the_model_space(bench):
    fams = bench.FAMILIES
    assert len({f.vehicle for f in fams}) >= 3
    soils = {type(f.soil).__name__ for f in fams}
    assert soils == {"SoilParameters", "PatchAverageSoil"}
    waviness = [f.terrain(200.0).W_pair[0] for f in fams]
    assert min(waviness) <= 1.5 and max(waviness) >= 3.3
    assert any(f.terrain(200.0).stretches for f in fams)
    assert any(f.profile_file for f in fams) and any(not f.tuned for f in fams)


@pytest.mark.parametrize(("index", "soil"), [(101, "patch"), (102, "elastic"), (103, "patch")])
def test_mode_check_on_held_out_vehicles(bench, tmp_path, index, soil):
    """Vehicles drawn at random (not among those the thresholds were chosen on): the default's
    inverse-filter decision is never clearly worse than the better of the true vehicle's modes
    and no inverse filter, with or without the [vehicle] table, nor worse than integration."""
    rv = bench.random_vehicle(index)
    for rec in bench.run_random_vehicle(rv, soil, 120.0, 300.0, tmp_path):
        rmse = rec["rmse_m"]
        assert not rec["wrong_call"], rec
        assert rmse["auto"] <= rmse["integrate"], rec


@pytest.mark.parametrize(("index", "soil"), [(14, "patch"), (4, "elastic")])
def test_held_out_vehicles_w_without_their_table(bench, tmp_path, index, soil):
    """Two held-out vehicles that missed W by more than 0.15 without a [vehicle] table: 14 on
    the patch soil (the body's 3.3 Hz bounce in the anti-phase spectrum was inverted as the
    axle's roll) and 4 (a 2.8 Hz bounce on W 3.1 terrain with no peak to find, so the fit band
    stopped below the lowest plausible bounce). Judged by the motion's symmetry, no in-phase
    peak is inverted as a roll, the bounce is found in the in-phase/anti-phase ratio, and W is
    within 0.15 on both tracks."""
    from effprof import io as effprof_io
    from effprof import pipeline, psd, simulate

    rv = bench.random_vehicle(index)
    spec = bench._spec(C_m3=rv.Gd_n0_m3 * psd.ISO_N0_CPM**rv.W, W=rv.W)(200.0)
    sim = simulate.simulate_run(
        "hard_field_road",
        speed_kmh=rv.speed_kmh,
        length_m=200.0,
        seed=rv.run_seed,
        fs_hz=500.0,
        vehicle=rv.params,
        terrain=spec,
        soil=bench.RANDOM_SOILS[soil],
    )
    run = effprof_io.read_run(simulate.write_run(sim, tmp_path))
    run.vehicle = {}
    est = pipeline.estimate(run)
    inverse = est.report["preprocessing"]["inverse_filter"]
    assert not [m for m in inverse["modes"] if m["name"] == "roll" and m["fn_hz"] < 5.0]
    if not inverse["applied"]:
        bounce = inverse["spectral_check"]["bounce"]["symmetry_search"]["bounce"]
        assert 2.5 < bounce["fn_hz"] < 3.8
    rough = bench.roughness_check(est)
    assert all(abs(rough[t]["W_error"]) <= bench.TARGET_W_ERROR for t in rough), rough
