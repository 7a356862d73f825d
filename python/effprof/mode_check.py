"""Spectral smoothness check of the inverse filter's modes (the ``auto`` policy's last step).

The ``auto`` inverse filter takes the bounce and axle-roll resonances found as peaks in the
wheels' spectra, checked against the run's [vehicle] parameters. Both can be wrong: the
parameters may describe another tractor (or be missing), and a peak search on an
output-only spectrum confuses the axle's roll with the body's. The terrain, however, drives the
wheels with a spectrum that is smooth in frequency, so the right inverse is the one that leaves
the in-phase and anti-phase acceleration spectra smoothest: :func:`refine_modes` drops a mode
whose inverse roughens its spectrum and puts in a scanned mode when that one is clearly
smoother. Only the frequencies where the spectrum stands clear of the accelerometers' white
noise floor count: on the floor the spectrum is the sensors', not the terrain's, and undoing a
mode there only reshapes the noise (on a smooth road at walking pace most of 0.5-20 Hz is
floor, and judging the modes by it dropped or replaced the vehicle's correct bounce mode).
With too few such frequencies the modes stay as given.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
from scipy import signal

from effprof.dynamics import Mode, transmissibility

__all__ = ["refine_modes", "spectral_roughness"]

#: spectral smoothness check of the auto inverse filter (see refine_modes)
SMOOTHNESS_SCAN_HZ = {"bounce": (1.2, 6.0), "roll": (3.0, 14.0)}
SMOOTHNESS_DAMPING = (0.05, 0.1, 0.2)
#: a chosen mode that roughens the wheels' acceleration spectrum by more than this factor
#: (relative to no inversion) is dropped; the anti-phase spectrum also holds the body's roll,
#: which a 1-DOF axle-roll model does not remove, hence the looser limit there
SMOOTHNESS_REJECT = {"bounce": 1.0, "roll": 2.0}
#: a scanned mode replaces the chosen one when its spectrum is this much smoother still
SMOOTHNESS_SWITCH = 0.6


def spectral_roughness(
    f_hz: np.ndarray, psd_: np.ndarray, mode: Mode | None, max_gain: float
) -> float:
    """Mean squared residual of log PSD about a cubic in log f, after undoing ``mode``.

    The terrain drives the wheels with a spectrum that is smooth in frequency (a power law
    shaped by the tyre's enveloping); a resonance adds a bump, a wrongly placed inverse adds a
    notch or another bump. The right inverse leaves the smoothest spectrum.
    """
    p = np.asarray(psd_, dtype=float)
    if mode is not None:
        t = transmissibility(f_hz, mode)
        eps = 1.0 / (4.0 * max_gain**2)
        p = p * np.abs(np.conj(t) / (np.abs(t) ** 2 + eps)) ** 2
    x, z = np.log(f_hz), np.log(np.maximum(p, 1e-300))
    coef = np.polyfit(x, z, 3)
    return float(np.mean((z - np.polyval(coef, x)) ** 2))


#: the check uses only frequencies where the spectrum exceeds the sensors' noise floor this many
#: times: on the floor the spectrum is the noise's, and undoing a mode there only reshapes it
NOISE_FLOOR_FACTOR = 4.0
#: the floor is the median PSD over this share of the Nyquist band's top (the sensors' white
#: noise; engine lines are narrow and the median ignores them)
NOISE_FLOOR_BAND = (0.5, 0.9)


def _above_noise_floor(f: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Bins where the spectrum stands clear of the sensors' noise floor."""
    nyquist = float(f[-1])
    floor_sel = (f >= NOISE_FLOOR_BAND[0] * nyquist) & (f <= NOISE_FLOOR_BAND[1] * nyquist)
    if np.count_nonzero(floor_sel) < 8:
        return np.ones(f.shape, dtype=bool)
    return cast("np.ndarray", p >= NOISE_FLOOR_FACTOR * float(np.median(p[floor_sel])))


def refine_modes(
    accel_left: np.ndarray,
    accel_right: np.ndarray,
    fs_hz: float,
    speed_mps: float,
    modes: list[Mode],
    max_gain: float,
) -> tuple[list[Mode], dict[str, Any]]:
    """Check each mode of the inverse filter against the wheels' own acceleration spectra.

    In-phase (bounce) and anti-phase (roll) acceleration spectra from 0.5 Hz (or the band's
    lowest frequency) to 20 Hz: a mode is dropped when undoing it makes its spectrum rougher
    (:func:`spectral_roughness`) than not inverting, by more than ``SMOOTHNESS_REJECT``; a mode
    scanned over ``SMOOTHNESS_SCAN_HZ`` × ``SMOOTHNESS_DAMPING`` replaces it (or fills its
    place) when it is smoother by ``SMOOTHNESS_SWITCH``. Wrong or missing [vehicle] parameters
    and resonances the peak search missed are caught this way.
    """
    aL = np.asarray(accel_left, dtype=float)
    aR = np.asarray(accel_right, dtype=float)
    lo, hi = max(0.5, 0.05 * speed_mps), min(20.0, 0.4 * fs_hz)
    nperseg = int(min(aL.size // 8, fs_hz * 8))
    out: list[Mode] = []
    info: dict[str, Any] = {}
    # a peak the data's peak search found outside the range where this check looks for that
    # mode is not a tractor's resonance of that kind (e.g. a terrain bump at 1 Hz)
    implausible = [
        m
        for m in modes
        if m.source == "data"
        and m.name in SMOOTHNESS_SCAN_HZ
        and not SMOOTHNESS_SCAN_HZ[m.name][0] <= m.fn_hz <= SMOOTHNESS_SCAN_HZ[m.name][1]
    ]
    modes = [m for m in modes if m not in implausible]
    if implausible:
        info["implausible_data_peaks"] = [m.to_dict() for m in implausible]
    by_name = {m.name: m for m in modes}
    if nperseg < 64 or hi <= 2 * lo:
        return modes, {"skipped": "record too short for the spectral check", **info}
    for name, sig in (("bounce", 0.5 * (aL + aR)), ("roll", 0.5 * (aL - aR))):
        f, p = signal.welch(sig, fs=fs_hz, nperseg=nperseg)
        sel = (f >= lo) & (f <= hi) & (p > 0) & _above_noise_floor(f, p)
        f, p = f[sel], p[sel]
        if f.size < 16:
            # nothing to check against: the vehicle's own parameters stand, an output-only
            # peak (which the terrain's spectrum can fake) is not inverted unverified
            given = by_name.get(name)
            if given is not None and given.source == "vehicle":
                out.append(given)
                decision = "kept unchecked (vehicle parameters)"
            elif given is not None:
                decision = "dropped: a data peak that cannot be checked"
            else:
                decision = "none"
            info[name] = {
                "decision": decision,
                "reason": "fewer than 16 spectral bins clear of the sensors' noise floor",
            }
            if given is not None:
                info[name]["given"] = given.to_dict()
            continue
        s_none = spectral_roughness(f, p, None, max_gain)
        chosen = by_name.get(name)
        s_chosen = spectral_roughness(f, p, chosen, max_gain) if chosen else s_none
        best, s_best = None, s_none
        for fn in np.geomspace(*SMOOTHNESS_SCAN_HZ[name], 30):
            for zeta in SMOOTHNESS_DAMPING:
                cand = Mode(name, float(fn), zeta, "data (spectral smoothness)")
                s = spectral_roughness(f, p, cand, max_gain)
                if s < s_best:
                    best, s_best = cand, s
        decision = "kept"
        if chosen is not None and s_chosen > SMOOTHNESS_REJECT[name] * s_none:
            chosen, decision = None, "dropped: undoing it roughens the spectrum"
        if best is not None and s_best < SMOOTHNESS_SWITCH * min(s_chosen, s_none):
            chosen, decision = best, "replaced by the smoothest scanned mode"
        info[name] = {
            "given": by_name[name].to_dict() if name in by_name else None,
            "decision": decision if by_name.get(name) or chosen else "none",
            "roughness_vs_none": {
                "given": s_chosen / s_none if s_none > 0 else 1.0,
                "best_scanned": s_best / s_none if s_none > 0 else 1.0,
            },
        }
        if chosen is not None:
            out.append(chosen)
    return out, info
