"""The estimation methods, one module each, behind one interface (:mod:`effprof.methods.base`).

- ``sources`` (:mod:`~effprof.methods.sources`, the paper): one ICA source per track,
  back-projected onto its wheel channel.
- ``subspace`` (:mod:`~effprof.methods.subspace`): ICA as a denoiser; the noise sources
  removed, each wheel rebuilt from the terrain sources.
- ``kinematic`` (:mod:`~effprof.methods.kinematic`, the default): no ICA; a noise-weighted
  projection of the three channels onto the rigid-axle terrain plane.
- ``integrate`` (:mod:`~effprof.methods.integrate`): each wheel's own displacement (baseline).

All work on the observed channel displacements ``X`` (n × N, on the uniform distance grid,
band-limited) and, for the separating ones, an ICA result (``mixing`` H, n × k and ``sources``
S, k × N with ``X ≈ H S``). :func:`get_method` returns a method by its ``EstimateConfig.method``
name; a new method is a module with a class decorated with :func:`register`, imported below.
"""

from __future__ import annotations

from effprof.config import METHODS
from effprof.methods import integrate, kinematic, sources, subspace
from effprof.methods.base import (
    EstimationMethod,
    MethodInput,
    MethodResult,
    get_method,
    register,
    registered,
)

__all__ = [
    "EstimationMethod",
    "MethodInput",
    "MethodResult",
    "get_method",
    "integrate",
    "kinematic",
    "register",
    "registered",
    "sources",
    "subspace",
]

if set(registered()) != set(METHODS):  # pragma: no cover - a method added to one list only
    raise ImportError(
        f"effprof.config.METHODS {METHODS} and the registered methods {registered()} differ"
    )
