"""The CSV block reader (effprof.io.readers.csv_blocks): blocks equal the whole-file read."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from test_logger_csv import N, _variant, signals, write_logger

from effprof.io import RunError
from effprof.io.readers import csv as csv_reader
from effprof.io.readers import iter_blocks
from effprof.io.readers.csv import CsvOptions

COLUMNS = ["time", "acc_l", "acc_r", "acc_mid"]
KINDS = ["decimal-comma-cp1252-preamble-units", "iso-times-comments", "tab-plain"]


@pytest.fixture(params=["pyarrow", "numpy"])
def reader(request, monkeypatch):
    """Both fast readers: pyarrow's streaming reader when installed, numpy's as the fallback."""
    if request.param == "numpy":
        monkeypatch.setitem(sys.modules, "pyarrow", None)
    else:
        pytest.importorskip("pyarrow")
    return request.param


def joined(blocks):
    parts = list(blocks)
    assert len(parts) > 1  # small blocks: the file is read in several
    for part in parts:
        assert len({len(v) for v in part.values()}) == 1
        assert all(v.dtype == np.float64 and not v.flags.writeable for v in part.values())
    return {n: np.concatenate([p[n] for p in parts]) for n in parts[0]}


@pytest.mark.parametrize("kind", KINDS)
def test_blocks_equal_the_whole_file_read_bit_for_bit(tmp_path, reader, kind):
    path, options = _variant(tmp_path, kind)
    whole = csv_reader.read_csv(path, False, options, COLUMNS, "time")
    careful = csv_reader._read_with_options_slowly(path, options, "time")
    blocks = iter_blocks(path, COLUMNS, options=options, time_column="time", block_bytes=4096)
    assert blocks.names == COLUMNS and blocks.columns == COLUMNS
    assert blocks.units == whole.units
    assert blocks.first_data_line == whole.first_data_line
    got = joined(blocks)
    assert blocks.rows_read == N
    assert blocks.time_origins_ns == whole.time_origins_ns
    for name in COLUMNS:
        np.testing.assert_array_equal(got[name], whole.columns[name], err_msg=name)
        np.testing.assert_array_equal(got[name], careful.columns[name], err_msg=name)
    np.testing.assert_allclose(got["acc_r"], signals()["acc_r"], atol=1e-9)
    if kind == "iso-times-comments":
        assert blocks.time_origins_ns["time"] == np.datetime64("2024-05-01T10:15", "ns").astype(
            np.int64
        )
        np.testing.assert_allclose(got["time"], np.arange(N) * 0.02, atol=1e-9)


def test_only_the_named_columns_in_the_order_asked(tmp_path, reader):
    path, options = _variant(tmp_path, "tab-plain")
    blocks = iter_blocks(path, ["acc_mid", "acc_l"], options=options, block_bytes=2048)
    assert blocks.columns == ["acc_mid", "acc_l"]
    first = next(iter(blocks))
    assert list(first) == ["acc_mid", "acc_l"]
    np.testing.assert_allclose(first["acc_mid"], signals()["acc_mid"][: first["acc_mid"].size],
                               atol=1e-9)  # fmt: skip
    with pytest.raises(RuntimeError, match="read once"):
        iter(blocks)


def test_a_missing_column_is_named_with_what_it_is_for(tmp_path, reader):
    path, options = _variant(tmp_path, "decimal-comma-cp1252-preamble-units")
    with pytest.raises(
        RunError, match=r"\[channels\] left: no column 'ACC_L'.*Did you mean 'acc_l'"
    ):
        iter_blocks(path, {"ACC_L": "[channels] left"}, options=options)
    with pytest.raises(RunError, match="no column 'speed'.*Available columns: 'time', 'acc_l'"):
        iter_blocks(path, ["acc_l", "speed"], options=options)


def test_a_damaged_row_is_named_as_the_whole_file_reader_names_it(tmp_path, reader):
    data = signals()
    path = write_logger(tmp_path / "log.csv", data, delimiter=",", decimal=".", encoding="utf-8")
    lines = path.read_text(encoding="utf-8").splitlines()
    lines[1200] = "24.0,0.5,oops,0.1"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(RunError) as whole:
        csv_reader.read_csv(path, False, None, COLUMNS, "time")
    assert "'oops' at data row 1200 (line 1201" in str(whole.value)
    blocks = iter_blocks(path, COLUMNS, time_column="time", block_bytes=4096)
    seen = []
    with pytest.raises(RunError) as by_blocks:
        for block in blocks:
            seen.append(block["acc_l"])
    assert str(by_blocks.value) == str(whole.value)
    kept = np.concatenate(seen)  # the blocks before the damage are the file's values
    assert 0 < kept.size < 1200
    np.testing.assert_allclose(kept, data["acc_l"][: kept.size], atol=1e-9)
    # an undecodable byte in a cp1252-declared... a utf-8 file: the encoding is named
    raw = path.read_bytes().replace(b"oops", b"0.\xff")
    path.write_bytes(raw)
    with pytest.raises(RunError, match="not a UTF-8 text file"):
        list(iter_blocks(path, COLUMNS, block_bytes=4096))


def test_what_only_the_careful_parser_reads_comes_in_blocks_too(tmp_path, reader):
    # trailing delimiters on some rows (pyarrow counts an extra column) and a header the fast
    # readers do not take (quoted names with a blank line before): the careful parser's values
    data = signals()
    path = write_logger(tmp_path / "log.csv", data, delimiter=",", decimal=".", encoding="utf-8")
    lines = path.read_text(encoding="utf-8").splitlines()
    lines[900] += ","
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    got = joined(iter_blocks(path, ["acc_l", "acc_r"], block_bytes=4096))
    np.testing.assert_allclose(got["acc_l"], data["acc_l"], atol=1e-9)
    assert got["acc_r"].size == N


def test_no_data_rows_and_bad_arguments(tmp_path, reader):
    path = tmp_path / "empty.csv"
    path.write_text("time,acc_l\n", encoding="utf-8")
    with pytest.raises(RunError, match="header but no data rows"):
        list(iter_blocks(path, ["acc_l"]))
    with pytest.raises(RunError, match="cannot open"):
        iter_blocks(tmp_path / "absent.csv", ["acc_l"])
    path.write_text("time,acc_l\n0,1\n", encoding="utf-8")
    with pytest.raises(ValueError, match="block_bytes"):
        iter_blocks(path, ["acc_l"], block_bytes=10)
    with pytest.raises(ValueError, match="at least one column"):
        iter_blocks(path, [])
    assert list(iter_blocks(path, ["acc_l"], options=CsvOptions(delimiter=",")))[0]["acc_l"] == [1]


@pytest.mark.parametrize("long_first", [True, False])
def test_whole_file_read_when_the_first_lines_misjudge_the_row_count(tmp_path, reader, long_first):
    # the columns are sized from the first 64 KiB: long rows first make them grow (in place),
    # short rows first leave them too long (shrunk at the end); either way the careful
    # parser's values
    rng = np.random.default_rng(4)
    values = rng.standard_normal((30000, 2))
    lines = ["a,b"]
    for i, (x, y) in enumerate(values):
        wide = (i < 3000) == long_first
        lines.append(f"{x:.17f},{y:.17f}" if wide else f"{x:.2f},{y:.2f}")
    path = tmp_path / "mixed.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    fast = csv_reader.read_csv(path, False)
    careful = csv_reader.read_csv_slowly(path, False)
    for name in ("a", "b"):
        assert fast.columns[name].size == 30000 and fast.columns[name].flags.owndata
        np.testing.assert_array_equal(fast.columns[name], careful.columns[name])
