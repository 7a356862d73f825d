"""Simulator model families: each does what its physics says; measured terrain round-trips."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal, stats

from effprof import simulate as S
from effprof.simulate.terrain import roughness_summary, synthesize_terrain
from effprof.simulate.tractor import TractorModel
from effprof.simulate.tyre import TyreParameters, effective_profile, patch_average

DX = 0.01
FRONT = TyreParameters(0.6, 0.38, 11870.0, 3e5)


def _terrain(seed: int = 3, length: float = 120.0, **kw) -> np.ndarray:
    spec = S.TerrainSpec(C_m3=4e-6, W=2.0, **kw)
    return synthesize_terrain(spec, length, dx_m=DX, seed=seed).tracks


def test_patch_soil_without_flattening_is_the_enveloped_original():
    z = _terrain()
    soil = S.PatchAverageSoil(crest_flattening=0.0)
    eff = effective_profile(z, DX, FRONT, soil)
    patch = soil.patch_length_for(FRONT)
    assert patch == pytest.approx(2 * np.sqrt(2 * 0.6 * FRONT.static_deflection_m))
    np.testing.assert_array_equal(eff, patch_average(z, DX, patch))
    # a box average: a wave whose length is the patch vanishes, long waves pass
    points = 2 * round(0.5 * patch / DX - 0.5) + 1
    x = DX * np.arange(points * 150)  # periodic record (the filter is circular)
    assert np.std(patch_average(np.sin(2 * np.pi * x / (points * DX)), DX, patch)) < 1e-12
    long_wave = np.sin(2 * np.pi * x / (x.size * DX / 3))
    assert np.std(patch_average(long_wave, DX, patch)) == pytest.approx(np.std(long_wave), 1e-3)


def test_patch_soil_flattens_crests_not_troughs():
    z = _terrain()
    plain = effective_profile(z, DX, FRONT, S.PatchAverageSoil(crest_flattening=0.0))
    flat = effective_profile(z, DX, FRONT, S.PatchAverageSoil(crest_flattening=0.5))
    drop = plain - flat
    assert np.all(drop >= -1e-15)  # never raised
    reference = patch_average(plain, DX, 1.5)
    np.testing.assert_allclose(drop[plain <= reference], 0.0, atol=1e-15)  # troughs untouched
    short_plain = (plain - reference)[0]
    short_flat = (flat - patch_average(flat, DX, 1.5))[0]
    assert stats.skew(short_flat) < stats.skew(short_plain) - 0.3
    s_plain = roughness_summary(plain[0], DX)
    s_flat = roughness_summary(flat[0], DX)
    assert s_flat["C_m3"] < s_plain["C_m3"] and s_flat["rms_m"] < s_plain["rms_m"]


def test_simulated_run_uses_the_patch_family():
    soil = S.PatchAverageSoil(crest_flattening=0.0, patch_length_m=0.3)
    run = S.simulate_run("hard_field_road", speed_kmh=6.0, length_m=20.0, soil=soil, seed=2)
    np.testing.assert_allclose(
        run.effective_front_grid, patch_average(run.terrain.tracks, run.terrain.dx_m, 0.3)
    )
    assert run.tyre_info["front"]["flat_patch_length_m"] == 0.3


def _transfer_peak(run: S.SimulatedRun, part: str, lo: float, hi: float) -> float:
    sign = 1.0 if part == "bounce" else -1.0
    a = 0.5 * (run.acc_left + sign * run.acc_right)
    e = 0.5 * (run.eff_left + sign * run.eff_right)
    dt = 1.0 / run.fs_hz
    e_dd = np.gradient(np.gradient(e, dt), dt)
    f, p_xy = signal.csd(e_dd, a, fs=run.fs_hz, nperseg=8192)
    _, p_xx = signal.welch(e_dd, fs=run.fs_hz, nperseg=8192)
    sel = (f >= lo) & (f <= hi)
    return float(f[sel][np.argmax(np.abs(p_xy[sel]) / p_xx[sel])])


@pytest.mark.parametrize("vehicle", sorted(S.VEHICLES))
def test_vehicle_family_resonances_show_in_the_data(vehicle):
    run = S.simulate_run(
        "hard_field_road",
        speed_kmh=7.5,
        length_m=150.0,
        vehicle=vehicle,
        seed=1,
        sensor_noise_mps2=0.0,
        engine_amplitude_mps2=0.0,
    )
    modes = TractorModel(run.vehicle).modes()
    axle_roll = next(m["frequency_hz"] for m in modes if m["dominant_dof"] == "axle roll")
    body = [m["frequency_hz"] for m in modes if m["dominant_dof"] in ("bounce", "pitch")]
    assert 1.7 <= min(body) and max(body) <= 4.5 and 4.0 <= axle_roll <= 11.0
    roll_peak = _transfer_peak(run, "roll", 3.0, 14.0)
    assert roll_peak == pytest.approx(axle_roll, rel=0.06)
    bounce_peak = _transfer_peak(run, "bounce", 1.0, 6.0)
    assert min(abs(bounce_peak / f - 1) for f in body) < 0.08


def test_vehicle_families_differ():
    roll = {
        name: next(
            m["frequency_hz"] for m in TractorModel(p).modes() if m["dominant_dof"] == "axle roll"
        )
        for name, p in S.VEHICLES.items()
    }
    assert roll["heavy_soft"] < 5.5 < roll["midsize"] < 7.5 < roll["light_stiff"]
    with pytest.raises(ValueError, match="unknown vehicle"):
        S.get_vehicle("tank")


@pytest.mark.parametrize("waviness", [1.5, 3.5])
def test_terrain_waviness_range(waviness):
    spec = S.TerrainSpec(C_m3=2e-6, W=waviness, n_low_cpm=0.01)
    z = synthesize_terrain(spec, 400.0, dx_m=0.02, seed=5).left_m
    assert roughness_summary(z, 0.02)["W"] == pytest.approx(waviness, abs=0.1)


def test_stretches_are_local_and_non_gaussian():
    x0 = 0.0
    base = S.TerrainSpec(C_m3=2e-6, W=2.0, n_low_cpm=0.05)
    stretches = (
        S.Stretch("potholes", 10.0, 60.0, depth_m=0.05, length_m=0.4, spacing_m=3.0),
        S.Stretch("tramline", 70.0, 100.0, depth_m=0.04, length_m=1.0, gain=0.5),
        S.Stretch("rough", 110.0, 140.0, length_m=1.0, gain=3.0),
    )
    plain = synthesize_terrain(base, 160.0, dx_m=DX, x_start_m=x0, seed=4)
    laid = synthesize_terrain(base.with_changes(stretches=stretches), 160.0, dx_m=DX, seed=4)
    x, dz = plain.x_m, laid.tracks - plain.tracks
    outside = (x < 9.0) | ((x > 61.0) & (x < 69.0)) | ((x > 101.0) & (x < 109.0)) | (x > 141.0)
    np.testing.assert_allclose(dz[:, outside], 0.0, atol=1e-15)
    holes = (x > 10) & (x < 60)
    assert np.all(dz[:, holes] <= 1e-15) and dz[:, holes].min() < -0.025
    assert stats.kurtosis(laid.tracks[0, holes]) > stats.kurtosis(plain.tracks[0, holes]) + 1
    rut = (x > 72) & (x < 98)
    np.testing.assert_allclose(laid.tracks[:, rut], 0.5 * plain.tracks[:, rut] - 0.04)
    rough = (x > 112) & (x < 138)
    np.testing.assert_allclose(laid.tracks[:, rough], 3.0 * plain.tracks[:, rough])
    with pytest.raises(ValueError, match="unknown stretch kind"):
        S.Stretch("crater", 0.0, 1.0)
    with pytest.raises(ValueError, match="end_m must exceed"):
        S.Stretch("rough", 5.0, 1.0)


# ------------------------------------------------------------------ measured terrain input


@pytest.fixture(scope="module")
def measured_profile():
    rng = np.random.default_rng(0)
    x = np.arange(0.0, 80.0, 0.005)  # finer than the simulation grid
    base = synthesize_terrain(S.TerrainSpec(C_m3=3e-6, W=2.5), 80.0, dx_m=0.005, seed=1)
    left = base.left_m[: x.size]
    right = base.right_m[: x.size] + 1e-4 * rng.standard_normal(x.size)
    return x, left, right


def _expected_orig(run, x, z):
    grid, tracks = S.MeasuredTerrain(x, z[0], z[1]).on_grid(run.terrain.dx_m)
    start = grid[0] + run.vehicle.wheelbase_m + 2.0 + run.vehicle.rear_tyre_radius_m
    return np.interp(run.distance_m, grid - start, tracks[0])


@pytest.mark.parametrize("fmt", ["csv", "npz", "array"])
def test_measured_terrain_round_trips(tmp_path, measured_profile, fmt):
    x, left, right = measured_profile
    if fmt == "csv":
        source = tmp_path / "profile.csv"
        table = np.column_stack([x, left, right])
        np.savetxt(source, table, delimiter=",", header="distance,height,height_right", comments="")
    elif fmt == "npz":
        source = tmp_path / "profile.npz"
        np.savez(source, distance=x, height=left, height_right=right)
    else:
        source = np.column_stack([x, left, right])
    run = S.simulate_run(terrain=source, speed_kmh=6.0, seed=0)
    # the run drives as far as the profile allows, over exactly the given heights
    assert run.length_m == pytest.approx(80.0 - 2 * 2.8 - 2.5, abs=0.05)
    np.testing.assert_allclose(run.orig_left, _expected_orig(run, x, (left, right)), atol=1e-9)
    grid_x = run.terrain.x_m
    back = np.interp(grid_x, x - x[0] - (2.5 + 2.8), left)
    inside = (grid_x > grid_x[0] + 1) & (grid_x < grid_x[-1] - 1)
    detrended = signal.detrend(back)
    assert np.corrcoef(run.terrain.left_m[inside], detrended[inside])[0, 1] > 0.999
    assert run.preset == "measured" and run.terrain.spec.n_tracks == 2
    written = S.write_run(run, tmp_path / "out", name="measured-run")
    assert 'kind = "measured"' in written.read_text()


def test_measured_single_track_drives_both_wheels(tmp_path, measured_profile):
    x, left, _ = measured_profile
    source = tmp_path / "one.csv"
    np.savetxt(source, np.column_stack([x * 1e3, left * 1e3]), delimiter=",")
    terrain = S.load_measured_terrain(source, units="mm")
    run = S.simulate_run(terrain=terrain, speed_kmh=4.0, length_m=30.0)
    np.testing.assert_array_equal(run.orig_left, run.orig_right)
    assert run.length_m == pytest.approx(30.0, abs=0.01)
    assert terrain.to_dict()["right_track"] == "copy of the left"


def test_measured_terrain_errors(tmp_path, measured_profile):
    x, left, _ = measured_profile
    with pytest.raises(ValueError, match="increase strictly"):
        S.load_measured_terrain(np.column_stack([x[::-1], left]))
    bad = left.copy()
    bad[5] = np.nan
    with pytest.raises(ValueError, match="NaN or inf at point 5"):
        S.load_measured_terrain(np.column_stack([x, bad]))
    with pytest.raises(ValueError, match="2 or 3 columns"):
        S.load_measured_terrain(np.ones((100, 5)))
    with pytest.raises(ValueError, match="exceeds what the measured profile allows"):
        S.simulate_run(terrain=np.column_stack([x, left]), length_m=500.0)
    with pytest.raises(ValueError, match="too short"):
        S.simulate_run(terrain=np.column_stack([x[:1000], left[:1000]]))
    with pytest.raises(FileNotFoundError, match="does not exist"):
        S.load_measured_terrain(tmp_path / "missing.csv")
    (tmp_path / "p.xlsx").write_text("x")
    with pytest.raises(ValueError, match=r"\.csv or \.npz"):
        S.load_measured_terrain(tmp_path / "p.xlsx")
    np.savez(tmp_path / "wrong.npz", a=x, b=left)
    with pytest.raises(ValueError, match="needs arrays 'distance' and 'height'"):
        S.load_measured_terrain(tmp_path / "wrong.npz")
    (tmp_path / "text.csv").write_text("distance,height\nm,m\n0,1\n1,abc\n")
    with pytest.raises(ValueError, match="not a numeric CSV"):
        S.load_measured_terrain(tmp_path / "text.csv")
    with pytest.raises(ValueError, match="units must be one of"):
        S.load_measured_terrain(np.column_stack([x, left]), units="ft")
    with pytest.raises(TypeError, match="terrain must be"):
        S.simulate_run(terrain=42)
