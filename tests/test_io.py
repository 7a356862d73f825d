"""Tests of effprof.io: every reader on a small file written here, and every bad-input case."""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from effprof.io import (
    STANDARD_GRAVITY,
    MissingExtraError,
    Run,
    RunError,
    RunWarning,
    read_run,
    read_table,
)

FS = 200.0
N = 400


def signals(n: int = N) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(7)
    t = np.arange(n) / FS
    return {
        "t": t,
        "acc_left": rng.normal(size=n),
        "acc_right": rng.normal(size=n),
        "acc_axle": rng.normal(size=n),
        "prof_left": rng.normal(scale=0.01, size=n),
        "prof_right": rng.normal(scale=0.01, size=n),
        "v": np.full(n, 1.0),
    }


def write_csv(path: Path, columns: dict[str, np.ndarray], units: dict[str, str] | None = None):
    names = list(columns)
    lines = [",".join(names)]
    if units is not None:
        lines.append(",".join(units.get(name, "") for name in names))
    for i in range(len(columns[names[0]])):
        lines.append(",".join(repr(float(columns[name][i])) for name in names))
    path.write_text("\n".join(lines) + "\n")
    return path


def write_toml(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


BASIC_TOML = """
[run]
file = "data/run.csv"
sample_rate_hz = 200
speed_kmh = 3.6
name = "field-road"
[channels]
left = "acc_left"
right = "acc_right"
noise = "acc_axle"
units = "m/s2"
[reference]
left = "prof_left"
right = "prof_right"
units = "m"
[vehicle]
front_axle_mass_kg = 500
track_width_m = 1.8
[simulation]
preset = "field-road"
seed = 3
"""

BARE = {"left": "acc_left", "right": "acc_right", "sample_rate_hz": FS, "speed_kmh": 3.6}


@pytest.fixture
def csv_run(tmp_path: Path) -> Path:
    return write_csv(tmp_path / "run.csv", signals())


def expect_error(match: str, func, *args, **kwargs) -> str:
    with pytest.raises(RunError, match=match) as info:
        func(*args, **kwargs)
    return str(info.value)


# ------------------------------------------------------------------------------- readers


def test_csv_without_units_row(csv_run: Path):
    columns, units = read_table(csv_run)
    data = signals()
    assert list(columns) == list(data)
    assert units == {}
    for name in data:
        np.testing.assert_allclose(columns[name], data[name], rtol=0, atol=0)


def test_csv_with_units_row_is_detected_and_applied(tmp_path: Path):
    data = signals()
    path = write_csv(
        tmp_path / "run.csv",
        data,
        {"t": "s", "acc_left": "g", "acc_right": "[g]", "prof_left": "mm", "prof_right": "mm"},
    )
    columns, units = read_table(path)
    assert units["acc_left"] == "g" and units["acc_right"] == "g" and units["t"] == "s"
    assert "v" not in units  # empty unit cell
    assert columns["t"].shape == (N,)
    run = read_run(
        path,
        left="acc_left",
        right="acc_right",
        time_column="t",
        speed_kmh=3.6,
        reference_left="prof_left",
        reference_right="prof_right",
    )
    np.testing.assert_allclose(run.accel["left"], data["acc_left"] * STANDARD_GRAVITY)
    np.testing.assert_allclose(run.reference["right"], data["prof_right"] * 1e-3)
    assert run.meta["units"]["left"] == "g"
    assert run.meta["reference_units"] == {"left": "mm", "right": "mm"}
    assert run.fs_hz == pytest.approx(FS, rel=1e-9)


def test_csv_semicolon_and_trailing_delimiter(tmp_path: Path):
    path = tmp_path / "semi.csv"
    path.write_text("a;b\n1;2\n3;4\n")
    columns, _ = read_table(path)
    np.testing.assert_array_equal(columns["b"], [2.0, 4.0])
    path = tmp_path / "trail.csv"
    path.write_text("a,b\n1,2,\n3,4,\n")
    columns, _ = read_table(path)
    np.testing.assert_array_equal(columns["a"], [1.0, 3.0])


def test_npz_reader_and_2d_expansion(tmp_path: Path):
    data = signals()
    path = tmp_path / "run.npz"
    np.savez(path, **data, fs=np.float64(FS), matrix=np.ones((N, 2)))
    columns, units = read_table(path)
    assert "fs" not in columns  # scalars are not columns
    assert {"matrix_1", "matrix_2"} <= set(columns)
    np.testing.assert_array_equal(columns["acc_left"], data["acc_left"])
    run = read_run(path, **BARE)
    assert run.meta["format"] == "npz"
    assert run.n_samples == N


def test_mat_v5_reader_with_struct(tmp_path: Path):
    scipy_io = pytest.importorskip("scipy.io")
    data = signals()
    path = tmp_path / "run.mat"
    scipy_io.savemat(
        path, {**{k: v.reshape(-1, 1) for k, v in data.items()}, "meas": {"x": data["acc_left"]}}
    )
    columns, _ = read_table(path)
    np.testing.assert_allclose(columns["acc_right"], data["acc_right"])
    np.testing.assert_allclose(columns["meas.x"], data["acc_left"])
    run = read_run(path, **BARE)
    assert run.meta["format"] == "mat"


def test_hdf5_reader_with_units_attribute(tmp_path: Path):
    h5py = pytest.importorskip("h5py")
    data = signals()
    path = tmp_path / "run.h5"
    with h5py.File(path, "w") as handle:
        group = handle.create_group("acq")
        for name, values in data.items():
            group.create_dataset(name, data=values)
        group["acc_left"].attrs["units"] = "g"
    columns, units = read_table(path)
    assert units == {"acq/acc_left": "g"}
    run = read_run(
        path, left="acq/acc_left", right="acq/acc_right", sample_rate_hz=FS, speed_kmh=2.0
    )
    np.testing.assert_allclose(run.accel["left"], data["acc_left"] * STANDARD_GRAVITY)
    np.testing.assert_allclose(columns["acq/t"], data["t"])


def test_mat_v73_goes_through_hdf5(tmp_path: Path):
    h5py = pytest.importorskip("h5py")
    data = signals()
    path = tmp_path / "v73.mat"
    # a MATLAB v7.3 file is HDF5 with a 512-byte user block; vectors are stored as (1, N)
    with h5py.File(path, "w", userblock_size=512) as handle:
        for name, values in data.items():
            dataset = handle.create_dataset(name, data=values.reshape(1, -1))
            dataset.attrs["MATLAB_class"] = np.bytes_(b"double")
    columns, _ = read_table(path)
    np.testing.assert_allclose(columns["acc_axle"], data["acc_axle"])


def test_tdms_reader_uses_waveform_increment(tmp_path: Path):
    nptdms = pytest.importorskip("nptdms")
    data = signals()
    path = tmp_path / "run.tdms"
    channels = [
        nptdms.ChannelObject(
            "acq",
            name,
            values,
            properties={
                "unit_string": "g" if name == "acc_left" else "m/s^2",
                "wf_increment": 1.0 / FS,
            },
        )
        for name, values in data.items()
        if name.startswith("acc")
    ]
    with nptdms.TdmsWriter(path) as writer:
        writer.write_segment(channels)
    columns, units = read_table(path)
    assert units["acc_left"] == "g" and units["acc_right"] == "m/s^2"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RunWarning)
        run = read_run(path, left="acc_left", right="acc_right", speed_kmh=3.0)
    assert run.fs_hz == pytest.approx(FS)
    assert any("TDMS" in w for w in run.warnings)
    np.testing.assert_allclose(run.accel["right"], data["acc_right"])


def test_missing_extra_names_pip_install(tmp_path: Path, monkeypatch):
    path = tmp_path / "run.tdms"
    path.write_bytes(b"TDSm not really")
    # a None entry in sys.modules makes the import fail as if the package were not installed
    monkeypatch.setitem(sys.modules, "nptdms", None)
    monkeypatch.setitem(sys.modules, "h5py", None)
    with pytest.raises(MissingExtraError, match=r"pip install 'effprof\[tdms\]'"):
        read_table(path)
    h5 = tmp_path / "run.h5"
    h5.write_bytes(b"\x89HDF\r\n")
    with pytest.raises(MissingExtraError, match=r"pip install 'effprof\[hdf5\]'"):
        read_table(h5)
    v73 = tmp_path / "v73.mat"
    v73.write_bytes(b"MATLAB 7.3 MAT-file".ljust(512, b" ") + b"\x89HDF\r\n\x1a\n" + bytes(64))
    with pytest.raises(MissingExtraError, match=r"v7.3.*pip install 'effprof\[hdf5\]'"):
        read_table(v73)


# ------------------------------------------------------------------------------- TOML runs


def test_toml_run_with_relative_path(tmp_path: Path):
    (tmp_path / "data").mkdir()
    data = signals()
    write_csv(tmp_path / "data" / "run.csv", data)
    toml = write_toml(tmp_path / "run.toml", BASIC_TOML)
    run = read_run(toml)
    assert isinstance(run, Run)
    assert run.name == "field-road"
    assert run.fs_hz == FS and run.n_samples == N
    assert run.duration_s == pytest.approx(N / FS)
    np.testing.assert_allclose(run.speed_mps, 1.0)
    assert run.distance_m == pytest.approx(N / FS * 1.0)
    assert set(run.accel) == {"left", "right", "noise"}
    np.testing.assert_array_equal(run.accel["noise"], data["acc_axle"])
    np.testing.assert_array_equal(run.reference["left"], data["prof_left"])
    assert run.truth is None
    assert run.vehicle == {"front_axle_mass_kg": 500.0, "track_width_m": 1.8}
    assert run.meta["simulation"] == {"preset": "field-road", "seed": 3}
    assert run.meta["toml"].endswith("run.toml")
    assert run.meta["channels"] == {"left": "acc_left", "right": "acc_right", "noise": "acc_axle"}
    np.testing.assert_allclose(np.diff(run.time_s), 1 / FS)


def test_toml_is_independent_of_working_directory(tmp_path: Path, monkeypatch):
    (tmp_path / "data").mkdir()
    write_csv(tmp_path / "data" / "run.csv", signals())
    toml = write_toml(tmp_path / "run.toml", BASIC_TOML)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert read_run(toml).n_samples == N


def test_overrides_replace_toml_fields(tmp_path: Path):
    (tmp_path / "data").mkdir()
    data = signals()
    write_csv(tmp_path / "data" / "run.csv", data)
    toml = write_toml(tmp_path / "run.toml", BASIC_TOML)
    run = read_run(
        toml,
        left="acc_right",
        right="acc_left",
        speed_column="v",
        time_column="t",
        noise=None,
        name="renamed",
        units="g",
    )
    np.testing.assert_allclose(run.accel["left"], data["acc_right"] * STANDARD_GRAVITY)
    np.testing.assert_allclose(run.speed_mps, data["v"])
    assert run.name == "renamed"
    assert run.meta["time_column"] == "t" and run.meta["speed_column"] == "v"
    assert "noise" in run.accel  # None overrides are ignored


def test_bare_file_name_defaults_to_stem(csv_run: Path):
    run = read_run(csv_run, **BARE)
    assert run.name == "run"
    assert run.reference is None and run.vehicle == {}
    assert set(run.accel) == {"left", "right"}


def test_truth_section(tmp_path: Path):
    write_csv(tmp_path / "run.csv", signals())
    toml = write_toml(
        tmp_path / "sim.toml",
        """
[run]
file = "run.csv"
sample_rate_hz = 200.0
speed_kmh = 5
[channels]
left = "acc_left"
right = "acc_right"
[truth]
left = "prof_left"
right = "prof_right"
units = "mm"
""",
    )
    run = read_run(toml)
    np.testing.assert_allclose(run.truth["left"], signals()["prof_left"] * 1e-3)


def test_speed_column_in_kmh_from_units_row(tmp_path: Path):
    data = signals()
    data["v"] = np.full(N, 3.6)
    path = write_csv(tmp_path / "run.csv", data, {"v": "km/h"})
    run = read_run(path, left="acc_left", right="acc_right", sample_rate_hz=FS, speed_column="v")
    np.testing.assert_allclose(run.speed_mps, 1.0)


def test_time_column_in_ms_and_rounded_stamps(tmp_path: Path):
    data = signals()
    data["t"] = np.round(data["t"] * 1000 + 12.0, 1)  # ms, offset start, rounded
    path = write_csv(tmp_path / "run.csv", data, {"t": "ms"})
    run = read_run(path, left="acc_left", right="acc_right", time_column="t", speed_kmh=3)
    assert run.fs_hz == pytest.approx(FS, rel=1e-6)
    assert run.time_s[0] == pytest.approx(0.012)


# ------------------------------------------------------------------------------- bad input


def test_missing_file(tmp_path: Path):
    message = expect_error("does not exist", read_run, tmp_path / "nope.csv", **BARE)
    assert "nope.csv" in message
    expect_error("does not exist", read_run, tmp_path / "nope.toml")


def test_missing_file_suggests_close_name(tmp_path: Path, csv_run: Path):
    expect_error("Did you mean 'run.csv'", read_table, tmp_path / "runn.csv")


def test_directory_and_unknown_extension(tmp_path: Path):
    expect_error("directory", read_table, tmp_path)
    other = tmp_path / "run.xlsx"
    other.write_bytes(b"PK\x03\x04")
    expect_error("unknown data file type '.xlsx'", read_table, other)


def test_empty_files(tmp_path: Path):
    for name in ("empty.csv", "empty.npz", "empty.mat"):
        (tmp_path / name).write_bytes(b"")
        expect_error("empty", read_table, tmp_path / name)
    (tmp_path / "blank.csv").write_text("\n\n  \n")
    expect_error("no header row", read_table, tmp_path / "blank.csv")
    (tmp_path / "header.csv").write_text("a,b\n")
    expect_error("no data rows", read_table, tmp_path / "header.csv")


def test_unreadable_binary_files(tmp_path: Path):
    for name in ("garbage.npz", "garbage.mat"):
        (tmp_path / name).write_bytes(b"this is not the expected format at all" * 10)
        expect_error("cannot read", read_table, tmp_path / name)
    (tmp_path / "binary.csv").write_bytes(bytes(range(128, 256)) * 4)
    expect_error("UTF-8", read_table, tmp_path / "binary.csv")


def test_permission_denied(csv_run: Path, monkeypatch):
    import builtins
    import os

    if hasattr(os, "geteuid") and os.geteuid() == 0:
        # root reads any file whatever its mode: make opening this one fail the way it would
        real_open = builtins.open

        def denying_open(file, *args, **kwargs):
            if Path(file) == csv_run:
                raise PermissionError(13, "Permission denied", str(file))
            return real_open(file, *args, **kwargs)

        monkeypatch.setattr(builtins, "open", denying_open)
    csv_run.chmod(0)
    try:
        message = expect_error("cannot (read|open)", read_table, csv_run)
        assert "permission denied" in message.lower() and "run.csv" in message
    finally:
        csv_run.chmod(0o644)


def test_missing_column_lists_available_and_suggests(csv_run: Path):
    message = expect_error("no column 'acc_lft'", read_run, csv_run, **{**BARE, "left": "acc_lft"})
    assert "Did you mean 'acc_left'" in message
    assert "'acc_axle'" in message and "left acceleration" in message
    message = expect_error("no column", read_run, csv_run, **{**BARE, "right": "ACC_RIGHT"})
    assert "Did you mean 'acc_right'" in message


def test_non_numeric_cell_names_row_and_column(tmp_path: Path):
    path = tmp_path / "bad.csv"
    path.write_text("t,acc_left,acc_right\ns,g,g\n0,1,2\n0.01,oops,2\n")
    message = expect_error("non-numeric", read_table, path)
    assert "'acc_left'" in message and "'oops'" in message
    assert "data row 2" in message and "line 4" in message


def test_ragged_rows(tmp_path: Path):
    path = tmp_path / "ragged.csv"
    path.write_text("a,b,c\n1,2,3\n4,5\n")
    message = expect_error("has 2 cells", read_table, path)
    assert "data row 2" in message and "line 3" in message


def test_duplicate_and_empty_header(tmp_path: Path):
    (tmp_path / "dup.csv").write_text("a,b,a\n1,2,3\n")
    expect_error("duplicate column names.*'a'", read_table, tmp_path / "dup.csv")
    (tmp_path / "noname.csv").write_text("a,,c\n1,2,3\n")
    expect_error("column 2 of the header", read_table, tmp_path / "noname.csv")
    (tmp_path / "noheader.csv").write_text("1,2\n3,4\n")
    expect_error("header", read_table, tmp_path / "noheader.csv")


def test_nan_gap_names_column_and_first_bad_row(tmp_path: Path):
    data = signals()
    lines = write_csv(tmp_path / "run.csv", data, {"t": "s"}).read_text().splitlines()
    # blank the acc_right cell of data row 7 (file line 9: header, units, rows 1..)
    cells = lines[8].split(",")
    cells[2] = ""
    lines[8] = ",".join(cells)
    path = tmp_path / "gap.csv"
    path.write_text("\n".join(lines) + "\n")
    message = expect_error("gap", read_run, path, **BARE)
    assert "'acc_right'" in message and "data row 7" in message and "line 9" in message
    assert "spreadsheet" in message
    # a gap in a column that is not used does not matter
    cells = lines[5].split(",")
    cells[5] = "nan"
    lines[5] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    message = expect_error("gap", read_run, path, **BARE)
    assert "'acc_right'" in message
    ok = read_run(path, **{**BARE, "right": "acc_axle"})
    assert ok.n_samples == N


def test_nan_in_array_file_names_sample(tmp_path: Path):
    data = signals()
    data["acc_left"][10] = np.inf
    path = tmp_path / "run.npz"
    np.savez(path, **data)
    message = expect_error("infinite", read_run, path, **BARE)
    assert "sample 11" in message and "'acc_left'" in message


def test_unknown_units(csv_run: Path):
    message = expect_error("unknown unit 'ft/s2'", read_run, csv_run, **BARE, units="ft/s2")
    assert "'m/s2'" in message and "'g'" in message
    expect_error(
        "unknown unit 'cm'",
        read_run,
        csv_run,
        **BARE,
        reference_left="prof_left",
        reference_right="prof_right",
        reference_units="cm",
    )


def test_units_in_file_unknown_or_conflicting(tmp_path: Path):
    data = signals()
    path = write_csv(tmp_path / "volts.csv", data, {"acc_left": "V"})
    expect_error("'V'", read_run, path, **BARE)
    path = write_csv(tmp_path / "conflict.csv", data, {"acc_left": "g"})
    expect_error("units row says 'g'", read_run, path, **BARE, units="m/s2")


def test_non_monotonic_time_names_row(tmp_path: Path):
    data = signals()
    data["t"][50] = data["t"][49]
    path = write_csv(tmp_path / "run.csv", data)
    message = expect_error(
        "not strictly increasing",
        read_run,
        path,
        left="acc_left",
        right="acc_right",
        time_column="t",
        speed_kmh=3,
    )
    assert "data row 51" in message and "line 52" in message


def test_non_uniform_time_suggests_resampling(tmp_path: Path):
    data = {k: np.delete(v, 100) for k, v in signals().items()}  # one sample missing
    path = write_csv(tmp_path / "run.csv", data)
    message = expect_error(
        "not uniformly sampled",
        read_run,
        path,
        left="acc_left",
        right="acc_right",
        time_column="t",
        speed_kmh=3,
    )
    assert "Resample" in message and "--fs" in message


def test_unknown_toml_key_and_section(tmp_path: Path):
    write_csv(tmp_path / "run.csv", signals())
    toml = write_toml(
        tmp_path / "a.toml",
        BASIC_TOML.replace("data/run.csv", "run.csv").replace("speed_kmh = 3.6", "sped_kmh = 3.6"),
    )
    message = expect_error("unknown key 'sped_kmh' in \\[run\\]", read_run, toml)
    assert "Did you mean 'speed_kmh'" in message and "time_column" in message
    toml = write_toml(tmp_path / "b.toml", BASIC_TOML + "\n[chanels]\nleft='x'\n")
    expect_error(r"unknown section \[chanels\].*Did you mean \[channels\]", read_run, toml)


def test_unknown_override(csv_run: Path):
    expect_error("unknown run option 'speed'", read_run, csv_run, **BARE, speed=3.0)


def test_wrong_types_in_toml(tmp_path: Path):
    write_csv(tmp_path / "run.csv", signals())
    base = BASIC_TOML.replace("data/run.csv", "run.csv")
    cases = {
        'sample_rate_hz = "200"': "sample_rate_hz must be a number",
        "sample_rate_hz = true": "sample_rate_hz must be a number",
    }
    for replacement, match in cases.items():
        toml = write_toml(tmp_path / "t.toml", base.replace("sample_rate_hz = 200", replacement))
        expect_error(match, read_run, toml)
    toml = write_toml(tmp_path / "t.toml", base.replace('left = "acc_left"', "left = 3"))
    expect_error("left must be a string", read_run, toml)
    toml = write_toml(
        tmp_path / "t.toml",
        base.replace("front_axle_mass_kg = 500", 'front_axle_mass_kg = "heavy"'),
    )
    expect_error(r"\[vehicle\] front_axle_mass_kg must be a number", read_run, toml)
    toml = write_toml(tmp_path / "t.toml", "run = 3\n")
    expect_error("must be a table", read_run, toml)
    toml = write_toml(tmp_path / "t.toml", "[run\nfile=")
    expect_error("not valid TOML", read_run, toml)


def test_no_sampling_rate(csv_run: Path):
    message = expect_error(
        "no sampling rate", read_run, csv_run, left="acc_left", right="acc_right", speed_kmh=3
    )
    assert "--fs" in message and "--time-column" in message


def test_fs_and_time_column_both_in_toml(tmp_path: Path):
    write_csv(tmp_path / "run.csv", signals())
    toml = write_toml(
        tmp_path / "t.toml",
        BASIC_TOML.replace("data/run.csv", "run.csv").replace(
            "speed_kmh = 3.6", 'speed_kmh = 3.6\ntime_column = "t"'
        ),
    )
    expect_error("not both", read_run, toml)


def test_no_speed(csv_run: Path):
    message = expect_error(
        "no speed", read_run, csv_run, left="acc_left", right="acc_right", sample_rate_hz=FS
    )
    assert "--speed-kmh" in message and "--speed-column" in message


def test_no_left_channel(csv_run: Path):
    message = expect_error(
        "no left-wheel", read_run, csv_run, right="acc_right", sample_rate_hz=FS, speed_kmh=2
    )
    assert "--left" in message and "'acc_left'" in message


def test_same_column_twice(csv_run: Path):
    expect_error("both name column 'acc_left'", read_run, csv_run, **{**BARE, "right": "acc_left"})


def test_reference_needs_both_tracks(csv_run: Path):
    expect_error("--reference-right", read_run, csv_run, **BARE, reference_left="prof_left")


@pytest.mark.parametrize("speed", [0.0, -3.0, math.nan, math.inf])
def test_bad_constant_speed(csv_run: Path, speed: float):
    expect_error("speed_kmh must be a positive", read_run, csv_run, **{**BARE, "speed_kmh": speed})


@pytest.mark.parametrize("fs", [0.0, -10.0, math.nan])
def test_bad_sampling_rate(csv_run: Path, fs: float):
    expect_error(
        "sample_rate_hz must be a positive", read_run, csv_run, **{**BARE, "sample_rate_hz": fs}
    )


def test_implausible_speed_warns(csv_run: Path):
    with pytest.warns(RunWarning, match="implausible"):
        run = read_run(csv_run, **{**BARE, "speed_kmh": 90.0})
    assert any("implausible" in w for w in run.meta["warnings"])


def test_speed_column_negative_or_zero(tmp_path: Path):
    data = signals()
    data["v"][30] = -0.5
    path = write_csv(tmp_path / "neg.csv", data)
    opts = {"left": "acc_left", "right": "acc_right", "sample_rate_hz": FS, "speed_column": "v"}
    message = expect_error("negative", read_run, path, **opts)
    assert "data row 31" in message
    data["v"][:] = 0.0
    path = write_csv(tmp_path / "zero.csv", data)
    expect_error("zero throughout", read_run, path, **opts)


def test_column_lengths_must_match(tmp_path: Path):
    path = tmp_path / "run.npz"
    data = signals()
    data["acc_right"] = data["acc_right"][:-5]
    np.savez(path, **data)
    expect_error("different lengths", read_run, path, **BARE)


def test_too_few_samples(tmp_path: Path):
    path = tmp_path / "one.csv"
    path.write_text("acc_left,acc_right\n1,2\n")
    expect_error("only 1 sample", read_run, path, **BARE)


def test_bare_file_and_file_option_conflict(csv_run: Path):
    expect_error("not both", read_run, csv_run, **BARE, file="other.csv")


def test_large_csv_progress_bar(tmp_path: Path, capsys, monkeypatch):
    import effprof.io.progress as progress_module

    monkeypatch.setattr(progress_module, "PROGRESS_MIN_BYTES", 1000)
    path = write_csv(tmp_path / "run.csv", signals())
    read_table(path, progress=True)
    assert "reading run.csv" in capsys.readouterr().err
    read_table(path, progress=False)
    assert capsys.readouterr().err == ""


def test_fast_and_careful_csv_parsers_agree(tmp_path: Path):
    from effprof.io.readers import csv as csv_reader

    data = signals()
    path = write_csv(tmp_path / "run.csv", data, {"t": "s", "acc_left": "g"})
    fast = csv_reader.read_csv(path, False)
    careful = csv_reader.read_csv_slowly(path, False)
    assert fast.units == careful.units == {"t": "s", "acc_left": "g"}
    assert fast.first_data_line == careful.first_data_line == 3
    for name in data:
        np.testing.assert_array_equal(fast.columns[name], careful.columns[name])


def test_quoted_cells_and_blank_lines(tmp_path: Path):
    path = tmp_path / "quoted.csv"
    path.write_text('"t","acc"\n"0","1.5"\n\n"0.1","2.5"\n\n')
    columns, _ = read_table(path)
    np.testing.assert_array_equal(columns["acc"], [1.5, 2.5])
    # a blank line inside the data: rows are still named, by data row (no misleading line)
    path = tmp_path / "gap.csv"
    path.write_text("acc_left,acc_right\n1,2\n\n3,\n")
    message = expect_error("gap", read_run, path, **BARE)
    assert "data row 2" in message or "sample 2" in message


def test_the_command_line_fixes_glibcs_mmap_threshold():
    import platform

    from effprof.io.allocator import return_large_blocks_to_the_os

    on_glibc = platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"
    assert return_large_blocks_to_the_os() is on_glibc
