"""Simulated tractor runs over synthetic terrain, written as effprof run files.

The simulator and the estimation pipeline meet only through files: :func:`simulate_run` makes
a :class:`SimulatedRun` and :func:`write_run` writes its data file plus a TOML run description
that ``effprof.io.read_run`` reads.

Stages: :mod:`~effprof.simulate.terrain` (spectral synthesis of two coherent tracks),
:mod:`~effprof.simulate.tyre` (tyre enveloping and soil deformation: original → effective
profile), :mod:`~effprof.simulate.tractor` (4-DOF tractor on Kelvin–Voigt tyres),
:mod:`~effprof.simulate.measured` (a profiler's data as terrain input),
:mod:`~effprof.simulate.presets` (terrain presets and vehicle families),
:mod:`~effprof.simulate.scenario` (sensors, engine noise, profiler) and
:mod:`~effprof.simulate.runfile` (CSV/NPZ + TOML writer).
"""

from __future__ import annotations

from effprof.simulate.measured import MeasuredTerrain, load_measured_terrain
from effprof.simulate.presets import PRESETS, VEHICLES, Preset, get_preset, get_vehicle
from effprof.simulate.runfile import write_run
from effprof.simulate.scenario import COLUMN_UNITS, SimulatedRun, simulate_run
from effprof.simulate.terrain import (
    ISO8608_CLASS_MEANS_M3,
    Stretch,
    TerrainProfiles,
    TerrainSpec,
    coherence_function,
    roughness_summary,
    synthesize_terrain,
)
from effprof.simulate.tractor import TractorModel, TractorParameters, VehicleResponse
from effprof.simulate.tyre import (
    RIGID_GROUND,
    PatchAverageSoil,
    SoilParameters,
    TyreParameters,
    effective_profile,
    patch_average,
    rigid_disc_envelope,
)

__all__ = [
    "COLUMN_UNITS",
    "ISO8608_CLASS_MEANS_M3",
    "MeasuredTerrain",
    "PRESETS",
    "PatchAverageSoil",
    "Preset",
    "RIGID_GROUND",
    "SimulatedRun",
    "SoilParameters",
    "Stretch",
    "TerrainProfiles",
    "TerrainSpec",
    "TractorModel",
    "TractorParameters",
    "TyreParameters",
    "VEHICLES",
    "VehicleResponse",
    "coherence_function",
    "effective_profile",
    "get_preset",
    "get_vehicle",
    "load_measured_terrain",
    "patch_average",
    "rigid_disc_envelope",
    "roughness_summary",
    "simulate_run",
    "synthesize_terrain",
    "write_run",
]
