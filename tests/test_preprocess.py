"""Tests of effprof.preprocess: detrend, zero-phase filters, double integration, resampling."""

from __future__ import annotations

import numpy as np
import pytest

from effprof import preprocess


def test_detrend_removes_polynomial_exactly():
    t = np.linspace(0, 10, 2001)
    x = np.sin(2 * np.pi * 3 * t)
    trend = 0.5 - 0.2 * t + 0.03 * t**2 - 0.001 * t**3
    out = preprocess.detrend(np.vstack([x + trend, 2 * trend]), order=3)
    assert np.allclose(out[1], 0, atol=1e-9)
    # linear: the signal part is what detrending the signal alone gives
    assert np.allclose(out[0], preprocess.detrend(x, 3), atol=1e-9)
    assert np.allclose(preprocess.detrend(x + 5.0, 0), x - x.mean())
    with pytest.raises(ValueError, match="order"):
        preprocess.detrend(x, -1)


def test_bandpass_zero_phase_gain():
    fs = 100.0
    t = np.arange(20000) / fs
    inband = np.sin(2 * np.pi * 1.0 * t)
    low = 3 * np.sin(2 * np.pi * 0.01 * t)
    high = 0.2 * np.sin(2 * np.pi * 30.0 * t)  # displacements are low-frequency dominated
    out = preprocess.bandpass(inband + low + high, fs, (0.2, 5.0))
    core = slice(2000, -2000)
    # unit gain, no phase shift in band; out-of-band suppressed
    assert np.max(np.abs(out[core] - inband[core])) < 0.01
    # the ends: within one period of the 0.2 Hz band edge of the record ends, a transient
    edge = int(10 * fs)  # two periods of the 0.2 Hz band edge
    assert np.max(np.abs(out[edge:-edge] - inband[edge:-edge])) < 0.01
    assert np.max(np.abs(out - inband)) < 0.3  # end transient, bounded


def test_filter_rejects_bad_cutoffs():
    x = np.zeros(100)
    with pytest.raises(ValueError, match="Nyquist"):
        preprocess.bandpass(x, 10.0, (1.0, 6.0))
    with pytest.raises(ValueError, match="increasing"):
        preprocess.bandpass(x, 10.0, (2.0, 1.0))
    with pytest.raises(ValueError, match="order"):
        preprocess.butter_sos("lowpass", 1.0, 10.0, order=0)
    with pytest.raises(ValueError, match="kind"):
        preprocess.butter_sos("notch", 1.0, 10.0)
    with pytest.raises(ValueError, match="NaN"):
        preprocess.lowpass(np.array([0.0, np.nan] * 10), 10.0, 1.0)


def test_double_integration_with_bias_no_drift():
    fs = 200.0
    t = np.arange(int(120 * fs)) / fs
    f1, f2 = 0.5, 1.7
    disp = 0.01 * np.sin(2 * np.pi * f1 * t + 0.3) + 0.004 * np.sin(2 * np.pi * f2 * t)
    acc = -((2 * np.pi * f1) ** 2) * 0.01 * np.sin(2 * np.pi * f1 * t + 0.3)
    acc += -((2 * np.pi * f2) ** 2) * 0.004 * np.sin(2 * np.pi * f2 * t)
    acc += 0.05  # constant accelerometer bias (m/s²)
    est = preprocess.accel_to_displacement(acc, fs, (0.2, 5.0))
    err = est - disp
    # in band: the known displacement (amplitude 14 mm) to a few micrometres away from the
    # ends, no drift over the first 20 s; the band-pass end effect stays below 2 mm
    settle = int(10 * fs)  # two periods of the 0.2 Hz band edge
    assert np.max(np.abs(err[settle : int(20 * fs)])) < 5e-5
    assert np.max(np.abs(err[settle:-settle])) < 5e-5
    assert np.max(np.abs(err)) < 4e-3
    assert np.sqrt(np.mean(err**2)) < 3e-4


def test_integrate_twice_exact_polynomial():
    fs = 50.0
    t = np.arange(1000) / fs
    acc = np.cos(2 * np.pi * 0.8 * t)
    d = preprocess.integrate_twice(acc, fs, detrend_order=3)
    expected = preprocess.detrend(-np.cos(2 * np.pi * 0.8 * t) / (2 * np.pi * 0.8) ** 2, 3)
    assert np.max(np.abs(d - expected)) < 1e-4


def test_distance_from_speed():
    t = np.arange(0, 10, 0.01)
    v = 1.0 + 0.1 * t
    x = preprocess.distance_from_speed(t, v)
    assert x[0] == 0.0
    assert np.allclose(x, t + 0.05 * t**2, atol=1e-9)
    with pytest.raises(ValueError, match="negative"):
        preprocess.distance_from_speed(t, v - 2.0)
    with pytest.raises(ValueError, match="increasing"):
        preprocess.distance_from_speed(t[::-1], v)


def test_resample_to_distance_varying_speed_and_antialias():
    fs = 500.0
    t = np.arange(0, 60, 1 / fs)
    v = 1.0 + 0.5 * np.sin(2 * np.pi * t / 30)  # 0.5 .. 1.5 m/s
    x = preprocess.distance_from_speed(t, v)
    wavelength = 2.0
    short = 0.015  # far beyond the 0.05 m grid's Nyquist wavelength (0.1 m): must be removed
    sig = np.sin(2 * np.pi * x / wavelength) + 0.5 * np.sin(2 * np.pi * x / short)
    grid, out, info = preprocess.resample_to_distance(sig, x, 0.05)
    assert grid[0] == 0.0 and np.allclose(np.diff(grid), 0.05)
    assert grid[-1] <= x[-1] + 1e-9
    core = slice(50, -50)
    assert np.max(np.abs(out[core] - np.sin(2 * np.pi * grid[core] / wavelength))) < 0.02
    assert info.antialias_cutoff_cpm == pytest.approx(0.8 * 10.0)
    assert info.dropped_stationary_samples == 0


def test_resample_drops_stationary_samples():
    t = np.arange(0, 20, 0.01)
    v = np.where((t > 5) & (t < 6), 0.0, 1.0)
    x = preprocess.distance_from_speed(t, v)
    _, _, info = preprocess.resample_to_distance(np.sin(x), x, 0.05)
    assert info.dropped_stationary_samples > 90
    with pytest.raises(ValueError, match="too short"):
        preprocess.resample_to_distance(np.ones(10), np.linspace(0, 0.1, 10), 0.05)


def test_band_hz_from_cpm():
    out = preprocess.band_hz_from_cpm((0.05, 2.0), np.array([1.0, 2.0, 3.0]))
    assert out["band_hz_at_mean_speed"] == [pytest.approx(0.1), pytest.approx(4.0)]
    assert out["band_hz_at_min_speed"] == [0.05, 2.0]
