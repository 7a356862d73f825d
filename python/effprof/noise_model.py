"""The noise PSD of an estimated profile, for noise-corrected roughness statistics.

An estimated track is a linear combination ``y = Σ wᵢ xᵢ`` of the channel displacements, each
the double integral of its accelerometer's signal, band-passed on the distance grid and,
optionally, inverse-filtered. The accelerometers' own noise is white with one-sided PSD σᵢ²
((m/s²)²/Hz), measured from the kinematic residual
(``effprof.methods.kinematic.sensor_noise_levels``), and independent between sensors, so the
track carries noise of PSD over distance

    N(n) = Σ wᵢ² σᵢ² · v / (2π n v)⁴ · |G(n v)|²

before the band-pass (v the mean speed, f = n v; G the inverse filter's gain, averaged over
its in-phase and anti-phase parts, 1 when none is applied). ``psd.roughness`` applies the
band-pass's power response itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from effprof.dynamics import DEFAULT_MAX_INVERSE_GAIN, transmissibility

__all__ = ["TrackNoise", "NOISE_LEVEL_REL_SE"]

#: relative standard error assumed for a measured noise level: the median over the residual's
#: high-frequency bins scatters by a few per cent; the rest covers a noise floor that is not
#: exactly white
NOISE_LEVEL_REL_SE = 0.1


@dataclass
class TrackNoise:
    """Noise model of one estimated track (see the module docstring)."""

    accel_psd: float  # Σ wᵢ² σᵢ², (m/s²)²/Hz
    speed_mps: float
    source: str
    modes: list[Any] = field(default_factory=list)  # inverse-filter modes, [] if not applied
    max_gain: float = DEFAULT_MAX_INVERSE_GAIN
    rel_se: float = NOISE_LEVEL_REL_SE
    #: resonances known (vehicle table, data) but not undone: the track still carries them
    residual_modes: list[Any] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.accel_psd) and self.accel_psd >= 0):
            raise ValueError(f"accel_psd must be >= 0, got {self.accel_psd!r}")
        if not (math.isfinite(self.speed_mps) and self.speed_mps > 0):
            raise ValueError(f"speed_mps must be positive, got {self.speed_mps!r}")

    def inverse_gain_sq(self, n_cpm: np.ndarray) -> np.ndarray:
        """Mean over the bounce and roll parts of the inverse filter's squared gain."""
        n = np.asarray(n_cpm, dtype=float)
        if not self.modes:
            return np.ones_like(n)
        eps = 1.0 / (4.0 * self.max_gain**2)
        f_hz = n * self.speed_mps
        by_name = {m.name: m for m in self.modes}
        total = np.zeros_like(n)
        for name in ("bounce", "roll"):
            mode = by_name.get(name)
            if mode is None:
                total += 1.0
                continue
            t = transmissibility(f_hz, mode)
            total += np.abs(np.conj(t) / (np.abs(t) ** 2 + eps)) ** 2
        return 0.5 * total

    def psd(self, n_cpm: np.ndarray) -> np.ndarray:
        """Noise PSD (m³) of the track over spatial frequency, before the band-pass."""
        n = np.asarray(n_cpm, dtype=float)
        v = self.speed_mps
        with np.errstate(divide="ignore"):
            base = np.where(
                n > 0, self.accel_psd * v / (2 * math.pi * np.maximum(n, 1e-300) * v) ** 4, 0.0
            )
        return cast("np.ndarray", base * self.inverse_gain_sq(n))

    def to_dict(self) -> dict[str, Any]:
        """Plain description for the report."""
        return {
            "accel_noise_psd_m2s4_per_hz": self.accel_psd,
            "speed_mps": self.speed_mps,
            "source": self.source,
            "inverse_filter_modes": [m.name for m in self.modes],
            "rel_se": self.rel_se,
            "resonances_not_undone": [
                {"name": m.name, "fn_hz": m.fn_hz} for m in self.residual_modes
            ],
        }
