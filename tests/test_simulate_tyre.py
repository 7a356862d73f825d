"""Tyre enveloping and soil deformation: original → effective profile."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from effprof.simulate.presets import PRESETS, get_preset
from effprof.simulate.terrain import roughness_summary, synthesize_terrain
from effprof.simulate.tyre import (
    RIGID_GROUND,
    SoilParameters,
    TyreParameters,
    effective_profile,
    rigid_disc_envelope,
)

DX = 0.01
FRONT = TyreParameters(
    radius_m=0.6, width_m=0.38, static_load_n=11870.0, vertical_stiffness_n_per_m=3e5
)
SOFT = SoilParameters(stiffness_n_per_m3=5e6, yield_pressure_pa=60e3, name="soft")


def _sine(wavelength_m: float, amplitude_m: float, n: int = 4000) -> np.ndarray:
    x = DX * np.arange(n)
    return amplitude_m * np.sin(2 * np.pi * x / wavelength_m)


@pytest.mark.parametrize("soil", [RIGID_GROUND, SOFT])
def test_flat_ground_gives_zero_effective_profile(soil):
    eff, info = effective_profile(np.zeros(2000), DX, FRONT, soil, return_info=True)
    np.testing.assert_allclose(eff, 0.0, atol=1e-9)
    assert info["flat_sinkage_m"] >= FRONT.static_deflection_m - 1e-12


def test_rigid_ground_static_deflection_is_load_over_stiffness():
    _, info = effective_profile(np.zeros(2000), DX, FRONT, RIGID_GROUND, return_info=True)
    assert info["flat_sinkage_m"] == pytest.approx(FRONT.static_load_n / 3e5, rel=1e-6)
    assert info["soil_sinkage_m"] == pytest.approx(0.0, abs=1e-9)
    # contact patch of a 0.6 m tyre deflected ~4 cm: 2 sqrt(2 R δ) ≈ 0.44 m
    assert info["flat_patch_length_m"] == pytest.approx(2 * math.sqrt(2 * 0.6 * 0.0396), abs=0.03)


def test_enveloping_passes_long_waves_and_filters_short_ones():
    long_wave = _sine(20.0, 0.02)
    eff_long = effective_profile(long_wave, DX, FRONT)
    assert np.std(eff_long) / np.std(long_wave) == pytest.approx(1.0, abs=0.01)
    short_wave = _sine(0.4, 0.003)
    eff_short = effective_profile(short_wave, DX, FRONT)
    assert np.std(eff_short - eff_short.mean()) < 0.3 * np.std(short_wave)


@pytest.mark.parametrize("half_width_m", [0.08, 0.2])
def test_yielding_soil_flattens_a_crest_more_than_rigid_ground(half_width_m):
    x = DX * np.arange(3000)
    bump = 0.04 * np.exp(-(((x - 15.0) / half_width_m) ** 2))  # 4 cm crest
    rigid = effective_profile(bump, DX, FRONT, RIGID_GROUND)
    yielding = effective_profile(bump, DX, FRONT, SoilParameters(2e7, 100e3))
    assert 0.0 < yielding.max() < 0.85 * rigid.max()
    assert rigid.max() < bump.max()  # the tyre envelops part of it even on rigid ground


def test_grass_preset_effective_profile_is_smoother_than_original():
    preset = get_preset("grass_field")
    terrain = synthesize_terrain(preset.terrain, 250.0, dx_m=DX, seed=5)
    eff = effective_profile(terrain.tracks, DX, FRONT, preset.soil)
    for orig_track, eff_track in zip(terrain.tracks, eff, strict=True):
        o = roughness_summary(orig_track, DX)
        e = roughness_summary(eff_track, DX)
        assert e["rms_m"] < o["rms_m"]
        assert e["rms_band_m"] < 0.95 * o["rms_band_m"]
        assert e["C_m3"] < 0.7 * o["C_m3"]
        assert e["W"] > o["W"] + 0.1


def test_hard_road_effective_equals_enveloped_original():
    preset = PRESETS["hard_field_road"]
    assert preset.soil.is_rigid
    terrain = synthesize_terrain(preset.terrain, 120.0, dx_m=DX, seed=1)
    eff = effective_profile(terrain.left_m, DX, FRONT, preset.soil)
    # long waves carried through unchanged: low-passed versions agree closely
    from scipy import signal

    sos = signal.butter(4, 0.3, fs=1 / DX, output="sos")
    lo_orig = signal.sosfiltfilt(sos, terrain.left_m)
    lo_eff = signal.sosfiltfilt(sos, eff)
    assert np.std(lo_eff - lo_orig) < 0.05 * np.std(lo_orig)


@settings(max_examples=25, deadline=None)
@given(
    st.lists(st.floats(-0.05, 0.05, allow_nan=False), min_size=64, max_size=200),
    st.floats(0.02, 0.3),
)
def test_rigid_disc_rests_on_the_profile(heights, radius):
    z = np.asarray(heights)
    h = rigid_disc_envelope(z, DX, radius)
    assert np.all(h >= z - 1e-12)  # never below the terrain under its centre
    assert np.all(h <= np.max(z) + 1e-12)
    # flat terrain: the disc follows it exactly
    np.testing.assert_allclose(rigid_disc_envelope(np.full(100, 0.3), DX, radius), 0.3)


def test_two_dimensional_input_is_per_track():
    z = np.vstack([_sine(5.0, 0.01, 1500), _sine(3.0, 0.02, 1500)])
    both = effective_profile(z, DX, FRONT)
    np.testing.assert_allclose(both[1], effective_profile(z[1], DX, FRONT), atol=1e-10)


@pytest.mark.parametrize(
    "maker, match",
    [
        (lambda: TyreParameters(-0.6, 0.38, 1e4, 3e5), "radius"),
        (lambda: TyreParameters(0.6, 0.38, 1e4, float("nan")), "stiffness"),
        (lambda: TyreParameters(0.6, 0.38, 1e5, 3e5), "deflection"),
        (lambda: SoilParameters(stiffness_n_per_m3=0.0), "stiffness"),
        (lambda: SoilParameters(yield_pressure_pa=-5.0), "yield"),
        (lambda: SoilParameters(compaction_fraction=1.0), "compaction"),
    ],
)
def test_bad_parameters_raise(maker, match):
    with pytest.raises(ValueError, match=match):
        maker()


def test_bad_profiles_raise():
    with pytest.raises(ValueError, match="NaN"):
        effective_profile(np.array([0.0, np.nan] * 50), DX, FRONT)
    with pytest.raises(ValueError, match="1-D"):
        effective_profile(np.zeros((2, 2, 50)), DX, FRONT)
    with pytest.raises(ValueError, match="shorter than the tyre window"):
        effective_profile(np.zeros(40), DX, FRONT)
    with pytest.raises(TypeError, match="TyreParameters"):
        effective_profile(np.zeros(400), DX, {"radius_m": 0.6})
    with pytest.raises(ValueError, match="dx_m"):
        rigid_disc_envelope(np.zeros(400), -0.01, 0.1)
