"""simulate_run end to end and the run-file writer (TOML + CSV/NPZ)."""

from __future__ import annotations

import csv
import math
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from effprof import simulate
from effprof.simulate import PRESETS, TractorParameters, simulate_run, write_run
from effprof.simulate.runfile import toml_dumps

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

EXPECTED_COLUMNS = [
    "t",
    "acc_left",
    "acc_right",
    "acc_axle",
    "prof_left",
    "prof_right",
    "eff_left",
    "eff_right",
    "orig_left",
    "orig_right",
]


@pytest.fixture(scope="module")
def short_run():
    return simulate_run("grass_field", speed_kmh=5.0, length_m=30.0, seed=7)


def test_short_run_shapes_and_kinematics(short_run):
    run = short_run
    n = run.n_samples
    assert n == pytest.approx(30.0 / (5.0 / 3.6) * 1000, abs=2)
    for name in EXPECTED_COLUMNS:
        col = run.columns()[name]
        assert col.shape == (n,) and np.all(np.isfinite(col))
    np.testing.assert_allclose(np.diff(run.time_s), 1e-3)
    np.testing.assert_allclose(run.distance_m, run.time_s * 5.0 / 3.6)
    assert run.solver == "linear" and not run.contact_lost
    # the profiler measures the original profile (small wheel + noise), not the effective one
    assert np.std(run.prof_left - run.orig_left) < 2e-3
    assert np.std(run.eff_left - run.orig_left) > np.std(run.prof_left - run.orig_left)


def test_reproducible_by_seed(short_run):
    again = simulate_run("grass_field", speed_kmh=5.0, length_m=30.0, seed=7)
    other = simulate_run("grass_field", speed_kmh=5.0, length_m=30.0, seed=8)
    for name, col in short_run.columns().items():
        np.testing.assert_array_equal(col, again.columns()[name])
    assert not np.allclose(short_run.acc_left, other.acc_left)


def test_midpoint_is_mean_of_wheels_for_terrain_input():
    clean = simulate_run(
        "hard_field_road",
        speed_kmh=6.0,
        length_m=25.0,
        seed=1,
        engine_amplitude_mps2=0.0,
        sensor_noise_mps2=0.0,
    )
    mean = 0.5 * (clean.acc_left + clean.acc_right)
    np.testing.assert_allclose(clean.acc_axle, mean, atol=1e-9 * np.abs(mean).max())
    noisy = simulate_run("hard_field_road", speed_kmh=6.0, length_m=25.0, seed=1)
    residual = noisy.acc_axle - 0.5 * (noisy.acc_left + noisy.acc_right)
    # what breaks the kinematics is only the engine and sensor noise
    assert np.std(residual) < 0.5 * np.std(noisy.acc_axle)
    assert np.std(residual) > 0.01


def test_engine_harmonics_appear_at_the_firing_frequency():
    from scipy import signal

    run = simulate_run("hard_field_road", speed_kmh=4.0, length_m=20.0, seed=2)
    f, p = signal.welch(run.acc_axle, fs=run.fs_hz, nperseg=4096)
    peak = f[np.argmax(np.where(f > 30, p, 0))]
    assert abs(peak - 70.0) < 2.0
    near_140 = p[(f > 135) & (f < 145)].max()
    assert near_140 > 10 * np.median(p[(f > 150) & (f < 200)])


def test_speed_variation_gives_speed_column():
    run = simulate_run(
        "hard_field_road", speed_kmh=4.0, length_m=40.0, seed=3, speed_variation=0.15
    )
    assert run.speed_varies and "v" in run.columns()
    assert np.all(run.speed_mps > 0)
    assert np.std(run.speed_mps) / np.mean(run.speed_mps) > 0.03
    assert run.distance_m[-1] == pytest.approx(40.0, abs=0.01)
    # positions are the integral of the speed
    x = np.concatenate([[0.0], np.cumsum(0.5 * (run.speed_mps[1:] + run.speed_mps[:-1]) / 1000.0)])
    np.testing.assert_allclose(run.distance_m, x, atol=1e-9)


def test_profile_statistics_original_vs_effective(short_run):
    stats = short_run.profile_statistics(band_cpm=(0.2, 2.0))
    for track in ("left", "right"):
        assert stats[f"effective_{track}"]["C_m3"] < stats[f"original_{track}"]["C_m3"]


def test_presets_are_named_and_distinct():
    assert set(PRESETS) == {"hard_field_road", "grass_field", "corn_stubble_field"}
    assert PRESETS["hard_field_road"].soil.is_rigid
    assert not PRESETS["grass_field"].soil.is_rigid
    assert simulate.get_preset("Grass-Field") is PRESETS["grass_field"]
    with pytest.raises(ValueError, match="unknown terrain preset"):
        simulate.get_preset("moon")


@pytest.mark.parametrize(
    "kwargs, err, match",
    [
        (dict(speed_kmh=-3.0), ValueError, "speed_kmh"),
        (dict(speed_kmh=float("nan")), ValueError, "speed_kmh"),
        (dict(length_m=1.0), ValueError, "length_m"),
        (dict(fs_hz=10.0), ValueError, "fs_hz"),
        (dict(contact="sometimes"), ValueError, "contact"),
        (dict(engine_firing_hz=600.0), ValueError, "engine_firing_hz"),
        (dict(vehicle={"body_mass_kg": 1.0}), TypeError, "TractorParameters"),
        (dict(seed="abc"), TypeError, "seed"),
        (dict(speed_kmh="3"), TypeError, "speed_kmh"),
    ],
)
def test_bad_options_raise(kwargs, err, match):
    with pytest.raises(err, match=match):
        simulate_run("hard_field_road", **{"length_m": 10.0, **kwargs})


def test_vehicle_parameters_are_used():
    heavy = simulate_run(
        "hard_field_road",
        speed_kmh=5.0,
        length_m=10.0,
        vehicle=TractorParameters(front_tyre_stiffness_n_per_m=250e3),
    )
    assert heavy.vehicle.front_tyre_stiffness_n_per_m == 250e3
    assert heavy.tyre_info["front"]["flat_sinkage_m"] == pytest.approx(
        heavy.vehicle.static_wheel_loads_n[0] / 250e3, rel=1e-6
    )


# ----------------------------------------------------------------------------- files
@pytest.mark.parametrize("fmt", ["npz", "csv"])
def test_written_run_parses_back(short_run, tmp_path, fmt):
    toml_path = write_run(short_run, tmp_path, fmt=fmt, name="grass-5kmh")
    assert toml_path == tmp_path / "grass-5kmh.toml"
    desc = tomllib.loads(toml_path.read_text(encoding="utf-8"))
    assert desc["run"] == {
        "file": f"grass-5kmh.{fmt}",
        "sample_rate_hz": 1000.0,
        "speed_kmh": 5.0,
        "name": "grass-5kmh",
    }
    assert desc["channels"] == {
        "left": "acc_left",
        "right": "acc_right",
        "noise": "acc_axle",
        "units": "m/s2",
    }
    assert desc["reference"] == {"left": "prof_left", "right": "prof_right", "units": "m"}
    assert desc["truth"] == {"left": "eff_left", "right": "eff_right", "units": "m"}
    for key in (
        "front_axle_mass_kg",
        "body_mass_kg",
        "front_mass_fraction",
        "front_tyre_stiffness_n_per_m",
        "front_tyre_damping_ns_per_m",
        "track_width_m",
        "wheelbase_m",
    ):
        assert isinstance(desc["vehicle"][key], float)
    assert all(isinstance(v, float) for v in desc["vehicle"].values())
    assert desc["simulation"]["preset"] == "grass_field"
    assert desc["simulation"]["seed"] == 7
    assert desc["simulation"]["soil"]["yield_pressure_pa"] == 150e3

    data_path = tmp_path / desc["run"]["file"]
    if fmt == "npz":
        with np.load(data_path) as npz:
            assert list(npz.files) == EXPECTED_COLUMNS
            for name in EXPECTED_COLUMNS:
                assert npz[name].ndim == 1
                np.testing.assert_array_equal(npz[name], short_run.columns()[name])
    else:
        with open(data_path, newline="") as f:
            rows = list(csv.reader(f))
        assert rows[0] == EXPECTED_COLUMNS
        assert rows[1] == [short_run.units()[c] for c in EXPECTED_COLUMNS]
        assert rows[1][:4] == ["s", "m/s2", "m/s2", "m/s2"]
        table = np.array(rows[2:], dtype=float)
        assert table.shape == (short_run.n_samples, len(EXPECTED_COLUMNS))
        for i, name in enumerate(EXPECTED_COLUMNS):
            np.testing.assert_allclose(
                table[:, i], short_run.columns()[name], rtol=1e-11, atol=1e-15
            )


def test_varying_speed_run_writes_speed_column(tmp_path):
    run = simulate_run("hard_field_road", speed_kmh=4.0, length_m=15.0, speed_variation=0.1)
    desc = tomllib.loads(write_run(run, tmp_path, fmt="npz", name="vary").read_text())
    assert desc["run"]["speed_column"] == "v" and "speed_kmh" not in desc["run"]
    with np.load(tmp_path / "vary.npz") as npz:
        assert "v" in npz.files
        np.testing.assert_array_equal(npz["v"], run.speed_mps)


def test_written_run_reads_with_effprof_io(short_run, tmp_path):
    io = pytest.importorskip("effprof.io")
    for fmt in ("npz", "csv"):
        path = write_run(short_run, tmp_path / fmt, fmt=fmt)
        run = io.read_run(path)
        assert run.n_samples == short_run.n_samples
        assert run.fs_hz == 1000.0
        np.testing.assert_allclose(run.accel["left"], short_run.acc_left, rtol=1e-10)
        np.testing.assert_allclose(run.accel["noise"], short_run.acc_axle, rtol=1e-10)
        np.testing.assert_allclose(run.truth["right"], short_run.eff_right, rtol=1e-10, atol=1e-15)
        np.testing.assert_allclose(
            run.reference["left"], short_run.prof_left, rtol=1e-10, atol=1e-15
        )
        assert run.vehicle["front_tyre_stiffness_n_per_m"] == 3e5


def test_write_run_bad_arguments(short_run, tmp_path):
    with pytest.raises(ValueError, match="fmt"):
        write_run(short_run, tmp_path, fmt="xlsx")
    with pytest.raises(ValueError, match="file name"):
        write_run(short_run, tmp_path, name="../escape")
    with pytest.raises(TypeError, match="SimulatedRun"):
        write_run({"t": [0.0]}, tmp_path)
    write_run(short_run, tmp_path, name="once")
    with pytest.raises(FileExistsError):
        write_run(short_run, tmp_path, name="once", overwrite=False)


@settings(max_examples=60, deadline=None)
@given(
    text=st.text(max_size=30),
    number=st.floats(allow_nan=False),
    integer=st.integers(-(2**62), 2**62),
    flag=st.booleans(),
    numbers=st.lists(st.floats(allow_nan=False, allow_infinity=False), max_size=5),
)
def test_toml_writer_round_trips(text, number, integer, flag, numbers):
    doc = {
        "title": text,
        "table": {"x": number, "n": integer, "flag": flag, "list": numbers},
        "outer": {"inner": {"s": text}, "keys": {text or "k": 1}},
    }
    back = tomllib.loads(toml_dumps(doc))
    assert back["title"] == text
    assert back["table"]["x"] == number
    assert back["table"]["n"] == integer and back["table"]["flag"] is flag
    assert back["table"]["list"] == numbers
    assert back["outer"]["inner"]["s"] == text
    assert back["outer"]["keys"] == {text or "k": 1}


def test_toml_writer_special_floats_and_bad_values():
    back = tomllib.loads(toml_dumps({"t": {"a": math.inf, "b": -math.inf, "c": math.nan}}))
    assert back["t"]["a"] == math.inf and back["t"]["b"] == -math.inf and math.isnan(back["t"]["c"])
    with pytest.raises(TypeError, match="cannot write"):
        toml_dumps({"t": {"a": object()}})


def test_rough_terrain_switches_to_lift_off_solver():
    rough = simulate.TerrainSpec.from_iso8608("F")
    auto = simulate_run("hard_field_road", terrain=rough, speed_kmh=10.0, length_m=15.0, seed=0)
    assert auto.contact_lost and auto.solver == "contact-loss"
    with pytest.warns(RuntimeWarning, match="lift off"):
        linear = simulate_run(
            "hard_field_road",
            terrain=rough,
            speed_kmh=10.0,
            length_m=15.0,
            seed=0,
            contact="linear",
        )
    assert linear.solver == "linear"
    # same terrain and noise; the responses differ only around the lift-off events
    assert not np.allclose(auto.acc_left, linear.acc_left)
    np.testing.assert_array_equal(auto.eff_left, linear.eff_left)
