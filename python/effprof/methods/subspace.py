"""Method ``subspace`` (ICA as a denoiser): the noise sources removed, the wheels rebuilt.

The noise sources are identified by rigid-axle kinematics when a midpoint channel exists (terrain
moves a rigid axle so that ``H_mid ≈ (H_left + H_right)/2``), else by back-projected energy;
each wheel's displacement is rebuilt from all the other (terrain) sources. This keeps what the two
tracks share.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np

from effprof.config import DEFAULT_KINEMATIC_THRESHOLD
from effprof.methods.base import MethodInput, MethodResult, check_separation, register
from effprof.methods.sources import assign_sources

__all__ = ["Subspace", "classify_noise", "kinematic_residuals", "profiles_from_subspace"]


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
    return cast("np.ndarray", violation / np.maximum(norm, 1e-300))


def classify_noise(
    mixing: np.ndarray,
    sources: np.ndarray,
    names: list[str],
    *,
    kinematic_threshold: float = DEFAULT_KINEMATIC_THRESHOLD,
) -> dict[str, Any]:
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


def profiles_from_subspace(
    displacements: np.ndarray,
    names: list[str],
    mixing: np.ndarray,
    sources: np.ndarray,
    *,
    kinematic_threshold: float = DEFAULT_KINEMATIC_THRESHOLD,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Method ``subspace``: each wheel rebuilt from all terrain (non-noise) sources."""
    X, H, S = check_separation(displacements, names, mixing, sources)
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


@register
class Subspace:
    """Each wheel rebuilt from every source not classified as noise."""

    name = "subspace"
    needs_separation = True

    def estimate_profiles(self, data: MethodInput) -> MethodResult:
        mixing, sources = data.require_separation(self.name)
        left, right, info = profiles_from_subspace(
            data.displacements,
            data.names,
            mixing,
            sources,
            kinematic_threshold=data.config.kinematic_threshold,
        )
        return MethodResult(left, right, info)
