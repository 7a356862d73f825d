"""Report statistics of an estimate: noise-corrected roughness with intervals, roughness per
segment along the track, effective vs original profile."""

from __future__ import annotations

import numpy as np
import pytest

from effprof import io, pipeline
from effprof import simulate as S


@pytest.fixture(scope="module")
def patchy_estimate(tmp_path_factory):
    spec = S.TerrainSpec(
        C_m3=1.2e-5,
        W=1.8,
        coherence="exponential",
        coherence_cutoff_cpm=0.35,
        stretches=(S.Stretch("rough", 100.0, 200.0, gain=3.0, length_m=2.0),),
    )
    sim = S.simulate_run("grass_field", speed_kmh=5.41, length_m=200.0, fs_hz=300.0, terrain=spec)
    run = io.read_run(S.write_run(sim, tmp_path_factory.mktemp("patchy")))
    return pipeline.estimate(run)


def test_report_roughness_has_intervals_and_fit_band(patchy_estimate):
    r = patchy_estimate.report["roughness"]["left"]
    lo, hi = r["fit_band_cpm"]
    assert 0.05 < lo < hi < 2.0  # inside the band-pass, off its edges
    for key, value in (("C_m3_ci", r["C_m3"]), ("W_ci", r["W"]), ("Gd_n0_m3_ci", r["Gd_n0_m3"])):
        assert r[key][0] < value < r[key][1]
    assert 0 < r["iso_class_probability"] <= 1
    assert sum(r["iso_class_probabilities"].values()) == pytest.approx(1, abs=0.01)
    assert r["corrections"]["noise_subtracted"] and r["corrections"]["shrinkage_undone"]
    assert r["rms_m"] <= r["rms_uncorrected_m"]


def test_roughness_segments_show_where_the_ground_changes(patchy_estimate):
    seg = patchy_estimate.report["roughness_segments"]
    assert seg["segment_m"] == 50.0
    for track in ("left", "right"):
        rows = seg[track]
        assert len(rows) == 4 and all("error" not in r for r in rows)
        assert rows[0]["start_m"] == 0.0 and rows[-1]["end_m"] > 195
        smooth = np.mean([r["Gd_n0_m3"] for r in rows[:2]])
        rough = np.mean([r["Gd_n0_m3"] for r in rows[2:]])
        assert rough > 4 * smooth  # heights x3 -> PSD x9 on the second half
        assert all(r["Gd_n0_m3_ci"][0] < r["Gd_n0_m3"] < r["Gd_n0_m3_ci"][1] for r in rows)


def test_segment_length_is_configurable(patchy_estimate):
    run = patchy_estimate.run
    est = pipeline.estimate(run, pipeline.EstimateConfig(roughness_segment_m=100.0))
    assert len(est.report["roughness_segments"]["left"]) == 2
    est = pipeline.estimate(run, pipeline.EstimateConfig(roughness_segment_m=None))
    assert "roughness_segments" not in est.report
    with pytest.raises(ValueError, match="roughness_segment_m"):
        pipeline.EstimateConfig(roughness_segment_m=2.0)


def test_effective_vs_original(patchy_estimate):
    evo = patchy_estimate.report["effective_vs_original"]
    for track in ("left", "right"):
        e = evo[track]
        # soft sod and tyre enveloping: lower RMS and C, higher W (docs/domain.md, "The effective
        # profile")
        assert e["change"]["rms_ratio"] < 1 and e["change"]["C_ratio"] < 1
        assert e["change"]["W_change"] > 0
        transfer = np.asarray(e["spectra"]["transfer"])
        assert transfer[-1] < transfer[0] and np.all(transfer < 1.2)
    run = patchy_estimate.run
    saved = run.reference
    try:
        run.reference = None
        assert "effective_vs_original" not in pipeline.estimate(run).report
    finally:
        run.reference = saved


def test_fit_stays_clear_of_resonances_that_were_not_undone():
    """A resonance known but not inverted still shapes the track: the fit stops where it would
    raise the PSD by 10 %; with no bounce known at all, below the lowest plausible one."""
    from effprof import noise_model, preprocess
    from effprof import roughness_stats as RS

    info = {
        "kind": "auto",
        "applied": False,
        "modes": [{"name": "roll", "fn_hz": 6.0, "zeta": 0.1, "source": "data"}],
        "spectral_check": {
            "bounce": {
                "decision": "dropped: undoing it roughens the spectrum",
                "given": {"name": "bounce", "fn_hz": 2.8, "zeta": 0.06, "source": "vehicle"},
            }
        },
    }
    undone, residual = RS.track_modes(info)
    assert not undone and sorted(m.fn_hz for m in residual) == [2.8, 6.0]
    _, prior = RS.track_modes({"kind": "auto", "applied": False, "modes": []})
    assert [m.fn_hz for m in prior] == [RS.LOWEST_BOUNCE_HZ]
    assert RS.track_modes({"kind": "none", "applied": False}) == ([], [])
    cfg = pipeline.EstimateConfig()
    rng = np.random.default_rng(0)
    y = np.cumsum(rng.standard_normal(20_000)) * 1e-4
    y = preprocess.bandpass(y, 1 / cfg.dx_m, cfg.band_cpm, cfg.filter_order)
    speed = 1.5
    noise = noise_model.TrackNoise(1e-6, speed, "test", [], residual_modes=residual)
    r = RS.track_roughness(y, cfg, noise)
    top = RS.RESIDUAL_FIT_FRACTION * 2.8 / speed
    assert r.fit_band_cpm[1] <= top * 10 ** (0.5 / cfg.psd_bins_per_decade) + 1e-9
    assert "not undone" in r.corrections["max_fit_reason"]
