"""A CSV table block by block: the named columns as float64 arrays, a few thousand rows at a
time, so a long recording is read (or streamed) without holding the file's text.

Usage::

    from effprof.io.readers.csv_blocks import iter_blocks

    blocks = iter_blocks("log.csv", ["time", "acc_l", "acc_r"], options=CsvOptions(decimal=","),
                         time_column="time")
    blocks.units                      # units row per column, e.g. {"acc_l": "m/s2"}
    for block in blocks:              # {"time": array, "acc_l": array, "acc_r": array}
        consume(block)                # equal lengths; a block's arrays are read-only

Every option of ``[run.csv]`` (:class:`~effprof.io.readers.csv.CsvOptions`: delimiter sniffing,
decimal comma, encoding with or without BOM, ``skip_rows``, units row, ``#`` comment lines) and
ISO 8601 time stamps (seconds from the first one, which :attr:`CsvBlocks.time_origins_ns`
holds) work as in :func:`~effprof.io.readers.csv.read_csv`; the blocks put together equal what
it reads, bit for bit. Blocks come from pyarrow's streaming reader (``pyarrow.csv.open_csv``)
when pyarrow is installed, else from ``numpy.loadtxt`` on the lines of each block. Problems are
:class:`~effprof.io.errors.RunError` with the whole-file reader's messages: a column the file
lacks when :func:`iter_blocks` is called (with a did-you-mean); a damaged row when the block
holding it is reached (the careful parser then reads the file to name row and column, so the
blocks before it were valid and are kept). Files the fast readers cannot take (an unusual header,
irregular rows that the careful parser accepts) come from that careful parser, in blocks too.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from effprof.io.errors import RunError
from effprof.io.readers import csv as csv_reader
from effprof.io.readers.csv import DEFAULT_OPTIONS, CsvOptions
from effprof.io.table import Table, nfc

__all__ = ["DEFAULT_BLOCK_BYTES", "CsvBlocks", "iter_blocks"]

#: bytes of CSV text per block (~8 000 rows of four columns): pyarrow's streaming reader reads
#: up to 32 blocks ahead, so this bounds what reading holds beside the rows (~16 MiB) while
#: keeping the cost per block small
DEFAULT_BLOCK_BYTES = 1 << 19


def iter_blocks(
    path: str | os.PathLike[str],
    columns: Sequence[str] | Mapping[str, str],
    *,
    options: CsvOptions | None = None,
    time_column: str | None = None,
    block_bytes: int = DEFAULT_BLOCK_BYTES,
) -> CsvBlocks:
    """The blocks of ``columns`` of the CSV file ``path`` (see the module's docstring).

    Args:
        path: the CSV file.
        columns: the column names to read, or a mapping name -> what it is used as (e.g.
            ``{"acc_l": "[channels] left"}``), which a missing column's message names.
        options: how the file is written (``[run.csv]``; default: sniffed delimiter, ".",
            UTF-8 with or without BOM, units row detected, ``#`` comments).
        time_column: a column of seconds or ISO 8601 date-times (read as seconds from its first
            value).
        block_bytes: about how many bytes of text each block covers.

    Returns:
        A :class:`CsvBlocks`: iterate it for the blocks (once); its ``names``, ``units`` and
        ``first_data_line`` are known as soon as it is returned.

    Raises:
        RunError: the file cannot be opened, has no header or data, or lacks a column.
    """
    return CsvBlocks(Path(os.path.expanduser(os.fspath(path))), columns, options, time_column,
                     block_bytes)  # fmt: skip


class CsvBlocks:
    """An opened CSV table read block by block (from :func:`iter_blocks`).

    Attributes:
        path: the file.
        names: every column the file offers (header order, Unicode NFC).
        columns: the columns each block holds, in the order asked for.
        units: the units row's unit per asked-for column (only where the file states one).
        first_data_line: 1-based file line of the first data row (None when comment or blank
            lines sit among the rows, so row numbers cannot be mapped to lines).
        time_origins_ns: for a date-time ``time_column``: its first value in ns since the
            epoch (known once the first block is read).
        rows_read: rows yielded so far.
    """

    def __init__(
        self,
        path: Path,
        columns: Sequence[str] | Mapping[str, str],
        options: CsvOptions | None,
        time_column: str | None,
        block_bytes: int,
    ) -> None:
        if not isinstance(block_bytes, int) or block_bytes < 1024:
            raise ValueError(f"block_bytes must be an integer >= 1024, got {block_bytes!r}")
        self.path = path
        self.options = options or DEFAULT_OPTIONS
        self.block_bytes = block_bytes
        self.time_origins_ns: dict[str, int] = {}
        self.rows_read = 0
        self._started = False
        uses = dict(columns) if isinstance(columns, Mapping) else {c: "column" for c in columns}
        self.columns = [nfc(c) for c in uses]
        if not self.columns:
            raise ValueError("iter_blocks needs at least one column name")
        try:
            size = path.stat().st_size
        except OSError as exc:
            raise RunError(f"cannot open {str(path)!r}: {exc.strerror or exc}.") from exc
        self._size = size
        head = csv_reader._logger_head(path, self.options)
        self._careful: Table | None = None
        if head is None:  # unusual: the careful parser says what, or reads it
            self._careful = self._careful_table(time_column)
            self.names = list(self._careful.names or self._careful.columns)
            self.units = {n: u for n, u in self._careful.units.items() if n in self.columns}
            self.first_data_line = self._careful.first_data_line
            self.time_origins_ns = dict(self._careful.time_origins_ns)
            self._time_column = time_column
        else:
            delimiter, names, units, header_lines, data_line, first_row = head
            self.names = names
            self.units = {n: u for n, u in units.items() if n in self.columns}
            self.first_data_line = data_line
            self._delimiter = delimiter
            self._header_lines = header_lines
            self._time_column = time_column
            if time_column in names and len(first_row) == len(names):
                cell = first_row[names.index(time_column)].strip()
                if csv_reader.is_number(cell.replace(self.options.decimal, ".")):
                    self._time_column = None  # seconds as numbers: a float column
        listing = Table(path, "csv", {}, {}, names=self.names)
        for name, what in zip(self.columns, uses.values(), strict=True):
            if name not in self.names:
                listing.column(name, what)  # raises, naming what is there
        self._requested_time = time_column

    def __iter__(self) -> Iterator[dict[str, np.ndarray]]:
        if self._started:
            raise RuntimeError("a CsvBlocks is read once; call iter_blocks again to re-read")
        self._started = True
        return self._blocks()

    def _blocks(self) -> Iterator[dict[str, np.ndarray]]:
        if self._careful is None:
            try:
                for block in self._fast_blocks():
                    self.rows_read += len(block[self.columns[0]])
                    yield block
            except (ValueError, UnicodeDecodeError, csv_reader._Irregular):
                pass
            else:
                if self.rows_read:
                    return
            self._careful = self._careful_table(self._requested_time)
            self.time_origins_ns = dict(self._careful.time_origins_ns)
        yield from self._careful_blocks(self._careful)

    def _careful_table(self, time_column: str | None) -> Table:
        """The whole table by the careful parser: it raises the message naming the problem, or
        (for what only it accepts) gives the columns."""
        origins = csv_reader._ORIGINS
        origins.clear()
        if self.options != DEFAULT_OPTIONS:
            table = csv_reader._read_with_options_slowly(self.path, self.options, time_column)
        else:
            table = csv_reader.read_csv_slowly(self.path, False, self.columns)
        table.time_origins_ns = {k: v for k, v in origins.items() if k in table.columns}
        return table

    def _careful_blocks(self, table: Table) -> Iterator[dict[str, np.ndarray]]:
        arrays = {n: table.column(n, "column") for n in self.columns}
        n = len(arrays[self.columns[0]])
        if n == 0:
            raise RunError(f"{self.path.name} has a header but no data rows.")
        step = max(1, self.block_bytes // 64)
        for start in range(self.rows_read, n, step):
            block = {k: v[start : start + step] for k, v in arrays.items()}
            for v in block.values():
                v.flags.writeable = False
            self.rows_read += len(block[self.columns[0]])
            yield block

    def _fast_blocks(self) -> Iterator[dict[str, np.ndarray]]:
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            return self._numpy_blocks()
        return self._arrow_blocks()

    def _arrow_blocks(self) -> Iterator[dict[str, np.ndarray]]:
        import pyarrow as pa
        from pyarrow import csv as pacsv

        options = self.options
        comment = options.comment
        time_column = self._time_column

        def invalid(row: Any) -> str:  # comment lines among the data are skipped
            if comment and str(row.text).lstrip().startswith(comment):
                return "skip"
            return "error"

        encoding = options.encoding.lower().replace("_", "-")
        if encoding in ("utf-8-sig", "utf-8", "utf8"):
            encoding = "utf8"
        errors = (pa.ArrowInvalid, pa.ArrowNotImplementedError, pa.ArrowTypeError)
        with _quiet_undecodable_rows():
            try:
                reader = pacsv.open_csv(
                    self.path,
                    read_options=pacsv.ReadOptions(
                        skip_rows=self._header_lines,
                        column_names=self.names,
                        encoding=encoding,
                        block_size=self.block_bytes,
                    ),
                    parse_options=pacsv.ParseOptions(
                        delimiter=self._delimiter, invalid_row_handler=invalid
                    ),
                    convert_options=pacsv.ConvertOptions(
                        include_columns=self.columns,
                        column_types={n: pa.float64() for n in self.columns if n != time_column},
                        decimal_point=options.decimal,
                        null_values=[""],
                        strings_can_be_null=True,
                    ),
                    # the system allocator: what is freed goes back to NumPy's arrays (Arrow's
                    # own pool would keep it for Arrow)
                    memory_pool=pa.system_memory_pool(),
                )
            except errors as exc:
                raise csv_reader._Irregular(str(exc)) from exc
        with reader:
            while True:
                with _quiet_undecodable_rows():
                    try:
                        batch = reader.read_next_batch()
                    except StopIteration:
                        return
                    except errors as exc:
                        raise csv_reader._Irregular(str(exc)) from exc
                if batch.num_rows == 0:
                    continue
                block: dict[str, np.ndarray] = {}
                for name in self.columns:
                    column = batch.column(name)
                    if pa.types.is_timestamp(column.type) or pa.types.is_string(column.type):
                        values = column.to_numpy(zero_copy_only=False)
                        block[name] = csv_reader._seconds_from_times(
                            values, name, self.time_origins_ns
                        )
                    else:
                        block[name] = np.asarray(
                            column.to_numpy(zero_copy_only=False), dtype=np.float64
                        )
                    block[name].flags.writeable = False
                yield block

    def _numpy_blocks(self) -> Iterator[dict[str, np.ndarray]]:
        options = self.options
        with open(self.path, newline="", encoding=options.encoding) as handle:
            for _ in range(self._header_lines):
                handle.readline()
            while True:
                lines = handle.readlines(self.block_bytes)
                if not lines:
                    return
                block = csv_reader._parse_lines(
                    lines,
                    options,
                    self._delimiter,
                    self.names,
                    self.columns,
                    self._time_column,
                    self.time_origins_ns,
                )
                if block is None:
                    continue
                for v in block.values():
                    v.flags.writeable = False
                yield block


class _quiet_undecodable_rows:  # noqa: N801 (used as a statement)
    """pyarrow decodes a bad row's text for the handler; bytes that are not text make that
    decoding fail before the handler runs, which Python would print as an ignored exception:
    such a row simply counts as an error (the careful parser then names the encoding problem)."""

    def __enter__(self) -> None:
        self._previous = sys.unraisablehook
        previous = self._previous

        def quiet(unraisable: Any) -> None:
            if not isinstance(unraisable.exc_value, UnicodeDecodeError):
                previous(unraisable)

        sys.unraisablehook = quiet

    def __exit__(self, *exc: object) -> None:
        sys.unraisablehook = self._previous
