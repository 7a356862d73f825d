"""Vehicle dynamics between the effective profile and the wheel centres, and their inverse.

An optional inverse tyre/axle filter (``inverse_filter``) undoes the wheel-centre dynamics in the
band: single-DOF base-excitation transmissibilities for the in-phase (bounce) and anti-phase
(axle roll) motion, from vehicle parameters (:func:`vehicle_modes`) or identified in the data's
spectra (:func:`identify_modes`), inverted with Tikhonov regularisation (:func:`inverse_filter`).
:func:`apply_inverse_filter` is the policy of ``EstimateConfig.inverse_filter`` ("auto":
invert when the band's top reaches half the bounce frequency), :func:`inverse_modes` where its
modes come from.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import signal

from effprof.config import DEFAULT_INVERSE_MAX_GAIN

if TYPE_CHECKING:
    from effprof.config import EstimateConfig

__all__ = [
    "AUTO_INVERSE_FRACTION",
    "AUTO_MODE_TOLERANCE",
    "DEFAULT_AXLE_ROLL_INERTIA_KGM2",
    "Mode",
    "apply_inverse_filter",
    "identify_modes",
    "inverse_filter",
    "inverse_modes",
    "transmissibility",
    "vehicle_modes",
]

#: maximum gain of the regularised inverse filter
DEFAULT_MAX_INVERSE_GAIN = DEFAULT_INVERSE_MAX_GAIN


#: default front-axle roll inertia about the pivot when the run gives none (docs/domain.md,
#: "Vehicle parameters")
DEFAULT_AXLE_ROLL_INERTIA_KGM2 = 300.0


#: "auto" inverts the tyre/axle dynamics when the band's top reaches this fraction of the bounce
#: frequency (there the transmissibility already exceeds ~1.3)
AUTO_INVERSE_FRACTION = 0.5


#: "auto" takes a resonance found in the data when it lies within this relative distance of the
#: vehicle parameters' prediction (or when there are no parameters)
AUTO_MODE_TOLERANCE = 0.3


@dataclass
class Mode:
    """A single-DOF base-excited mode: natural frequency (Hz) and damping ratio."""

    name: str
    fn_hz: float
    zeta: float
    source: str  # how it was obtained

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def transmissibility(f_hz: np.ndarray, mode: Mode) -> np.ndarray:
    """Wheel-centre displacement / effective-profile input of a base-excited 1-DOF system."""
    r = np.asarray(f_hz, dtype=float) / mode.fn_hz
    num = 1.0 + 2j * mode.zeta * r
    return num / (1.0 - r**2 + 2j * mode.zeta * r)


def _vehicle_value(vehicle: dict[str, Any], key: str, default: float | None = None) -> float:
    if key in vehicle:
        value = float(vehicle[key])
    elif default is not None:
        value = float(default)
    else:
        raise ValueError(
            f"inverse_filter='vehicle' needs [vehicle] {key} in the run description "
            "(or use inverse_filter='data')"
        )
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"[vehicle] {key} must be a positive number, got {vehicle.get(key)!r}")
    return value


def vehicle_modes(vehicle: dict[str, Any]) -> list[Mode]:
    """Bounce and axle-roll modes of the front end from vehicle parameters (SI).

    Bounce: the front share of the mass (``front_bounce_mass_kg``, else ``body_mass_kg ×
    front_mass_fraction``) on the two front tyres (``front_tyre_stiffness_n_per_m``,
    ``front_tyre_damping_ns_per_m`` each): ``m/2`` per tyre. Axle roll about the central pivot:
    inertia ``front_axle_roll_inertia_kgm2`` (default 300 kg·m²) on the tyres at half the
    ``track_width_m``: effective mass ``I / (2 (t/2)²)`` per tyre.
    """
    if not isinstance(vehicle, dict):
        raise TypeError("vehicle parameters must be a dict of numbers")
    k = _vehicle_value(vehicle, "front_tyre_stiffness_n_per_m")
    c = _vehicle_value(vehicle, "front_tyre_damping_ns_per_m")
    if "front_bounce_mass_kg" in vehicle:
        m_bounce = _vehicle_value(vehicle, "front_bounce_mass_kg")
    else:
        m_bounce = _vehicle_value(vehicle, "body_mass_kg") * _vehicle_value(
            vehicle, "front_mass_fraction"
        )
    inertia = _vehicle_value(
        vehicle, "front_axle_roll_inertia_kgm2", DEFAULT_AXLE_ROLL_INERTIA_KGM2
    )
    half_track = _vehicle_value(vehicle, "track_width_m") / 2.0
    modes = []
    for name, m_per_tyre in (("bounce", m_bounce / 2.0), ("roll", inertia / (2 * half_track**2))):
        wn = math.sqrt(k / m_per_tyre)
        modes.append(Mode(name, wn / (2 * math.pi), c / (2 * math.sqrt(k * m_per_tyre)), "vehicle"))
    return modes


def _find_peak(f: np.ndarray, p: np.ndarray, lo: float, hi: float, name: str) -> Mode | None:
    sel = (f >= lo) & (f <= hi)
    if np.count_nonzero(sel) < 5:
        return None
    fs_, ps = f[sel], p[sel]
    i = int(np.argmax(ps))
    peak = ps[i]
    if i == 0 or i == ps.size - 1 or peak < 2.0 * np.median(ps):
        return None  # no interior resonance peak clearly above the floor
    half = peak / 2.0
    left = i
    while left > 0 and ps[left] > half:
        left -= 1
    right = i
    while right < ps.size - 1 and ps[right] > half:
        right += 1
    fn = float(fs_[i])
    zeta = float(np.clip((fs_[right] - fs_[left]) / (2 * fn), 0.02, 0.5))
    return Mode(name, fn, zeta, "data")


def identify_modes(
    accel_left: np.ndarray,
    accel_right: np.ndarray,
    fs_hz: float,
    *,
    bounce_range_hz: tuple[float, float] = (1.0, 5.0),
    roll_range_hz: tuple[float, float] = (3.0, 12.0),
) -> tuple[list[Mode], list[str]]:
    """Bounce and roll resonances from the wheel accelerations' spectra.

    Bounce from the in-phase motion (L+R)/2, roll from the anti-phase (L−R)/2. A terrain PSD
    ~ n⁻² makes the acceleration PSD ~ f²|T(f)|², so the spectrum is divided by f² before the
    peak search; damping from the half-power bandwidth. Returns the modes found and warnings.
    """
    aL = np.asarray(accel_left, dtype=float)
    aR = np.asarray(accel_right, dtype=float)
    if aL.shape != aR.shape or aL.ndim != 1:
        raise ValueError("accel_left and accel_right must be 1-D arrays of equal length")
    nperseg = int(min(aL.size // 4, round(fs_hz * 20)))
    if nperseg < 64:
        raise ValueError("record too short to identify resonances from the data")
    modes, warnings = [], []
    for name, sig, rng in (
        ("bounce", 0.5 * (aL + aR), bounce_range_hz),
        ("roll", 0.5 * (aL - aR), roll_range_hz),
    ):
        f, p = signal.welch(sig, fs=fs_hz, nperseg=nperseg)
        with np.errstate(divide="ignore", invalid="ignore"):
            compensated = np.where(f > 0, p / np.maximum(f, 1e-12) ** 2, 0.0)
        mode = _find_peak(f, compensated, rng[0], rng[1], name)
        if mode is None:
            warnings.append(f"no clear {name} resonance in {rng[0]:g}-{rng[1]:g} Hz: not inverted")
        else:
            modes.append(mode)
    return modes, warnings


def inverse_filter(
    left_m: np.ndarray,
    right_m: np.ndarray,
    dx_m: float,
    speed_mps: float,
    modes: list[Mode],
    *,
    max_gain: float = DEFAULT_MAX_INVERSE_GAIN,
) -> tuple[np.ndarray, np.ndarray]:
    """Undo the wheel-centre dynamics on profiles sampled over distance.

    The in-phase part (L+R)/2 is divided by the bounce transmissibility, the anti-phase part
    (L−R)/2 by the roll transmissibility, at temporal frequency ``f = n · speed``. Tikhonov
    regularisation ``T* / (|T|² + ε)`` with ``ε = 1 / (4 max_gain²)`` caps the gain at
    ``max_gain``. The record is extended by reflection to limit wrap-around.
    """
    yl = np.asarray(left_m, dtype=float)
    yr = np.asarray(right_m, dtype=float)
    if yl.shape != yr.shape or yl.ndim != 1:
        raise ValueError("left and right profiles must be 1-D arrays of equal length")
    if not (math.isfinite(speed_mps) and speed_mps > 0):
        raise ValueError(f"speed must be positive for the inverse filter, got {speed_mps!r}")
    if not max_gain > 1:
        raise ValueError(f"max_gain must exceed 1, got {max_gain!r}")
    eps = 1.0 / (4.0 * max_gain**2)
    n = yl.size
    pad = min(n - 1, n // 2)
    by_name = {m.name: m for m in modes}
    parts = {"bounce": 0.5 * (yl + yr), "roll": 0.5 * (yl - yr)}
    out = {}
    for name, part in parts.items():
        mode = by_name.get(name)
        if mode is None:
            out[name] = part
            continue
        ext = np.pad(part, pad, mode="reflect")
        spec = np.fft.rfft(ext)
        f_hz = np.fft.rfftfreq(ext.size, dx_m) * speed_mps
        T = transmissibility(f_hz, mode)
        spec *= np.conj(T) / (np.abs(T) ** 2 + eps)
        out[name] = np.fft.irfft(spec, ext.size)[pad : pad + n]
    return out["bounce"] + out["roll"], out["bounce"] - out["roll"]


def inverse_modes(run: Any, kind: str, fs: float, warnings: list[str]) -> tuple[list[Any], str]:
    """Modes for the inverse filter: from [vehicle] parameters or identified in the data."""
    if kind == "vehicle":
        return vehicle_modes(dict(getattr(run, "vehicle", {}) or {})), "vehicle"
    try:
        found, mode_warnings = identify_modes(
            np.asarray(run.accel["left"], dtype=float),
            np.asarray(run.accel["right"], dtype=float),
            fs,
        )
    except ValueError:
        if kind == "data":
            raise
        found, mode_warnings = [], []  # auto: too short to identify; vehicle values or nothing
    if kind == "data":
        warnings.extend(mode_warnings)
        return found, "data"
    # auto: the resonances as found in the data (tyre pressure, load and soil shift them from
    # nominal values), each checked against the vehicle's prediction when parameters exist
    try:
        nominal = {m.name: m for m in vehicle_modes(dict(run.vehicle or {}))}
    except (ValueError, TypeError, AttributeError):
        nominal = {}
    by_name = {m.name: m for m in found}
    modes, origin = [], []
    for name in ("bounce", "roll"):
        seen, expected = by_name.get(name), nominal.get(name)
        if seen is not None and (
            expected is None or abs(seen.fn_hz / expected.fn_hz - 1) <= AUTO_MODE_TOLERANCE
        ):
            modes.append(seen)
            origin.append(f"{name}: data")
        elif expected is not None:
            modes.append(expected)
            origin.append(f"{name}: vehicle" + (" (data peak implausible)" if seen else ""))
        else:
            origin.append(f"{name}: none found")
    return modes, ", ".join(origin)


def apply_inverse_filter(
    run: Any,
    cfg: EstimateConfig,
    left: np.ndarray,
    right: np.ndarray,
    speed: np.ndarray,
    fs: float,
    warnings: list[str],
    modes_origin: tuple[list[Any], str] | None = None,
) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    """The inverse tyre/axle filter where ``cfg.inverse_filter`` asks for it; ``modes_origin``
    (modes, where from) when already known (a stream), else found by :func:`inverse_modes`."""
    info: dict[str, Any] = {"kind": cfg.inverse_filter, "applied": False}
    if cfg.inverse_filter == "none":
        return info, left, right
    v_mean = float(np.mean(speed))
    if modes_origin is None:
        modes_origin = inverse_modes(run, cfg.inverse_filter, fs, warnings)
        if cfg.inverse_filter == "auto":
            from effprof import mode_check  # it builds on this module's modes

            refined, check = mode_check.refine_modes(
                np.asarray(run.accel["left"], dtype=float),
                np.asarray(run.accel["right"], dtype=float),
                fs,
                v_mean,
                modes_origin[0],
                cfg.inverse_max_gain,
            )
            info["spectral_check"] = check
            modes_origin = (refined, modes_origin[1] + "; checked by spectral smoothness")
    modes, origin = modes_origin
    info["modes_from"] = origin
    info["modes"] = [m.to_dict() for m in modes]
    top_hz = cfg.band_cpm[1] * v_mean
    if cfg.inverse_filter == "auto":
        bounce = [m for m in modes if m.name == "bounce"]
        if not bounce:
            info["reason"] = "no bounce mode known or identified: not applied"
            return info, left, right
        ratio = top_hz / bounce[0].fn_hz
        if ratio < AUTO_INVERSE_FRACTION:
            info["reason"] = (
                f"band top {top_hz:.3g} Hz is {ratio:.2f} of the bounce frequency "
                f"{bounce[0].fn_hz:.3g} Hz (< {AUTO_INVERSE_FRACTION:g}): dynamics negligible, "
                "not applied"
            )
            return info, left, right
        info["reason"] = (
            f"band top {top_hz:.3g} Hz reaches {ratio:.2f} of the bounce frequency "
            f"{bounce[0].fn_hz:.3g} Hz (>= {AUTO_INVERSE_FRACTION:g}): applied"
        )
    left, right = inverse_filter(
        left, right, cfg.dx_m, v_mean, modes, max_gain=cfg.inverse_max_gain
    )
    info.update(
        {
            "applied": True,
            "speed_mps": v_mean,
            "max_gain": cfg.inverse_max_gain,
            "note": "1-DOF transmissibilities of bounce (L+R)/2 and roll (L-R)/2 inverted at "
            "the mean speed with Tikhonov regularisation",
        }
    )
    if np.ptp(speed) > 0.2 * v_mean:
        warnings.append("speed varies by more than 20 %: the inverse filter used the mean speed")
    return info, left, right
