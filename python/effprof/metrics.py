"""Error measures between an estimated profile y and a measured profile s (docs/domain.md,
"Error measures").

Both profiles must be on the same uniform distance grid and band-limited the same way (the
pipeline does both); :func:`compare` aligns them by the cross-correlation lag first.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import signal

#: default |s| exclusion threshold of E_f, as a fraction of RMS(s)
DEFAULT_EF_THRESHOLD_REL = 0.1
#: default bound of the lag search, metres
DEFAULT_MAX_LAG_M = 1.0


def _pair(y: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ya = np.asarray(y)
    sa = np.asarray(s)
    for name, a in (("y", ya), ("s", sa)):
        if a.dtype.kind not in "biuf":
            raise TypeError(f"{name} must be a real numeric array, got dtype {a.dtype}")
        if a.ndim != 1:
            raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
        if a.size < 2:
            raise ValueError(f"{name} needs at least 2 samples, got {a.size}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} contains NaN or inf")
    if ya.shape != sa.shape:
        raise ValueError(
            f"y and s must be on the same grid (equal lengths), got {ya.size} and {sa.size}"
        )
    return ya.astype(np.float64, copy=False), sa.astype(np.float64, copy=False)


def align(
    y: np.ndarray, s: np.ndarray, dx_m: float, max_lag_m: float = DEFAULT_MAX_LAG_M
) -> tuple[np.ndarray, np.ndarray, float]:
    """Shift y against s by the lag (|lag| <= max_lag_m) that maximises their cross-correlation.

    Returns the overlapping parts ``(y_aligned, s_aligned, lag_m)``; a positive lag means y is
    late: ``y[i + lag] ≈ s[i]``.
    """
    ya, sa = _pair(y, s)
    dx = float(dx_m)
    if not (math.isfinite(dx) and dx > 0):
        raise ValueError(f"dx_m must be a positive finite step in metres, got {dx_m!r}")
    if not (math.isfinite(float(max_lag_m)) and max_lag_m >= 0):
        raise ValueError(f"max_lag_m must be a non-negative finite distance, got {max_lag_m!r}")
    n = ya.size
    max_lag = min(int(round(max_lag_m / dx)), n // 2)
    yc, sc = ya - ya.mean(), sa - sa.mean()
    full = signal.correlate(yc, sc, mode="full", method="auto")  # index n-1 is lag 0
    lags = np.arange(-max_lag, max_lag + 1)
    # normalise by the overlap length so that long lags are not penalised
    overlap = n - np.abs(lags)
    values = full[lags + n - 1] / overlap
    lag = int(lags[int(np.argmax(values))])
    if lag >= 0:
        return ya[lag:], sa[: n - lag], lag * dx
    return ya[: n + lag], sa[-lag:], lag * dx


def rmse(y: np.ndarray, s: np.ndarray) -> float:
    """Root-mean-square error, paper's Eq. 9: sqrt(Σ (y_i − s_i)² / N), same units as inputs."""
    ya, sa = _pair(y, s)
    return float(np.sqrt(np.mean((ya - sa) ** 2)))


def ef_percent(y: np.ndarray, s: np.ndarray, threshold: float | None = None) -> tuple[float, int]:
    """Paper's Eq. 10, E_f = (1/N) Σ (y_i − s_i) / s_i × 100 %, exactly as written (signed).

    Points with ``|s_i| < threshold`` (metres; default ``0.1 × RMS(s)``) are excluded because
    the ratio is undefined at 0 and explodes near it; N counts the points kept. Returns
    ``(E_f in %, number excluded)``; raises ValueError when no point remains.
    """
    ya, sa = _pair(y, s)
    if threshold is None:
        threshold = DEFAULT_EF_THRESHOLD_REL * float(np.sqrt(np.mean(sa**2)))
    threshold = float(threshold)
    if not math.isfinite(threshold) or threshold < 0:
        raise ValueError(f"E_f threshold must be a non-negative distance, got {threshold!r}")
    keep = np.abs(sa) >= threshold
    keep &= sa != 0
    n_kept = int(np.count_nonzero(keep))
    if n_kept == 0:
        raise ValueError(
            f"E_f undefined: every |s_i| is below the threshold {threshold:g} m; "
            "lower the threshold or use profiles measured as heights above a datum"
        )
    value = float(np.mean((ya[keep] - sa[keep]) / sa[keep]) * 100.0)
    return value, int(sa.size - n_kept)


def nrmse(y: np.ndarray, s: np.ndarray) -> float:
    """RMSE / RMS(s) (scale-free)."""
    ya, sa = _pair(y, s)
    rms_s = float(np.sqrt(np.mean(sa**2)))
    if rms_s == 0:
        raise ValueError("the measured profile s is identically zero: normalised RMSE undefined")
    return rmse(ya, sa) / rms_s


def correlation(y: np.ndarray, s: np.ndarray) -> float:
    """Pearson correlation coefficient of y and s."""
    ya, sa = _pair(y, s)
    yc, sc = ya - ya.mean(), sa - sa.mean()
    den = float(np.sqrt(np.sum(yc**2) * np.sum(sc**2)))
    if den == 0:
        raise ValueError("correlation undefined: one of the profiles is constant")
    return float(np.sum(yc * sc) / den)


def energy_ratio(y: np.ndarray, s: np.ndarray) -> float:
    """‖y‖² / ‖s‖²: the estimate's energy over the measurement's (1 = amplitude kept, < 1 the
    estimate is smoother). Not an error measure: the error's share is :func:`nrmse`."""
    ya, sa = _pair(y, s)
    ns = float(np.sum(sa**2))
    if ns == 0:
        raise ValueError("the measured profile s is identically zero: energy ratio undefined")
    return float(np.sum(ya**2) / ns)


def compare(
    y: np.ndarray,
    s: np.ndarray,
    dx_m: float,
    *,
    max_lag_m: float = DEFAULT_MAX_LAG_M,
    ef_threshold_m: float | None = None,
    ef_threshold_rel: float = DEFAULT_EF_THRESHOLD_REL,
) -> dict[str, Any]:
    """Align y to s and compute every error measure; the validation dict of the contract.

    The E_f threshold is ``ef_threshold_m`` if given, else ``ef_threshold_rel × RMS(s)`` of the
    aligned measured profile.
    """
    y_al, s_al, lag_m = align(y, s, dx_m, max_lag_m)
    rms_s = float(np.sqrt(np.mean(s_al**2)))
    threshold = ef_threshold_rel * rms_s if ef_threshold_m is None else float(ef_threshold_m)
    ef, excluded = ef_percent(y_al, s_al, threshold)
    return {
        "rmse_m": rmse(y_al, s_al),
        "rmse_mm": rmse(y_al, s_al) * 1e3,
        "ef_percent": ef,
        "ef_excluded": excluded,
        "ef_threshold_m": threshold,
        "nrmse": nrmse(y_al, s_al),
        "correlation": correlation(y_al, s_al),
        "energy_ratio": energy_ratio(y_al, s_al),
        "lag_m": lag_m,
        "n_points": int(s_al.size),
        "rms_estimate_m": float(np.sqrt(np.mean(y_al**2))),
        "rms_measured_m": rms_s,
    }
