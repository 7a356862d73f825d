"""`effprof stream RUN.toml` on a CSV run read block by block (effprof.stream_input): the same
profile as the run read whole, every way of giving the speed, the batch reader's messages for a
bad row in a later block (with the profile up to there kept), decimation of a high-rate run."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from streamed import stream_whole

from effprof import io, simulate
from effprof.stream_input import CsvRunStream, streams_incrementally

FS = 500.0


@pytest.fixture(scope="module")
def csv_run(tmp_path_factory):
    """A simulated run (varying speed) as a logger's CSV: time, accelerations, speed, distance;
    a 10 Hz GNSS speed file beside it; one TOML per way of giving the speed."""
    d = tmp_path_factory.mktemp("csvrun")
    sim = simulate.simulate_run(
        "grass_field", speed_kmh=4.0, length_m=90.0, seed=8, fs_hz=FS, speed_variation=0.15
    )
    run = io.read_run(simulate.write_run(sim, d))
    n = run.speed_mps.size
    t = np.arange(n) / FS
    v = run.speed_mps
    x = np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2 / FS)])
    a = run.accel
    table = np.column_stack([t, a["left"], a["right"], a["noise"], v, x])
    np.savetxt(
        d / "log.csv", table, delimiter=",", header="t,al,ar,an,v,x", comments="", fmt="%.10g"
    )
    tg = np.arange(0, t[-1] + 0.2, 0.1)
    np.savetxt(
        d / "gnss.csv", np.column_stack([tg, np.interp(tg, t, v)]), delimiter=",",
        header="time,speed", comments="", fmt="%.10g",
    )  # fmt: skip
    head = '[run]\nfile = "log.csv"\ntime_column = "t"\n'
    channels = '[channels]\nleft = "al"\nright = "ar"\nnoise = "an"\n'
    tomls = {
        "column": head + 'speed_column = "v"\n' + channels,
        "distance": head + 'distance_column = "x"\n' + channels,
        "gnss": head + channels + '[speed]\nfile = "gnss.csv"\ntime_column = "time"\n'
        'column = "speed"\n',
        "constant": head + "speed_kmh = 4.0\n" + channels,
    }
    paths = {}
    for kind, text in tomls.items():
        paths[kind] = d / f"{kind}.toml"
        paths[kind].write_text(text)
    return run, paths, d


def _main(args):
    from effprof.cli import main

    return main(list(args))


def _profiles(out):
    return np.loadtxt(out / "profiles.csv", delimiter=",", skiprows=1)


@pytest.mark.parametrize("kind", ["column", "distance", "gnss"])
def test_csv_run_streams_block_by_block_like_the_whole_read(csv_run, tmp_path, kind, monkeypatch):
    _, paths, _ = csv_run
    toml = str(paths[kind])
    assert streams_incrementally(toml, {})
    whole = io.read_run(toml)
    # the blocks are the file's rows in the batch's units, checked, in order
    blocks = list(CsvRunStream(toml, {}).blocks())
    assert len(blocks) > 2
    for role in ("left", "right", "noise"):
        np.testing.assert_array_equal(np.concatenate([b[role] for b in blocks]), whole.accel[role])
    speed = np.concatenate([b["speed"] for b in blocks])
    np.testing.assert_allclose(speed, whole.speed_mps, rtol=0, atol=1e-9)
    # nothing reads the file whole
    monkeypatch.setattr(io, "read_run", None)
    out = tmp_path / "out"
    assert _main(["stream", toml, "-o", str(out), "-q"]) == 0
    monkeypatch.undo()
    got, ref = _profiles(out), stream_whole(whole)
    assert got.shape == ref.shape
    scale = np.abs(ref[:, 1:]).max()
    np.testing.assert_allclose(got[:, 0], ref[:, 0], rtol=0, atol=1e-6)
    np.testing.assert_allclose(got[:, 1:], ref[:, 1:], rtol=0, atol=1e-4 * scale)
    report = json.loads((out / "report.json").read_text())
    assert report["run"]["format"] == "csv" and "block by block" in report["run"]["read"]
    assert report["stream"]["n_samples"] == whole.speed_mps.size


def _bad_copy(csv_run, tmp_path, row, column, value):
    """The CSV run with one cell of a later block replaced."""
    _, paths, d = csv_run
    lines = (d / "log.csv").read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[row].split(",")
    cells[header.index(column)] = value
    lines[row] = ",".join(cells)
    (tmp_path / "log.csv").write_text("\n".join(lines) + "\n")
    toml = tmp_path / "run.toml"
    toml.write_text(paths["column"].read_text())
    return toml


@pytest.mark.parametrize(
    ("column", "value", "match"),
    [
        ("ar", "", "gap"),
        ("al", "2e6", "beyond"),
        ("v", "-1", "negative"),
        ("t", "0.5", "not strictly increasing"),
    ],
)
def test_a_bad_row_in_a_later_block_is_named_as_the_batch_names_it(
    csv_run, tmp_path, column, value, match, capsys
):
    row = 30_000  # far beyond the first block
    toml = _bad_copy(csv_run, tmp_path, row, column, value)
    with pytest.raises(io.RunError, match=match) as batch:
        io.read_run(toml)
    out = tmp_path / "out"
    assert _main(["stream", str(toml), "-o", str(out), "-q", "--latency", "5"]) != 0
    err = capsys.readouterr().err
    # the batch's message (row and line of the file), then where the profile so far is
    assert str(batch.value) in err and "profiles.csv" in err
    assert len(_profiles(out)) > 1000  # what was final before the bad row is kept
    report = json.loads((out / "report.json").read_text())
    assert str(batch.value) in report["error"]


def test_the_first_block_is_checked_as_the_batch_checks_a_run(csv_run, tmp_path):
    _, paths, d = csv_run
    # a missing column: the batch reader's did-you-mean message, before OUT is touched
    toml = tmp_path / "typo.toml"
    text = paths["column"].read_text().replace('file = "log.csv"', f'file = "{d / "log.csv"}"')
    toml.write_text(text.replace('left = "al"', 'left = "a1"'))
    with pytest.raises(io.RunError) as batch:
        io.read_run(toml)
    with pytest.raises(io.RunError) as streamed:
        CsvRunStream(str(toml), {})
    assert str(streamed.value) == str(batch.value)
    # accelerations in g read as m/s²: the batch's gravity warning
    lines = (d / "log.csv").read_text().splitlines()
    rows = [line.split(",") for line in lines[1:]]
    for cells in rows:
        cells[1] = repr(float(cells[1]) / 9.81 + 1.0)
    (tmp_path / "log.csv").write_text("\n".join([lines[0]] + [",".join(c) for c in rows]) + "\n")
    g_toml = tmp_path / "g.toml"
    g_toml.write_text(paths["column"].read_text())
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        whole = io.read_run(g_toml)
    stream = CsvRunStream(str(g_toml), {})
    gravity = [w for w in whole.meta["warnings"] if "gravity in g" in w]
    assert gravity and [w for w in stream.warns if "gravity in g" in w]


def test_a_high_rate_csv_run_is_decimated_while_streaming(tmp_path):
    fs = 2000.0
    sim = simulate.simulate_run("hard_field_road", speed_kmh=5.0, length_m=60.0, seed=2, fs_hz=fs)
    run = io.read_run(simulate.write_run(sim, tmp_path))
    n = run.speed_mps.size
    table = np.column_stack([np.arange(n) / fs, run.accel["left"], run.accel["right"]])
    np.savetxt(tmp_path / "hr.csv", table, delimiter=",", header="t,l,r", comments="", fmt="%.9g")
    toml = tmp_path / "hr.toml"
    toml.write_text(
        '[run]\nfile = "hr.csv"\ntime_column = "t"\nspeed_kmh = 5.0\n'
        '[channels]\nleft = "l"\nright = "r"\n'
    )
    out = tmp_path / "out"
    assert _main(["stream", str(toml), "-o", str(out), "-q", "--latency", "20"]) == 0
    report = json.loads((out / "report.json").read_text())
    dec = report["stream"]["decimation"]
    assert dec["factor"] >= 6 and dec["planned_from"] == "top_speed_kmh"
    assert report["stream"]["n_samples"] == n and len(_profiles(out)) > 1000


# ---------------------------------------------------------------------------------- fuzzing

FUZZ_FS = 100.0
FUZZ_ROWS = 3000
FUZZ_COLUMNS = ("t", "al", "ar", "an", "v")
FUZZ_VALUES = ("", "nan", "inf", "-inf", "-1", "0", "1e9", "-3e5", "abc", "1,5", "0x10", "1e-300")


@pytest.fixture(scope="module")
def fuzz_rows():
    rng = np.random.default_rng(5)
    t = np.arange(FUZZ_ROWS) / FUZZ_FS
    accel = rng.standard_normal((3, FUZZ_ROWS))
    speed = 1.2 + 0.1 * np.sin(t)
    table = np.column_stack([t, *accel, speed])
    return [",".join(f"{x:.10g}" for x in row) for row in table]


def _fuzz_budget():
    from hypothesis import HealthCheck, settings

    return settings(
        max_examples=40,
        derandomize=True,
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    )


def test_fuzzed_cells_are_judged_as_the_batch_judges_them(fuzz_rows, tmp_path):
    """A cell anywhere replaced by junk, a gap, a limit-breaking or negative value: the stream
    (small blocks, so the cell is in a later block mostly) raises exactly the batch reader's
    error, or, where the batch reads the run, yields the same samples."""
    from hypothesis import given
    from hypothesis import strategies as st

    toml = tmp_path / "fuzz.toml"
    toml.write_text(
        '[run]\nfile = "fuzz.csv"\ntime_column = "t"\nspeed_column = "v"\n'
        '[channels]\nleft = "al"\nright = "ar"\nnoise = "an"\n'
    )

    @_fuzz_budget()
    @given(
        row=st.integers(0, FUZZ_ROWS - 1),
        column=st.sampled_from(FUZZ_COLUMNS),
        value=st.one_of(st.sampled_from(FUZZ_VALUES), st.floats(allow_nan=False).map(repr)),
    )
    def check(row, column, value):
        lines = list(fuzz_rows)
        cells = lines[row].split(",")
        cells[FUZZ_COLUMNS.index(column)] = value
        lines[row] = ",".join(cells)
        (tmp_path / "fuzz.csv").write_text(",".join(FUZZ_COLUMNS) + "\n" + "\n".join(lines) + "\n")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                whole = io.read_run(toml)
        except io.RunError as exc:
            with pytest.raises(io.RunError) as streamed:
                list(CsvRunStream(str(toml), {}, block_bytes=4096).blocks())
            assert str(streamed.value) == str(exc)
            return
        stream = CsvRunStream(str(toml), {}, block_bytes=4096)
        blocks = list(stream.blocks())
        for role in ("left", "right", "noise"):
            got = np.concatenate([b[role] for b in blocks])
            np.testing.assert_array_equal(got, whole.accel[role])
        speed = np.concatenate([b["speed"] for b in blocks])
        np.testing.assert_allclose(speed, whole.speed_mps, rtol=1e-12)
        assert stream.fs_hz == pytest.approx(whole.fs_hz, rel=1e-6)

    check()


def test_speed_of_the_runs_own_file_streams(csv_run, tmp_path):
    """[speed] as a gappy column of the run's own file (GNSS every 50th row on its own clock):
    interpolated as the batch interpolates, the samples after the last value waiting for the
    next one; a run outlasting its speed values is the batch's error."""
    run, _, d = csv_run
    lines = (d / "log.csv").read_text().splitlines()
    out = [lines[0] + ",gnss_t,gnss_v"]
    for i, line in enumerate(lines[1:]):
        cells = line.split(",")
        gnss = f"{float(cells[0]) + 0.003:.6f},{float(cells[4]) * 3.6:.6f}" if i % 50 == 7 else ","
        out.append(line + "," + gnss)
    (tmp_path / "log.csv").write_text("\n".join(out) + "\n")
    toml = tmp_path / "own.toml"
    toml.write_text(
        '[run]\nfile = "log.csv"\ntime_column = "t"\n[channels]\nleft = "al"\nright = "ar"\n'
        'noise = "an"\n[speed]\ntime_column = "gnss_t"\ncolumn = "gnss_v"\nunits = "km/h"\n'
    )
    assert streams_incrementally(str(toml), {})
    whole = io.read_run(toml)
    blocks = list(CsvRunStream(str(toml), {}, block_bytes=8192).blocks())
    assert len(blocks) > 10
    np.testing.assert_array_equal(np.concatenate([b["left"] for b in blocks]), whole.accel["left"])
    speed = np.concatenate([b["speed"] for b in blocks])
    np.testing.assert_allclose(speed, whole.speed_mps, rtol=0, atol=1e-9)
    # the speed values stop 20 s before the run ends
    cut = [out[0]] + [
        line if i < len(out) - 1 - int(20 * FS) else ",".join(line.split(",")[:-2]) + ",,"
        for i, line in enumerate(out[1:])
    ]
    (tmp_path / "log.csv").write_text("\n".join(cut) + "\n")
    with pytest.raises(io.RunError, match="cover") as batch:
        io.read_run(toml)
    with pytest.raises(io.RunError) as streamed:
        list(CsvRunStream(str(toml), {}, block_bytes=8192).blocks())
    assert str(streamed.value) == str(batch.value)


def test_stop_speed_reaches_the_stream_from_the_command_line(csv_run, tmp_path):
    run, paths, d = csv_run
    lines = (d / "log.csv").read_text().splitlines()
    rows = [line.split(",") for line in lines[1:]]
    for i in range(12_000, 15_000):  # 6 s creeping at 0.15 m/s, across block boundaries
        rows[i][4] = "0.15"
    (tmp_path / "log.csv").write_text("\n".join([lines[0]] + [",".join(c) for c in rows]) + "\n")
    toml = tmp_path / "stops.toml"
    toml.write_text(paths["column"].read_text())
    from effprof import pipeline

    batch = pipeline.estimate(io.read_run(toml), pipeline.EstimateConfig(stop_speed_mps=0.2))
    out = tmp_path / "out"
    assert _main(["stream", str(toml), "-o", str(out), "-q", "--stop-speed-mps", "0.2"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["stream"]["stops"] == pytest.approx(batch.report["preprocessing"]["stops"])
    assert report["stream"]["stops"]["creeping_samples"] == 3000
    got = _profiles(out)
    np.testing.assert_allclose(got[:, 0], batch.distance_m[: len(got)], atol=1e-6)


def test_csv_options_and_a_units_row_stream_as_the_batch_reads_them(tmp_path):
    rng = np.random.default_rng(0)
    n, fs = 4000, 200.0
    accel_g = rng.standard_normal((3, n)) * 0.05
    lines = ["time;acc_l;acc_r;acc_m;speed", "s;g;g;g;km/h"]
    for i in range(n):
        cells = (i / fs, *accel_g[:, i], 4.0 + 0.5 * np.sin(i / 300))
        lines.append(";".join(f"{x:.6f}".replace(".", ",") for x in cells))
    (tmp_path / "log.csv").write_text("\n".join(lines) + "\n")
    toml = tmp_path / "run.toml"
    toml.write_text(
        '[run]\nfile = "log.csv"\ntime_column = "time"\nspeed_column = "speed"\n'
        '[run.csv]\ndelimiter = ";"\ndecimal = ","\n'
        '[channels]\nleft = "acc_l"\nright = "acc_r"\nnoise = "acc_m"\n'
    )
    whole = io.read_run(toml)
    stream = CsvRunStream(str(toml), {}, block_bytes=4096)
    assert stream.meta["units"] == whole.meta["units"] == {"left": "g", "right": "g", "noise": "g"}
    blocks = list(stream.blocks())
    assert len(blocks) > 10
    for role in ("left", "right", "noise"):
        np.testing.assert_array_equal(np.concatenate([b[role] for b in blocks]), whole.accel[role])
    np.testing.assert_array_equal(np.concatenate([b["speed"] for b in blocks]), whole.speed_mps)
