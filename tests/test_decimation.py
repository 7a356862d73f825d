"""Early decimation: the filter, when it applies, and results at the analysis rate."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from effprof import decimation, io, pipeline, simulate


def test_the_antialias_filter_keeps_the_band_and_stops_aliases():
    fs, q = 1000.0, 10
    t = np.arange(20000) / fs
    rate = fs / q
    for f_hz, gain in ((2.0, 1.0), (0.4 * rate, 1.0), (0.6 * rate, 0.0), (3.3 * rate, 0.0)):
        x = np.sin(2 * np.pi * f_hz * t) + 9.81  # an offset (gravity) leaves no end transient
        y = decimation.decimate(x, q)
        assert y.shape == (t[::q].size,)
        core = slice(100, -100)
        if gain:
            # zero phase: sample k of the output is the input's sample k q
            np.testing.assert_allclose(y[core], x[::q][core], atol=2e-3)
        else:
            assert np.max(np.abs(y[core] - 9.81)) < 1e-3
    np.testing.assert_allclose(decimation.decimate(np.full(5000, 9.81), 10), 9.81, atol=1e-9)


def test_the_analysis_rate_comes_from_band_speed_modes_and_grid():
    rate, highest = decimation.analysis_rate_hz((0.05, 2.0), 4 / 3.6, [], 0.02)
    assert highest == decimation.HIGHEST_MODE_HZ and 100 <= rate <= 150
    assert decimation.decimation_factor(1000.0, rate) == 7
    assert decimation.decimation_factor(300.0, rate) == 1  # ordinary rates stay as they are
    fast, _ = decimation.analysis_rate_hz((0.05, 2.0), 10 / 3.6, [], 0.02)
    assert fast > 2.5 * (10 / 3.6) / 0.02 - 1e-9  # samples stay closer than the grid step
    stiff, _ = decimation.analysis_rate_hz((0.05, 2.0), 1.0, [35.0], 0.02)
    assert stiff == pytest.approx(5 * 35.0)


def _run(tmp_path, fs):
    sim = simulate.simulate_run("hard_field_road", speed_kmh=4.0, length_m=60.0, seed=2, fs_hz=fs)
    return io.read_run(simulate.write_run(sim, tmp_path / f"run-{fs:g}", fmt="npz"))


def _estimate(run, **config):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pipeline.estimate(run, pipeline.EstimateConfig(**config))


def test_a_1khz_run_is_analysed_at_the_analysis_rate_and_agrees_with_every_sample(tmp_path):
    run = _run(tmp_path, 1000.0)
    decimated, full = _estimate(run), _estimate(run, decimate=False)
    record = decimated.report["preprocessing"]["decimation"]
    assert record["input_rate_hz"] == 1000.0 and record["factor"] == 7
    assert record["analysis_rate_hz"] == pytest.approx(1000.0 / 7)
    assert full.report["preprocessing"]["decimation"] is None
    assert decimated.report["run"]["fs_hz"] == 1000.0  # the run as recorded
    np.testing.assert_array_equal(decimated.distance_m, full.distance_m)
    for track in ("left", "right"):
        a, b = decimated.validation["truth"][track], full.validation["truth"][track]
        assert a["rmse_m"] == pytest.approx(b["rmse_m"], rel=0.05)
        ra, rb = decimated.roughness[track], full.roughness[track]
        assert ra.C_m3 == pytest.approx(rb.C_m3, rel=0.05)
        assert ra.W == pytest.approx(rb.W, abs=0.05)
        diff = np.sqrt(
            np.mean((getattr(decimated, f"{track}_m") - getattr(full, f"{track}_m")) ** 2)
        )
        assert diff < 0.1 * b["rmse_m"]


def test_a_run_at_an_ordinary_rate_is_left_exactly_as_it_is(tmp_path):
    run = _run(tmp_path, 200.0)
    default, every = _estimate(run), _estimate(run, decimate=False)
    assert default.report["preprocessing"]["decimation"] is None
    np.testing.assert_array_equal(default.left_m, every.left_m)
    np.testing.assert_array_equal(default.right_m, every.right_m)
