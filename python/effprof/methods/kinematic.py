"""Method ``kinematic`` (no ICA): a noise-weighted projection onto the rigid-axle terrain plane.

The rigid-axle kinematics themselves define the terrain plane ``X_mid = (X_left + X_right)/2``;
the three channels are projected onto it by generalised least squares, weighted by each sensor's
noise level measured from the kinematic residual ``a_mid − (a_left + a_right)/2``
(:func:`sensor_noise_levels`, :func:`kinematic_projection`). The midpoint becomes a redundant
third look at the terrain; nothing is removed that moves the axle rigidly, so the tracks' shared
long waves are kept. ``benches/accuracy.py`` measured it more accurate than the others on every
preset and speed (the pipeline's default). Where the measured sensor noise, integrated twice,
rivals the estimate, :func:`wiener_shrink` attenuates it (``noise_shrinkage="wiener"``).
:func:`kinematic_noise_levels` and :func:`kinematic_from_levels` are the method's two halves
(a stream measures the noise levels once and projects block by block).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from scipy import signal

from effprof import spectra
from effprof.methods.base import MethodInput, MethodResult, register
from effprof.methods.integrate import profiles_from_integration
from effprof.preprocess import butter_sos

if TYPE_CHECKING:
    from effprof.config import EstimateConfig

__all__ = [
    "KINEMATIC_CONSISTENCY_LIMIT",
    "Kinematic",
    "kinematic_annihilator",
    "kinematic_consistency",
    "kinematic_from_levels",
    "kinematic_noise_levels",
    "kinematic_profiles",
    "kinematic_projection",
    "rigid_axle_basis",
    "sensor_noise_levels",
    "wiener_shrink",
]


def rigid_axle_basis(names: list[str]) -> np.ndarray:
    """Terrain directions of a rigid, centrally pivoted axle: (n, 2), columns left/right.

    A unit movement of the left wheel moves the midpoint by 1/2 (and the right wheel not at
    all); likewise for the right wheel.
    """
    names = list(names)
    A = np.zeros((len(names), 2))
    A[names.index("left"), 0] = 1.0
    A[names.index("right"), 1] = 1.0
    if "noise" in names:
        A[names.index("noise")] = 0.5
    return A


def kinematic_annihilator(names: list[str]) -> np.ndarray:
    """Weights w with ``wᵀ A = 0`` for the rigid-axle basis: ``mid − (left + right)/2``."""
    names = list(names)
    w = np.zeros(len(names))
    w[names.index("noise")] = 1.0
    w[names.index("left")] = w[names.index("right")] = -0.5
    return w


def sensor_noise_levels(
    accel: np.ndarray,
    names: list[str],
    fs_hz: float,
    *,
    min_hz: float,
) -> tuple[np.ndarray | None, str]:
    """White-noise PSD of each accelerometer ((m/s²)²/Hz), from the kinematic residual.

    ``r = a_mid − (a_left + a_right)/2`` contains no rigid-axle motion, only the sensors' own
    noise (and engine/structural lines); for independent sensor noises ``E[r a_i*] = w_i σ_i²``.
    The cross-spectra are averaged (Welch) and the median over ``min_hz`` … 0.45 fs is taken,
    where terrain-driven motion is small and the median ignores narrow engine lines. Assumes a
    white noise floor (the usual accelerometer noise above its 1/f corner). Returns ``(levels,
    note)``; ``levels`` is None with the reason in ``note`` when a level is not significantly
    above its standard error (then the caller should not weight by it).
    """
    a = np.asarray(accel, dtype=float)
    names = list(names)
    w = kinematic_annihilator(names)
    r = w @ a
    nperseg = int(min(a.shape[1] // 8, 2 ** round(math.log2(max(fs_hz, 64.0)))))
    if nperseg < 64:
        return None, "record too short to estimate sensor noise levels"
    hi = 0.45 * fs_hz
    if min_hz >= 0.8 * hi:
        return None, f"no frequency range above {min_hz:.3g} Hz below 0.45 fs to estimate noise"
    levels = np.empty(len(names))
    for i in range(len(names)):
        f, p = spectra.csd(r, a[i], fs_hz, nperseg)  # scipy's estimate, batched (long runs)
        sel = (f >= min_hz) & (f <= hi)
        if np.count_nonzero(sel) < 16:
            return None, "too few frequency bins to estimate sensor noise levels"
        values = np.real(p[sel]) / w[i]
        levels[i] = float(np.median(values))
        # standard error of the median from the spread over bins (terrain cross terms)
        spread = 1.4826 * float(np.median(np.abs(values - levels[i])))
        if not levels[i] > 3.0 * 1.25 * spread / math.sqrt(values.size):
            return None, (
                f"the {names[i]} sensor's noise is not resolved above {min_hz:.3g} Hz "
                "(terrain-driven motion dominates there)"
            )
    f, p_rr = spectra.csd(r, r, fs_hz, nperseg)
    p_rr = p_rr.real
    total = float(np.median(p_rr[(f >= min_hz) & (f <= hi)]))
    if not np.all(np.isfinite(levels)) or total <= 0:
        return None, "sensor noise levels not finite"
    return levels, (
        f"median cross-spectrum of the kinematic residual with each channel over "
        f"{min_hz:.3g}-{hi:.3g} Hz"
    )


#: in-band kinematic residual variance / the variance its sensor noise explains, above which the
#: midpoint is taken not to follow the rigid-axle kinematics (simulated rigid axles: 0.5-0.9)
KINEMATIC_CONSISTENCY_LIMIT = 4.0


def kinematic_consistency(
    displacements: np.ndarray,
    names: list[str],
    noise_levels: np.ndarray,
    band_hz: tuple[float, float],
) -> float:
    """How far the in-band displacements violate ``X_mid = (X_left + X_right)/2``.

    Ratio of the variance of ``wᵀX`` (:func:`kinematic_annihilator`) to what the sensors'
    white acceleration noise (``noise_levels``, one-sided PSD) explains after double integration
    over ``band_hz``: ``Σ w_i² σ_i² ∫ (2π f)⁻⁴ df``. About 1 (below, after detrending and
    filter skirts) when the midpoint moves with a rigid axle; much larger when it does not
    (sensor not at the midpoint, flexible axle, wrong channel roles).
    """
    X = np.asarray(displacements, dtype=float)
    w = kinematic_annihilator(list(names))
    lo, hi = (float(b) for b in band_hz)
    explained = float(np.sum(w**2 * np.asarray(noise_levels, dtype=float)))
    explained *= (lo**-3 - hi**-3) / (3.0 * (2.0 * math.pi) ** 4)
    return float(np.var(w @ X) / max(explained, 1e-300))


def kinematic_projection(
    displacements: np.ndarray,
    names: list[str],
    noise_levels: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Method ``kinematic``: left/right terrain by a noise-weighted projection onto the plane
    of rigid-axle motion.

    A rigid, centrally pivoted axle moved by the terrain keeps ``X_mid = (X_left + X_right)/2``;
    the three channels are ``X = A t + e`` with ``A`` (:func:`rigid_axle_basis`) and ``e`` the
    sensors' independent noise of variances ``noise_levels`` (equal when None). The generalised
    least-squares estimate ``t = (Aᵀ D⁻¹ A)⁻¹ Aᵀ D⁻¹ X`` is the best linear unbiased one: the
    midpoint becomes a third, redundant look at the terrain, weighted by how noisy it is. Its
    noise variance never exceeds that of plain integration (which is another unbiased linear
    estimate), if the noise levels are right.
    """
    X = np.asarray(displacements, dtype=float)
    names = list(names)
    if "noise" not in names:
        raise ValueError(
            "method 'kinematic' needs the axle-midpoint ('noise') channel; map it in "
            "[channels] noise = ... or use method 'integrate'"
        )
    if X.ndim != 2 or X.shape[0] != len(names):
        raise ValueError(f"displacements must be (channels x samples) for {names}, got {X.shape}")
    A = rigid_axle_basis(names)
    if noise_levels is None:
        D = np.ones(len(names))
        source = "equal (not estimated)"
    else:
        D = np.asarray(noise_levels, dtype=float)
        if D.shape != (len(names),) or not np.all(np.isfinite(D)) or np.any(D <= 0):
            raise ValueError(f"noise_levels must be {len(names)} positive numbers, got {D!r}")
        source = "estimated"
    Dinv = 1.0 / D
    M = A.T @ (Dinv[:, None] * A)
    Minv = np.linalg.inv(M)
    G = Minv @ (A.T * Dinv)  # (2, n): rows give left, right
    T = G @ X
    i, j = names.index("left"), names.index("right")
    info = {
        "roles": [],
        "reasons": [],
        "weights": {"left": G[0].tolist(), "right": G[1].tolist(), "channels": names},
        "noise_levels": (D / D.max()).tolist(),
        "noise_levels_source": source,
        "noise_variance_vs_integration": [
            float(Minv[0, 0] / D[i]),
            float(Minv[1, 1] / D[j]),
        ],
    }
    return T[0] - T[0].mean(), T[1] - T[1].mean(), info


#: relative half-width of the running frequency average of the spectrum in :func:`wiener_shrink`
DEFAULT_SHRINK_SMOOTHING = 0.3


def _log_smooth(values: np.ndarray, n: np.ndarray, rel_width: float) -> np.ndarray:
    """Running mean over ±rel_width·n (a constant relative bandwidth) along a frequency axis."""
    csum = np.concatenate([[0.0], np.cumsum(values)])
    lo = np.searchsorted(n, n * (1 - rel_width), side="left")
    hi = np.maximum(np.searchsorted(n, n * (1 + rel_width), side="right"), lo + 1)
    return cast("np.ndarray", (csum[hi] - csum[lo]) / (hi - lo))


def wiener_shrink(
    profile_m: np.ndarray,
    dx_m: float,
    speed_mps: float,
    accel_noise_psd: float,
    band_cpm: tuple[float, float],
    *,
    filter_order: int = 4,
    smoothing: float = DEFAULT_SHRINK_SMOOTHING,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Attenuate the spatial frequencies where double-integrated sensor noise rivals the profile.

    The noise of the estimate is white acceleration noise of one-sided PSD ``accel_noise_psd``
    ((m/s²)²/Hz) integrated twice and band-passed like the data: over distance its PSD is
    ``S v / (2π n v)⁴ · |H(n)|²``. With ``S_y`` the estimate's periodogram averaged over
    ±``smoothing``·n, the gain ``max(0, 1 − noise / S_y)`` (a Wiener gain with the profile's
    spectrum estimated as ``S_y − noise``) is applied in the frequency domain. Where the noise
    is negligible (most of the band at usual noise levels) the gain is 1; where it dominates
    (lowest frequencies at low speed, noisy sensors) the estimate is pulled towards 0, which
    minimises the mean-square error but lowers the PSD there. Returns ``(profile, info)``.
    """
    y = np.asarray(profile_m, dtype=float)
    if not (math.isfinite(accel_noise_psd) and accel_noise_psd >= 0):
        raise ValueError(f"accel_noise_psd must be >= 0, got {accel_noise_psd!r}")
    if not (math.isfinite(speed_mps) and speed_mps > 0):
        raise ValueError(f"speed must be positive for the noise model, got {speed_mps!r}")
    if not 0 < smoothing < 1:
        raise ValueError(f"smoothing must be in (0, 1), got {smoothing!r}")
    N = y.size
    n_fft = int(2 ** math.ceil(math.log2(2 * N)))  # zero padding: no circular wrap
    Y = np.fft.rfft(y, n_fft)
    n = np.fft.rfftfreq(n_fft, dx_m)
    periodogram = 2.0 * np.abs(Y) ** 2 * dx_m / N
    sos = butter_sos("bandpass", band_cpm, 1.0 / dx_m, filter_order)
    _, h = signal.sosfreqz(sos, worN=n, fs=1.0 / dx_m)
    n_safe = np.where(n > 0, n, 1.0)
    noise = np.where(
        n > 0, accel_noise_psd * speed_mps / (2 * math.pi * n_safe * speed_mps) ** 4, 0
    )
    noise *= np.abs(h) ** 4  # zero-phase: the filter's magnitude applied twice
    smoothed = _log_smooth(periodogram, n, smoothing)
    gain = np.clip(1.0 - noise / np.maximum(smoothed, 1e-300), 0.0, 1.0)
    out = np.fft.irfft(Y * gain, n_fft)[:N]
    bands = []
    lo = band_cpm[0]
    while lo < band_cpm[1] * 0.999:
        hi = min(2 * lo, band_cpm[1])
        sel = (n >= lo) & (n < hi)
        if np.any(sel):
            bands.append({"band_cpm": [float(lo), float(hi)], "mean_gain": float(gain[sel].mean())})
        lo = hi
    return out - out.mean(), {"gain_by_octave": bands, "smoothing": smoothing}


def kinematic_profiles(
    disp: np.ndarray,
    accel: np.ndarray,
    names: list[str],
    fs: float,
    speed: np.ndarray,
    cfg: EstimateConfig,
    warnings: list[str],
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Method "kinematic": noise levels, consistency check, GLS projection, Wiener shrinkage;
    plain integration (with a warning saying why) when the kinematics cannot be used."""
    levels, note = kinematic_noise_levels(accel, names, fs, speed, cfg)
    return kinematic_from_levels(disp, names, levels, note, speed, cfg, warnings)


def kinematic_noise_levels(
    accel: np.ndarray, names: list[str], fs: float, speed: np.ndarray, cfg: EstimateConfig
) -> tuple[np.ndarray | None, str]:
    """Sensor noise levels for the kinematic method (None and the reason when unknown)."""
    min_hz = max(10.0, 4.0 * float(np.max(speed)) * cfg.band_cpm[1])
    if "noise" in names:
        return sensor_noise_levels(accel, names, fs, min_hz=min_hz)
    return None, "no axle-midpoint ('noise') channel to check kinematics against"


def kinematic_from_levels(
    disp: np.ndarray,
    names: list[str],
    levels: np.ndarray | None,
    note: str,
    speed: np.ndarray,
    cfg: EstimateConfig,
    warnings: list[str],
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """The kinematic method given the sensor noise levels (shared by batch and stream)."""
    consistency = None
    if levels is not None:
        v_mean = float(np.mean(speed))
        band_hz = (cfg.band_cpm[0] * v_mean, cfg.band_cpm[1] * v_mean)
        consistency = kinematic_consistency(disp, names, levels, band_hz)
        if consistency > KINEMATIC_CONSISTENCY_LIMIT:
            levels, note = (
                None,
                (
                    f"the midpoint does not follow the rigid-axle kinematics in band (residual "
                    f"variance {consistency:.3g} x what sensor noise explains, limit "
                    f"{KINEMATIC_CONSISTENCY_LIMIT:g}); is 'noise' the axle "
                    "midpoint?"
                ),
            )
    if levels is None:
        # unknown noise levels: weighting by a guess could let a noisy midpoint in, so
        # the wheels are taken as they are (plain integration)
        warnings.append(f"kinematic: {note}; fell back to plain integration")
        left, right, info = profiles_from_integration(disp, names)
        info["fallback"] = "integrate"
    else:
        left, right, info = kinematic_projection(disp, names, levels)
        info["accel_noise_psd"] = levels.tolist()
        if cfg.noise_shrinkage == "wiener":
            v_mean = float(np.mean(speed))
            shrunk = {}
            for track, y in (("left", left), ("right", right)):
                weights = np.asarray(info["weights"][track])
                y_noise_psd = float(np.sum(weights**2 * levels))
                shrunk[track] = wiener_shrink(
                    y,
                    cfg.dx_m,
                    v_mean,
                    y_noise_psd,
                    cfg.band_cpm,
                    filter_order=cfg.filter_order,
                )
            info["_unshrunk"] = (left, right)
            (left, info_l), (right, info_r) = shrunk["left"], shrunk["right"]
            info["wiener"] = {"left": info_l, "right": info_r}
    info["noise_shrinkage"] = cfg.noise_shrinkage if levels is not None else "none"
    info["noise_levels_note"] = note
    info["kinematic_consistency"] = consistency
    info["description"] = (
        "plain integration (the kinematic projection could not be used: see noise_levels_note)"
        if levels is None
        else "noise-weighted (GLS) projection of the three channels onto the rigid-axle plane "
        "X_mid = (X_left + X_right)/2, sensor noise measured from the kinematic residual"
        + (
            ", then Wiener shrinkage against that noise"
            if info["noise_shrinkage"] == "wiener"
            else ""
        )
    )
    return left, right, info


@register
class Kinematic:
    """Rigid-axle GLS projection of the three channels (plain integration when it cannot be
    used, with a warning saying why); its details go to the report's ``projection``."""

    name = "kinematic"
    needs_separation = False

    def estimate_profiles(self, data: MethodInput) -> MethodResult:
        warnings: list[str] = []
        left, right, info = kinematic_profiles(
            data.displacements,
            data.accel,
            data.names,
            data.fs_hz,
            data.speed_mps,
            data.config,
            warnings,
        )
        unshrunk = info.pop("_unshrunk", None)
        projection = {k: v for k, v in info.items() if k not in ("roles", "reasons")}
        return MethodResult(
            left, right, info, warnings=warnings, projection=projection, unshrunk=unshrunk
        )
