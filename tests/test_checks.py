"""Tests of effprof.checks against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from effprof import checks


def test_kurtosis_hand_computed():
    # centred ±1 square wave: E{s^4}=1, E{s^2}=1 -> Kurt = 1 - 3 = -2, normalised -2
    s = np.array([1.0, -1.0] * 50) + 5.0  # offset must not matter (centred data)
    assert checks.kurtosis(s)[0] == pytest.approx(-2.0)
    assert checks.normalized_kurtosis(2 * s)[0] == pytest.approx(-2.0)
    assert checks.kurtosis(2 * s)[0] == pytest.approx(-32.0)  # scales with the 4th power
    # sparse spikes: values 0 (x8) and ±2 -> after centring mean 0: E4 = 32/10, E2 = 8/10
    v = np.array([0.0] * 8 + [2.0, -2.0])
    assert checks.kurtosis(v)[0] == pytest.approx(3.2 - 3 * 0.64)


def test_covariance_and_labels():
    rng = np.random.default_rng(0)
    t = 20000
    uniform = rng.uniform(-1, 1, t)  # sub-Gaussian, normalised kurtosis -1.2
    laplace = rng.laplace(0, 1, t)  # super-Gaussian, +3
    gauss = rng.normal(0, 1, t)
    rep = checks.check_assumptions(np.vstack([uniform, laplace, gauss]), ["left", "right", "noise"])
    assert rep.labels == ["sub-Gaussian", "super-Gaussian", "Gaussian"]
    assert rep.normalized_kurtosis[0] == pytest.approx(-1.2, abs=0.1)
    assert rep.normalized_kurtosis[1] == pytest.approx(3.0, abs=0.6)
    expected_cov = np.mean((uniform - uniform.mean()) * (laplace - laplace.mean()))
    assert rep.left_right_covariance == pytest.approx(expected_cov)
    assert abs(rep.left_right_correlation) < 0.05
    assert rep.n_channels == 3 and rep.n_sources == 3
    assert rep.n_eff[0] > 0.8 * t  # white samples are independent
    text = rep.table()
    assert "* " in text and "sub-Gaussian" in text
    d = rep.to_dict()
    assert d["labels"] == rep.labels and len(d["covariance"]) == 3


def test_correlated_tracks_and_short_record_warned():
    rng = np.random.default_rng(1)
    common = np.convolve(rng.normal(size=2000), np.ones(50) / 50, mode="same")
    a = common + 0.3 * rng.uniform(-1, 1, 2000)
    b = common + 0.3 * rng.uniform(-1, 1, 2000)
    rep = checks.check_assumptions(np.vstack([a, b]), ["left", "right"])
    assert rep.left_right_correlation > 0.3
    assert any("correlated" in w for w in rep.warnings)
    assert any("short record" in w for w in rep.warnings)


def test_rigid_axle_near_rank_two():
    rng = np.random.default_rng(2)
    left = rng.uniform(-1, 1, 5000)
    right = rng.uniform(-1, 1, 5000)
    mid = 0.5 * (left + right) + 1e-4 * rng.normal(size=5000)
    rep = checks.check_assumptions(np.vstack([left, right, mid]), ["left", "right", "noise"])
    assert rep.condition_number > 1e3
    assert rep.midpoint_residual < 0.01
    assert any("nearly singular" in w and "rigid" in w for w in rep.warnings)


def test_more_sources_than_channels_warned():
    rng = np.random.default_rng(3)
    rep = checks.check_assumptions(rng.uniform(size=(2, 1000)), ["left", "right"], n_sources=3)
    assert rep.n_sources == 3
    assert any("at least as many" in w for w in rep.warnings)


def test_effective_sample_size_band_limited():
    # band-limited white noise: N_eff ≈ 2 B T = N * (2B/fs)
    from scipy import signal

    rng = np.random.default_rng(4)
    x = rng.normal(size=40000)
    sos = signal.butter(8, 0.1, btype="lowpass", output="sos")  # B = 0.05 fs
    y = signal.sosfiltfilt(sos, x)
    assert checks.effective_sample_size(y) == pytest.approx(40000 * 0.1, rel=0.2)


@pytest.mark.parametrize(
    "signals,names,match",
    [
        (np.ones(100), ["a"], "2-D"),
        (np.ones((2, 100)), ["a"], "names"),
        (np.ones((2, 100)), ["a", "a"], "unique"),
        (np.vstack([np.arange(100.0), np.ones(100)]), ["a", "b"], "constant"),
        (np.vstack([np.arange(100.0), np.full(100, np.nan)]), ["a", "b"], "NaN"),
        (np.ones((2, 10)), ["a", "b"], "at least 32"),
    ],
)
def test_bad_input(signals, names, match):
    with pytest.raises(ValueError, match=match):
        checks.check_assumptions(signals, names)


def test_duplicate_channel_warned():
    x = np.random.default_rng(5).uniform(size=500)
    rep = checks.check_assumptions(np.vstack([x, 2 * x]), ["left", "right"])
    assert any("duplicate" in w for w in rep.warnings)
