"""Streamed roughness (StreamEstimator) against the batch estimate's noise-corrected fit."""

from __future__ import annotations

import numpy as np
import pytest

from effprof import io, pipeline, simulate
from effprof.streaming import StreamEstimator


@pytest.mark.parametrize(("preset", "kmh"), [("hard_field_road", 2.56), ("grass_field", 7.5)])
def test_streamed_roughness_matches_the_batch_corrected_fit(tmp_path, preset, kmh):
    sim = simulate.simulate_run(preset, speed_kmh=kmh, length_m=200.0, seed=3, fs_hz=300.0)
    run = io.read_run(simulate.write_run(sim, tmp_path))
    batch = pipeline.estimate(run)
    stream = StreamEstimator(sample_rate_hz=run.fs_hz, vehicle=run.vehicle)
    a, v = run.accel, run.speed_mps
    rng = np.random.default_rng(0)
    pos = 0
    while pos < v.size:
        sl = slice(pos, pos + int(rng.integers(500, 5000)))
        stream.push(a["left"][sl], a["right"][sl], a["noise"][sl], speed=v[sl])
        pos = sl.stop
    stream.flush()
    rough = stream.roughness()
    for track in ("left", "right"):
        b, s = batch.roughness[track], rough[track]
        assert s is not None
        # the same corrections as the batch: noise subtracted, band-pass divided out
        assert s.corrections["noise_subtracted"] and s.corrections["passband_divided"]
        assert s.psd_corrected_m3 is not None and np.isfinite(s.C_m3_ci).all()
        assert b.C_m3_ci[0] <= s.C_m3 <= b.C_m3_ci[1], (s.C_m3, b.C_m3_ci)
        assert b.W_ci[0] <= s.W <= b.W_ci[1], (s.W, b.W_ci)
        assert s.fit_band_cpm[0] >= b.band_cpm[0] and s.fit_band_cpm[1] <= b.band_cpm[1]
        assert 0.8 < s.rms_m / b.rms_m < 1.25
    report = stream.report()
    assert report["roughness"]["left"]["W_ci"] == list(rough["left"].W_ci)
