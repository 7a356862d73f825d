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

Which kind of motion a resonance is, is decided by its symmetry, not by where it lies
(:func:`in_phase_share`): a bounce moves both wheels together, so over its peak the in-phase
part (L+R)/2 carries more power than the anti-phase part (L−R)/2; an axle roll the reverse.
Both parts see the same terrain through the same tyres, so the contact patch's averaging
(a notch of the excitation at speed / patch length) scales both alike and cancels in the
comparison; the same holds for the terrain's spectral slope. A data peak or scanned mode whose
symmetry contradicts its name is not inverted (the body's bounce shows in the anti-phase
spectrum of a patch-averaging soil as a bump the roll search took for the axle's roll). When no
bounce is found or kept, :func:`symmetry_bounce` looks for it in the ratio of the anti-phase to
the in-phase spectrum (the terrain's spectrum and the patch's notch divide out): the bounce
found there is reported and bounds the roughness fit band (instead of the lowest plausible
bounce), but is not inverted.
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np
from scipy import signal, stats

from effprof.dynamics import Mode, transmissibility

__all__ = [
    "in_phase_share",
    "ratio_confirms_bounce",
    "refine_modes",
    "spectral_roughness",
    "symmetry_bounce",
]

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


#: bins either side of a candidate's frequency (relative) over which its symmetry is judged
SYMMETRY_HALF_WIDTH = 0.1
#: the symmetry search uses bins where both spectra stand this many times above their floors
SYMMETRY_FLOOR_FACTOR = 2.0
#: modes the symmetry search scans: frequencies (Hz) and damping ratios
SYMMETRY_SCAN_DAMPING = (0.05, 0.1, 0.2, 0.35)
#: the roll the symmetry search fits beside the bounce lies at least this factor above it
SYMMETRY_MIN_ROLL_RATIO = 1.2


def _noise_floor(f: np.ndarray, p: np.ndarray) -> float:
    nyquist = float(f[-1])
    sel = (f >= NOISE_FLOOR_BAND[0] * nyquist) & (f <= NOISE_FLOOR_BAND[1] * nyquist)
    return float(np.median(p[sel])) if np.count_nonzero(sel) >= 8 else 0.0


def in_phase_share(
    f: np.ndarray, p_in: np.ndarray, p_anti: np.ndarray, fn_hz: float
) -> float | None:
    """Share of the in-phase part in the wheels' motion around ``fn_hz`` (None: undecidable).

    Power above each spectrum's sensor-noise floor, summed over ``fn ± SYMMETRY_HALF_WIDTH``:
    ``in / (in + anti)``. Above 0.5 the motion there is mainly in-phase (a bounce), below it
    mainly anti-phase (a roll). Sums over the peak, not ratios per bin, so a bin where the
    contact patch's notch leaves both parts on the floor counts for nothing rather than for a
    ratio of two noise values. None when neither part stands above its floor there.
    """
    sel = (f >= fn_hz * (1 - SYMMETRY_HALF_WIDTH)) & (f <= fn_hz * (1 + SYMMETRY_HALF_WIDTH))
    if not np.any(sel):
        return None
    fl_in, fl_anti = _noise_floor(f, p_in), _noise_floor(f, p_anti)
    a = float(np.sum(np.maximum(p_in[sel] - fl_in, 0.0)))
    b = float(np.sum(np.maximum(p_anti[sel] - fl_anti, 0.0)))
    # the peak must stand clear of the floors as the smoothness check requires of its bins
    if a + b <= 0 or a + b < (NOISE_FLOOR_FACTOR - 1.0) * (fl_in + fl_anti) * np.sum(sel):
        return None
    return a / (a + b)


def _symmetry_agrees(
    name: str, f: np.ndarray, p_in: np.ndarray, p_anti: np.ndarray, mode: Mode
) -> tuple[bool, float | None]:
    share = in_phase_share(f, p_in, p_anti, mode.fn_hz)
    if share is None:
        return True, None
    return (share > 0.5) == (name == "bounce"), share


def _log_t2(f: np.ndarray, fn_hz: float, zeta: float) -> np.ndarray:
    return cast("np.ndarray", np.log(np.abs(transmissibility(f, Mode("", fn_hz, zeta, ""))) ** 2))


def _ratio_fit_costs(
    f: np.ndarray,
    p_in: np.ndarray,
    p_anti: np.ndarray,
    lo_hz: float,
    hi_hz: float,
    bounces: list[tuple[float, float]],
) -> tuple[np.ndarray | None, float, tuple[float, float] | None, dict[str, Any]]:
    """Weighted residual of the log ratio anti/in for each bounce (best roll beside it).

    Returns (costs per bounce, cost with no bounce, the roll fitted beside the best bounce,
    info); costs None when too few bins stand clear of the noise floor.
    """
    fl_in, fl_anti = _noise_floor(f, p_in), _noise_floor(f, p_anti)
    q_in, q_anti = p_in - fl_in, p_anti - fl_anti
    sel = (
        (f >= lo_hz)
        & (f <= hi_hz)
        & (p_in > SYMMETRY_FLOOR_FACTOR * fl_in)
        & (p_anti > SYMMETRY_FLOOR_FACTOR * fl_anti)
        & (q_in > 0)
        & (q_anti > 0)
    )
    info: dict[str, Any] = {"bins": int(np.count_nonzero(sel))}
    if np.count_nonzero(sel) < 16:
        info["reason"] = "fewer than 16 bins where both parts stand clear of the noise floor"
        return None, math.inf, None, info
    fs_, qi, qa = f[sel], q_in[sel], q_anti[sel]
    info["band_hz"] = [float(fs_[0]), float(fs_[-1])]
    # the variance of log(q) from a Welch estimate p of q + floor grows as (p / q)^2
    weight = np.sqrt(1.0 / ((p_in[sel] / qi) ** 2 + (p_anti[sel] / qa) ** 2))
    basis, _ = np.linalg.qr(np.vander(np.log(fs_), 3) * weight[:, None])

    def residual(v: np.ndarray) -> np.ndarray:
        v = v * weight
        return cast("np.ndarray", v - (v @ basis) @ basis.T)

    r_lo, r_hi = SMOOTHNESS_SCAN_HZ["roll"]
    rolls = [(float(fn), z) for fn in np.geomspace(r_lo, r_hi, 48) for z in SYMMETRY_SCAN_DAMPING]
    zero = np.zeros_like(fs_)
    a_b = residual(np.array([_log_t2(fs_, *m) for m in bounces] + [zero]))
    a_r = residual(np.array([_log_t2(fs_, *m) for m in rolls] + [zero]))
    r0 = residual(np.log(qa / qi))
    # |r0 - a_r[j] + a_b[i]|^2 for every pair (i, j), the last row/column being "no mode"
    cost = (
        float(r0 @ r0)
        + np.sum(a_r * a_r, axis=1)[None, :]
        + np.sum(a_b * a_b, axis=1)[:, None]
        - 2.0 * (a_r @ r0)[None, :]
        + 2.0 * (a_b @ r0)[:, None]
        - 2.0 * (a_b @ a_r.T)
    )
    fb = np.array([m[0] for m in bounces] + [0.0])
    fr = np.array([m[0] for m in rolls] + [np.inf])
    cost[(fr[None, :] < SYMMETRY_MIN_ROLL_RATIO * fb[:, None])] = np.inf
    best_roll = np.argmin(cost, axis=1)
    per_bounce = cost[np.arange(cost.shape[0]), best_roll]
    i = int(np.argmin(per_bounce[:-1])) if bounces else 0
    j = int(best_roll[i]) if bounces else len(rolls)
    roll = rolls[j] if j < len(rolls) else None
    return per_bounce[:-1], float(per_bounce[-1]), roll, info


def symmetry_bounce(
    f: np.ndarray, p_in: np.ndarray, p_anti: np.ndarray, lo_hz: float, hi_hz: float
) -> tuple[Mode | None, dict[str, Any]]:
    """The bounce that best explains the ratio of the anti-phase to the in-phase acceleration
    spectrum.

    ``log(anti / in) = log|T_roll|² − log|T_bounce|² + a quadratic in log f``: both parts
    see the same terrain through the same tyres, so the terrain's spectrum and the contact
    patch's notch divide out, and the quadratic takes the two tracks' coherence (which lowers
    the anti-phase part at long wavelengths). Fitted by weighted least squares (weights from
    each bin's noise-floor share) over a grid of bounce × roll modes (the roll at least
    ``SYMMETRY_MIN_ROLL_RATIO`` above the bounce, or none) on the bins where both spectra stand
    ``SYMMETRY_FLOOR_FACTOR`` above their floors. The bounce is returned when it fits the ratio
    clearly better than no bounce (residual below ``SMOOTHNESS_SWITCH`` of it) and its motion is
    in-phase (:func:`in_phase_share`).
    """
    b_lo, b_hi = SMOOTHNESS_SCAN_HZ["bounce"]
    bounces = [(float(fn), z) for fn in np.geomspace(b_lo, b_hi, 48) for z in SYMMETRY_SCAN_DAMPING]
    costs, none, roll, info = _ratio_fit_costs(f, p_in, p_anti, lo_hz, hi_hz, bounces)
    if costs is None:
        return None, info
    i = int(np.argmin(costs))
    info["residual_vs_no_bounce"] = float(costs[i] / none) if none > 0 else 1.0
    if not info["residual_vs_no_bounce"] < SMOOTHNESS_SWITCH:
        info["reason"] = "no bounce explains the in-phase/anti-phase ratio"
        return None, info
    bounce = Mode("bounce", *bounces[i], "data (in-phase/anti-phase ratio)")
    if roll is not None:
        info["roll_fitted_beside"] = Mode("roll", *roll, "ratio fit").to_dict()
    agrees, share = _symmetry_agrees("bounce", f, p_in, p_anti, bounce)
    info["in_phase_share"] = share
    if not agrees:
        info["reason"] = "the best fitting bounce is not an in-phase motion"
        return None, info
    return bounce, info


#: a given bounce is confirmed by the ratio when the ratio's own best bounce near it lies within
#: this relative distance (a single-mode fit of a ratio that also holds the body's pitch is
#: pulled towards the pitch by up to about this much)
SYMMETRY_CONFIRM_TOLERANCE = 0.2
#: significance level of the F test by which the ratio confirms a given bounce
SYMMETRY_CONFIRM_LEVEL = 0.99


def ratio_confirms_bounce(
    f: np.ndarray,
    p_in: np.ndarray,
    p_anti: np.ndarray,
    lo_hz: float,
    hi_hz: float,
    bounce: Mode,
) -> tuple[bool, dict[str, Any]]:
    """Whether the in-phase/anti-phase ratio shows ``bounce`` (:func:`symmetry_bounce`'s model
    fitted over ``fn / 2 .. 2 fn``, where this bounce shapes the ratio, rather than the whole
    band, whose other modes and the soil's notches would drown it).

    Confirmed when a bounce at ``fn`` (its own damping or one of ``SYMMETRY_SCAN_DAMPING``: a
    half-power width read off a notched spectrum is not reliable) explains the ratio
    significantly better than no bounce (nested-model F test of its two parameters at the
    ``SYMMETRY_CONFIRM_LEVEL``), and the best bounce scanned over ``fn / 1.5 .. 1.5 fn`` lies
    within ``SYMMETRY_CONFIRM_TOLERANCE`` of it (so that a wrong given mode next to the real
    one is not confirmed by the real one's dip).
    """
    lo, hi = max(lo_hz, bounce.fn_hz / 2), min(hi_hz, bounce.fn_hz * 2)
    dampings = sorted({bounce.zeta, *SYMMETRY_SCAN_DAMPING})
    given = [(bounce.fn_hz, z) for z in dampings]
    scanned = [
        (float(fn), z)
        for fn in np.geomspace(bounce.fn_hz / 1.5, bounce.fn_hz * 1.5, 17)
        for z in SYMMETRY_SCAN_DAMPING
    ]
    costs, none, _, info = _ratio_fit_costs(f, p_in, p_anti, lo, hi, given + scanned)
    if costs is None or not none > 0:
        return False, info
    best = scanned[int(np.argmin(costs[len(given) :]))][0]
    cost = float(np.min(costs[: len(given)]))
    info["residual_vs_no_bounce"] = cost / none
    info["best_nearby_hz"] = best
    # parameters: the quadratic and the roll (no bounce), plus the bounce's two
    dof = info["bins"] - 7
    significant = dof > 0 and (
        cost <= 0
        or ((none - cost) / 2) / (cost / dof) > float(stats.f.ppf(SYMMETRY_CONFIRM_LEVEL, 2, dof))
    )
    confirmed = significant and abs(best / bounce.fn_hz - 1) <= SYMMETRY_CONFIRM_TOLERANCE
    return bool(confirmed), info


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
    f_all, p_in = signal.welch(0.5 * (aL + aR), fs=fs_hz, nperseg=nperseg)
    _, p_anti = signal.welch(0.5 * (aL - aR), fs=fs_hz, nperseg=nperseg)

    def symmetric(name: str, mode: Mode) -> bool:
        return _symmetry_agrees(name, f_all, p_in, p_anti, mode)[0]

    for name, p in (("bounce", p_in), ("roll", p_anti)):
        f = f_all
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
                if not symmetric(name, cand):
                    continue  # e.g. the body's bounce in the anti-phase spectrum: no roll
                s = spectral_roughness(f, p, cand, max_gain)
                if s < s_best:
                    best, s_best = cand, s
        decision = "kept"
        if chosen is not None and s_chosen > SMOOTHNESS_REJECT[name] * s_none:
            # the in-phase spectrum alone also holds the terrain's slope and the contact
            # patch's notch; the ratio to the anti-phase one has neither
            confirmed, confirm = (
                ratio_confirms_bounce(f_all, p_in, p_anti, lo, hi, chosen)
                if name == "bounce"
                else (False, {})
            )
            if confirmed and symmetric(name, chosen):
                decision = (
                    "kept: the in-phase/anti-phase ratio confirms it (residual "
                    f"{confirm['residual_vs_no_bounce']:.2f} of no bounce's, best nearby "
                    f"{confirm['best_nearby_hz']:.3g} Hz)"
                )
            else:
                chosen, decision = None, "dropped: undoing it roughens the spectrum"
        if best is not None and s_best < SMOOTHNESS_SWITCH * min(s_chosen, s_none):
            chosen, decision = best, "replaced by the smoothest scanned mode"
        elif chosen is not None and not symmetric(name, chosen):
            share = _symmetry_agrees(name, f_all, p_in, p_anti, chosen)[1]
            chosen = None
            decision = (
                f"dropped: its motion is mainly {'anti-phase' if name == 'bounce' else 'in-phase'}"
                f" (in-phase share {share:.2f})"
            )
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
    if not any(m.name == "bounce" for m in out):
        found, search = symmetry_bounce(f_all, p_in, p_anti, lo, hi)
        if found is not None:
            search["bounce"] = found.to_dict()
        info.setdefault("bounce", {"decision": "none"})["symmetry_search"] = search
    return out, info
