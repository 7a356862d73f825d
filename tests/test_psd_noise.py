"""Noise-corrected roughness: recovery of C/W under known noise, fit band, interval coverage.

Cheap by design: Gaussian profiles with a known power-law PSD plus double-integrated white
accelerometer noise of known level, band-passed like the pipeline's displacements; no vehicle
simulation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from effprof import preprocess, psd

DX = 0.02
BAND = (0.05, 2.0)


def _gaussian(rng: np.random.Generator, n_points: int, psd_of) -> np.ndarray:
    """A Gaussian process with one-sided PSD ``psd_of(n)`` (random amplitudes and phases)."""
    n = np.fft.rfftfreq(n_points, DX)
    g = np.zeros_like(n)
    g[1:] = psd_of(n[1:])
    amplitude = np.sqrt(g * n_points / (4 * DX))
    spectrum = amplitude * (rng.standard_normal(n.size) + 1j * rng.standard_normal(n.size))
    spectrum[0] = spectrum[-1] = 0.0
    return np.fft.irfft(spectrum, n_points)


def _case(
    seed: int,
    *,
    W: float,
    rms_m: float,
    speed_mps: float,
    accel_noise: float,
    length_m: float = 200.0,
    return_truth: bool = False,
):
    rng = np.random.default_rng(seed)
    nn = np.geomspace(*BAND, 400)
    C = rms_m**2 / np.trapezoid(nn**-W, nn)

    def terrain(n):
        return C * n**-W * np.where(n < 0.01, (n / 0.01) ** 4, 1.0)

    def noise(n):
        return accel_noise**2 * speed_mps / (2 * math.pi * n * speed_mps) ** 4

    n_points = int(length_m / DX)
    z = _gaussian(rng, n_points, terrain)
    y = preprocess.bandpass(z + _gaussian(rng, n_points, noise), 1 / DX, BAND, 4)

    def noise_after_filter(n):
        return noise(n) * psd.passband_power(n, DX, BAND)

    if return_truth:
        return y, C, noise_after_filter, preprocess.bandpass(z, 1 / DX, BAND, 4)
    return y, C, noise_after_filter


@pytest.mark.parametrize(
    ("W", "speed", "sigma"),
    [(1.5, 1.5, 0.02), (2.0, 2.0, 0.01), (3.3, 2.0, 0.01), (3.5, 2.8, 0.02)],
)
def test_noise_corrected_fit_recovers_C_and_W(W, speed, sigma):
    """Against the truth's C/W computed the same way (same band, same band-pass correction)."""
    for seed in range(3):
        y, C, noise, truth = _case(
            seed, W=W, rms_m=0.008, speed_mps=speed, accel_noise=sigma, return_truth=True
        )
        r = psd.roughness(y, DX, BAND, passband_cpm=BAND, noise_psd=noise)
        assert not r.warnings
        # inside the band-pass, off its edges (the filter keeps >= 80 % of the power there)
        lo, hi = r.fit_band_cpm
        assert BAND[0] * 1.25 < lo < hi < BAND[1] / 1.25
        t = psd.roughness(truth, DX, r.fit_band_cpm, passband_cpm=BAND)
        assert abs(r.W - t.W) <= 0.15
        assert 1 / 1.3 <= r.C_m3 / t.C_m3 <= 1.3
        # and the truth's own fit scatters around the population values as its interval says
        assert abs(t.W - W) < 3 * (t.W_ci[1] - t.W_ci[0])


def test_uncorrected_fit_is_biased_by_the_noise():
    y, C, noise, truth = _case(
        1, W=2.5, rms_m=0.008, speed_mps=1.0, accel_noise=0.02, length_m=400, return_truth=True
    )
    corrected = psd.roughness(y, DX, BAND, passband_cpm=BAND, noise_psd=noise)
    plain = psd.roughness(y, DX, BAND)
    t = psd.roughness(truth, DX, corrected.fit_band_cpm, passband_cpm=BAND)
    assert abs(corrected.W - t.W) < 0.15
    # double-integrated noise (~n^-4) steepens the plain fit at the low end
    assert plain.W > t.W + 0.3
    assert corrected.rms_m < corrected.rms_uncorrected_m
    assert corrected.corrections["noise_subtracted"] and corrected.corrections["passband_divided"]


def test_noise_dominated_band_is_left_out_and_said():
    y, _, noise = _case(1, W=2.0, rms_m=0.008, speed_mps=0.7, accel_noise=0.01)
    r = psd.roughness(y, DX, BAND, passband_cpm=BAND, noise_psd=noise)
    assert r.fit_band_cpm[0] > 0.15 and not r.warnings  # long waves buried in integrated noise
    assert r.corrections["snr_in_fit_band"][0] >= 1.0
    with pytest.raises(ValueError, match="noise_psd"):
        psd.roughness(y, DX, BAND, noise_psd=lambda n: -np.ones_like(n))


def test_iso_class_probability_at_a_boundary():
    probs = psd._class_probabilities(math.log(2 * 256e-6), 0.2)  # C/D boundary
    assert set(probs) == {"C", "D"} and probs["C"] == pytest.approx(0.5, abs=1e-6)
    assert sum(psd._class_probabilities(math.log(1e-4), 0.5).values()) == pytest.approx(1, 1e-3)


@pytest.mark.slow
def test_interval_coverage_on_200_seeds():
    """90 % intervals of C, W and Gd(n0) contain the truth in 85-95 % of 200 runs."""
    hits = {"C": 0, "W": 0, "Gd": 0}
    runs = 200
    for seed in range(runs):
        rng = np.random.default_rng(10_000 + seed)
        W = float(rng.uniform(1.5, 3.5))
        y, C, noise = _case(
            seed,
            W=W,
            rms_m=float(rng.uniform(0.003, 0.02)),
            speed_mps=float(rng.uniform(0.55, 2.8)),
            accel_noise=float(rng.uniform(0.005, 0.05)),
        )
        r = psd.roughness(y, DX, BAND, passband_cpm=BAND, noise_psd=noise, noise_rel_se=0.0)
        hits["C"] += r.C_m3_ci[0] <= C <= r.C_m3_ci[1]
        hits["W"] += r.W_ci[0] <= W <= r.W_ci[1]
        # Gd(n0) with w = 2: the geometric mean of G (n/n0)^2 over the fit bins, of the truth
        nb = r.fit_n_cpm
        gd_true = math.exp(float(np.mean(np.log(C * nb**-W * (nb / psd.ISO_N0_CPM) ** 2))))
        hits["Gd"] += r.Gd_n0_m3_ci[0] <= gd_true <= r.Gd_n0_m3_ci[1]
    coverage = {k: v / runs for k, v in hits.items()}
    assert all(0.85 <= c <= 0.95 for c in coverage.values()), coverage
