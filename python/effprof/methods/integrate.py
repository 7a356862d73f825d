"""Method ``integrate``: each wheel's own displacement, no separation (the baseline)."""

from __future__ import annotations

from typing import Any

import numpy as np

from effprof.methods.base import MethodInput, MethodResult, register

__all__ = ["Integrate", "profiles_from_integration"]


def profiles_from_integration(
    displacements: np.ndarray, names: list[str]
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Method ``integrate``: each wheel's own (centred) displacement."""
    X = np.asarray(displacements, dtype=float)
    names = list(names)
    for role in ("left", "right"):
        if role not in names:
            raise ValueError(f"channel {role!r} is required; got channels {names}")
    left = X[names.index("left")]
    right = X[names.index("right")]
    return left - left.mean(), right - right.mean(), {"roles": [], "reasons": []}


@register
class Integrate:
    """Each wheel's own band-limited displacement, centred."""

    name = "integrate"
    needs_separation = False

    def estimate_profiles(self, data: MethodInput) -> MethodResult:
        left, right, info = profiles_from_integration(data.displacements, data.names)
        return MethodResult(left, right, info)
