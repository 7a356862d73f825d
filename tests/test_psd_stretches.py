"""The per-50 m roughness's batched pieces against the plain computations they replace:
psd.roughness_of_stretches vs psd.roughness per stretch (errors included), spectra.welch_rows
vs scipy.signal.welch per row, and the log bins' banded covariance vs the dense matrices."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from effprof import psd, spectra

#: the likelihood fit (Nelder-Mead, xatol 1e-7 in log10 C and W) stops at a point that moves
#: by up to its tolerance when its inputs change by rounding
FIT_RTOL = 1e-6


def _noise_psd(n: np.ndarray) -> np.ndarray:
    return 1e-9 * np.asarray(n) ** -1.5


def _assert_close(got: object, want: object, path: str = "") -> None:
    if isinstance(want, dict):
        assert isinstance(got, dict) and set(got) == set(want), path
        for key in want:
            _assert_close(got[key], want[key], f"{path}.{key}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), path
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            _assert_close(g, w, f"{path}[{i}]")
    elif isinstance(want, float):
        assert isinstance(got, float), path
        assert (math.isnan(got) and math.isnan(want)) or got == pytest.approx(
            want, rel=FIT_RTOL, abs=1e-300
        ), path
    else:
        assert got == want, path


@pytest.mark.parametrize("with_noise", [False, True])
def test_stretches_equal_roughness_of_each(with_noise: bool) -> None:
    rng = np.random.default_rng(3)
    dx = 0.05
    # terrain-like (integrated) profiles: three of one length, one longer, one too short
    profiles = [np.cumsum(rng.standard_normal(m)) * 1e-3 for m in (1000, 1000, 1000, 1400, 20)]
    options = {
        "rms_band_cpm": (0.1, 4.0),
        "min_segments": 4,
        "passband_cpm": (0.1, 4.0),
        "noise_psd": _noise_psd if with_noise else None,
        "noise_rel_se": 0.1 if with_noise else 0.0,
    }
    batched = psd.roughness_of_stretches(profiles, dx, (0.1, 4.0), **options)
    assert len(batched) == len(profiles)
    for profile, got in zip(profiles, batched, strict=True):
        try:
            want = psd.roughness(profile, dx, (0.1, 4.0), **options)
        except ValueError as exc:
            assert isinstance(got, ValueError)
            assert str(got) == str(exc)
            continue
        assert isinstance(got, psd.Roughness)
        _assert_close(got.to_dict(), want.to_dict())


@pytest.mark.parametrize("nperseg", [64, 101])
def test_welch_rows_equal_scipy_per_row(nperseg: int) -> None:
    rng = np.random.default_rng(5)
    rows = np.cumsum(rng.standard_normal((6, 500)), axis=1) + np.arange(500) * 0.3
    f, got = spectra.welch_rows(rows, 20.0, nperseg)
    for row, pxx in zip(rows, got, strict=True):
        f_ref, ref = signal.welch(row, fs=20.0, nperseg=nperseg, detrend="linear")
        np.testing.assert_array_equal(f, f_ref)
        np.testing.assert_allclose(pxx, ref, rtol=1e-9, atol=1e-12 * ref.max())


def test_log_bins_covariance_equals_dense_matrices() -> None:
    rng = np.random.default_rng(7)
    n = np.linspace(0.01, 5.0, 3000)
    raw = n**-2.0 * rng.chisquare(8, n.size) / 8
    noise = np.full_like(n, 1e-2)
    gain = np.clip(n, 0.5, 1.0)
    corrected = (raw - noise) / gain
    bins = psd._log_bins(n, corrected, raw, noise, gain, (0.05, 2.0), 10, 8.0, 0.1)
    # the dense formulation: membership matrix A, Welch-bin covariance rho * sd sd'
    inside = np.flatnonzero((n >= 0.05) & (n <= 2.0))
    edges = np.geomspace(0.05, 2.0, int(math.ceil(math.log10(2.0 / 0.05) * 10)) + 1)
    idx = np.clip(np.searchsorted(edges, n[inside], side="right") - 1, 0, edges.size - 2)
    used = np.unique(idx)
    A = np.array([(idx == b) / np.count_nonzero(idx == b) for b in used])
    lag = np.abs(np.subtract.outer(inside, inside))
    rho = np.select([lag == 0, lag == 1, lag == 2], [1.0, 4.0 / 9.0, 1.0 / 36.0], 0.0)
    sd = raw[inside] / gain[inside] * math.sqrt(2.0 / 8.0)
    noise_means = A @ (noise / gain)[inside]
    cov = A @ (rho * np.outer(sd, sd)) @ A.T + 0.01 * np.outer(noise_means, noise_means)
    g = A @ corrected[inside]
    np.testing.assert_allclose(bins.g, g, rtol=1e-12)
    np.testing.assert_allclose(bins.noise, noise_means, rtol=1e-12)
    np.testing.assert_allclose(bins.raw, A @ (raw / gain)[inside], rtol=1e-12)
    scale = 1.0 / (g * math.log(10.0))
    np.testing.assert_allclose(bins.cov_log10, cov * np.outer(scale, scale), rtol=1e-12)
