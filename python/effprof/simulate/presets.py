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
from effprof.simulate.tractor import TractorParameters
from effprof.simulate.tyre import RIGID_GROUND, PatchAverageSoil, SoilParameters

__all__ = ["Preset", "PRESETS", "get_preset", "VEHICLES", "get_vehicle"]


@dataclass(frozen=True)
class Preset:
    """A named terrain: original-profile spectrum and the soil under the tyres."""

    name: str
    description: str
    terrain: TerrainSpec
    soil: SoilParameters | PatchAverageSoil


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


#: vehicle families: the default mid-size tractor and two that differ the way real ones do
#: (modes of the 4-DOF model: bounce / axle roll)
VEHICLES: dict[str, TractorParameters] = {
    # 4.8 t body, 0.5 t axle: bounce 3.1 Hz, pitch 2.5 Hz, axle roll 6.4 Hz
    "midsize": TractorParameters(),
    # small tractor, light front axle on stiff, narrow tyres: bounce 3.8 Hz, axle roll 10.5 Hz
    "light_stiff": TractorParameters(
        body_mass_kg=3200.0,
        front_axle_mass_kg=300.0,
        front_axle_roll_inertia_kgm2=160.0,
        front_tyre_stiffness_n_per_m=430e3,
        rear_tyre_stiffness_n_per_m=700e3,
        front_tyre_damping_ns_per_m=1800.0,
        body_pitch_inertia_kgm2=4200.0,
        body_roll_inertia_kgm2=1200.0,
        front_tyre_radius_m=0.5,
        front_tyre_width_m=0.3,
    ),
    # large tractor on soft, wide tyres: bounce/pitch 1.7-2.0 Hz, axle roll 4.8 Hz
    "heavy_soft": TractorParameters(
        body_mass_kg=8500.0,
        front_axle_mass_kg=800.0,
        front_axle_roll_inertia_kgm2=420.0,
        front_tyre_stiffness_n_per_m=240e3,
        rear_tyre_stiffness_n_per_m=400e3,
        front_tyre_damping_ns_per_m=2500.0,
        rear_tyre_damping_ns_per_m=3500.0,
        body_pitch_inertia_kgm2=16000.0,
        body_roll_inertia_kgm2=4500.0,
        wheelbase_m=2.9,
        front_tyre_radius_m=0.7,
        rear_tyre_radius_m=0.9,
        front_tyre_width_m=0.48,
        rear_tyre_width_m=0.62,
    ),
}


def get_vehicle(vehicle: str | TractorParameters) -> TractorParameters:
    """Vehicle parameters by family name (see :data:`VEHICLES`), or pass parameters through."""
    if isinstance(vehicle, TractorParameters):
        return vehicle
    if not isinstance(vehicle, str):
        raise TypeError(
            f"vehicle must be a name or TractorParameters, got {type(vehicle).__name__}"
        )
    key = vehicle.strip().lower().replace("-", "_").replace(" ", "_")
    if key not in VEHICLES:
        raise ValueError(f"unknown vehicle {vehicle!r}; choose one of {sorted(VEHICLES)}")
    return VEHICLES[key]
