"""Terrain presets: a terrain spectrum plus the soil it is made of.

Parameters are chosen to resemble the terrains of Wang et al. (2021): the grass field's
original spectrum is the paper's (C = 1182e-8 / 1254e-8 m³, W = 1.78 / 1.95, left / right);
the hard field road is a compacted earth road of ISO 8608 class C (band RMS ≈ 8–9 mm, the
scale at which the paper's 3.7–5.4 mm estimation errors make sense); the corn stubble field is
rougher, looser and more strongly sub-Gaussian. Left/right coherence is an exponential model
tuned so that the tracks correlate about 0.6–0.7 in the 0.05–2 cycles/m band.
"""

from __future__ import annotations

from dataclasses import dataclass

from effprof.simulate.terrain import TerrainSpec
from effprof.simulate.tyre import RIGID_GROUND, SoilParameters

__all__ = ["Preset", "PRESETS", "get_preset"]


@dataclass(frozen=True)
class Preset:
    """A named terrain: original-profile spectrum and the soil under the tyres."""

    name: str
    description: str
    terrain: TerrainSpec
    soil: SoilParameters


PRESETS: dict[str, Preset] = {
    "hard_field_road": Preset(
        name="hard_field_road",
        description="compacted earth field road, rigid under the tyres (ISO 8608 class C)",
        terrain=TerrainSpec(
            C_m3=(300e-8, 320e-8),
            W=(2.05, 2.10),
            n_low_cpm=0.02,
            excess_kurtosis=-0.3,
            kurtosis_band_cpm=(0.05, 2.0),
            coherence="exponential",
            coherence_cutoff_cpm=0.35,
            name="hard_field_road",
        ),
        soil=RIGID_GROUND,
    ),
    "grass_field": Preset(
        name="grass_field",
        description="grass field on firm moist soil: sod compacts and crests yield under the tyres",
        terrain=TerrainSpec(
            C_m3=(1182e-8, 1254e-8),
            W=(1.78, 1.95),
            n_low_cpm=(0.012, 0.016),
            excess_kurtosis=-0.6,
            kurtosis_band_cpm=(0.05, 2.0),
            coherence="exponential",
            coherence_cutoff_cpm=0.35,
            name="grass_field",
        ),
        soil=SoilParameters(
            stiffness_n_per_m3=2.0e7,
            yield_pressure_pa=150e3,
            compaction_fraction=0.12,
            pan_wavelength_m=50.0,
            name="grass sod on loam",
        ),
    ),
    "corn_stubble_field": Preset(
        name="corn_stubble_field",
        description="harvested corn field: rough, loose stubble-covered soil",
        terrain=TerrainSpec(
            C_m3=(2000e-8, 2200e-8),
            W=(1.70, 1.75),
            n_low_cpm=0.012,
            excess_kurtosis=-0.8,
            kurtosis_band_cpm=(0.05, 2.0),
            coherence="exponential",
            coherence_cutoff_cpm=0.35,
            name="corn_stubble_field",
        ),
        soil=SoilParameters(
            stiffness_n_per_m3=1.0e7,
            yield_pressure_pa=100e3,
            compaction_fraction=0.2,
            pan_wavelength_m=40.0,
            name="loose loam with stubble",
        ),
    ),
}


def get_preset(preset: str | Preset) -> Preset:
    """Return a :class:`Preset` by name (or pass one through)."""
    if isinstance(preset, Preset):
        return preset
    if not isinstance(preset, str):
        raise TypeError(f"preset must be a name or a Preset, got {type(preset).__name__}")
    key = preset.strip().lower().replace("-", "_").replace(" ", "_")
    if key not in PRESETS:
        raise ValueError(f"unknown terrain preset {preset!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[key]
