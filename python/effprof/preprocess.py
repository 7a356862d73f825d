"""Preprocessing: detrending, zero-phase filters, double integration, time -> distance.

Conventions: signals are float64 arrays, one channel per row for 2-D input, samples along the
last axis. Frequencies are in Hz for time-domain signals and in cycles/m for signals on a
distance grid; the functions only see "samples per unit" (``fs``) and "cycles per unit".

Double integration follows docs/domain.md ("From accelerations to displacements"): exact
cumulative (trapezoidal) integration twice, removal of a low-order polynomial trend, then a
zero-phase band-pass. High-pass filtering between the integration stages or dividing by -omega^2
over a finite record produces large transients at the record ends, so neither is done here.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass
from typing import Any, cast

import numpy as np
from scipy import integrate, signal

#: default number of periods of the lowest pass-band frequency used as filter padding
DEFAULT_PAD_PERIODS = 2.0
#: anti-alias low-pass edge as a fraction of the target grid's Nyquist frequency
DEFAULT_ANTIALIAS_FRACTION = 0.8


def _as_signal(x: np.ndarray, name: str = "signal", min_samples: int = 8) -> np.ndarray:
    """Validate a 1-D or 2-D real array of finite samples; return it as float64."""
    arr = np.asarray(x)
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"{name} must be a real numeric array, got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    if arr.ndim not in (1, 2):
        raise ValueError(
            f"{name} must be 1-D (samples) or 2-D (channels x samples), got {arr.shape}"
        )
    if arr.shape[-1] < min_samples:
        raise ValueError(f"{name} has {arr.shape[-1]} samples; at least {min_samples} are needed")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(
            f"{name} contains NaN or inf (first at index {tuple(int(i) for i in bad)})"
        )
    return arr


def _check_positive(value: float, name: str) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return value


def detrend(x: np.ndarray, order: int = 1, *, abscissa: np.ndarray | None = None) -> np.ndarray:
    """Remove a least-squares polynomial trend of degree ``order`` along the last axis.

    A Legendre basis on [-1, 1] keeps the fit well conditioned for long records and high
    orders. ``order=0`` removes the mean. ``abscissa`` (one increasing value per sample, e.g.
    the sample times of a signal on a distance grid): the trend is a polynomial in it instead
    of in the sample index.
    """
    arr = _as_signal(x, "x", min_samples=2)
    if not isinstance(order, (int, np.integer)) or order < 0:
        raise ValueError(f"detrend order must be a non-negative integer, got {order!r}")
    n = arr.shape[-1]
    if order >= n:
        raise ValueError(f"detrend order {order} needs more than {order} samples, got {n}")
    if abscissa is None:
        u = np.linspace(-1.0, 1.0, n)
    else:
        t = np.asarray(abscissa, dtype=float)
        if t.shape != (n,) or not np.all(np.isfinite(t)) or not t[-1] > t[0]:
            raise ValueError(f"abscissa must be {n} finite increasing values, got {t.shape}")
        u = 2.0 * (t - t[0]) / (t[-1] - t[0]) - 1.0
    return _remove_trend(arr, u, int(order), in_place=False)


def _remove_trend(arr: np.ndarray, u: np.ndarray, order: int, *, in_place: bool) -> np.ndarray:
    """``arr`` minus its least-squares Legendre trend in ``u`` (in ``arr`` itself when
    ``in_place``: a long record's stage then holds no second copy of it)."""
    n = arr.shape[-1]
    basis = np.polynomial.legendre.legvander(u, order)  # (n, order+1)
    del u
    flat = arr.reshape(-1, n)
    coef, *_ = np.linalg.lstsq(basis, flat.T, rcond=None)
    trend = (basis @ coef).T
    del basis
    if in_place and np.may_share_memory(flat, arr):  # a view of arr (not a reshaped copy)
        flat -= trend
        return arr
    return cast("np.ndarray", (flat - trend).reshape(arr.shape))


def butter_sos(kind: str, cutoff: Any, fs: float, order: int = 4) -> np.ndarray:
    """Butterworth filter in second-order sections.

    ``kind`` is "lowpass", "highpass" (``cutoff`` a float) or "bandpass" (``cutoff`` a pair),
    in the same units as ``fs`` (Hz, or cycles/m with ``fs`` in samples/m).
    """
    fs = _check_positive(fs, "fs")
    if kind not in ("lowpass", "highpass", "bandpass"):
        raise ValueError(f"filter kind must be lowpass, highpass or bandpass, got {kind!r}")
    if not isinstance(order, (int, np.integer)) or not 1 <= order <= 12:
        raise ValueError(f"filter order must be an integer in 1..12, got {order!r}")
    nyq = fs / 2.0
    edges = np.atleast_1d(np.asarray(cutoff, dtype=float))
    expected = 2 if kind == "bandpass" else 1
    if edges.size != expected:
        raise ValueError(f"{kind} needs {expected} cutoff value(s), got {cutoff!r}")
    if not np.all(np.isfinite(edges)) or np.any(edges <= 0) or np.any(edges >= nyq):
        raise ValueError(
            f"{kind} cutoff {cutoff!r} must lie strictly between 0 and the Nyquist frequency "
            f"{nyq:g} (sampling rate {fs:g}); lower the cutoff or raise the sampling rate"
        )
    if kind == "bandpass" and not edges[0] < edges[1]:
        raise ValueError(f"band-pass edges must be increasing, got {cutoff!r}")
    wn = (float(edges[0]), float(edges[1])) if kind == "bandpass" else float(edges[0])
    return cast("np.ndarray", _butter_sos(kind, wn, fs, int(order)).copy())


@functools.lru_cache(maxsize=64)
def _butter_sos(kind: str, wn: float | tuple[float, float], fs: float, order: int) -> np.ndarray:
    # designs repeat for every block of a stream (effprof.streaming); cached, returned as copies
    return cast("np.ndarray", signal.butter(order, wn, btype=kind, fs=fs, output="sos"))


def _padlen(n: int, fs: float, lowest_hz: float, pad_periods: float) -> int:
    """Padding for filtfilt: a few periods of the lowest pass-band frequency, within the record."""
    want = int(math.ceil(pad_periods * fs / lowest_hz))
    return max(0, min(n - 1, want))


def zero_phase(
    x: np.ndarray,
    sos: np.ndarray,
    *,
    fs: float,
    lowest: float,
    pad_periods: float = DEFAULT_PAD_PERIODS,
) -> np.ndarray:
    """Apply ``sos`` forwards and backwards (zero phase) along the last axis.

    The record is extended by odd reflection (value and slope continuous) over ``pad_periods``
    periods of ``lowest`` (the lowest frequency the filter must pass undistorted), capped at the
    record length, so the start-up transient falls in the padding rather than in the data.
    Odd padding suits the low-frequency-dominated displacements filtered here; a strong
    out-of-band component at the very last sample still leaks a short end transient.
    """
    arr = _as_signal(x, "x")
    padlen = _padlen(arr.shape[-1], fs, lowest, pad_periods)
    if padlen < 1:
        return cast("np.ndarray", signal.sosfiltfilt(sos, arr, axis=-1, padtype=None))
    return cast("np.ndarray", signal.sosfiltfilt(sos, arr, axis=-1, padtype="odd", padlen=padlen))


def bandpass(
    x: np.ndarray,
    fs: float,
    band: tuple[float, float],
    order: int = 4,
    pad_periods: float = DEFAULT_PAD_PERIODS,
) -> np.ndarray:
    """Zero-phase Butterworth band-pass; ``band`` in the units of ``fs`` (Hz or cycles/m)."""
    sos = butter_sos("bandpass", band, fs, order)
    return zero_phase(x, sos, fs=fs, lowest=float(band[0]), pad_periods=pad_periods)


def highpass(
    x: np.ndarray,
    fs: float,
    cutoff: float,
    order: int = 4,
    pad_periods: float = DEFAULT_PAD_PERIODS,
) -> np.ndarray:
    """Zero-phase Butterworth high-pass at ``cutoff`` (units of ``fs``)."""
    sos = butter_sos("highpass", cutoff, fs, order)
    return zero_phase(x, sos, fs=fs, lowest=float(cutoff), pad_periods=pad_periods)


def lowpass(
    x: np.ndarray,
    fs: float,
    cutoff: float,
    order: int = 4,
    pad_periods: float = DEFAULT_PAD_PERIODS,
) -> np.ndarray:
    """Zero-phase Butterworth low-pass at ``cutoff`` (units of ``fs``)."""
    sos = butter_sos("lowpass", cutoff, fs, order)
    return zero_phase(x, sos, fs=fs, lowest=float(cutoff), pad_periods=pad_periods)


def integrate_twice(accel: np.ndarray, fs: float, detrend_order: int = 3) -> np.ndarray:
    """Acceleration -> displacement by exact cumulative trapezoidal integration, twice.

    The mean acceleration (a constant sensor bias) is removed first; the polynomial trend of
    degree ``detrend_order`` left by the unknown initial velocity/position and any residual
    bias drift is then removed. No band-limiting here: see :func:`accel_to_displacement`.
    """
    arr = _as_signal(accel, "acceleration")
    fs = _check_positive(fs, "fs")
    dt = 1.0 / fs
    centred = arr - arr.mean(axis=-1, keepdims=True)
    # each intermediate freed as soon as the next exists, the trend removed in place: the
    # stage holds two copies of the channels at most
    velocity = integrate.cumulative_trapezoid(centred, dx=dt, axis=-1, initial=0.0)
    del centred
    displacement = integrate.cumulative_trapezoid(velocity, dx=dt, axis=-1, initial=0.0)
    del velocity
    displacement = _as_signal(displacement, "x", min_samples=2)  # as detrend checks it
    n = displacement.shape[-1]
    if not isinstance(detrend_order, (int, np.integer)) or not 0 <= detrend_order < n:
        return detrend(displacement, detrend_order)  # its message
    u = np.linspace(-1.0, 1.0, n)
    return _remove_trend(displacement, u, int(detrend_order), in_place=True)


def accel_to_displacement(
    accel: np.ndarray,
    fs: float,
    band_hz: tuple[float, float],
    *,
    detrend_order: int = 3,
    filter_order: int = 4,
    pad_periods: float = DEFAULT_PAD_PERIODS,
) -> np.ndarray:
    """Band-limited displacement (m) from acceleration (m/s²) sampled in time.

    Cumulative trapezoidal integration twice, polynomial detrend, zero-phase band-pass in
    ``band_hz``. For varying speed prefer :func:`integrate_twice` followed by resampling to
    distance and a band-pass on the distance grid (what the pipeline does).
    """
    disp = integrate_twice(accel, fs, detrend_order)
    return bandpass(disp, fs, band_hz, filter_order, pad_periods)


def distance_from_speed(time_s: np.ndarray, speed_mps: np.ndarray) -> np.ndarray:
    """Travelled distance ``x(t) = ∫ v dt`` (trapezoidal), 0 at the first sample."""
    t = _as_signal(time_s, "time_s", min_samples=2)
    v = _as_signal(speed_mps, "speed_mps", min_samples=2)
    if t.ndim != 1 or v.shape != t.shape:
        raise ValueError(
            f"time_s and speed_mps must be 1-D of equal length, got {t.shape}, {v.shape}"
        )
    if np.any(np.diff(t) <= 0):
        raise ValueError("time_s must be strictly increasing")
    if np.any(v < 0):
        i = int(np.argmax(v < 0))
        raise ValueError(
            f"speed is negative at sample {i} ({v[i]:g} m/s): reversing is not supported; "
            "cut the run to the forward-driving part"
        )
    return cast("np.ndarray", integrate.cumulative_trapezoid(v, t, initial=0.0))


@dataclass
class ResampleInfo:
    """What :func:`resample_to_distance` did (echoed in the report)."""

    dx_m: float
    native_dx_m: float
    antialias_cutoff_cpm: float | None
    dropped_stationary_samples: int
    total_distance_m: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


#: a distance grid may be at most this many times denser than the samples it interpolates
#: (more points between two samples add nothing but memory)
MAX_GRID_POINTS_PER_SAMPLE = 64


def check_grid_size(
    n_samples: int, distance_m: float, step_m: float, *, rows: int = 1, what: str = "dx_m"
) -> int:
    """Number of points of a grid of ``step_m`` over ``distance_m``, checked before allocating.

    Raises ValueError (naming the likely cause: sampling rate, speed units, grid step) when the
    grid would be far denser than the ``n_samples`` samples or would not fit in memory.
    """
    from effprof._limits import format_bytes, too_large

    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        points = float(distance_m) / float(step_m) + 1.0
    limit = MAX_GRID_POINTS_PER_SAMPLE * max(int(n_samples), 1) + 4096
    if not math.isfinite(points) or points > limit:
        raise ValueError(
            f"the distance grid would have {points:.3g} points for {n_samples} samples "
            f"({float(distance_m):.3g} m at a step of {float(step_m):.3g} m, "
            f"{points / max(n_samples, 1):.3g} points per sample): check the sampling rate and "
            f"the speed (km/h vs m/s) of the run, or use a larger {what}"
        )
    n_bytes = points * 8.0 * max(rows, 1) * 3  # the grid, the rows and their filtered copy
    if too_large(n_bytes):
        raise ValueError(
            f"the distance grid of {points:.3g} points needs about {format_bytes(n_bytes)}, more "
            f"than half the memory available now: use a larger {what} or cut the run"
        )
    return int(points)


def resample_to_distance(
    signals: np.ndarray,
    distance_m: np.ndarray,
    dx_m: float,
    *,
    antialias: bool = True,
    antialias_fraction: float = DEFAULT_ANTIALIAS_FRACTION,
    filter_order: int = 4,
    origin_m: float | None = None,
) -> tuple[np.ndarray, np.ndarray, ResampleInfo]:
    """Resample time-sampled ``signals`` (n, T) or (T,) onto a uniform distance grid of step dx.

    Samples are first interpolated onto a fine uniform distance grid at the native spacing
    (median distance per sample), low-pass filtered there at ``antialias_fraction`` of the
    target grid's Nyquist wavenumber (so a varying speed is handled), then interpolated onto the
    target grid ``0, dx, 2 dx, ...``. Samples where the vehicle does not advance are dropped.
    Returns ``(grid, resampled, info)``.

    ``origin_m`` (a block of a longer stream): the grid is instead the absolute distances
    ``origin_m + k dx`` (k integer) inside the samples' distance range, so blocks of one stream
    share one grid.
    """
    arr = _as_signal(signals, "signals", min_samples=2)
    x = _as_signal(distance_m, "distance_m", min_samples=2)
    dx_m = _check_positive(dx_m, "dx_m")
    if x.ndim != 1 or x.shape[0] != arr.shape[-1]:
        raise ValueError(f"distance_m must be 1-D with {arr.shape[-1]} samples, got {x.shape}")
    if not 0 < antialias_fraction <= 1:
        raise ValueError(f"antialias_fraction must be in (0, 1], got {antialias_fraction!r}")
    # keep only samples where the distance strictly increases (the vehicle moved)
    keep = np.concatenate([[True], np.diff(x) > 0])
    running_max = np.maximum.accumulate(x)
    keep &= x >= running_max
    dropped = int(np.count_nonzero(~keep))
    x = x[keep]
    flat = arr.reshape(-1, arr.shape[-1])[:, keep]
    total = float(x[-1] - x[0])
    if total <= dx_m * 8:
        raise ValueError(
            f"the run covers only {total:.3g} m, too short for a grid step of {dx_m:g} m; "
            "check the speed (units km/h vs m/s) or use a smaller dx_m"
        )
    native = float(np.median(np.diff(x)))
    cutoff = None
    x0 = x - x[0]
    check_grid_size(x.size, x0[-1], dx_m, rows=flat.shape[0])
    if antialias and native < dx_m / 2.0:
        check_grid_size(x.size, x0[-1], native, rows=flat.shape[0], what="speed variation")
        n_fine = int(math.floor(x0[-1] / native)) + 1
        fine = np.arange(n_fine) * native
        fine_sig = np.vstack([np.interp(fine, x0, row) for row in flat])
        cutoff = antialias_fraction * 0.5 / dx_m
        fine_sig = lowpass(fine_sig, 1.0 / native, cutoff, filter_order)
        x0, flat = fine, fine_sig
    if origin_m is None:
        n_grid = int(math.floor(x0[-1] / dx_m + 1e-9)) + 1
        grid = np.arange(n_grid) * dx_m
        out = np.vstack([np.interp(grid, x0, row) for row in flat])
    else:
        first = int(math.ceil((x[0] - origin_m) / dx_m - 1e-9))
        last = int(math.floor((x[0] + x0[-1] - origin_m) / dx_m + 1e-9))
        grid = origin_m + np.arange(first, last + 1) * dx_m
        out = np.vstack([np.interp(grid - x[0], x0, row) for row in flat])
    if arr.ndim == 1:
        out = out[0]
    info = ResampleInfo(
        dx_m=dx_m,
        native_dx_m=native,
        antialias_cutoff_cpm=cutoff,
        dropped_stationary_samples=dropped,
        total_distance_m=total,
    )
    return grid, out, info


def band_hz_from_cpm(
    band_cpm: tuple[float, float], speed_mps: np.ndarray | float
) -> dict[str, Any]:
    """Temporal frequencies (Hz) of a spatial band at the run's min/mean/max speed (for reports)."""
    v = np.atleast_1d(np.asarray(speed_mps, dtype=float))
    lo, hi = float(band_cpm[0]), float(band_cpm[1])
    return {
        "band_cpm": [lo, hi],
        "band_hz_at_mean_speed": [lo * float(v.mean()), hi * float(v.mean())],
        "band_hz_at_min_speed": [lo * float(v.min()), hi * float(v.min())],
        "band_hz_at_max_speed": [lo * float(v.max()), hi * float(v.max())],
    }
