"""Tyre–terrain interaction: from the original profile to the effective one.

Model (quasi-static, per position x along the track):

* The tyre is a circle of radius R with a bed of independent radial springs (the classic
  radial-spring enveloping model): a point of the terrain that the undeformed circle would
  penetrate by d is pushed back with pressure ``k_c d`` (Pa), k_c chosen so that on flat rigid
  ground the static load gives the static deflection ``load / vertical_stiffness``.
* Deformable soil is an elasto-plastic Winkler layer in series with that bed: elastic stiffness
  ``k_s`` (N/m³), and it yields at the bearing pressure ``p_y`` (Pa). The local contact pressure
  is therefore ``min(k_eff d, p_y)`` with ``k_eff = 1 / (1/k_c + 1/k_s)``, and zero where the
  tyre does not touch. Crests that carry more than ``p_y`` are pushed down (flattened).
* A loose top layer may be compacted by a fraction of its height above a smoother pan (a
  height-dependent sinkage that lowers all wavelengths shorter than the pan's).
* The height of the tyre circle is found so that the contact pressure integrated over the
  tyre width and the contact length carries the static wheel load. The *effective profile* is
  that height, offset so that flat ground gives zero.

On rigid ground (``k_s = p_y = inf``) this is pure enveloping: the tyre averages over its
contact patch and bridges short troughs. On soft soil the patch grows and crests yield, so the
effective profile loses short-wave content (lower C, higher W) and its crests are flattened.
Plastic history (a crest crushed by the front of the patch stays crushed) and rutting by the
front tyres ahead of the rear ones are not modelled.

A second, simpler family (:class:`PatchAverageSoil`) stands beside it so that results can be
checked on a soil/tyre model the estimation was not tuned on: the tyre averages the original
profile uniformly over its contact patch (a box filter, not the radial-spring envelope), and the
soil then flattens crests by a fixed fraction of their height above the local mean level
(troughs are left as they are). With no flattening it is exactly the patch average.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike

__all__ = [
    "TyreParameters",
    "SoilParameters",
    "PatchAverageSoil",
    "patch_average",
    "RIGID_GROUND",
    "effective_profile",
    "rigid_disc_envelope",
]


def _positive(value: float, what: str, allow_inf: bool = False) -> float:
    value = float(value)
    ok = value > 0 and (math.isfinite(value) or (allow_inf and value == math.inf))
    if not ok:
        raise ValueError(
            f"{what} must be a positive{'' if allow_inf else ' finite'} number, got {value}"
        )
    return value


@dataclass(frozen=True)
class TyreParameters:
    """One tyre: radius (m), width (m), static load (N) and vertical stiffness (N/m)."""

    radius_m: float
    width_m: float
    static_load_n: float
    vertical_stiffness_n_per_m: float

    def __post_init__(self) -> None:
        _positive(self.radius_m, "tyre radius_m")
        _positive(self.width_m, "tyre width_m")
        _positive(self.static_load_n, "tyre static_load_n")
        _positive(self.vertical_stiffness_n_per_m, "tyre vertical_stiffness_n_per_m")
        if self.static_deflection_m >= 0.5 * self.radius_m:
            raise ValueError(
                f"static tyre deflection {self.static_deflection_m:.3f} m is more than half the "
                f"radius {self.radius_m} m: the load or the stiffness is wrong"
            )

    @property
    def static_deflection_m(self) -> float:
        """Deflection on flat rigid ground under the static load."""
        return self.static_load_n / self.vertical_stiffness_n_per_m


@dataclass(frozen=True)
class SoilParameters:
    """Deformable ground under a tyre.

    ``stiffness_n_per_m3`` (inf = rigid) and ``yield_pressure_pa`` (bearing pressure, inf = no
    yield) make the elasto-plastic Winkler layer. ``compaction_fraction`` is the share of the
    loose top layer that the tyre compacts: the layer lies on a firmer pan that follows the
    surface only at wavelengths longer than ``pan_wavelength_m``, so heights relative to the pan
    shrink by this fraction under the tyre (0 = no compaction).
    """

    stiffness_n_per_m3: float = math.inf
    yield_pressure_pa: float = math.inf
    compaction_fraction: float = 0.0
    pan_wavelength_m: float = 50.0
    name: str = "rigid"

    def __post_init__(self) -> None:
        _positive(self.stiffness_n_per_m3, "soil stiffness_n_per_m3", allow_inf=True)
        _positive(self.yield_pressure_pa, "soil yield_pressure_pa", allow_inf=True)
        if not (0.0 <= float(self.compaction_fraction) < 0.9):
            raise ValueError(
                f"soil compaction_fraction must lie in [0, 0.9), got {self.compaction_fraction}"
            )
        _positive(self.pan_wavelength_m, "soil pan_wavelength_m")

    @property
    def is_rigid(self) -> bool:
        """True for undeformable ground."""
        return (
            math.isinf(self.stiffness_n_per_m3)
            and math.isinf(self.yield_pressure_pa)
            and self.compaction_fraction == 0.0
        )

    def compacted(self, profile: np.ndarray, dx_m: float) -> np.ndarray:
        """Surface after compaction of the loose layer (periodic profile along the last axis)."""
        if self.compaction_fraction == 0.0:
            return profile
        n_cpm = np.fft.rfftfreq(profile.shape[-1], d=dx_m)
        pan_response = 1.0 / (1.0 + (n_cpm * self.pan_wavelength_m) ** 4)
        pan = np.fft.irfft(np.fft.rfft(profile, axis=-1) * pan_response, n=profile.shape[-1])
        return profile - self.compaction_fraction * (profile - pan)

    def to_dict(self) -> dict[str, Any]:
        """Plain-type description (inf written as inf)."""
        return {
            "name": self.name,
            "stiffness_n_per_m3": self.stiffness_n_per_m3,
            "yield_pressure_pa": self.yield_pressure_pa,
            "compaction_fraction": self.compaction_fraction,
            "pan_wavelength_m": self.pan_wavelength_m,
        }


RIGID_GROUND = SoilParameters()


@dataclass(frozen=True)
class PatchAverageSoil:
    """Contact-patch average plus crest flattening (the second soil/tyre model family).

    The effective profile is the original profile averaged uniformly over ``patch_length_m``
    (None: the tyre's flat-ground patch ``2 sqrt(2 R δ)``, δ its static deflection), after which
    every crest loses ``crest_flattening`` of its height above the running mean over
    ``crest_reference_m`` (0 = no flattening: the effective profile is the patch average).
    """

    patch_length_m: float | None = None
    crest_flattening: float = 0.3
    crest_reference_m: float = 1.5
    name: str = "patch average"

    def __post_init__(self) -> None:
        if self.patch_length_m is not None:
            _positive(self.patch_length_m, "soil patch_length_m")
        if not (0.0 <= float(self.crest_flattening) < 1.0):
            raise ValueError(
                f"soil crest_flattening must lie in [0, 1), got {self.crest_flattening}"
            )
        _positive(self.crest_reference_m, "soil crest_reference_m")

    @property
    def is_rigid(self) -> bool:
        """The patch model always smooths: never rigid ground in the elasto-plastic sense."""
        return False

    def patch_length_for(self, tyre: TyreParameters) -> float:
        """Length (m) of the averaging patch under ``tyre``."""
        if self.patch_length_m is not None:
            return float(self.patch_length_m)
        return 2.0 * math.sqrt(2.0 * tyre.radius_m * tyre.static_deflection_m)

    def to_dict(self) -> dict[str, Any]:
        """Plain-type description (``model`` names the family)."""
        return {
            "model": "patch_average",
            "name": self.name,
            "patch_length_m": (
                "tyre contact patch" if self.patch_length_m is None else self.patch_length_m
            ),
            "crest_flattening": self.crest_flattening,
            "crest_reference_m": self.crest_reference_m,
        }


def patch_average(profile: ArrayLike, dx_m: float, length_m: float) -> np.ndarray:
    """Uniform (box) average of a periodic profile over ``length_m`` centred on each point.

    The window holds the odd number of grid points nearest to ``length_m / dx_m``.
    """
    z, dx_m = _check_profile(profile, dx_m)
    length_m = _positive(length_m, "length_m")
    z2 = np.atleast_2d(z)
    half = max(0, int(round(0.5 * length_m / dx_m - 0.5)))
    half = min(half, z2.shape[1] // 2 - 1)
    if half == 0:
        return cast("np.ndarray", z.copy())
    padded = np.concatenate([z2[:, -half:], z2, z2[:, :half]], axis=1)
    csum = np.concatenate([np.zeros((z2.shape[0], 1)), np.cumsum(padded, axis=1)], axis=1)
    width = 2 * half + 1
    out = (csum[:, width:] - csum[:, :-width]) / width
    return cast("np.ndarray", out.reshape(z.shape))


def _patch_effective(
    z: np.ndarray, dx_m: float, tyre: TyreParameters, soil: PatchAverageSoil
) -> tuple[np.ndarray, dict[str, float]]:
    patch = soil.patch_length_for(tyre)
    enveloped = patch_average(z, dx_m, patch)
    out = enveloped
    if soil.crest_flattening > 0:
        reference = patch_average(enveloped, dx_m, soil.crest_reference_m)
        out = enveloped - soil.crest_flattening * np.maximum(enveloped - reference, 0.0)
    return out, {
        "flat_sinkage_m": tyre.static_deflection_m,
        "soil_sinkage_m": 0.0,
        "flat_patch_length_m": patch,
    }


def _check_profile(z: ArrayLike, dx_m: float) -> tuple[np.ndarray, float]:
    arr = np.asarray(z, dtype=float)
    if arr.ndim not in (1, 2) or arr.shape[-1] < 16:
        raise ValueError("profile must be a 1-D (N,) or 2-D (tracks, N) array with N >= 16")
    if not np.all(np.isfinite(arr)):
        raise ValueError("profile contains NaN or inf")
    dx_m = _positive(dx_m, "dx_m")
    return arr, dx_m


def _windows(z2: np.ndarray, half: int) -> np.ndarray:
    """(tracks, N, 2*half+1) circular windows of a periodic profile."""
    padded = np.concatenate([z2[:, -half:], z2, z2[:, :half]], axis=1) if half else z2
    return sliding_window_view(padded, 2 * half + 1, axis=1)


def rigid_disc_envelope(profile: ArrayLike, dx_m: float, radius_m: float) -> np.ndarray:
    """Path of the lowest point of a rigid disc of ``radius_m`` rolling over ``profile``.

    The disc touches the highest point of the terrain under it: ``h(x) = max_ξ z(x+ξ) - (R -
    sqrt(R² - ξ²))``. Troughs narrower than the disc are bridged (a profiler's small wheel). The
    profile is treated as periodic (as synthesised).
    """
    z, dx_m = _check_profile(profile, dx_m)
    radius_m = _positive(radius_m, "radius_m")
    z2 = np.atleast_2d(z)
    half = int(math.floor(radius_m / dx_m))
    half = min(half, z2.shape[1] // 2 - 1)
    out = z2.copy()
    for j in range(1, half + 1):
        drop = radius_m - math.sqrt(max(radius_m**2 - (j * dx_m) ** 2, 0.0))
        np.maximum(out, np.roll(z2, -j, axis=1) - drop, out=out)
        np.maximum(out, np.roll(z2, j, axis=1) - drop, out=out)
    return cast("np.ndarray", out.reshape(z.shape))


class _ContactModel:
    """Radial-spring tyre on elasto-plastic soil, discretised on the profile grid."""

    def __init__(self, tyre: TyreParameters, soil: SoilParameters, dx_m: float) -> None:
        self.tyre = tyre
        self.soil = soil
        self.dx = dx_m
        r = tyre.radius_m
        delta = tyre.static_deflection_m
        # carcass bed stiffness from flat rigid ground: load = k_c b dx Σ (δ - drop)+
        half_flat = int(math.ceil(math.sqrt(2 * r * delta) / dx_m)) + 1
        xi = dx_m * np.arange(-half_flat, half_flat + 1)
        drop = r - np.sqrt(np.maximum(r**2 - xi**2, 0.0))
        self.k_bed = tyre.static_load_n / (
            tyre.width_m * dx_m * np.sum(np.maximum(delta - drop, 0))
        )
        k_s = soil.stiffness_n_per_m3
        self.k_eff = self.k_bed if math.isinf(k_s) else 1.0 / (1.0 / self.k_bed + 1.0 / k_s)
        self.p_yield = soil.yield_pressure_pa
        # flat-ground sinkage with a generous window, then a window 1.6 times the flat patch
        # (the circle rises ~9 cm at that reach for R = 0.6 m, beyond any field's short bumps)
        self.half = max(1, int(math.floor(0.95 * r / dx_m)))
        self._set_window(self.half)
        flat_height = self.solve(np.zeros((1, 1)), np.zeros((1, 1, 2 * self.half + 1)))
        self.flat_sinkage_m = float(-flat_height[0, 0])
        xi_full = dx_m * np.arange(-self.half, self.half + 1)
        contact = (self.flat_sinkage_m - self.drop) > 0
        patch_half = float(np.max(np.abs(xi_full[contact]))) if contact.any() else dx_m
        self.flat_patch_length_m = 2 * patch_half
        self.half = max(2, min(self.half, int(math.ceil((1.6 * patch_half + 0.03) / dx_m))))
        self._set_window(self.half)

    def _set_window(self, half: int) -> None:
        r = self.tyre.radius_m
        xi = self.dx * np.arange(-half, half + 1)
        self.drop = r - np.sqrt(np.maximum(r**2 - xi**2, 0.0))

    def force_and_slope(self, height: np.ndarray, reach: np.ndarray) -> tuple[np.ndarray, ...]:
        """Carried load (N) and its derivative with respect to the tyre height (N/m).

        ``reach`` is the terrain height minus the circle's rise at each window offset.
        """
        penetration = reach - height[..., None]
        elastic = penetration > 0
        pressure = np.maximum(penetration, 0.0, out=penetration)
        pressure *= self.k_eff
        if math.isfinite(self.p_yield):
            elastic &= pressure < self.p_yield
            np.minimum(pressure, self.p_yield, out=pressure)
        scale = self.tyre.width_m * self.dx
        force = scale * pressure.sum(axis=-1)
        slope = -scale * self.k_eff * elastic.sum(axis=-1)
        return force, slope

    def solve(self, height_guess: np.ndarray, window: np.ndarray) -> np.ndarray:
        """Tyre height (lowest point of the undeformed circle) that carries the static load.

        Safeguarded Newton on the piecewise-linear load/height relation, iterating only the
        positions that have not converged yet (most converge in two or three steps).
        """
        load = self.tyre.static_load_n
        shape = height_guess.shape
        reach = window.reshape(-1, window.shape[-1]) - self.drop
        top = np.max(reach, axis=-1)  # at or above this height nothing touches
        h = np.minimum(height_guess.reshape(-1).astype(float), top)
        lo = np.full_like(h, -np.inf)
        hi = top.copy()
        step0 = max(self.tyre.static_deflection_m, 0.01)
        tolerance_n = 1e-7 * load
        active = np.arange(h.size)
        for _ in range(200):
            if active.size == 0:
                break
            ha = h[active]
            part = reach if active.size == h.size else reach[active]
            force, slope = self.force_and_slope(ha, part)
            residual = force - load
            done = (np.abs(residual) < tolerance_n) | (hi[active] - lo[active] < 1e-10)
            too_low = residual > 0
            la = np.where(too_low, ha, lo[active])
            ua = np.where(too_low, hi[active], ha)
            with np.errstate(divide="ignore", invalid="ignore"):
                newton = ha - residual / slope
            ok = np.isfinite(newton) & (newton > la) & (newton < ua)
            fallback = np.where(
                np.isfinite(la), 0.5 * (la + ua), ha - np.maximum(step0, 2.0 * (ua - ha))
            )
            lo[active] = la
            hi[active] = ua
            h[active] = np.where(done, ha, np.where(ok, newton, fallback))
            active = active[~done]
        else:
            raise ValueError(
                "tyre/soil equilibrium did not converge: the soil cannot carry the tyre load "
                "within the tyre's reach; raise the soil stiffness or yield pressure"
            )
        return cast("np.ndarray", h.reshape(shape))


def effective_profile(
    profile: ArrayLike,
    dx_m: float,
    tyre: TyreParameters,
    soil: SoilParameters | PatchAverageSoil = RIGID_GROUND,
    *,
    return_info: bool = False,
) -> np.ndarray | tuple[np.ndarray, dict[str, float]]:
    """Effective profile seen by ``tyre`` rolling over ``profile`` (periodic, grid step ``dx_m``).

    ``soil`` is an elasto-plastic :class:`SoilParameters` (radial-spring tyre) or a
    :class:`PatchAverageSoil` (patch average plus crest flattening).
    ``profile`` is (N,) or (tracks, N) in metres. Returns the same shape: the height of the
    tyre's contact circle relative to its height on flat ground of the same soil. With
    ``return_info`` also a dict with the flat-ground sinkage (tyre deflection + soil sinkage,
    m), the flat contact-patch length (m) and the carcass bed stiffness (Pa/m).
    """
    z, dx_m = _check_profile(profile, dx_m)
    if not isinstance(tyre, TyreParameters):
        raise TypeError(f"tyre must be TyreParameters, got {type(tyre).__name__}")
    if isinstance(soil, PatchAverageSoil):
        out, info = _patch_effective(z, dx_m, tyre, soil)
        return (out, info) if return_info else out
    if not isinstance(soil, SoilParameters):
        raise TypeError(
            f"soil must be SoilParameters or PatchAverageSoil, got {type(soil).__name__}"
        )
    model = _ContactModel(tyre, soil, dx_m)
    z2 = soil.compacted(np.atleast_2d(z), dx_m)
    if z2.shape[1] <= 2 * model.half + 1:
        raise ValueError(
            f"profile of {z2.shape[1]} points is shorter than the tyre window "
            f"({2 * model.half + 1} points at dx={dx_m} m)"
        )
    window = _windows(z2, model.half)
    weights = np.maximum(model.flat_sinkage_m - model.drop, 0.0)
    guess = (window @ (weights / weights.sum())) - model.flat_sinkage_m
    height = model.solve(guess, window)
    out = (height + model.flat_sinkage_m).reshape(z.shape)
    if return_info:
        return out, {
            "flat_sinkage_m": model.flat_sinkage_m,
            "soil_sinkage_m": model.flat_sinkage_m - tyre.static_deflection_m,
            "flat_patch_length_m": model.flat_patch_length_m,
            "bed_stiffness_pa_per_m": model.k_bed,
        }
    return out
