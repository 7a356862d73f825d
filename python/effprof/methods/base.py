"""The interface every estimation method implements, and the registry of methods by name.

A method turns the prepared displacements (band-limited, on the distance grid) and their context
(the raw accelerations, the sampling, the speed, the configuration and, for the methods that need
one, the ICA separation) into the left and right profiles plus the fields it reports.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from effprof.config import EstimateConfig

__all__ = [
    "EstimationMethod",
    "MethodInput",
    "MethodResult",
    "check_separation",
    "get_method",
    "register",
    "registered",
]


@dataclass
class MethodInput:
    """What a method works on.

    Attributes:
        displacements: (n, N) band-limited channel displacements on the distance grid (m).
        names: the channel roles, one per row ("left", "right" and optionally "noise").
        accel: (n, T) the accelerations (m/s²) the displacements came from, per time sample.
        fs_hz: sampling rate of ``accel``.
        speed_mps: (T,) forward speed per time sample.
        config: the estimation parameters.
        mixing: (n, k) ICA mixing matrix H, or None when no separation was run.
        sources: (k, N) ICA sources S with ``X ≈ H S``, or None.
    """

    displacements: np.ndarray
    names: list[str]
    accel: np.ndarray
    fs_hz: float
    speed_mps: np.ndarray
    config: EstimateConfig
    mixing: np.ndarray | None = None
    sources: np.ndarray | None = None

    def require_separation(self, method: str) -> tuple[np.ndarray, np.ndarray]:
        """``(mixing, sources)``; a ValueError when the method needs them and they are absent."""
        if self.mixing is None or self.sources is None:
            raise ValueError(f"method {method!r} needs an ICA separation (mixing and sources)")
        return self.mixing, self.sources


@dataclass
class MethodResult:
    """What a method returns.

    Attributes:
        left, right: (N,) profiles in metres on the grid.
        info: how they were obtained; ``roles`` and ``reasons`` (one per source, empty for the
            methods without separation) and method-specific entries that go to the report's
            ``separation`` (``kinematic_residuals``, ``energy_share``, ``assignment``).
        warnings: messages for the report's warning list.
        projection: the report's ``projection`` entry (method ``kinematic``), else None.
        unshrunk: ``(left, right)`` before a shrinkage the method applied (the roughness
            statistics undo it), else None.
    """

    left: np.ndarray
    right: np.ndarray
    info: dict[str, Any]
    warnings: list[str] = field(default_factory=list)
    projection: dict[str, Any] | None = None
    unshrunk: tuple[np.ndarray, np.ndarray] | None = None


class EstimationMethod(Protocol):
    """An estimation method: a ``name`` (the value of ``EstimateConfig.method``), whether it
    needs the ICA separation, and the step from the prepared displacements to the profiles."""

    name: str
    needs_separation: bool

    def estimate_profiles(self, data: MethodInput) -> MethodResult:
        """The left and right profiles of ``data`` and the fields to report."""
        ...


_REGISTRY: dict[str, EstimationMethod] = {}


def register(cls: type[Any]) -> type[Any]:
    """Class decorator: register one instance of ``cls`` under ``cls.name``."""
    method: EstimationMethod = cls()
    if method.name in _REGISTRY:
        raise ValueError(f"estimation method {method.name!r} is registered twice")
    _REGISTRY[method.name] = method
    return cls


def registered() -> tuple[str, ...]:
    """Names of the registered methods, in registration order."""
    return tuple(_REGISTRY)


def get_method(name: str) -> EstimationMethod:
    """The method registered as ``name`` (ValueError naming the known ones otherwise)."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"method must be one of {', '.join(_REGISTRY)}, got {name!r}") from None


def check_separation(
    displacements: np.ndarray, names: list[str], mixing: np.ndarray, sources: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The displacements, mixing and sources as float arrays, checked to fit each other."""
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
