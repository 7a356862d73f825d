"""Simulated tractor runs over synthetic terrain, written as effprof run files.

The simulator and the estimation pipeline meet only through files: :func:`simulate_run` makes
a :class:`SimulatedRun` and :func:`write_run` writes its data file plus a TOML run description
that ``effprof.io.read_run`` reads.

Stages: :mod:`~effprof.simulate.terrain` (spectral synthesis of two coherent tracks),
:mod:`~effprof.simulate.tyre` (tyre enveloping and soil deformation: original → effective
profile), :mod:`~effprof.simulate.tractor` (4-DOF tractor on Kelvin–Voigt tyres),
:mod:`~effprof.simulate.scenario` (sensors, engine noise, profiler) and
:mod:`~effprof.simulate.runfile` (CSV/NPZ + TOML writer).
"""

from __future__ import annotations

from effprof.simulate.presets import PRESETS, Preset, get_preset
from effprof.simulate.runfile import write_run
from effprof.simulate.scenario import COLUMN_UNITS, SimulatedRun, simulate_run
from effprof.simulate.terrain import (
    ISO8608_CLASS_MEANS_M3,
    TerrainProfiles,
    TerrainSpec,
    coherence_function,
    roughness_summary,
    synthesize_terrain,
)
from effprof.simulate.tractor import TractorModel, TractorParameters, VehicleResponse
from effprof.simulate.tyre import (
    RIGID_GROUND,
    SoilParameters,
    TyreParameters,
    effective_profile,
    rigid_disc_envelope,
)

__all__ = [
    "COLUMN_UNITS",
    "ISO8608_CLASS_MEANS_M3",
    "PRESETS",
    "Preset",
    "RIGID_GROUND",
    "SimulatedRun",
    "SoilParameters",
    "TerrainProfiles",
    "TerrainSpec",
    "TractorModel",
    "TractorParameters",
    "TyreParameters",
    "VehicleResponse",
    "coherence_function",
    "effective_profile",
    "get_preset",
    "rigid_disc_envelope",
    "roughness_summary",
    "simulate_run",
    "synthesize_terrain",
    "write_run",
]
