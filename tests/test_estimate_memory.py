"""pipeline.estimate(release_input=True): the run's full-rate arrays are let go after
decimation, and nothing in the results changes."""

from __future__ import annotations

import gc
import weakref

import numpy as np
import pytest

from effprof import pipeline
from effprof.io import Run


def long_run(fs=1000.0, seconds=60.0):
    rng = np.random.default_rng(11)
    n = int(fs * seconds)
    kernel = np.hanning(301) / np.hanning(301).sum()
    base = [np.convolve(rng.standard_normal(n), kernel, "same") * 20 for _ in range(2)]
    left = base[0] + 0.05 * rng.standard_normal(n)
    right = base[1] + 0.05 * rng.standard_normal(n)
    mid = 0.5 * (base[0] + base[1]) + 0.05 * rng.standard_normal(n)
    return Run.from_arrays(left, right, mid, sample_rate_hz=fs, speed_kmh=4.0, name="long")


def test_release_input_frees_the_full_rate_arrays_and_keeps_the_results():
    cfg = pipeline.EstimateConfig(method="integrate")
    kept = pipeline.estimate(long_run(), cfg)
    run = long_run()
    full_left = weakref.ref(run.accel["left"])
    n, fs = run.n_samples, run.fs_hz
    released = pipeline.estimate(run, cfg, release_input=True)
    gc.collect()
    assert full_left() is None  # nothing holds the full-rate channel any more
    decimation = released.report["preprocessing"]["decimation"]
    assert decimation["factor"] > 1
    # the run object now holds the analysis-rate arrays, and says so
    assert released.run is run and run.fs_hz == pytest.approx(fs / decimation["factor"])
    assert run.accel["left"].size == run.time_s.size < n
    assert run.meta["decimation"] == decimation
    # the report describes the run as recorded; every number and profile is the same
    assert released.report["run"]["fs_hz"] == fs and released.report["run"]["n_samples"] == n
    assert released.report["run"] == kept.report["run"]
    assert released.report["roughness"] == kept.report["roughness"]
    for name in ("left_m", "right_m", "distance_m", "displacements"):
        np.testing.assert_array_equal(getattr(released, name), getattr(kept, name))


def test_release_input_leaves_a_run_that_is_not_decimated_alone():
    run = long_run(fs=100.0, seconds=120.0)
    left = run.accel["left"]
    est = pipeline.estimate(run, pipeline.EstimateConfig(method="integrate"), release_input=True)
    assert est.report["preprocessing"]["decimation"] is None
    assert run.accel["left"] is left and "decimation" not in run.meta
