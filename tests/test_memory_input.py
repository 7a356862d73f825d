"""Runs from memory: DataFrame, xarray Dataset and mapping input equal the file route."""

from __future__ import annotations

import numpy as np
import pytest

from effprof.io import Run, RunError, read_run

FS = 200.0


@pytest.fixture(scope="module")
def columns():
    rng = np.random.default_rng(5)
    n = 2000
    return {
        "t": np.arange(n) / FS,
        "acc_l": rng.standard_normal(n) * 0.3,
        "acc_r": rng.standard_normal(n) * 0.3,
        "acc_mid": rng.standard_normal(n) * 0.2,
        "v": np.full(n, 1.0) + 0.1 * np.sin(np.arange(n) / 300),
        "prof_l": rng.standard_normal(n),
    }


FIELDS = dict(left="acc_l", right="acc_r", noise="acc_mid", speed_column="v")


@pytest.fixture(scope="module")
def from_file(columns, tmp_path_factory):
    path = tmp_path_factory.mktemp("run") / "run.csv"
    data = np.column_stack(list(columns.values()))
    np.savetxt(path, data, delimiter=",", header=",".join(columns), comments="", fmt="%.17g")
    return read_run(path, time_column="t", units="g", **FIELDS)


def assert_same_run(run, reference):
    assert run.fs_hz == pytest.approx(reference.fs_hz)
    np.testing.assert_allclose(run.time_s, reference.time_s)
    np.testing.assert_allclose(run.speed_mps, reference.speed_mps)
    assert run.accel.keys() == reference.accel.keys()
    for role in run.accel:
        np.testing.assert_allclose(run.accel[role], reference.accel[role])
    assert run.meta["units"] == reference.meta["units"]


def test_mapping_equals_the_file(columns, from_file):
    run = read_run(dict(columns), time_column="t", units="g", **FIELDS)
    assert_same_run(run, from_file)
    assert run.meta["format"] == "memory" and run.meta["file"] is None


def test_dataframe_equals_the_file(columns, from_file):
    pd = pytest.importorskip("pandas")
    frame = pd.DataFrame(columns)
    assert_same_run(read_run(frame, time_column="t", units="g", **FIELDS), from_file)
    # a time-delta index is the time base, attrs["units"] the units row
    indexed = frame.drop(columns="t").set_index(pd.to_timedelta(columns["t"], unit="s"))
    indexed.attrs["units"] = {"acc_l": "g", "acc_r": "g", "acc_mid": "g", "v": "m/s"}
    assert_same_run(read_run(indexed, **FIELDS), from_file)


def test_xarray_dataset_equals_the_file(columns, from_file):
    xr = pytest.importorskip("xarray")
    data_vars = {
        name: ("time", values, {"units": "g"} if name.startswith("acc") else {})
        for name, values in columns.items()
        if name != "t"
    }
    dataset = xr.Dataset(data_vars, coords={"time": columns["t"]})
    assert_same_run(read_run(dataset, **FIELDS), from_file)
    with pytest.raises(RunError, match="one \\(time or sample\\) dimension"):
        read_run(xr.Dataset({"a": (("x", "y"), np.zeros((3, 4)))}))


def test_from_arrays_and_role_named_columns(columns):
    run = Run.from_arrays(
        columns["acc_l"], columns["acc_r"], columns["acc_mid"], sample_rate_hz=FS, speed_kmh=3.6
    )
    assert run.fs_hz == FS and run.speed_mps[0] == pytest.approx(1.0)
    np.testing.assert_array_equal(run.accel["noise"], columns["acc_mid"])
    same = read_run(
        {"left": columns["acc_l"], "right": columns["acc_r"], "sample_rate_hz": FS},
        speed_kmh=3.6,
    )
    np.testing.assert_array_equal(same.accel["left"], run.accel["left"])
    assert len(repr(run)) < 200 and "200 Hz" in repr(run)
    assert "speed" in run.summary() and "<table>" in run._repr_html_()


def test_memory_input_has_the_file_routes_messages(columns):
    data = dict(columns)
    with pytest.raises(RunError, match="no column 'acc_ll'.*Did you mean 'acc_l'"):
        read_run(data, left="acc_ll", right="acc_r", sample_rate_hz=FS, speed_kmh=3)
    gappy = {**data, "acc_r": np.where(np.arange(2000) == 7, np.nan, data["acc_r"])}
    with pytest.raises(RunError, match="'acc_r'.*gap.*sample 8"):
        read_run(gappy, left="acc_l", right="acc_r", sample_rate_hz=FS, speed_kmh=3)
    short = {**data, "acc_r": data["acc_r"][:-5]}
    with pytest.raises(RunError, match="different lengths"):
        read_run(short, left="acc_l", right="acc_r", sample_rate_hz=FS, speed_kmh=3)
    with pytest.raises(RunError, match="no sampling rate"):
        read_run(data, left="acc_l", right="acc_r", speed_kmh=3)
    with pytest.raises(RunError, match="'speed' is a single number.*speed_kmh"):
        read_run({"left": data["acc_l"], "right": data["acc_r"], "speed": 3.0})
    with pytest.raises(RunError, match="pandas DataFrame, an xarray Dataset or a mapping"):
        read_run(3.5)
