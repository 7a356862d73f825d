"""Logger exports as they come: [run.csv] options, ISO 8601 time, comments, units per column."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from effprof.io import RunError, read_run

FS = 50.0
N = 1500


def signals():
    rng = np.random.default_rng(3)
    return {
        "time": np.arange(N) / FS,
        "acc_l": rng.standard_normal(N) * 0.4,
        "acc_r": rng.standard_normal(N) * 0.4,
        "acc_mid": rng.standard_normal(N) * 0.2,
    }


def write_logger(
    path,
    data,
    *,
    delimiter=";",
    decimal=",",
    encoding="cp1252",
    preamble=(),
    units=None,
    times=None,
    comments_every=0,
):
    names = list(data)
    lines = list(preamble) + [delimiter.join(names)]
    if units:
        lines.append(delimiter.join(units.get(n, "") for n in names))
    for i in range(N):
        if comments_every and i and i % comments_every == 0:
            lines.append(f"# marker {i}: field edge")
        cells = []
        for name in names:
            if name == "time" and times is not None:
                cells.append(times[i])
            else:
                cells.append(f"{data[name][i]:.9f}".replace(".", decimal))
        lines.append(delimiter.join(cells))
    path.write_bytes(("\r\n".join(lines) + "\r\n").encode(encoding))
    return path


def describe(tmp_path, csv_block, extra_run="", channels='units = "m/s2"\n'):
    toml = tmp_path / "run.toml"
    toml.write_text(
        f'[run]\nfile = "log.csv"\nspeed_kmh = 4.0\n{extra_run}'
        f"[run.csv]\n{csv_block}"
        f'[channels]\nleft = "acc_l"\nright = "acc_r"\nnoise = "acc_mid"\n{channels}',
        encoding="utf-8",
    )
    return toml


def read(toml):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return read_run(toml)


def test_decimal_comma_cp1252_units_row_and_preamble(tmp_path):
    data = signals()
    write_logger(
        tmp_path / "log.csv",
        data,
        preamble=["Logger XY-1000 (c) Müller", "Kanal;Einheit", "Datum;2024-05-01", ""],
        units={"time": "s", "acc_l": "m/s²", "acc_r": "m/s²", "acc_mid": "m/s²"},
    )
    toml = describe(
        tmp_path,
        'delimiter = ";"\ndecimal = ","\nencoding = "cp1252"\nskip_rows = 4\nunits_row = true\n',
        extra_run='time_column = "time"\n',
        channels="",
    )
    run = read(toml)
    assert run.fs_hz == pytest.approx(FS)
    np.testing.assert_allclose(run.accel["left"], data["acc_l"], atol=1e-9)
    assert run.meta["units"] == {"left": "m/s2", "right": "m/s2", "noise": "m/s2"}
    # the delimiter and the decimal sign are sniffed/defaulted alike without the options
    toml = describe(
        tmp_path,
        'decimal = ","\nencoding = "cp1252"\nskip_rows = 4\n',
        extra_run='time_column = "time"\n',
        channels="",
    )
    np.testing.assert_allclose(read(toml).accel["right"], data["acc_r"], atol=1e-9)


def test_iso_8601_time_stamps_and_comment_lines(tmp_path):
    data = signals()
    start = np.datetime64("2024-05-01T10:15:00.000")
    stamps = [str(start + np.timedelta64(int(20 * i), "ms")) for i in range(N)]
    write_logger(
        tmp_path / "log.csv",
        data,
        delimiter=",",
        decimal=".",
        encoding="utf-8",
        times=stamps,
        comments_every=400,
    )
    toml = describe(tmp_path, "", extra_run='time_column = "time"\n')
    run = read(toml)
    assert run.fs_hz == pytest.approx(FS) and run.n_samples == N
    np.testing.assert_allclose(run.accel["noise"], data["acc_mid"], atol=1e-9)


def test_units_row_contradicting_the_toml_names_both(tmp_path):
    data = signals()
    write_logger(tmp_path / "log.csv", data, units={"acc_l": "g", "acc_r": "g", "acc_mid": "g"})
    toml = describe(
        tmp_path, 'decimal = ","\nencoding = "cp1252"\n', extra_run="sample_rate_hz = 50\n"
    )
    with pytest.raises(RunError, match=r"'m/s2'.*units row says 'g'"):
        read(toml)


def test_bad_csv_options_name_the_fix(tmp_path):
    write_logger(tmp_path / "log.csv", signals())
    toml = describe(tmp_path, 'decimals = ","\n', extra_run="sample_rate_hz = 50\n")
    with pytest.raises(RunError, match=r"unknown key 'decimals' in \[run.csv\].*'decimal'"):
        read(toml)
    toml = describe(tmp_path, 'decimal = ";"\n', extra_run="sample_rate_hz = 50\n")
    with pytest.raises(RunError, match='decimal must be "." or ","'):
        read(toml)
    # without the decimal option the comma numbers are named with the fix
    toml = describe(
        tmp_path, 'encoding = "cp1252"\ndelimiter = ";"\n', extra_run="sample_rate_hz = 50\n"
    )
    with pytest.raises(RunError, match=r"non-numeric value.*decimal = \",\" in \[run.csv\]"):
        read(toml)
    toml = describe(tmp_path, 'decimal = ","\n', extra_run="sample_rate_hz = 50\n")
    with pytest.raises(RunError, match=r"not valid utf-8-sig text.*cp1252"):
        (tmp_path / "log.csv").write_bytes(b"acc_l;acc_r;acc_mid\r\nm/s\xb2;;\r\n1,0;2,0;3,0\r\n")
        read(toml)


def test_only_the_named_columns_are_loaded(tmp_path):
    from effprof.io.readers.csv import read_csv

    data = {**signals(), **{f"spare_{k}": np.zeros(N) for k in range(20)}}
    path = write_logger(tmp_path / "log.csv", data, delimiter=",", decimal=".", encoding="utf-8")
    table = read_csv(path, False, columns=["acc_l", "acc_r"])
    assert sorted(table.columns) == ["acc_l", "acc_r"]


@pytest.fixture(params=["pyarrow", "numpy"])
def reader(request, monkeypatch):
    """Both fast readers: pyarrow's when installed, numpy's as the fallback."""
    if request.param == "numpy":
        monkeypatch.setitem(__import__("sys").modules, "pyarrow", None)
    else:
        pytest.importorskip("pyarrow")
    return request.param


def test_both_readers_agree(tmp_path, reader):
    data = signals()
    write_logger(tmp_path / "log.csv", data, units={"acc_l": "m/s²"})
    toml = describe(
        tmp_path,
        'decimal = ","\nencoding = "cp1252"\n',
        extra_run='time_column = "time"\n',
        channels="",
    )
    run = read(toml)
    np.testing.assert_allclose(run.accel["left"], data["acc_l"], atol=1e-9)
    assert run.fs_hz == pytest.approx(FS)


def test_mv_channels_with_their_sensitivity(tmp_path):
    data = signals()
    mv = {**data, **{k: data[k] / 9.80665 * 100.0 for k in ("acc_l", "acc_r", "acc_mid")}}
    write_logger(
        tmp_path / "log.csv",
        mv,
        delimiter=",",
        decimal=".",
        encoding="utf-8",
        units={"time": "s", "acc_l": "mV", "acc_r": "mV", "acc_mid": "mV"},
    )
    toml = describe(
        tmp_path,
        "",
        extra_run='time_column = "time"\n',
        channels="[channels.sensitivity_mv_per_g]\nleft = 100\nright = 100\nnoise = 100\n",
    )
    run = read(toml)
    np.testing.assert_allclose(run.accel["left"], data["acc_l"], atol=1e-6)
    assert run.meta["units"]["left"] == "mV"
    toml = describe(tmp_path, "", extra_run='time_column = "time"\n', channels="")
    with pytest.raises(RunError, match="is in mV: give the accelerometer's sensitivity"):
        read(toml)


def gnss_log(path, start, seconds, rate=10.0, kmh=4.5, stop=None):
    n = int(seconds * rate) + 1
    times = [str(start + np.timedelta64(int(1000 * i / rate), "ms")) for i in range(n)]
    speeds = np.full(n, kmh)
    if stop is not None:
        speeds[int(stop[0] * rate) : int(stop[1] * rate)] = 0.0
    lines = ["utc,speed", "UTC,km/h"] + [f"{t},{v:.3f}" for t, v in zip(times, speeds, strict=True)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_gnss_speed_in_its_own_file_and_time_base(tmp_path):
    data = signals()
    start = np.datetime64("2024-05-01T10:15:00.000")
    stamps = [str(start + np.timedelta64(int(20 * i), "ms")) for i in range(N)]
    write_logger(
        tmp_path / "log.csv", data, delimiter=",", decimal=".", encoding="utf-8", times=stamps
    )
    # the GNSS log starts 2 s earlier and runs at 10 Hz; the tractor stops for 5 s
    gnss_log(tmp_path / "gnss.csv", start - np.timedelta64(2, "s"), 35.0, stop=(12.0, 17.0))
    toml = describe(tmp_path, "", extra_run='time_column = "time"\n')
    text = toml.read_text().replace("speed_kmh = 4.0\n", "")
    toml.write_text(text + '[speed]\nfile = "gnss.csv"\ntime_column = "utc"\ncolumn = "speed"\n')
    run = read(toml)
    assert run.speed_mps[0] == pytest.approx(1.25)
    stopped = run.speed_mps < 0.05
    assert 0.1 < stopped.mean() < 0.2 and stopped[int(12 * FS)]
    assert any("stands still" in w and "dropped from the distance grid" in w for w in run.warnings)
    # a speed log that ends before the run does is an error naming both spans
    gnss_log(tmp_path / "gnss.csv", start, 20.0)
    with pytest.raises(RunError, match=r"\[speed\] data cover 0.000-20.000 s but the run spans"):
        read(toml)


def test_encoder_distance_column_with_a_stop(tmp_path):
    data = signals()
    speed = np.full(N, 1.25)
    speed[500:750] = 0.0  # 5 s standing
    distance = np.floor(np.cumsum(speed) / FS * 100) / 100  # a 1 cm encoder
    write_logger(
        tmp_path / "log.csv",
        {**data, "odo": distance},
        delimiter=",",
        decimal=".",
        encoding="utf-8",
    )
    toml = describe(tmp_path, "", extra_run='time_column = "time"\ndistance_column = "odo"\n')
    toml.write_text(toml.read_text().replace("speed_kmh = 4.0\n", ""))
    run = read(toml)
    assert run.distance_m == pytest.approx(distance[-1] - distance[0], rel=0.01)
    assert run.speed_mps[100] == pytest.approx(1.25, rel=0.05) and run.speed_mps[600] < 0.05
    assert any("stands still" in w for w in run.warnings)
    backwards = distance.copy()
    backwards[900] -= 1.0
    write_logger(
        tmp_path / "log.csv",
        {**data, "odo": backwards},
        delimiter=",",
        decimal=".",
        encoding="utf-8",
    )
    with pytest.raises(RunError, match="distance column 'odo' goes back"):
        read(toml)
