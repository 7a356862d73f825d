"""Logger exports as they come: [run.csv] options, ISO 8601 time, comments, units per column."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from effprof.io import Run, RunError, read_run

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


def _variant(tmp_path, kind):
    """One logger file of each kind the tests above write, and its [run.csv] options."""
    from effprof.io.readers.csv import CsvOptions

    data = signals()
    path = tmp_path / "log.csv"
    if kind == "decimal-comma-cp1252-preamble-units":
        write_logger(
            path,
            data,
            preamble=["Logger XY-1000 (c) Müller", "Datum;2024-05-01"],
            units={"time": "s", "acc_l": "m/s²", "acc_r": "m/s²", "acc_mid": "m/s²"},
        )
        options = CsvOptions(delimiter=";", decimal=",", encoding="cp1252", skip_rows=2)
    elif kind == "iso-times-comments":
        start = np.datetime64("2024-05-01T10:15:00.000")
        stamps = [str(start + np.timedelta64(int(20 * i), "ms")) for i in range(N)]
        write_logger(
            path, data, delimiter=",", decimal=".", encoding="utf-8", times=stamps,
            comments_every=400,
        )  # fmt: skip
        options = CsvOptions()
    else:  # tab-separated, plain
        write_logger(path, data, delimiter="\t", decimal=".", encoding="utf-8")
        options = CsvOptions(delimiter="\t")
    return path, options


@pytest.mark.parametrize(
    "kind", ["decimal-comma-cp1252-preamble-units", "iso-times-comments", "tab-plain"]
)
def test_pyarrow_numpy_and_careful_readers_agree_bit_for_bit(tmp_path, monkeypatch, kind):
    pytest.importorskip("pyarrow")
    from effprof.io.readers import csv as csv_reader

    path, options = _variant(tmp_path, kind)
    columns = ["time", "acc_l", "acc_r", "acc_mid"]
    by_arrow = csv_reader.read_csv(path, False, options, columns, "time").columns
    careful = csv_reader._read_with_options_slowly(path, options, "time").columns
    with monkeypatch.context() as patch:
        patch.setitem(__import__("sys").modules, "pyarrow", None)
        by_numpy = csv_reader.read_csv(path, False, options, columns, "time").columns
    for name in columns:
        assert by_arrow[name].dtype == by_numpy[name].dtype == np.float64
        np.testing.assert_array_equal(by_arrow[name], by_numpy[name], err_msg=name)
        np.testing.assert_array_equal(by_arrow[name], careful[name], err_msg=name)
    np.testing.assert_allclose(by_arrow["acc_l"], signals()["acc_l"], atol=1e-9)


def test_comment_lines_are_skipped_by_every_reader(tmp_path, reader):
    # a plain CSV (no [run.csv]) with '#' notes before the header and among the data, one of
    # them with as many commas as a row: the fast readers hand that file to the careful parser,
    # which skips the notes too instead of naming them as bad rows
    data = signals()
    lines = ["# exported by logger v2", "time,acc_l,acc_r,acc_mid"]
    for i in range(N):
        if i == 700:
            lines.append("# pause, operator, note, here")
        lines.append(",".join(f"{data[k][i]:.9f}" for k in data))
    (tmp_path / "log.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    toml = tmp_path / "run.toml"
    toml.write_text(
        '[run]\nfile = "log.csv"\nspeed_kmh = 4.0\ntime_column = "time"\n'
        '[channels]\nleft = "acc_l"\nright = "acc_r"\nnoise = "acc_mid"\n',
        encoding="utf-8",
    )
    run = read(toml)
    assert run.n_samples == N and run.fs_hz == pytest.approx(FS)
    np.testing.assert_allclose(run.accel["right"], data["acc_r"], atol=1e-9)
    from effprof.io.readers.csv import read_csv_slowly

    careful = read_csv_slowly(tmp_path / "log.csv", False)
    np.testing.assert_array_equal(careful.columns["acc_r"], run.accel["right"])
    bad = lines[:900] + ["1.0,2.0,oops,4.0"] + lines[900:]
    (tmp_path / "log.csv").write_text("\n".join(bad) + "\n", encoding="utf-8")
    with pytest.raises(RunError, match=r"'oops' at data row 898 \(line 901 of the file\)"):
        read_csv_slowly(tmp_path / "log.csv", False)


def test_gnss_jitter_at_a_standstill_counts_as_a_stop(tmp_path):
    from effprof import pipeline

    data = signals()
    write_logger(tmp_path / "log.csv", data, delimiter=",", decimal=".", encoding="utf-8")
    # GNSS at 10 Hz: 4.5 km/h, a 6 s standstill where the Doppler speed jitters around 0
    # (|N(0, 0.03 m/s)|, in km/h as the receiver writes it), then on again
    rate, kmh = 10.0, 4.5
    t = np.arange(int(30 * rate) + 1) / rate
    speed = np.full(t.size, kmh)
    stop = (t >= 12.0) & (t < 18.0)
    jitter = np.abs(np.random.default_rng(5).normal(0.0, 0.03, stop.sum())) * 3.6
    speed[stop] = jitter
    rows = ["t,speed", "s,km/h"] + [f"{a:.1f},{v:.4f}" for a, v in zip(t, speed, strict=True)]
    (tmp_path / "gnss.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")
    toml = describe(tmp_path, "", extra_run='time_column = "time"\n')
    text = toml.read_text().replace("speed_kmh = 4.0\n", "")
    toml.write_text(text + '[speed]\nfile = "gnss.csv"\ntime_column = "t"\ncolumn = "speed"\n')
    run = read(toml)
    assert np.count_nonzero((run.speed_mps > 0) & (run.speed_mps < 0.1)) > 200  # creeping
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est = pipeline.estimate(run)
        exact = pipeline.estimate(run, pipeline.EstimateConfig(stop_speed_mps=0.0))
    stops = est.report["preprocessing"]["stops"]
    assert stops["stop_speed_mps"] == 0.1 and stops["stretches"] == 1
    assert stops["stopped_s"] == pytest.approx(6.0, abs=0.3)
    assert any("counted as stopped" in w and "dropped" in w for w in est.report["warnings"])
    # the creep during the stop is not distance: the grid is shorter by it
    creep = float(np.sum(run.speed_mps[(run.speed_mps < 0.1)]) / run.fs_hz)
    assert creep > 0.05
    assert exact.distance_m[-1] - est.distance_m[-1] == pytest.approx(creep, abs=0.05)
    moving = float(np.sum(np.where(run.speed_mps < 0.1, 0.0, run.speed_mps)) / run.fs_hz)
    assert est.distance_m[-1] == pytest.approx(moving, abs=0.05)
    with pytest.raises(ValueError, match="stop_speed_mps must lie between 0 and 0.5"):
        pipeline.EstimateConfig(stop_speed_mps=1.0)


def _read_both(path, options, columns, monkeypatch):
    """The table by pyarrow's reader and by numpy's (or the error each gives)."""
    from effprof.io.readers import csv as csv_reader

    def one():
        try:
            return csv_reader.read_csv(path, False, options, columns, "time").columns
        except RunError as exc:
            return str(exc)

    by_arrow = one()
    with monkeypatch.context() as patch:
        patch.setitem(__import__("sys").modules, "pyarrow", None)
        by_numpy = one()
    return by_arrow, by_numpy


@pytest.mark.parametrize("kind", ["decimal-comma-cp1252-preamble-units", "tab-plain"])
def test_fuzzed_logger_files_read_the_same_by_both_readers(tmp_path_factory, kind):
    # the fuzz test's byte mutations (tests/test_fuzz_cli.py) on a logger file: both fast
    # readers give the same arrays bit for bit, or the same error
    pytest.importorskip("pyarrow")
    from hypothesis import given
    from test_fuzz_cli import MUTATIONS, _mutate, budget

    pristine_dir = tmp_path_factory.mktemp("pristine")
    path, options = _variant(pristine_dir, kind)
    pristine = path.read_bytes()
    columns = ["time", "acc_l", "acc_r", "acc_mid"]

    @budget(25)
    @given(mutations=MUTATIONS)
    def check(mutations):
        with pytest.MonkeyPatch.context() as monkeypatch:
            path.write_bytes(_mutate(pristine, mutations))
            by_arrow, by_numpy = _read_both(path, options, columns, monkeypatch)
        if isinstance(by_arrow, str) or isinstance(by_numpy, str):
            assert by_arrow == by_numpy
            return
        assert sorted(by_arrow) == sorted(by_numpy)
        for name in by_arrow:
            np.testing.assert_array_equal(by_arrow[name], by_numpy[name], err_msg=name)

    check()


def test_stop_speed_on_the_command_line_reaches_the_readers_warning(tmp_path, capsys):
    # an encoder run that creeps at 0.2 m/s for 6 s: above the default stop speed (0.1 m/s),
    # below --stop-speed-mps 0.3, which the reader's standing-still warning must use too
    from effprof.cli import main

    data = signals()
    speed = np.full(N, 1.25)
    speed[400:700] = 0.2
    distance = np.cumsum(speed) / FS
    write_logger(tmp_path / "log.csv", {**data, "odo": distance}, delimiter=",", decimal=".",
                 encoding="utf-8")  # fmt: skip
    toml = describe(tmp_path, "", extra_run='time_column = "time"\ndistance_column = "odo"\n')
    toml.write_text(toml.read_text().replace("speed_kmh = 4.0\n", ""))
    assert not any("stands still" in w for w in read(toml).warnings)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        run = read_run(toml, stop_speed_mps=0.3)
    assert any("below stop_speed_mps = 0.3 m/s" in w for w in run.warnings)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main(["estimate", str(toml), "-o", str(tmp_path / "out"), "--no-figures",
                     "--json", "--stop-speed-mps", "0.3"])  # fmt: skip
    assert code == 0
    report = __import__("json").loads(capsys.readouterr().out)["report"]
    assert report["preprocessing"]["stops"]["stop_speed_mps"] == 0.3
    said = [w for w in report["warnings"] if "stands still" in w]
    assert said and all("below stop_speed_mps = 0.3 m/s" in w for w in said)
    with pytest.raises(RunError, match=r"stop_speed_mps must be a number of m/s, got 'fast'"):
        read_run(toml, stop_speed_mps="fast")


def test_uniform_times_replace_the_read_ones_only_in_arrays_that_are_ours(tmp_path):
    # time stamps rounded to 1 ms as loggers write them: the run's times are uniform; a
    # caller's array is never written to, nor a column that another section reads too
    rng = np.random.default_rng(2)
    data = signals()
    stamps = np.round(10.0 + np.arange(N) / FS + rng.uniform(-2e-4, 2e-4, N), 3)
    given = stamps.copy()
    run = Run.from_arrays(data["acc_l"], data["acc_r"], time_s=given, speed_kmh=4.0)
    np.testing.assert_array_equal(given, stamps)
    np.testing.assert_allclose(run.time_s, 10.0 + np.arange(N) / run.fs_hz, rtol=0, atol=1e-12)
    assert run.fs_hz == pytest.approx(FS, rel=1e-5)
    write_logger(tmp_path / "log.csv", {**data, "time": stamps, "spd": np.full(N, 4.0)},
                 delimiter=",", decimal=".", encoding="utf-8")  # fmt: skip
    toml = describe(tmp_path, "", extra_run='time_column = "time"\n')
    from_file = read(toml)
    np.testing.assert_array_equal(from_file.time_s, run.time_s)
    text = toml.read_text().replace("speed_kmh = 4.0\n", "")
    toml.write_text(text + '[speed]\ntime_column = "time"\ncolumn = "spd"\nunits = "km/h"\n')
    shared = read(toml)
    np.testing.assert_array_equal(shared.time_s, run.time_s)
    np.testing.assert_allclose(shared.speed_mps, 4.0 / 3.6)


def test_time_steps_beyond_float32_are_judged_exactly():
    # the median step is kept in float32 for memory; steps it cannot hold take float64
    data = signals()
    times = np.arange(N) * 1e35
    times[N // 2 :] += 5e36  # one step 51x the others
    with pytest.raises(RunError, match="not uniformly sampled.*median step is 1e\\+35"):
        Run.from_arrays(data["acc_l"], data["acc_r"], time_s=times, speed_kmh=4.0)


def test_stop_share_never_reads_zero_or_all():
    from effprof.io.assembly import _share_text

    assert _share_text(3, 100_000) == "3 of the 100000 samples (< 0.1 %)"
    assert _share_text(99_998, 100_000) == "all but 2 of the 100000 samples (> 99.9 %)"
    assert _share_text(12_345, 100_000) == "12.3 % of the samples"
    assert _share_text(100, 100) == "100.0 % of the samples"
