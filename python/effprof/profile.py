"""Compatibility shim: the names of the former single module ``effprof.profile``.

Nothing is defined here. The estimation methods live in :mod:`effprof.methods` (one module per
method) and the vehicle dynamics with the inverse filter in :mod:`effprof.dynamics`; this module
re-exports their public functions and constants under the names that code written against
``effprof.profile`` imports. New code should import from the owning modules.
"""

from __future__ import annotations

from effprof.config import DEFAULT_KINEMATIC_THRESHOLD, METHODS
from effprof.dynamics import (
    DEFAULT_AXLE_ROLL_INERTIA_KGM2,
    DEFAULT_MAX_INVERSE_GAIN,
    Mode,
    identify_modes,
    inverse_filter,
    transmissibility,
    vehicle_modes,
)
from effprof.methods.integrate import profiles_from_integration
from effprof.methods.kinematic import (
    DEFAULT_SHRINK_SMOOTHING,
    KINEMATIC_CONSISTENCY_LIMIT,
    kinematic_annihilator,
    kinematic_consistency,
    kinematic_projection,
    rigid_axle_basis,
    sensor_noise_levels,
    wiener_shrink,
)
from effprof.methods.sources import (
    assign_sources,
    backprojected_energy,
    backprojection,
    profiles_from_sources,
)
from effprof.methods.subspace import classify_noise, kinematic_residuals, profiles_from_subspace

__all__ = [
    "DEFAULT_AXLE_ROLL_INERTIA_KGM2",
    "DEFAULT_KINEMATIC_THRESHOLD",
    "DEFAULT_MAX_INVERSE_GAIN",
    "DEFAULT_SHRINK_SMOOTHING",
    "KINEMATIC_CONSISTENCY_LIMIT",
    "METHODS",
    "Mode",
    "assign_sources",
    "backprojected_energy",
    "backprojection",
    "classify_noise",
    "identify_modes",
    "inverse_filter",
    "kinematic_annihilator",
    "kinematic_consistency",
    "kinematic_projection",
    "kinematic_residuals",
    "profiles_from_integration",
    "profiles_from_sources",
    "profiles_from_subspace",
    "rigid_axle_basis",
    "sensor_noise_levels",
    "transmissibility",
    "vehicle_modes",
    "wiener_shrink",
]
