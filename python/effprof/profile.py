"""Separated sources -> effective profiles in metres (domain.md §2.4, §7).

Three estimation methods, all working on the observed channel displacements ``X`` (n × N, on
the uniform distance grid, band-limited) and, for the separating ones, an ICA result
(``mixing`` H, n × k and ``sources`` S, k × N with ``X ≈ H S``):

- ``sources`` (the paper): each source is assigned to the left track, the right track or noise
  by an optimal assignment on back-projected energies per channel; each track is its source
  back-projected onto its own wheel channel, ``H[i, k] · s_k`` (metres; the product does not
  depend on ICA's sign/scale ambiguity).
- ``subspace`` (ICA as a denoiser): identify the noise sources, by rigid-axle kinematics when
  a midpoint channel exists (terrain moves a rigid axle so that ``H_mid ≈ (H_left + H_right)/2``),
  else by back-projected energy, and rebuild each wheel's displacement from all the other
  (terrain) sources. This keeps what the two tracks share.
- ``kinematic`` (no ICA): the rigid-axle kinematics themselves define the terrain plane
  ``X_mid = (X_left + X_right)/2``; the three channels are projected onto it by generalised
  least squares, weighted by each sensor's noise level measured from the kinematic residual
  ``a_mid − (a_left + a_right)/2`` (:func:`sensor_noise_levels`, :func:`kinematic_projection`).
  The midpoint becomes a redundant third look at the terrain; nothing is removed that moves the
  axle rigidly, so the tracks' shared long waves are kept. ``benches/accuracy.py`` measured it
  more accurate than the others on every preset and speed (the pipeline's default).
- ``integrate``: each wheel's own displacement, no separation (the baseline).

An optional inverse tyre/axle filter (``inverse_filter``) undoes the wheel-centre dynamics in the
band: single-DOF base-excitation transmissibilities for the in-phase (bounce) and anti-phase
(axle roll) motion, from vehicle parameters (:func:`vehicle_modes`) or identified in the data's
spectra (:func:`identify_modes`), inverted with Tikhonov regularisation.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import optimize, signal

from effprof.config import DEFAULT_INVERSE_MAX_GAIN, DEFAULT_KINEMATIC_THRESHOLD
from effprof.preprocess import butter_sos

DEFAULT_MAX_INVERSE_GAIN = DEFAULT_INVERSE_MAX_GAIN
#: default front-axle roll inertia about the pivot when the run gives none (domain.md §6)
DEFAULT_AXLE_ROLL_INERTIA_KGM2 = 300.0


def _channel_index(names: list[str], role: str) -> int | None:
    return names.index(role) if role in names else None


def _check_separation(
    displacements: np.ndarray, names: list[str], mixing: np.ndarray, sources: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    X = np.asarray(displacements, dtype=float)
    H = np.asarray(mixing)
    S = np.asarray(sources)
    if np.iscomplexobj(H) or np.iscomplexobj(S):
        raise TypeError("profiles need a real-valued separation (real mixing and sources)")
    H, S = H.astype(float), S.astype(float)
    if X.ndim != 2 or len(names) != X.shape[0]:
        raise ValueError(
            f"displacements must be (channels x samples) with one row per name {names}, "
            f"got shape {X.shape}"
        )
    if H.ndim != 2 or S.ndim != 2 or H.shape[1] != S.shape[0] or H.shape[0] != X.shape[0]:
        raise ValueError(
            f"mixing (n x k) and sources (k x N) do not fit {X.shape[0]} channels: "
            f"mixing {H.shape}, sources {S.shape}"
        )
    if S.shape[1] != X.shape[1]:
        raise ValueError(f"sources have {S.shape[1]} samples, displacements {X.shape[1]}")
    for role in ("left", "right"):
        if role not in names:
            raise ValueError(f"channel {role!r} is required; got channels {names}")
    return X, H, S


def backprojection(mixing: np.ndarray, sources: np.ndarray, channel: int, source: int):
    """Contribution ``H[channel, source] · s_source`` of one source to one sensor (sensor units)."""
    return np.asarray(mixing)[channel, source] * np.asarray(sources)[source]


def backprojected_energy(mixing: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """Energy (mean square) of every source's contribution to every channel, shape (n, k)."""
    H = np.asarray(mixing, dtype=float)
    power = np.mean(np.asarray(sources, dtype=float) ** 2, axis=1)
    return H**2 * power[np.newaxis, :]


def assign_sources(mixing: np.ndarray, sources: np.ndarray, names: list[str]) -> dict:
    """Optimal assignment of sources to the roles left/right(/noise) by back-projected energy.

    The score of source k for role r is the share of channel r's energy carried by source k
    (scale-free per channel); ``scipy.optimize.linear_sum_assignment`` maximises the total.
    Sources left over (more sources than roles) are noise. Returns ``{"roles": [...],
    "reasons": [...], "by_role": {role: k}, "energy_share": (roles x k) list}``.
    """
    E = backprojected_energy(mixing, sources)
    names = list(names)
    roles = [r for r in ("left", "right", "noise") if r in names]
    rows = [names.index(r) for r in roles]
    share = E[rows] / np.maximum(E[rows].sum(axis=1, keepdims=True), 1e-300)
    k = E.shape[1]
    if k < 2:
        raise ValueError("at least 2 sources are needed to assign the left and right tracks")
    # left and right must be served first when sources are fewer than roles
    if k < len(roles):
        roles, rows, share = roles[:k], rows[:k], share[:k]
    row_ind, col_ind = optimize.linear_sum_assignment(-share)
    source_roles = ["noise"] * k
    reasons = ["not assigned to a track (more sources than roles): noise"] * k
    by_role: dict[str, int] = {}
    for r, c in zip(row_ind, col_ind, strict=True):
        role = roles[r]
        source_roles[c] = role
        by_role[role] = int(c)
        reasons[c] = (
            f"optimal assignment: carries {100 * share[r, c]:.1f} % of the {role} channel's energy"
        )
    return {
        "roles": source_roles,
        "reasons": reasons,
        "by_role": by_role,
        "energy_share": share.tolist(),
        "share_roles": roles,
    }


def kinematic_residuals(mixing: np.ndarray, names: list[str]) -> np.ndarray:
    """Relative violation of rigid-axle kinematics by each mixing column, shape (k,).

    ``r_k = |H_mid,k − (H_left,k + H_right,k)/2| / ‖H[:, k]‖`` with "noise" the midpoint
    channel. 0 for a terrain-driven column; 1 for a source seen only by the midpoint sensor,
    0.5 for one seen only by a wheel sensor (at most sqrt(1.5)).
    """
    H = np.asarray(mixing, dtype=float)
    names = list(names)
    if not all(r in names for r in ("left", "right", "noise")):
        raise ValueError("kinematic residuals need the left, right and noise (midpoint) channels")
    i, j, m = names.index("left"), names.index("right"), names.index("noise")
    violation = np.abs(H[m] - 0.5 * (H[i] + H[j]))
    norm = np.linalg.norm(H, axis=0)
    return violation / np.maximum(norm, 1e-300)


def classify_noise(
    mixing: np.ndarray,
    sources: np.ndarray,
    names: list[str],
    *,
    kinematic_threshold: float = DEFAULT_KINEMATIC_THRESHOLD,
) -> dict:
    """Roles "terrain"/"noise" of each source for the subspace method, with reasons.

    With a midpoint ("noise") channel the sources are ranked by their relative kinematic residual
    (:func:`kinematic_residuals`); a source whose residual exceeds ``kinematic_threshold``
    (default 0.45; a source seen by one wheel sensor only scores 0.5, by the midpoint only 1) is
    noise, while at least one terrain source is kept. When none exceeds it, every source is
    terrain and the method reduces to plain integration. (Always discarding the worst-ranked
    source, on the grounds that a rigid axle leaves only two consistent directions, was measured
    on simulated runs to discard terrain and double the error, so it is not done.)
    Without a midpoint channel: the energy assignment of
    :func:`assign_sources` decides (sources not assigned to a track are noise).
    """
    H = np.asarray(mixing, dtype=float)
    names = list(names)
    k = H.shape[1]
    if "noise" in names:
        res = kinematic_residuals(H, names)
        order = np.argsort(-res)
        roles = ["terrain"] * k
        reasons = [""] * k
        n_noise = 0
        for rank, idx in enumerate(order):
            above = res[idx] > kinematic_threshold
            head = f"kinematic residual {res[idx]:.3f} (rank {rank + 1} of {k}) "
            if above and n_noise < k - 1:
                roles[idx] = "noise"
                reasons[idx] = head + (
                    f"> threshold {kinematic_threshold:g}: violates H_mid = (H_left + H_right)/2"
                )
                n_noise += 1
            elif above:
                reasons[idx] = head + (
                    f"> threshold {kinematic_threshold:g}, kept as terrain: at least one terrain "
                    "source is needed"
                )
            else:
                reasons[idx] = head + (
                    f"<= threshold {kinematic_threshold:g}: consistent with rigid-axle terrain "
                    "motion"
                )
        return {"roles": roles, "reasons": reasons, "kinematic_residuals": res.tolist()}
    assigned = assign_sources(H, sources, names)
    roles = ["noise" if r == "noise" else "terrain" for r in assigned["roles"]]
    reasons = [
        ("terrain: " if r == "terrain" else "noise: ")
        + why
        + " (no midpoint channel: decided by back-projected energy)"
        for r, why in zip(roles, assigned["reasons"], strict=True)
    ]
    return {"roles": roles, "reasons": reasons, "energy_share": assigned["energy_share"]}


def profiles_from_sources(
    displacements: np.ndarray, names: list[str], mixing: np.ndarray, sources: np.ndarray
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Method ``sources``: each track = its assigned source back-projected on its own channel."""
    X, H, S = _check_separation(displacements, names, mixing, sources)
    names = list(names)
    a = assign_sources(H, S, names)
    kl, kr = a["by_role"]["left"], a["by_role"]["right"]
    left = backprojection(H, S, names.index("left"), kl)
    right = backprojection(H, S, names.index("right"), kr)
    return left, right, {"roles": a["roles"], "reasons": a["reasons"], "assignment": a}


def profiles_from_subspace(
    displacements: np.ndarray,
    names: list[str],
    mixing: np.ndarray,
    sources: np.ndarray,
    *,
    kinematic_threshold: float = DEFAULT_KINEMATIC_THRESHOLD,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Method ``subspace``: each wheel rebuilt from all terrain (non-noise) sources."""
    X, H, S = _check_separation(displacements, names, mixing, sources)
    names = list(names)
    c = classify_noise(H, S, names, kinematic_threshold=kinematic_threshold)
    terrain = np.array([r == "terrain" for r in c["roles"]])
    if not np.any(terrain):
        raise ValueError(
            "every source was classified as noise; raise kinematic_threshold or check the "
            "channel roles (is 'noise' really the axle midpoint?)"
        )
    rebuilt = H[:, terrain] @ S[terrain]
    left = rebuilt[names.index("left")]
    right = rebuilt[names.index("right")]
    return left, right, c


def profiles_from_integration(
    displacements: np.ndarray, names: list[str]
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Method ``integrate``: each wheel's own (centred) displacement."""
    X = np.asarray(displacements, dtype=float)
    names = list(names)
    for role in ("left", "right"):
        if role not in names:
            raise ValueError(f"channel {role!r} is required; got channels {names}")
    left = X[names.index("left")]
    right = X[names.index("right")]
    return left - left.mean(), right - right.mean(), {"roles": [], "reasons": []}


# ---------------------------------------------------------------------------------------------
# inverse tyre/axle filter


@dataclass
class Mode:
    """A single-DOF base-excited mode: natural frequency (Hz) and damping ratio."""

    name: str
    fn_hz: float
    zeta: float
    source: str  # how it was obtained

    def to_dict(self) -> dict:
        return asdict(self)


def transmissibility(f_hz: np.ndarray, mode: Mode) -> np.ndarray:
    """Wheel-centre displacement / effective-profile input of a base-excited 1-DOF system."""
    r = np.asarray(f_hz, dtype=float) / mode.fn_hz
    num = 1.0 + 2j * mode.zeta * r
    return num / (1.0 - r**2 + 2j * mode.zeta * r)


def _vehicle_value(vehicle: dict, key: str, default: float | None = None) -> float:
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


def vehicle_modes(vehicle: dict) -> list[Mode]:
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


# ---------------------------------------------------------------------------------------------
# kinematic projection: noise-weighted (GLS) projection onto the rigid-axle terrain plane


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
        f, p = signal.csd(r, a[i], fs=fs_hz, nperseg=nperseg)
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
    f, p_rr = signal.welch(r, fs=fs_hz, nperseg=nperseg)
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
) -> tuple[np.ndarray, np.ndarray, dict]:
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
    return (csum[hi] - csum[lo]) / (hi - lo)


def wiener_shrink(
    profile_m: np.ndarray,
    dx_m: float,
    speed_mps: float,
    accel_noise_psd: float,
    band_cpm: tuple[float, float],
    *,
    filter_order: int = 4,
    smoothing: float = DEFAULT_SHRINK_SMOOTHING,
) -> tuple[np.ndarray, dict]:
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
