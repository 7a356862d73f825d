"""Method ``sources`` (the paper): one separated source per track.

Each source is assigned to the left track, the right track or noise by an optimal assignment on
back-projected energies per channel; each track is its source back-projected onto its own wheel
channel, ``H[i, k] · s_k`` (metres; the product does not depend on ICA's sign/scale ambiguity).
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
from scipy import optimize

from effprof.methods.base import MethodInput, MethodResult, check_separation, register

__all__ = [
    "Sources",
    "assign_sources",
    "backprojected_energy",
    "backprojection",
    "profiles_from_sources",
]


def backprojection(
    mixing: np.ndarray, sources: np.ndarray, channel: int, source: int
) -> np.ndarray:
    """Contribution ``H[channel, source] · s_source`` of one source to one sensor (sensor units)."""
    return cast("np.ndarray", np.asarray(mixing)[channel, source] * np.asarray(sources)[source])


def backprojected_energy(mixing: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """Energy (mean square) of every source's contribution to every channel, shape (n, k)."""
    H = np.asarray(mixing, dtype=float)
    power = np.mean(np.asarray(sources, dtype=float) ** 2, axis=1)
    return cast("np.ndarray", H**2 * power[np.newaxis, :])


def assign_sources(mixing: np.ndarray, sources: np.ndarray, names: list[str]) -> dict[str, Any]:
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


def profiles_from_sources(
    displacements: np.ndarray, names: list[str], mixing: np.ndarray, sources: np.ndarray
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Method ``sources``: each track = its assigned source back-projected on its own channel."""
    X, H, S = check_separation(displacements, names, mixing, sources)
    names = list(names)
    a = assign_sources(H, S, names)
    kl, kr = a["by_role"]["left"], a["by_role"]["right"]
    left = backprojection(H, S, names.index("left"), kl)
    right = backprojection(H, S, names.index("right"), kr)
    return left, right, {"roles": a["roles"], "reasons": a["reasons"], "assignment": a}


@register
class Sources:
    """Each track is the source assigned to it, back-projected onto its wheel channel."""

    name = "sources"
    needs_separation = True

    def estimate_profiles(self, data: MethodInput) -> MethodResult:
        mixing, sources = data.require_separation(self.name)
        left, right, info = profiles_from_sources(data.displacements, data.names, mixing, sources)
        return MethodResult(left, right, info)
