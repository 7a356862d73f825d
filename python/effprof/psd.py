"""Roughness statistics from the spatial PSD (domain.md §4): Welch PSD, C/W fit, ISO 8608.

``G(n)`` is the one-sided displacement PSD in m³ (m² per cycle/m) over spatial frequency ``n``
in cycles/m. The power law ``G(n) = C n^-W`` is fitted by least squares on log10 G vs log10 n
over a stated band, on log-spaced band averages of the (already Welch-averaged) spectrum: the
spectrum is averaged *before* taking logarithms, because the log of a raw periodogram is biased
low by ~e^-γ, and the log-spaced bins stop the many high-frequency bins dominating the fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from effprof.preprocess import bandpass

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
    extra: dict = field(default_factory=dict)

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

    def to_dict(self, include_spectrum: bool = True) -> dict:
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
            "rms_band_cpm": list(self.rms_band_cpm),
            "segment_length_m": self.segment_length_m,
            "n_segments": self.n_segments,
            "fit_n_cpm": self.fit_n_cpm.tolist(),
            "fit_psd_m3": self.fit_psd_m3.tolist(),
            "warnings": list(self.warnings),
        }
        if include_spectrum:
            out["n_cpm"] = self.n_cpm.tolist()
            out["psd_m3"] = self.psd_m3.tolist()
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


def roughness(
    profile: np.ndarray,
    dx_m: float,
    band_cpm: tuple[float, float] = DEFAULT_BAND_CPM,
    *,
    rms_band_cpm: tuple[float, float] | None = None,
    min_segments: int = DEFAULT_MIN_SEGMENTS,
    bins_per_decade: int = DEFAULT_BINS_PER_DECADE,
    filter_order: int = 4,
) -> Roughness:
    """All roughness statistics of a uniformly sampled profile (metres, step ``dx_m``).

    ``band_cpm`` is the fit band; ``rms_band_cpm`` (default: the fit band) the band of the RMS.
    """
    arr, dx = _check_profile(profile, dx_m)
    band = _check_band(band_cpm)
    rms_band = band if rms_band_cpm is None else _check_band(rms_band_cpm, "rms_band_cpm")
    nyq = 0.5 / dx
    if band[1] > nyq:
        raise ValueError(
            f"fit band upper edge {band[1]:g} cycles/m exceeds the grid's Nyquist wavenumber "
            f"{nyq:g} cycles/m (dx = {dx:g} m); use a smaller dx or a lower band edge"
        )
    nperseg = segment_length(arr.size, min_segments)
    seg_len = nperseg * dx
    warnings = []
    if 2.0 / seg_len > band[0]:
        warnings.append(
            f"Welch segments of {seg_len:.3g} m give a resolution of {1 / seg_len:.3g} cycles/m, "
            f"coarse at the band's lower edge {band[0]:g} cycles/m; the lowest fitted bins are "
            f"uncertain (a record of at least {(min_segments + 1) / band[0]:.0f} m avoids this)"
        )
    n, G = welch_psd(arr, dx, nperseg=nperseg)
    C, W, r2 = fit_power_law(n, G, band, bins_per_decade=bins_per_decade)
    fit_n, fit_g = log_band_average(n, G, band, bins_per_decade)
    gd_fixed = gd_n0_fixed_w(n, G, band, bins_per_decade=bins_per_decade)
    gd_free = C * ISO_N0_CPM ** (-W)
    n_segments = (arr.size - nperseg) // (nperseg - nperseg // 2) + 1
    return Roughness(
        n_cpm=n,
        psd_m3=G,
        band_cpm=band,
        C_m3=C,
        W=W,
        r2=r2,
        Gd_n0_m3=gd_fixed,
        iso_class=iso8608_class(gd_fixed),
        Gd_n0_free_w_m3=gd_free,
        iso_class_free_w=iso8608_class(gd_free),
        rms_m=band_rms(arr, dx, rms_band, filter_order),
        fit_n_cpm=fit_n,
        fit_psd_m3=fit_g,
        rms_band_cpm=rms_band,
        segment_length_m=seg_len,
        n_segments=int(n_segments),
        warnings=warnings,
    )
