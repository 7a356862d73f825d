"""Roughness statistics from the spatial PSD: Welch PSD, C/W fit, ISO 8608 (docs/domain.md,
"Roughness statistics").

``G(n)`` is the one-sided displacement PSD in m³ (m² per cycle/m) over spatial frequency ``n``
in cycles/m. The power law ``G(n) = C n^-W`` is fitted by least squares on log10 G vs log10 n
over a stated band, on log-spaced band averages of the (already Welch-averaged) spectrum: the
spectrum is averaged *before* taking logarithms, because the log of a raw periodogram is biased
low by ~e^-γ, and the log-spaced bins stop the many high-frequency bins dominating the fit.

An *estimated* profile carries known distortions, which :func:`roughness` removes when told
about them: the band-pass it went through (``passband_cpm``: the filter's power response is
divided out and the fit stays where that response is at least ``passband_min_gain``, off the
band's edges) and its noise (``noise_psd``: the noise PSD is subtracted and the fit keeps only
the bins where the terrain's part is at least ``min_snr`` times the noise). The fit is weighted
least squares with each bin's variance from its equivalent degrees of freedom (Welch segments ×
averaged frequencies, corrected for the Hann window's correlations) and the noise level's
uncertainty; its covariance, widened by the reduced χ² when the spectrum departs from a power
law more than the scatter explains, gives the intervals of C, W and Gd(n0) and the
probability of the ISO class.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from scipy import optimize, signal, special

from effprof.preprocess import bandpass
from effprof.spectra import welch_rows

#: ISO 8608 reference spatial frequency, cycles/m
ISO_N0_CPM = 0.1
#: ISO 8608 classes and the geometric mean of Gd(n0) of each, m³
ISO_CLASS_MEANS_M3 = {
    "A": 16e-6,
    "B": 64e-6,
    "C": 256e-6,
    "D": 1024e-6,
    "E": 4096e-6,
    "F": 16384e-6,
    "G": 65536e-6,
    "H": 262144e-6,
}
DEFAULT_BAND_CPM = (0.05, 2.0)
#: minimum number of Welch segments (50 % overlap)
DEFAULT_MIN_SEGMENTS = 8
#: log-spaced bins per decade for the fit
DEFAULT_BINS_PER_DECADE = 10
#: the fit stays where the band-pass passes at least this share of the power
DEFAULT_PASSBAND_MIN_GAIN = 0.8
#: ... and where the terrain's PSD is at least this many times the noise PSD
DEFAULT_MIN_SNR = 1.0
#: coverage of the reported intervals
DEFAULT_CONFIDENCE = 0.9
#: fewest log bins a fit may use
MIN_FIT_BINS = 4


def _check_band(band: tuple[float, float], name: str = "band_cpm") -> tuple[float, float]:
    try:
        lo, hi = (float(b) for b in band)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high) in cycles/m, got {band!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise ValueError(f"{name} must satisfy 0 < low < high, got {band!r}")
    return lo, hi


def _check_profile(profile: np.ndarray, dx_m: float) -> tuple[np.ndarray, float]:
    arr = np.asarray(profile)
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"profile must be a real numeric array, got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    if arr.ndim != 1:
        raise ValueError(
            f"profile must be 1-D (samples on a uniform distance grid), got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError("profile contains NaN or inf")
    dx = float(dx_m)
    if not (math.isfinite(dx) and dx > 0):
        raise ValueError(f"dx_m must be a positive finite step in metres, got {dx_m!r}")
    return arr, dx


def segment_length(n_samples: int, min_segments: int = DEFAULT_MIN_SEGMENTS) -> int:
    """Longest Welch segment giving at least ``min_segments`` half-overlapping segments."""
    if min_segments < 1:
        raise ValueError(f"min_segments must be >= 1, got {min_segments}")
    # K segments of length L with 50 % overlap need (K + 1) L / 2 samples
    nperseg = int(2 * n_samples // (min_segments + 1))
    if nperseg < 16:
        raise ValueError(
            f"profile of {n_samples} samples is too short for {min_segments} Welch segments of "
            "at least 16 samples; use a longer record or a smaller grid step"
        )
    return nperseg


def welch_psd(
    profile: np.ndarray,
    dx_m: float,
    *,
    min_segments: int = DEFAULT_MIN_SEGMENTS,
    nperseg: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch PSD of a uniformly sampled profile.

    Hann window, 50 % overlap, linear detrend per segment, sampling rate 1/dx samples per metre.
    Returns ``(n_cpm, G_m3)`` without the zero-frequency bin.
    """
    arr, dx = _check_profile(profile, dx_m)
    if nperseg is None:
        nperseg = segment_length(arr.size, min_segments)
    elif not 16 <= int(nperseg) <= arr.size:
        raise ValueError(f"nperseg must be in 16..{arr.size}, got {nperseg}")
    nperseg = int(nperseg)
    n, g = signal.welch(
        arr,
        fs=1.0 / dx,
        window="hann",
        nperseg=nperseg,
        noverlap=nperseg // 2,
        detrend="linear",
        return_onesided=True,
        scaling="density",
    )
    return n[1:], g[1:]


def log_band_average(
    n: np.ndarray,
    G: np.ndarray,
    band: tuple[float, float],
    bins_per_decade: int = DEFAULT_BINS_PER_DECADE,
) -> tuple[np.ndarray, np.ndarray]:
    """Average ``G`` (linearly) in log-spaced bins of ``n`` inside ``band``.

    Returns the geometric-mean frequency of each non-empty bin and the mean PSD in it.
    """
    lo, hi = _check_band(band)
    n = np.asarray(n, dtype=float)
    G = np.asarray(G, dtype=float)
    inside = (n >= lo) & (n <= hi) & (G > 0)
    if np.count_nonzero(inside) < 2:
        raise ValueError(
            f"fewer than 2 PSD bins with positive power inside the band {lo:g}-{hi:g} cycles/m; "
            "use a longer record (finer frequency resolution) or a wider band"
        )
    n_in, g_in = n[inside], G[inside]
    n_edges = max(2, int(math.ceil(math.log10(hi / lo) * bins_per_decade)) + 1)
    edges = np.geomspace(lo, hi, n_edges)
    idx = np.clip(np.searchsorted(edges, n_in, side="right") - 1, 0, n_edges - 2)
    centres, means = [], []
    for b in range(n_edges - 1):
        sel = idx == b
        if np.any(sel):
            centres.append(math.exp(float(np.mean(np.log(n_in[sel])))))
            means.append(float(np.mean(g_in[sel])))
    return np.asarray(centres), np.asarray(means)


def fit_power_law(
    n: np.ndarray,
    G: np.ndarray,
    band: tuple[float, float] = DEFAULT_BAND_CPM,
    *,
    bins_per_decade: int = DEFAULT_BINS_PER_DECADE,
) -> tuple[float, float, float]:
    """Least-squares fit of ``G = C n^-W`` on log10 G vs log10 n over ``band`` (cycles/m).

    The fit uses log-spaced band averages (see :func:`log_band_average`). Returns ``(C, W, r2)``
    with C in m³ (the PSD at n = 1 cycle/m) and R² of the log-log fit.
    """
    nb, gb = log_band_average(n, G, band, bins_per_decade)
    if nb.size < 2:
        raise ValueError("the band holds fewer than 2 log-spaced bins; widen the band")
    xs, ys = np.log10(nb), np.log10(gb)
    slope, intercept = np.polyfit(xs, ys, 1)
    pred = intercept + slope * xs
    ss_res = float(np.sum((ys - pred) ** 2))
    ss_tot = float(np.sum((ys - ys.mean()) ** 2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan")
    return float(10.0**intercept), float(-slope), r2


def gd_n0_fixed_w(
    n: np.ndarray,
    G: np.ndarray,
    band: tuple[float, float] = DEFAULT_BAND_CPM,
    *,
    n0: float = ISO_N0_CPM,
    bins_per_decade: int = DEFAULT_BINS_PER_DECADE,
) -> float:
    """ISO 8608 Gd(n0) for w = 2: geometric mean of G(n) (n/n0)² over the band (band averages)."""
    nb, gb = log_band_average(n, G, band, bins_per_decade)
    return float(np.exp(np.mean(np.log(gb * (nb / n0) ** 2))))


def iso8608_class(gd_n0_m3: float) -> str:
    """ISO 8608 class A..H of Gd(n0) in m³ (limits at half/twice the class geometric means)."""
    g = float(gd_n0_m3)
    if not math.isfinite(g) or g <= 0:
        raise ValueError(f"Gd(n0) must be a positive finite value in m³, got {gd_n0_m3!r}")
    for letter, mean in ISO_CLASS_MEANS_M3.items():
        if letter != "H" and g < 2.0 * mean:
            return letter
    return "H"


@dataclass
class Roughness:
    """Roughness statistics of one profile (arrays are the full spectrum and the fitted bins)."""

    n_cpm: np.ndarray
    psd_m3: np.ndarray
    band_cpm: tuple[float, float]
    C_m3: float
    W: float
    r2: float
    Gd_n0_m3: float  # fixed w = 2 (ISO 8608 classification)
    iso_class: str
    Gd_n0_free_w_m3: float  # C n0^-W from the free-W fit
    iso_class_free_w: str
    rms_m: float
    fit_n_cpm: np.ndarray
    fit_psd_m3: np.ndarray
    rms_band_cpm: tuple[float, float] = DEFAULT_BAND_CPM
    n0_cpm: float = ISO_N0_CPM
    segment_length_m: float = float("nan")
    n_segments: int = 0
    warnings: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict[str, Any])
    fit_band_cpm: tuple[float, float] = DEFAULT_BAND_CPM
    confidence: float = DEFAULT_CONFIDENCE
    C_m3_ci: tuple[float, float] = (float("nan"), float("nan"))
    W_ci: tuple[float, float] = (float("nan"), float("nan"))
    Gd_n0_m3_ci: tuple[float, float] = (float("nan"), float("nan"))
    iso_class_probability: float = float("nan")
    iso_class_probabilities: dict[str, float] = field(default_factory=dict)
    psd_corrected_m3: np.ndarray | None = None
    noise_psd_m3: np.ndarray | None = None
    rms_uncorrected_m: float = float("nan")
    corrections: dict[str, Any] = field(default_factory=dict[str, Any])

    def summary(self) -> str:
        """RMS, fit C/W/R², ISO 8608 class in three lines (:mod:`effprof.summary`)."""
        from effprof.summary import roughness_summary

        return roughness_summary(self)

    def __repr__(self) -> str:
        from effprof.summary import roughness_repr

        return roughness_repr(self)

    def _repr_html_(self) -> str:
        from effprof.summary import roughness_html

        return roughness_html(self)

    def to_dict(self, include_spectrum: bool = True) -> dict[str, Any]:
        """JSON-friendly dict (floats and lists)."""
        out = {
            "band_cpm": list(self.band_cpm),
            "C_m3": self.C_m3,
            "C_1e-8_m3": self.C_m3 * 1e8,
            "W": self.W,
            "r2": self.r2,
            "n0_cpm": self.n0_cpm,
            "Gd_n0_m3": self.Gd_n0_m3,
            "iso_class": self.iso_class,
            "Gd_n0_free_w_m3": self.Gd_n0_free_w_m3,
            "iso_class_free_w": self.iso_class_free_w,
            "rms_m": self.rms_m,
            "rms_uncorrected_m": self.rms_uncorrected_m,
            "rms_band_cpm": list(self.rms_band_cpm),
            "fit_band_cpm": list(self.fit_band_cpm),
            "confidence": self.confidence,
            "C_m3_ci": list(self.C_m3_ci),
            "W_ci": list(self.W_ci),
            "Gd_n0_m3_ci": list(self.Gd_n0_m3_ci),
            "iso_class_probability": self.iso_class_probability,
            "iso_class_probabilities": dict(self.iso_class_probabilities),
            "corrections": dict(self.corrections),
            "segment_length_m": self.segment_length_m,
            "n_segments": self.n_segments,
            "fit_n_cpm": self.fit_n_cpm.tolist(),
            "fit_psd_m3": self.fit_psd_m3.tolist(),
            "warnings": list(self.warnings),
        }
        if include_spectrum:
            out["n_cpm"] = self.n_cpm.tolist()
            out["psd_m3"] = self.psd_m3.tolist()
            if self.psd_corrected_m3 is not None:
                out["psd_corrected_m3"] = self.psd_corrected_m3.tolist()
            if self.noise_psd_m3 is not None:
                out["noise_psd_m3"] = self.noise_psd_m3.tolist()
        out.update(self.extra)
        return out


def band_rms(
    profile: np.ndarray, dx_m: float, band_cpm: tuple[float, float], filter_order: int = 4
) -> float:
    """RMS of the profile after a zero-phase band-pass in ``band_cpm`` (cycles/m).

    When the upper edge reaches the grid's Nyquist wavenumber only a high-pass is applied.
    """
    arr, dx = _check_profile(profile, dx_m)
    lo, hi = _check_band(band_cpm)
    nyq = 0.5 / dx
    if hi >= nyq:
        from effprof.preprocess import highpass

        filtered = highpass(arr - arr.mean(), 1.0 / dx, lo, filter_order)
    else:
        filtered = bandpass(arr - arr.mean(), 1.0 / dx, (lo, hi), filter_order)
    return float(np.sqrt(np.mean(filtered**2)))


def passband_power(
    n_cpm: np.ndarray, dx_m: float, band_cpm: tuple[float, float], filter_order: int = 4
) -> np.ndarray:
    """Power response of the zero-phase Butterworth band-pass (``preprocess.bandpass``): |H|⁴."""
    lo, hi = _check_band(band_cpm, "passband_cpm")
    n = np.asarray(n_cpm, dtype=float)
    key = np.ascontiguousarray(n).tobytes()
    return cast("np.ndarray", _passband_power(filter_order, lo, hi, dx_m, key, n.shape).copy())


@functools.lru_cache(maxsize=64)
def _passband_power(
    filter_order: int, lo: float, hi: float, dx_m: float, n_bytes: bytes, shape: tuple[int, ...]
) -> np.ndarray:
    """:func:`passband_power`, once per filter and frequency grid: a long record's per-stretch
    fits ask for the same one hundreds of times (the stretches share their grid)."""
    sos = signal.butter(filter_order, (lo, hi), btype="bandpass", fs=1.0 / dx_m, output="sos")
    n = np.frombuffer(n_bytes, dtype=float).reshape(shape)
    _, h = signal.sosfreqz(sos, worN=n, fs=1.0 / dx_m)
    return cast("np.ndarray", np.abs(h) ** 4)


def welch_dof(n_segments: int) -> float:
    """Equivalent degrees of freedom of a Hann, 50 %-overlap Welch estimate at one frequency.

    ``2K / (1 + 2 ρ²)`` with ρ = 1/6, the correlation of half-overlapping Hann segments
    (Welch 1967), exact for K = 1.
    """
    k = max(int(n_segments), 1)
    return 2.0 * k / (1.0 + 2.0 * (1.0 / 36.0) * (k - 1) / k)


def band_average_dof(n_bins: int, segment_dof: float) -> float:
    """Degrees of freedom of the mean of ``n_bins`` adjacent Welch frequency bins.

    Hann-windowed bins are correlated: their periodogram values 4/9 with the neighbour and
    1/36 with the next (|Σw² e^{-2πi k n/L}|² / (Σw²)²).
    """
    m = max(int(n_bins), 1)
    rho = {1: 4.0 / 9.0, 2: 1.0 / 36.0}
    factor = 1.0 + sum(2.0 * (m - lag) / m * r for lag, r in rho.items() if lag < m)
    return segment_dof * m / factor


#: correlation of Hann-windowed periodogram values 1 and 2 frequency bins apart
_HANN_BIN_CORRELATION = (1.0, 4.0 / 9.0, 1.0 / 36.0)


@dataclass
class _Bins:
    n: np.ndarray  # geometric-mean frequency per log bin
    g: np.ndarray  # corrected mean PSD per bin
    cov_log10: np.ndarray  # covariance of log10 g between bins
    snr: np.ndarray  # terrain / noise per bin
    raw: np.ndarray  # mean of (PSD / pass-band power) per bin: terrain + noise
    noise: np.ndarray  # mean of (noise PSD / pass-band power) per bin
    dof: np.ndarray  # equivalent degrees of freedom of each bin's mean

    @property
    def var_log10(self) -> np.ndarray:
        return np.diag(self.cov_log10)


def _log_bins(
    n: np.ndarray,
    corrected: np.ndarray,
    raw: np.ndarray,
    noise: np.ndarray,
    gain: np.ndarray,
    band: tuple[float, float],
    bins_per_decade: int,
    segment_dof: float,
    noise_rel_se: float,
) -> _Bins:
    """Log-spaced band averages of the corrected PSD with the covariance of their logs.

    Welch values have relative variance 2/dof and, between frequency bins 1 and 2 apart,
    the Hann correlations; the noise level's error is common to every bin.
    """
    lo, hi = band
    inside = np.flatnonzero((n >= lo) & (n <= hi))
    n_edges = max(2, int(math.ceil(math.log10(hi / lo) * bins_per_decade)) + 1)
    edges = np.geomspace(lo, hi, n_edges)
    idx = np.clip(np.searchsorted(edges, n[inside], side="right") - 1, 0, n_edges - 2)
    groups = [inside[idx == b] for b in range(n_edges - 1)]
    groups = [g for g in groups if g.size]
    k = len(groups)
    scaled_raw = raw / gain  # what each Welch value contributes, on the corrected scale
    scaled_noise = noise / gain
    members = np.concatenate(groups) if groups else inside[:0]
    label = np.repeat(np.arange(k), [grp.size for grp in groups])
    weight = np.repeat([1.0 / grp.size for grp in groups], [grp.size for grp in groups])
    sd = scaled_raw[members] * math.sqrt(2.0 / segment_dof)  # chi-square: var = 2 mean² / dof
    cov = _banded_group_cov(members, label, weight * sd, k)
    noise_means = _group_sums(label, weight * scaled_noise[members], k)
    cov += noise_rel_se**2 * np.outer(noise_means, noise_means)
    g = _group_sums(label, weight * corrected[members], k)
    centres = np.array([math.exp(float(np.mean(np.log(n[grp])))) for grp in groups])
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(g > 0, 1.0 / (g * math.log(10.0)), np.inf)
        cov_log = cov * np.outer(scale, scale)
        snr = np.where(noise_means > 0, g / noise_means, np.inf)
    raw_means = _group_sums(label, weight * scaled_raw[members], k)
    dofs = np.array([band_average_dof(grp.size, segment_dof) for grp in groups])
    return _Bins(centres, g, cov_log, snr, raw_means, noise_means, dofs)


def _group_sums(label: np.ndarray, values: np.ndarray, k: int) -> np.ndarray:
    return np.bincount(label, weights=values, minlength=k)


def _banded_group_cov(
    members: np.ndarray, label: np.ndarray, wsd: np.ndarray, k: int
) -> np.ndarray:
    """``A (rho * sd sd') A'`` of the band averages without the Welch-bin x Welch-bin matrices:
    ``rho`` (the Hann correlations) is zero beyond 2 bins apart, so only those pairs add."""
    cov = np.zeros((k, k))
    order = np.argsort(members, kind="stable")
    sorted_members = members[order]
    for d, r in enumerate(_HANN_BIN_CORRELATION):
        if d >= sorted_members.size:
            break
        i, j = order[: -d or None], order[d:]
        pairs = sorted_members[d:] - sorted_members[: sorted_members.size - d] == d
        i, j = i[pairs], j[pairs]
        np.add.at(cov, (label[i], label[j]), r * wsd[i] * wsd[j])
        if d:
            np.add.at(cov, (label[j], label[i]), r * wsd[i] * wsd[j])
    return cov


def _usable_run(ok: np.ndarray) -> slice | None:
    """Longest run of consecutive True values (the fit band must be contiguous)."""
    best, start, best_span = None, None, 0
    for i, flag in enumerate(list(ok) + [False]):
        if flag and start is None:
            start = i
        elif not flag and start is not None:
            if i - start > best_span:
                best, best_span = slice(start, i), i - start
            start = None
    return best


def _class_probabilities(log_gd: float, se: float) -> dict[str, float]:
    """P(class) for log(Gd) ~ N(log_gd, se²) over the ISO 8608 classes."""
    out = {}
    letters = list(ISO_CLASS_MEANS_M3)
    for i, letter in enumerate(letters):
        mean = ISO_CLASS_MEANS_M3[letter]
        lo = -math.inf if i == 0 else math.log(mean / 2.0)
        hi = math.inf if letter == "H" else math.log(2.0 * mean)
        if se > 0:
            p = float(special.ndtr((hi - log_gd) / se) - special.ndtr((lo - log_gd) / se))
        else:
            p = 1.0 if lo <= log_gd < hi else 0.0
        if p >= 1e-3:
            out[letter] = p
    return out


def _fit_power_law_ml(
    xs: np.ndarray,
    ys: np.ndarray,
    cov_log: np.ndarray,
    raw: np.ndarray,
    noise: np.ndarray,
    dof: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, float]:
    """(log10 C, -W), their covariance and the reduced χ² of ``raw ≈ C n^-W + noise``.

    A generalised least-squares fit on log10 of the noise-corrected bins starts a maximum
    likelihood fit of the band averages themselves: each bin mean is its expectation
    ``μ = C n^-W + noise`` times χ²_dof/dof (Whittle likelihood on band averages), which
    keeps bins near the noise level from dominating through the log of a small difference.
    Covariance from the Fisher information; χ² is Pearson's (observed scatter vs model).
    """
    precision = np.linalg.pinv(cov_log + 1e-12 * np.eye(xs.size))
    design = np.column_stack([np.ones_like(xs), xs])
    cov_gls = np.linalg.inv(design.T @ precision @ design)
    start = cov_gls @ (design.T @ precision @ ys)
    n = 10.0**xs
    half_dof = 0.5 * dof

    def nll(theta: np.ndarray) -> float:
        mu = 10.0 ** theta[0] * n ** theta[1] + noise
        # array methods, not np.any/np.sum: the same reductions without their dispatch cost
        if (mu <= 0).any():
            return math.inf
        return float((half_dof * (np.log(mu) + raw / mu)).sum())

    result = optimize.minimize(
        nll, start, method="Nelder-Mead", options={"xatol": 1e-7, "fatol": 1e-10, "maxiter": 2000}
    )
    theta = result.x if np.all(np.isfinite(result.x)) and result.fun <= nll(start) else start
    # Fisher information of (log10 C, slope): E[d² nll] = Σ dof/2 (dμ/μ)²
    terrain = 10.0 ** theta[0] * n ** theta[1]
    mu = terrain + noise
    grad = np.column_stack([terrain, terrain * xs]) * (math.log(10.0) / mu)[:, None]
    fisher = grad.T @ (half_dof[:, None] * grad)
    try:
        cov = np.linalg.inv(fisher)
    except np.linalg.LinAlgError:
        cov = cov_gls
    pearson = float(np.sum(half_dof * (raw / mu - 1.0) ** 2))
    chi2_red = pearson / max(xs.size - 2, 1)
    return np.asarray(theta, dtype=float), cov, chi2_red


def roughness(
    profile: np.ndarray,
    dx_m: float,
    band_cpm: tuple[float, float] = DEFAULT_BAND_CPM,
    *,
    rms_band_cpm: tuple[float, float] | None = None,
    min_segments: int = DEFAULT_MIN_SEGMENTS,
    bins_per_decade: int = DEFAULT_BINS_PER_DECADE,
    filter_order: int = 4,
    passband_cpm: tuple[float, float] | None = None,
    passband_min_gain: float = DEFAULT_PASSBAND_MIN_GAIN,
    noise_psd: Callable[[np.ndarray], np.ndarray] | None = None,
    noise_rel_se: float = 0.0,
    min_snr: float = DEFAULT_MIN_SNR,
    confidence: float = DEFAULT_CONFIDENCE,
    noise_note: str = "",
    max_fit_cpm: float | None = None,
    max_fit_reason: str = "",
) -> Roughness:
    """All roughness statistics of a uniformly sampled profile (metres, step ``dx_m``).

    ``band_cpm`` is the band the fit may use; ``rms_band_cpm`` (default: the fit band) the
    band of the RMS. For an estimated profile: ``passband_cpm`` is the zero-phase band-pass
    (order ``filter_order``) it went through, ``noise_psd(n)`` the PSD (m³) of its noise as
    it is in ``profile`` (after every filter), ``noise_rel_se`` that noise level's relative
    standard error. The fit band actually used (``fit_band_cpm``) is the longest run of log
    bins inside ``band_cpm`` where the band-pass keeps at least ``passband_min_gain`` of the
    power and the noise-corrected PSD is at least ``min_snr`` times the noise. Intervals are
    ``confidence`` (two-sided) intervals. ``max_fit_cpm`` caps the fit band further (e.g.
    below the vehicle resonances an inverse filter only approximately undid; say why in
    ``max_fit_reason``).
    """
    arr, dx = _check_profile(profile, dx_m)
    band = _check_band(band_cpm)
    rms_band = band if rms_band_cpm is None else _check_band(rms_band_cpm, "rms_band_cpm")
    nperseg = segment_length(arr.size, min_segments)
    seg_len = nperseg * dx
    warnings = _resolution_warnings(seg_len, band, min_segments)
    n, G = welch_psd(arr, dx, nperseg=nperseg)
    n_segments = (arr.size - nperseg) // (nperseg - nperseg // 2) + 1
    return roughness_from_spectrum(
        n,
        G,
        dx,
        n_segments=int(n_segments),
        segment_length_m=seg_len,
        band_cpm=band,
        rms_m=band_rms(arr, dx, rms_band, filter_order),
        rms_band_cpm=rms_band,
        rms_band_filtered=True,
        bins_per_decade=bins_per_decade,
        filter_order=filter_order,
        passband_cpm=passband_cpm,
        passband_min_gain=passband_min_gain,
        noise_psd=noise_psd,
        noise_rel_se=noise_rel_se,
        min_snr=min_snr,
        confidence=confidence,
        noise_note=noise_note,
        max_fit_cpm=max_fit_cpm,
        max_fit_reason=max_fit_reason,
        warnings=warnings,
    )


def _resolution_warnings(seg_len: float, band: tuple[float, float], min_segments: int) -> list[str]:
    if 2.0 / seg_len <= band[0]:
        return []
    return [
        f"Welch segments of {seg_len:.3g} m give a resolution of {1 / seg_len:.3g} cycles/m, "
        f"coarse at the band's lower edge {band[0]:g} cycles/m; the lowest fitted bins are "
        f"uncertain (a record of at least {(min_segments + 1) / band[0]:.0f} m avoids this)"
    ]


def roughness_of_stretches(
    profiles: list[np.ndarray],
    dx_m: float,
    band_cpm: tuple[float, float] = DEFAULT_BAND_CPM,
    *,
    rms_band_cpm: tuple[float, float] | None = None,
    min_segments: int = DEFAULT_MIN_SEGMENTS,
    filter_order: int = 4,
    **fit_options: Any,
) -> list[Roughness | ValueError]:
    """:func:`roughness` of each of ``profiles`` (e.g. consecutive stretches of one track),
    or the ``ValueError`` it raises for that profile.

    The same numbers as calling :func:`roughness` on each up to rounding (and the fit's
    stopping tolerance); the Welch PSDs (:func:`effprof.spectra.welch_rows`) and the
    band-passed RMS of the profiles of one length are computed in one call over all of
    them. ``fit_options`` are those of :func:`roughness` after ``filter_order``.
    """
    band = _check_band(band_cpm)
    rms_band = band if rms_band_cpm is None else _check_band(rms_band_cpm, "rms_band_cpm")
    results: list[Roughness | ValueError | None] = [None] * len(profiles)
    by_length: dict[int, list[int]] = {}
    checked: list[np.ndarray] = []
    dx = float(dx_m)
    for i, profile in enumerate(profiles):
        try:
            arr, dx = _check_profile(profile, dx_m)
            segment_length(arr.size, min_segments)
        except ValueError as exc:
            results[i] = exc
            checked.append(np.empty(0))
            continue
        checked.append(arr)
        by_length.setdefault(arr.size, []).append(i)
    for size, rows in by_length.items():
        stack = np.stack([checked[i] for i in rows])
        nperseg = segment_length(size, min_segments)
        seg_len = nperseg * dx
        rms = _band_rms_rows(stack, dx, rms_band, filter_order)
        n, G = welch_rows(stack, 1.0 / dx, nperseg)
        n, G = n[1:], G[:, 1:]
        n_segments = (size - nperseg) // (nperseg - nperseg // 2) + 1
        for row, i in enumerate(rows):
            try:
                results[i] = roughness_from_spectrum(
                    n,
                    G[row],
                    dx,
                    n_segments=int(n_segments),
                    segment_length_m=seg_len,
                    band_cpm=band,
                    rms_m=float(rms[row]),
                    rms_band_cpm=rms_band,
                    rms_band_filtered=True,
                    filter_order=filter_order,
                    warnings=_resolution_warnings(seg_len, band, min_segments),
                    **fit_options,
                )
            except ValueError as exc:
                results[i] = exc
    return cast("list[Roughness | ValueError]", results)


def _band_rms_rows(
    rows: np.ndarray, dx: float, band_cpm: tuple[float, float], filter_order: int
) -> np.ndarray:
    """:func:`band_rms` of each row of a 2-D array (the zero-phase filter runs along rows)."""
    lo, hi = band_cpm
    centred = rows - rows.mean(axis=1, keepdims=True)
    if hi >= 0.5 / dx:
        from effprof.preprocess import highpass

        filtered = highpass(centred, 1.0 / dx, lo, filter_order)
    else:
        filtered = bandpass(centred, 1.0 / dx, (lo, hi), filter_order)
    return cast("np.ndarray", np.sqrt(np.mean(filtered**2, axis=1)))


def roughness_from_spectrum(
    n: np.ndarray,
    G: np.ndarray,
    dx_m: float,
    *,
    n_segments: int,
    segment_length_m: float,
    band_cpm: tuple[float, float],
    rms_m: float,
    rms_band_cpm: tuple[float, float],
    rms_band_filtered: bool = True,
    bins_per_decade: int = DEFAULT_BINS_PER_DECADE,
    filter_order: int = 4,
    passband_cpm: tuple[float, float] | None = None,
    passband_min_gain: float = DEFAULT_PASSBAND_MIN_GAIN,
    noise_psd: Callable[[np.ndarray], np.ndarray] | None = None,
    noise_rel_se: float = 0.0,
    min_snr: float = DEFAULT_MIN_SNR,
    confidence: float = DEFAULT_CONFIDENCE,
    noise_note: str = "",
    max_fit_cpm: float | None = None,
    max_fit_reason: str = "",
    warnings: list[str] | None = None,
) -> Roughness:
    """:func:`roughness` from a Welch spectrum already averaged (a stream's running PSD).

    ``n``, ``G``: the one-sided Welch PSD without the zero frequency, averaged over
    ``n_segments`` half-overlapping Hann segments of ``segment_length_m``; ``rms_m`` the
    profile's RMS in ``rms_band_cpm``, measured after a band-pass over that band when
    ``rms_band_filtered`` (as :func:`band_rms`), else of the profile as it is (the noise's
    share is then removed without that band-pass's response).
    """
    dx = float(dx_m)
    band = _check_band(band_cpm)
    rms_band = _check_band(rms_band_cpm, "rms_band_cpm")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    if not (math.isfinite(noise_rel_se) and noise_rel_se >= 0):
        raise ValueError(f"noise_rel_se must be >= 0, got {noise_rel_se!r}")
    nyq = 0.5 / dx
    if band[1] > nyq:
        raise ValueError(
            f"fit band upper edge {band[1]:g} cycles/m exceeds the grid's Nyquist wavenumber "
            f"{nyq:g} cycles/m (dx = {dx:g} m); use a smaller dx or a lower band edge"
        )
    warnings = [] if warnings is None else warnings
    n = np.asarray(n, dtype=float)
    G = np.asarray(G, dtype=float)
    seg_len = float(segment_length_m)
    gain = np.ones_like(n)
    if passband_cpm is not None:
        gain = passband_power(n, dx, passband_cpm, filter_order)
    noise = np.zeros_like(n)
    if noise_psd is not None:
        noise = np.asarray(noise_psd(n), dtype=float)
        if noise.shape != n.shape or not np.all(np.isfinite(noise)) or np.any(noise < 0):
            raise ValueError("noise_psd(n) must return one finite PSD value >= 0 per frequency")
    passes = gain >= passband_min_gain
    safe_gain = np.where(passes, gain, 1.0)
    corrected = np.where(passes, (G - noise) / safe_gain, 0.0)
    segment_dof = welch_dof(n_segments)
    bins = _log_bins(
        n, corrected, G, noise, safe_gain, band, bins_per_decade, segment_dof, noise_rel_se
    )
    # bins wholly inside the pass band; terrain dominating the noise
    lo_pass = float(n[passes].min()) if np.any(passes) else band[1]
    hi_pass = float(n[passes].max()) if np.any(passes) else band[0]
    bin_lo = bins.n * 10 ** (-0.5 / bins_per_decade)
    bin_hi = bins.n * 10 ** (0.5 / bins_per_decade)
    in_pass = (bin_lo >= lo_pass * 0.999) & (bin_hi <= hi_pass * 1.001)
    if max_fit_cpm is not None:
        capped = in_pass & (bin_hi <= max_fit_cpm)
        if np.count_nonzero(capped) >= MIN_FIT_BINS:
            in_pass = capped
        else:
            max_fit_reason += " (not applied: too few bins below it)"
    usable = in_pass & (bins.g > 0) & (bins.snr >= min_snr)
    run = _usable_run(usable)
    if run is None or run.stop - run.start < MIN_FIT_BINS:
        # too few bins where the terrain dominates: fit on what the pass band holds, say so
        warnings.append(
            "the estimate's noise dominates most of the band: C and W come from bins where the "
            "terrain does not clearly dominate and are unreliable"
        )
        run = _usable_run(in_pass & (bins.g > 0))
        if run is None or run.stop - run.start < 2:
            warnings.append(
                "no band where the noise-corrected PSD stays positive: C and W are those of "
                "the uncorrected (noise-inflated) spectrum"
            )
            bins = _log_bins(
                n,
                G / safe_gain,
                G,
                np.zeros_like(G),
                safe_gain,
                band,
                bins_per_decade,
                segment_dof,
                0.0,
            )
            run = _usable_run(in_pass[: bins.n.size] & (bins.g > 0)) or slice(0, bins.n.size)
    fit_n, fit_g = bins.n[run], bins.g[run]
    fit_cov = bins.cov_log10[run, run]
    if fit_n.size < 2 or np.any(fit_g <= 0):
        raise ValueError(
            f"fewer than 2 PSD bins with positive power inside the band {band[0]:g}-{band[1]:g} "
            "cycles/m; use a longer record (finer frequency resolution) or a wider band"
        )
    edges_lo = float(fit_n[0] * 10 ** (-0.5 / bins_per_decade))
    edges_hi = float(fit_n[-1] * 10 ** (0.5 / bins_per_decade))
    fit_band = (max(band[0], edges_lo), min(band[1], edges_hi))
    xs, ys = np.log10(fit_n), np.log10(fit_g)
    coef, cov, chi2_red = _fit_power_law_ml(
        xs, ys, fit_cov, bins.raw[run], bins.noise[run], bins.dof[run]
    )
    dof = max(xs.size - 2, 1)
    inflation = max(1.0, chi2_red)
    cov = cov * inflation
    # special.stdtrit / ndtri are what stats.t.ppf / stats.norm.ppf evaluate, without their
    # per-call argument handling
    quantile = float(
        special.stdtrit(dof, 0.5 + confidence / 2)
        if chi2_red > 1
        else special.ndtri(0.5 + confidence / 2)
    )
    intercept, slope = float(coef[0]), float(coef[1])
    se_a, se_b = math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1])
    C, W = 10.0**intercept, -slope
    resid = ys - (intercept + slope * xs)
    ss_tot = float(np.sum((ys - ys.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0 else float("nan")
    # ISO 8608, w = 2: geometric mean of G (n/n0)^2 over the fit bins
    log_gd_terms = np.log(fit_g * (fit_n / ISO_N0_CPM) ** 2)
    log_gd = float(np.mean(log_gd_terms))
    se_log_gd = math.sqrt(float(np.sum(fit_cov)) * math.log(10.0) ** 2 * inflation) / fit_n.size
    gd_fixed = math.exp(log_gd)
    gd_free = C * ISO_N0_CPM ** (-W)
    z_gd = float(special.ndtri(0.5 + confidence / 2))
    probs = _class_probabilities(log_gd, se_log_gd)
    iso = iso8608_class(gd_fixed)
    # RMS: the band-passed profile's, with the noise's share removed
    rms_raw = float(rms_m)
    rms = rms_raw
    if noise_psd is not None:
        rms_gain = (
            passband_power(n, dx, rms_band, filter_order)
            if rms_band_filtered and rms_band[1] < nyq
            else 1.0
        )
        noise_var = float(np.trapezoid(noise * rms_gain, n))
        rms = math.sqrt(max(rms_raw**2 - noise_var, 0.0))
    corrections = {
        "passband_cpm": list(passband_cpm) if passband_cpm is not None else None,
        "passband_divided": passband_cpm is not None,
        "noise_subtracted": noise_psd is not None,
        "noise_model": noise_note or ("given noise PSD" if noise_psd is not None else "none"),
        "noise_rel_se": noise_rel_se,
        "min_snr": min_snr,
        "fit_bins": int(fit_n.size),
        "welch_dof": segment_dof,
        "chi2_reduced": chi2_red,
        "snr_in_fit_band": [float(bins.snr[run].min()), float(bins.snr[run].max())],
        "max_fit_cpm": max_fit_cpm,
        "max_fit_reason": max_fit_reason or None,
    }
    return Roughness(
        n_cpm=n,
        psd_m3=G,
        band_cpm=band,
        C_m3=C,
        W=W,
        r2=r2,
        Gd_n0_m3=gd_fixed,
        iso_class=iso,
        Gd_n0_free_w_m3=gd_free,
        iso_class_free_w=iso8608_class(gd_free),
        rms_m=rms,
        fit_n_cpm=fit_n,
        fit_psd_m3=fit_g,
        rms_band_cpm=rms_band,
        segment_length_m=seg_len,
        n_segments=int(n_segments),
        warnings=warnings,
        fit_band_cpm=fit_band,
        confidence=confidence,
        C_m3_ci=(10.0 ** (intercept - quantile * se_a), 10.0 ** (intercept + quantile * se_a)),
        W_ci=(W - quantile * se_b, W + quantile * se_b),
        Gd_n0_m3_ci=(
            math.exp(log_gd - z_gd * se_log_gd),
            math.exp(log_gd + z_gd * se_log_gd),
        ),
        iso_class_probability=probs.get(iso, 0.0),
        iso_class_probabilities=probs,
        psd_corrected_m3=corrected if (noise_psd is not None or passband_cpm is not None) else None,
        noise_psd_m3=noise if noise_psd is not None else None,
        rms_uncorrected_m=rms_raw,
        corrections=corrections,
    )
