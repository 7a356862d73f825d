"""Tests of effprof.psd: Welch PSD, power-law fit, ISO 8608 classes, band RMS."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from effprof import psd


def power_law_profile(C, W, length_m, dx_m, seed=0, n_min=None):
    """Random-phase profile whose one-sided PSD is exactly C n^-W (optionally zero below n_min)."""
    rng = np.random.default_rng(seed)
    n_pts = int(round(length_m / dx_m))
    n = np.fft.rfftfreq(n_pts, dx_m)
    G = np.zeros_like(n)
    G[1:] = C * n[1:] ** (-W)
    if n_min is not None:
        G[n < n_min] = 0.0
    amp = np.sqrt(G * n[1] / 2.0) * n_pts
    spectrum = amp * np.exp(1j * rng.uniform(0, 2 * np.pi, n.size))
    spectrum[0] = 0.0
    return np.fft.irfft(spectrum, n_pts)


def test_welch_white_noise_level_and_segments():
    rng = np.random.default_rng(1)
    dx = 0.05
    sigma = 0.01
    z = rng.normal(0, sigma, 20000)
    n, G = psd.welch_psd(z, dx)
    # one-sided white PSD: variance / Nyquist = sigma² · 2 dx
    assert np.mean(G[5:-5]) == pytest.approx(sigma**2 * 2 * dx, rel=0.05)
    assert n[0] > 0 and n[-1] == pytest.approx(0.5 / dx)
    # Parseval: the integral of G equals the variance
    assert np.sum(G) * (n[1] - n[0]) == pytest.approx(sigma**2, rel=0.05)
    assert psd.segment_length(20000) == 4444


@pytest.mark.parametrize("C,W", [(1e-6, 1.8), (4.4e-6, 2.0), (2e-7, 2.6)])
def test_fit_recovers_C_and_W_within_5_percent(C, W):
    z = power_law_profile(C, W, 1500.0, 0.02, seed=3)
    r = psd.roughness(z, 0.02, (0.05, 2.0))
    assert r.C_m3 == pytest.approx(C, rel=0.05)
    assert r.W == pytest.approx(W, rel=0.05)
    assert r.r2 > 0.98
    assert r.band_cpm == (0.05, 2.0)
    assert r.n_segments >= 8
    assert r.Gd_n0_free_w_m3 == pytest.approx(r.C_m3 * 0.1 ** (-r.W))


def test_fit_on_exact_power_law_is_exact():
    n = np.linspace(0.01, 5, 2000)
    C, W, r2 = psd.fit_power_law(n, 3e-6 * n**-2.3, (0.05, 2.0))
    # averaging G linearly inside each 1/10-decade bin biases C up by ~1 % (Jensen), not W
    assert C == pytest.approx(3e-6, rel=0.02)
    assert W == pytest.approx(2.3, rel=1e-3)
    assert r2 == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("letter", list("ABCDEFGH"))
def test_iso_class_of_profile_generated_at_class_mean(letter):
    gd = psd.ISO_CLASS_MEANS_M3[letter]
    # ISO 8608 with w = 2: G(n) = Gd(n0) (n/n0)^-2 = Gd(n0) n0² n^-2
    z = power_law_profile(gd * 0.1**2, 2.0, 800.0, 0.05, seed=ord(letter))
    r = psd.roughness(z, 0.05)
    assert r.iso_class == letter
    assert r.iso_class_free_w == letter
    assert r.Gd_n0_m3 == pytest.approx(gd, rel=0.25)


def test_iso_class_limits():
    assert psd.iso8608_class(1e-9) == "A"  # A has no lower limit
    assert psd.iso8608_class(31.9e-6) == "A"
    assert psd.iso8608_class(32.1e-6) == "B"
    assert psd.iso8608_class(127e-6) == "B"
    assert psd.iso8608_class(129e-6) == "C"
    assert psd.iso8608_class(131071e-6) == "G"
    assert psd.iso8608_class(10.0) == "H"  # H has no upper limit
    with pytest.raises(ValueError, match="positive"):
        psd.iso8608_class(0.0)
    with pytest.raises(ValueError, match="positive"):
        psd.iso8608_class(float("nan"))


def test_gd_fixed_w_is_geometric_mean():
    n = np.geomspace(0.05, 2.0, 400)
    G = 1e-4 * (n / 0.1) ** -2
    assert psd.gd_n0_fixed_w(n, G) == pytest.approx(1e-4, rel=0.02)
    # exact when the band averages are of a flat G(n)(n/n0)² (w = 2 exactly)
    assert psd.gd_n0_fixed_w(n, 1e-4 * 0.01 / n**2 * (n * 0 + 1)) == pytest.approx(1e-4, rel=0.02)


def test_band_rms_of_sinusoids():
    dx = 0.02
    x = np.arange(50000) * dx
    inband = 0.01 * np.sin(2 * np.pi * 0.5 * x)
    outband = 0.05 * np.sin(2 * np.pi * 5.0 * x) + 0.05 * np.sin(2 * np.pi * 0.005 * x)
    rms = psd.band_rms(inband + outband, dx, (0.05, 2.0))
    assert rms == pytest.approx(0.01 / np.sqrt(2), rel=0.02)


def test_rms_band_reported_and_short_record_warns():
    z = power_law_profile(1e-6, 2.0, 100.0, 0.02)
    r = psd.roughness(z, 0.02, rms_band_cpm=(0.1, 1.0))
    assert r.rms_band_cpm == (0.1, 1.0)
    assert any("resolution" in w for w in r.warnings)
    d = r.to_dict()
    assert d["rms_band_cpm"] == [0.1, 1.0] and d["iso_class"] == r.iso_class


@pytest.mark.parametrize(
    "profile,dx,band,match",
    [
        (np.zeros((3, 3)), 0.02, (0.05, 2), "1-D"),
        (np.array([1.0, np.nan] * 500), 0.02, (0.05, 2), "NaN"),
        (np.ones(1000), -1.0, (0.05, 2), "dx_m"),
        (np.ones(1000), 0.02, (2.0, 0.05), "low < high"),
        (np.ones(1000), 0.5, (0.05, 2.0), "Nyquist"),
        (np.ones(50), 0.02, (0.05, 2.0), "too short"),
    ],
)
def test_bad_input(profile, dx, band, match):
    with pytest.raises(ValueError, match=match):
        psd.roughness(profile, dx, band)


def test_fit_needs_points_in_band():
    with pytest.raises(ValueError, match="band"):
        psd.fit_power_law(np.array([5.0, 6.0]), np.array([1.0, 1.0]), (0.05, 2.0))


@given(st.floats(1e-9, 1.0), st.floats(1.0001, 100.0))
def test_iso_class_monotone_property(gd, factor):
    classes = "ABCDEFGH"
    assert classes.index(psd.iso8608_class(gd)) <= classes.index(psd.iso8608_class(gd * factor))
