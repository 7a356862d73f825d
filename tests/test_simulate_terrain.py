"""Terrain synthesis: spectrum, coherence, amplitude distribution, reproducibility."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal, stats

from effprof.simulate.terrain import (
    ISO8608_CLASS_MEANS_M3,
    TerrainSpec,
    coherence_function,
    roughness_summary,
    synthesize_terrain,
    tanh_excess_kurtosis,
)

DX = 0.02


def _fit_psd(z: np.ndarray, dx: float, band=(0.05, 2.0)) -> tuple[float, float]:
    """Welch on the distance grid, log-binned averages (before logs), least squares in log-log."""
    n, g = signal.welch(z, fs=1.0 / dx, nperseg=int(50 / dx), detrend="linear")
    edges = np.geomspace(*band, 13)
    centres, means = [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = (n >= a) & (n < b)
        centres.append(np.exp(np.mean(np.log(n[sel]))))
        means.append(np.mean(g[sel]))
    slope, intercept = np.polyfit(np.log10(centres), np.log10(means), 1)
    return 10.0**intercept, -slope


@pytest.mark.parametrize("kurt", [0.0, -0.8])
def test_psd_has_requested_c_and_w_per_track(kurt):
    spec = TerrainSpec(C_m3=(1182e-8, 400e-8), W=(1.78, 2.3), excess_kurtosis=kurt)
    terrain = synthesize_terrain(spec, 600.0, dx_m=DX, seed=3)
    for z, c_want, w_want in zip(terrain.tracks, spec.C_pair, spec.W_pair, strict=True):
        c_got, w_got = _fit_psd(z, DX)
        assert abs(c_got / c_want - 1) < 0.10, (c_got, c_want)
        assert abs(w_got / w_want - 1) < 0.10, (w_got, w_want)


def test_roughness_summary_agrees_with_independent_fit():
    spec = TerrainSpec(C_m3=2e-6, W=2.1)
    z = synthesize_terrain(spec, 400.0, dx_m=DX, seed=1).left_m
    summary = roughness_summary(z, DX)
    c_ref, w_ref = _fit_psd(z, DX)
    assert abs(summary["C_m3"] / c_ref - 1) < 0.1
    assert abs(summary["W"] - w_ref) < 0.1
    assert summary["r2"] > 0.98
    # band RMS from the PSD equals the variance of the analytic spectrum over the band
    analytic = np.sqrt(2e-6 * (0.05**-1.1 - 2.0**-1.1) / 1.1)
    assert abs(summary["rms_band_m"] / analytic - 1) < 0.1


def test_iso8608_class_geometry():
    assert ISO8608_CLASS_MEANS_M3["A"] == pytest.approx(16e-6)
    assert ISO8608_CLASS_MEANS_M3["H"] == pytest.approx(262144e-6)
    spec = TerrainSpec.from_iso8608("c")
    assert spec.W_pair == (2.0, 2.0)
    # Gd(n0) = C n0^-W must be the class mean 256e-6 m³
    assert spec.C_pair[0] * 0.1**-2 == pytest.approx(256e-6)
    z = synthesize_terrain(spec, 400.0, dx_m=DX, seed=0).left_m
    c_got, w_got = _fit_psd(z, DX)
    gd_n0 = c_got * 0.1**-w_got
    assert 128e-6 < gd_n0 < 512e-6  # inside class C limits
    with pytest.raises(ValueError, match="A..H"):
        TerrainSpec.from_iso8608("Z")


@pytest.mark.parametrize("model", ["isotropic", "exponential"])
def test_coherence_matches_model_at_long_and_short_wavelengths(model):
    spec = TerrainSpec(C_m3=1e-5, W=2.0, coherence=model, coherence_cutoff_cpm=0.3)
    dx = 0.05
    terrain = synthesize_terrain(spec, 4000.0, dx_m=dx, seed=11)
    f, coh = signal.coherence(terrain.left_m, terrain.right_m, fs=1 / dx, nperseg=int(50 / dx))
    long_band = (f >= 0.03) & (f <= 0.06)
    short_band = (f >= 1.0) & (f <= 2.0)
    want_long = np.mean(spec.coherence_msc(f[long_band]))
    assert want_long > 0.6  # long waves are shared by both tracks
    assert abs(np.mean(coh[long_band]) - want_long) < 0.1
    # short waves independent: estimator bias ~ 1/segments (~0.03 here)
    assert np.mean(coh[short_band]) < 0.08
    assert np.mean(spec.coherence_msc(f[short_band])) < 0.01


def test_coherence_extremes_and_isotropic_limit():
    n = np.array([0.0, 1e-4, 0.05, 1.0])
    iso = coherence_function(n, "isotropic", track_width_m=1.8, waviness=2.0)
    assert iso[0] == 1.0 and iso[1] == pytest.approx(1.0, abs=1e-3)
    assert np.all(np.diff(iso) <= 0)
    # ν = 1: ρ = x K1(x)
    from scipy.special import k1

    x = 2 * np.pi * 0.05 * 1.8
    assert iso[2] == pytest.approx((x * k1(x)) ** 2, rel=1e-9)
    assert np.all(coherence_function(n, "none") == 0)
    assert np.all(coherence_function(n, "full") == 1)
    full = synthesize_terrain(TerrainSpec(coherence="full"), 100.0, dx_m=DX, seed=2)
    np.testing.assert_allclose(full.left_m, full.right_m, atol=1e-15)
    with pytest.raises(ValueError, match="coherence model"):
        coherence_function(n, "gaussian")


def test_sub_gaussian_amplitudes_when_asked():
    for seed in (0, 1, 2):
        kw = dict(C_m3=1e-5, W=1.8, coherence="none")
        gauss = synthesize_terrain(TerrainSpec(**kw), 300.0, dx_m=DX, seed=seed)
        sub = synthesize_terrain(TerrainSpec(**kw, excess_kurtosis=-1.0), 300.0, dx_m=DX, seed=seed)
        for track in (0, 1):
            k_sub = stats.kurtosis(sub.tracks[track])
            assert k_sub < -0.5
            assert k_sub < stats.kurtosis(gauss.tracks[track])


def test_tanh_kurtosis_inverse():
    assert tanh_excess_kurtosis(0.0) == pytest.approx(0.0, abs=1e-9)
    values = [tanh_excess_kurtosis(s) for s in (0.2, 0.5, 1.0, 2.0)]
    assert all(a > b for a, b in zip(values, values[1:], strict=False))  # monotone
    assert values[-1] < -1.0


def test_reproducible_by_seed_and_seed_matters():
    spec = TerrainSpec(C_m3=1e-5, W=2.0, excess_kurtosis=-0.5)
    a = synthesize_terrain(spec, 120.0, dx_m=DX, seed=42)
    b = synthesize_terrain(spec, 120.0, dx_m=DX, seed=42)
    c = synthesize_terrain(spec, 120.0, dx_m=DX, seed=43)
    np.testing.assert_array_equal(a.tracks, b.tracks)
    assert not np.allclose(a.tracks, c.tracks)
    assert a.x_m[0] == 0.0 and np.allclose(np.diff(a.x_m), DX)
    assert abs(np.mean(a.left_m)) < 1e-12  # mean-free


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(C_m3=-1e-6), "C_m3"),
        (dict(C_m3=(1e-6, float("nan"))), "C_m3"),
        (dict(C_m3=(1e-6, 1e-6, 1e-6)), "pair"),
        (dict(W=0.1), "W"),
        (dict(n_low_cpm=0.0), "n_low_cpm"),
        (dict(excess_kurtosis=0.5), "excess_kurtosis"),
        (dict(coherence="wavy"), "coherence"),
        (dict(track_width_m=-1.0), "track_width_m"),
    ],
)
def test_bad_spec_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TerrainSpec(**kwargs)


def test_bad_synthesis_arguments_raise():
    spec = TerrainSpec()
    with pytest.raises(ValueError, match="length_m"):
        synthesize_terrain(spec, 0.5, dx_m=DX)
    with pytest.raises(ValueError, match="dx_m"):
        synthesize_terrain(spec, 100.0, dx_m=0.0)
    with pytest.raises(TypeError, match="TerrainSpec"):
        synthesize_terrain({"C_m3": 1e-6}, 100.0)
    with pytest.raises(ValueError, match="NaN"):
        roughness_summary(np.full(1000, np.nan), DX)
    with pytest.raises(ValueError, match="1-D"):
        roughness_summary(np.zeros((2, 1000)), DX)


def test_band_limited_component_is_sub_gaussian_when_asked():
    band = (0.05, 2.0)
    spec = TerrainSpec(C_m3=1e-5, W=1.9, excess_kurtosis=-0.8, kurtosis_band_cpm=band)
    plain = TerrainSpec(C_m3=1e-5, W=1.9, excess_kurtosis=-0.8)
    sos = signal.butter(4, band, btype="band", fs=1 / DX, output="sos")
    for seed in (0, 1):
        banded = synthesize_terrain(spec, 300.0, dx_m=DX, seed=seed)
        for z in banded.tracks:
            assert stats.kurtosis(signal.sosfiltfilt(sos, z)) < -0.4
            assert stats.kurtosis(z) < 0
            c_got, w_got = _fit_psd(z, DX)
            assert abs(c_got / 1e-5 - 1) < 0.1 and abs(w_got / 1.9 - 1) < 0.1
    # without the band option the in-band part is left close to Gaussian
    broad = synthesize_terrain(plain, 300.0, dx_m=DX, seed=0)
    k_broad = stats.kurtosis(signal.sosfiltfilt(sos, broad.left_m))
    k_band = stats.kurtosis(
        signal.sosfiltfilt(sos, synthesize_terrain(spec, 300.0, dx_m=DX, seed=0).left_m)
    )
    assert k_band < k_broad
    with pytest.raises(ValueError, match="kurtosis_band_cpm"):
        TerrainSpec(kurtosis_band_cpm=(2.0, 0.05))
