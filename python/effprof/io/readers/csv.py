"""CSV (and TSV/semicolon) tables: a fast path through numpy.loadtxt, a careful cell-by-cell
parser that names the offending row and column."""

from __future__ import annotations

import csv
import sys
import warnings
from collections import Counter
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np

from effprof.io.errors import RunError
from effprof.io.progress import progress_lines
from effprof.io.table import Table, is_number, nfc
from effprof.io.units import clean_unit


@dataclass(frozen=True)
class CsvOptions:
    """How a logger wrote its CSV (``[run.csv]`` of the run description).

    ``delimiter`` None: sniffed from the header (``;``, tab or ``,``; never the decimal
    sign); ``decimal`` "." or ","; ``encoding`` any Python codec (default UTF-8 with or
    without BOM); ``skip_rows`` lines before the header (a logger's preamble); ``units_row``
    True/False, or None to detect a row of units under the header; ``comment`` lines starting
    with it are skipped anywhere (default ``#``).
    """

    delimiter: str | None = None
    decimal: str = "."
    encoding: str = "utf-8-sig"
    skip_rows: int = 0
    units_row: bool | None = None
    comment: str = "#"


DEFAULT_OPTIONS = CsvOptions()
#: keys of [run.csv]
OPTION_KEYS = ("delimiter", "decimal", "encoding", "skip_rows", "units_row", "comment")


def read_csv(
    path: Path,
    show_progress: bool,
    options: CsvOptions | None = None,
    columns: Collection[str] | None = None,
    time_column: str | None = None,
) -> Table:
    """Read a CSV table: only ``columns`` when given (all otherwise), by pyarrow's
    multi-threaded reader when it is installed, else numpy's; any irregularity goes to the
    cell-by-cell parser, which finds and names the offending row and column. A time column of
    ISO 8601 date-times becomes seconds from its first value."""
    options = options or DEFAULT_OPTIONS
    _ORIGINS.clear()
    table = _read_csv(path, show_progress, options, columns, time_column)
    table.time_origins_ns = {k: v for k, v in _ORIGINS.items() if k in table.columns}
    return table


def _read_csv(
    path: Path,
    show_progress: bool,
    options: CsvOptions,
    columns: Collection[str] | None,
    time_column: str | None,
) -> Table:
    head = _logger_head(path, options)
    if head is None:
        if options != DEFAULT_OPTIONS:
            return _read_with_options_slowly(path, options, time_column)
        return read_csv_slowly(path, show_progress, columns)
    delimiter, names, units, header_lines, data_line, first_row = head
    if time_column in names and len(first_row) == len(names):
        cell = first_row[names.index(time_column)].strip().replace(options.decimal, ".")
        if is_number(cell):
            # seconds as numbers: read as a float column (what Arrow's type inference of a
            # long column would cost in memory is several times the column)
            time_column = None
    requested = None if columns is None else {nfc(c) for c in columns}
    if requested is not None and not requested <= set(names):
        # a name the file lacks: the others are read, the message (Table.column) lists all
        requested &= set(names)
    wanted = [n for n in names if requested is None or n in requested] or names
    read = None
    try:
        read = _read_fast(path, options, wanted, time_column, show_progress)
    except (ValueError, UnicodeDecodeError, _Irregular):
        read = None
    if read is None:
        if options != DEFAULT_OPTIONS:
            return _read_with_options_slowly(path, options, time_column)
        return read_csv_slowly(path, False, requested)
    table, origins = read
    _ORIGINS.update(origins)
    return Table(
        path,
        "csv",
        table,
        {n: u for n, u in units.items() if n in table},
        first_data_line=data_line,
        names=names,
    )


class _Irregular(Exception):
    """The fast readers met something only the careful parser can describe."""


def _logger_head(
    path: Path, options: CsvOptions
) -> tuple[str, list[str], dict[str, str], int, int | None, list[str]] | None:
    """Delimiter, names, units, lines before the data, the first data line (1-based) and the
    cells of the first data row; None when anything is unusual (the careful parser then says
    what)."""
    try:
        with open(path, newline="", encoding=options.encoding) as handle:
            lines = [handle.readline() for _ in range(options.skip_rows + 64)]
    except (OSError, UnicodeDecodeError, LookupError):
        return None
    index = options.skip_rows
    comment_lines = 0

    def next_line() -> tuple[int, str] | None:
        nonlocal index, comment_lines
        while index < len(lines):
            line = lines[index]
            index += 1
            if options.comment and line.lstrip().startswith(options.comment):
                comment_lines += 1
                continue
            if line.strip():
                return index, line
        return None

    header = next_line()
    if header is None:
        return None
    delimiter = options.delimiter or _sniff(header[1], options.decimal)
    try:
        names = [nfc(c.strip()) for c in next(csv.reader([header[1]], delimiter=delimiter))]
    except csv.Error:  # e.g. a cell beyond the csv module's limit: the careful parser says so
        return None
    if any(not n or is_number(n) for n in names) or len(set(names)) != len(names):
        return None
    units: dict[str, str] = {}
    consumed = header[0]
    second = next_line()
    if second is None:
        return None
    try:
        cells = [c.strip() for c in next(csv.reader([second[1]], delimiter=delimiter))]
    except csv.Error:
        return None
    filled = [c for c in cells if c]
    numeric = [c for c in filled if is_number(c.replace(options.decimal, "."))]
    is_units = options.units_row if options.units_row is not None else bool(filled) and not numeric
    if is_units:
        if len(cells) != len(names) or numeric:
            return None
        units = {n: clean_unit(c) for n, c in zip(names, cells, strict=True) if c}
        consumed = second[0]
        third = next_line()
        first_data = third[0] if third else None
        try:
            first_row = next(csv.reader([third[1]], delimiter=delimiter)) if third else []
        except csv.Error:
            return None
    else:
        first_data, first_row = second[0], cells
    # row numbers in messages are exact only when no comment line sits among the data
    exact = first_data if comment_lines == 0 else None
    return delimiter, names, units, consumed, exact, first_row


def _sniff(header: str, decimal: str) -> str:
    candidates = [d for d in (";", "\t", ",") if d != decimal]
    counts = {d: header.count(d) for d in candidates}
    best = max(counts, key=lambda d: counts[d])
    return best if counts[best] else ","


def _read_fast(
    path: Path,
    options: CsvOptions,
    wanted: list[str],
    time_column: str | None,
    show_progress: bool = False,
) -> tuple[dict[str, np.ndarray], dict[str, int]] | None:
    """The ``wanted`` columns by the block reader (pyarrow's streaming reader, else numpy's)
    and the time origins; None when the file holds no data rows.

    Each column is allocated once for the rows the file's size and its first 64 KiB imply
    (plus 10 %), grown by half when that is exceeded and shrunk to the rows read at the end,
    always in place (``ndarray.resize``: realloc, which glibc does by remapping the pages
    of a large block, no copy). Pages never written are never resident, so reading holds the
    columns plus one block (and pyarrow's read-ahead); a whole Arrow table, or arrays grown by
    copying (old and new at once: up to 2.5x the columns), would hold much more. A first pass
    counting the rows would cost a read of the file."""
    # imported here: csv_blocks builds on this module's header parsing and careful parser
    from effprof.io.readers.csv_blocks import CsvBlocks

    blocks = CsvBlocks(path, wanted, options, time_column, _READ_BLOCK_BYTES)
    if blocks._careful is not None:
        raise _Irregular("the careful parser reads this file")
    capacity = _estimated_rows(path)
    out = {n: np.empty(capacity) for n in wanted}
    n = 0
    bar = None
    if show_progress:
        from tqdm import tqdm

        size = path.stat().st_size
        bar = tqdm(total=size, unit="B", unit_scale=True, desc=f"reading {path.name}",
                   file=sys.stderr)  # fmt: skip
    try:
        for block in blocks:
            rows = len(block[wanted[0]])
            if n + rows > capacity:
                capacity = max(n + rows, capacity + capacity // 2)
                for name in wanted:
                    out[name] = _resized(out[name], capacity)
            for name in wanted:
                out[name][n : n + rows] = block[name]
            n += rows
            if bar is not None:
                bar.update(min(size * rows // max(capacity, 1), size - bar.n))
    finally:
        if bar is not None:
            bar.update(size - bar.n)
            bar.close()
    if n == 0:
        return None
    for name in wanted:
        if n < capacity:
            out[name] = _resized(out[name], n)
    return out, blocks.time_origins_ns


#: bytes per block of the whole-file read (csv_blocks.DEFAULT_BLOCK_BYTES: pyarrow's read-ahead
#: of 32 blocks is what reading holds beside the columns)
_READ_BLOCK_BYTES = 1 << 19


def _estimated_rows(path: Path) -> int:
    """Rows the file's size implies at the line length of its first 64 KiB, plus 10 %."""
    with open(path, "rb") as handle:
        head = handle.read(1 << 16)
    lines = head.count(b"\n")
    size = path.stat().st_size
    if lines == 0 or len(head) >= size:
        return lines + 1
    return int(size / (len(head) / lines) * 1.1) + 1


def _resized(values: np.ndarray, n: int) -> np.ndarray:
    """``values`` with ``n`` elements: in place when it owns its memory (realloc), else a
    copy."""
    try:
        values.resize(n, refcheck=False)
    except ValueError:
        grown = np.empty(n)
        k = min(n, values.size)
        grown[:k] = values[:k]
        return grown
    return values


#: first value (ns since the epoch) of each date-time column read in this thread, by name
_ORIGINS: dict[str, int] = {}


def _seconds_from_times(
    values: np.ndarray, name: str, origins: dict[str, int] | None = None
) -> np.ndarray:
    """ISO 8601 date-times (or numbers as text) -> seconds from the first value, which is
    kept in ``_ORIGINS[name]`` for the table; with ``origins`` (blocks), seconds from the value
    it holds for ``name``, set from this first block when it holds none."""
    if values.dtype.kind == "M":
        times = values.astype("datetime64[ns]")
    else:
        text = np.asarray([str(v).strip().rstrip("Zz") for v in values])
        try:
            return text.astype(np.float64)
        except ValueError:
            pass
        try:
            times = text.astype("datetime64[ns]")
        except ValueError as exc:
            raise _Irregular(f"column {name!r}: {exc}") from None
    ticks = times.astype(np.int64)
    if origins is None:  # a whole column
        origin = _ORIGINS[name] = int(ticks[0])
    else:  # a block: seconds from the first block's first value
        origin = origins.setdefault(name, int(ticks[0]))
    return cast("np.ndarray", (ticks - origin) / 1e9)


def _parse_lines(
    raw_lines: list[str],
    options: CsvOptions,
    delimiter: str,
    names: list[str],
    wanted: list[str],
    time_column: str | None,
    origins: dict[str, int],
) -> dict[str, np.ndarray] | None:
    """numpy's reader on lines of data rows (line ends kept or not): the ``wanted`` columns,
    or None when the lines hold no row."""
    indices = [names.index(n) for n in wanted]
    numeric = [i for i, n in zip(indices, wanted, strict=True) if n != time_column]
    # only whole lines are comments: a comment sign inside a row is damage the careful parser
    # names (numpy's own `comments` would cut the row there and read what precedes it)
    comment = options.comment
    lines = [
        line.rstrip("\r\n")
        for line in raw_lines
        if line.strip() and not (comment and line.lstrip().startswith(comment))
    ]
    if not lines:
        return None
    if options.decimal != ".":
        # the delimiter is never the decimal sign (sniffed or checked), so this is safe
        lines = [line.replace(options.decimal, ".") for line in lines]
    # loadtxt with usecols accepts rows with missing or extra cells, which would shift values
    # into the wrong columns: every data row must have the header's cell count (a trailing
    # delimiter allowed)
    expected = len(names) - 1
    for line in lines:
        count = line.count(delimiter)
        if count != expected and not (count == expected + 1 and line.rstrip().endswith(delimiter)):
            raise _Irregular("a row with another cell count than the header")
    out: dict[str, np.ndarray] = {}
    if numeric:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
            data = np.loadtxt(
                lines, delimiter=delimiter, ndmin=2, dtype=np.float64, comments=None,
                usecols=numeric,
            )  # fmt: skip
        if data.shape[0] != len(lines):
            raise _Irregular("rows numpy's reader did not read")
        out = {names[i]: np.ascontiguousarray(data[:, k]) for k, i in enumerate(numeric)}
    if time_column in wanted:
        j = names.index(time_column)
        cells = [row[j] for row in csv.reader(lines, delimiter=delimiter)]
        out[time_column] = _seconds_from_times(np.asarray(cells), time_column, origins)
    return {n: out[n] for n in wanted}


def _read_with_options_slowly(path: Path, options: CsvOptions, time_column: str | None) -> Table:
    """The careful parser for logger options: names the row and column of the first problem."""
    try:
        with open(path, newline="", encoding=options.encoding) as handle:
            text = handle.read()
    except LookupError:
        raise RunError(
            f"{path.name}: unknown encoding {options.encoding!r} in [run.csv]; use e.g. "
            '"utf-8", "cp1252" or "latin-1".'
        ) from None
    except UnicodeDecodeError as exc:
        raise RunError(
            f"{path.name} is not valid {options.encoding} text ({exc.reason} at byte "
            f'{exc.start}); set encoding in [run.csv] (e.g. "cp1252" for Windows loggers).'
        ) from None
    lines = text.splitlines()[options.skip_rows :]
    numbered = [
        (i + 1 + options.skip_rows, line)
        for i, line in enumerate(lines)
        if line.strip() and not (options.comment and line.lstrip().startswith(options.comment))
    ]
    if not numbered:
        raise RunError(
            f"{path.name} holds no header row and no data after {options.skip_rows} "
            "skipped line(s)."
        )
    header_line, header = numbered[0]
    delimiter = options.delimiter or _sniff(header, options.decimal)
    rows = []
    for n, line in numbered:
        try:
            rows.append((n, next(csv.reader([line], delimiter=delimiter))))
        except csv.Error as exc:
            raise RunError(_csv_error_text(path, exc, n)) from exc
    names = [nfc(c.strip()) for c in rows[0][1]]
    for j, name in enumerate(names):
        if not name or is_number(name):
            raise RunError(
                f"{path.name}: line {header_line} should be the header of column names, but "
                f"column {j + 1} is {name!r}; set skip_rows in [run.csv] to the number of "
                "lines before the header."
            )
    duplicates = sorted(n for n, count in Counter(names).items() if count > 1)
    if duplicates:  # the later column would silently replace the earlier
        raise RunError(
            f"{path.name}: duplicate column names in the header (line {header_line}): "
            + ", ".join(repr(n) for n in duplicates)
            + "; give every column its own name."
        )
    body = rows[1:]
    for line_no, row in body:
        if len(row) > len(names) and any(cell.strip() for cell in row[len(names) :]):
            raise RunError(  # cells beyond the header would shift nothing but are lost data
                f"{path.name}: line {line_no} has {len(row)} cells but the header (line "
                f"{header_line}) has {len(names)} columns; check the delimiter in [run.csv]."
            )
    units: dict[str, str] = {}
    if body and options.units_row is not False:
        cells = [c.strip() for c in body[0][1]]
        filled = [c for c in cells if c]
        if options.units_row or (filled and not any(is_number(c) for c in filled)):
            units = {n: clean_unit(c) for n, c in zip(names, cells, strict=False) if c}
            body = body[1:]
    if not body:
        raise RunError(f"{path.name} has a header but no data rows.")
    columns: dict[str, np.ndarray] = {}
    for j, name in enumerate(names):
        cells = [row[j] if j < len(row) else "" for _, row in body]
        if name == time_column:
            try:
                columns[name] = _seconds_from_times(np.asarray(cells), name)
                continue
            except _Irregular:
                pass
        columns[name] = _parse_cells_slowly(path, name, cells, body, options.decimal)
    return Table(path, "csv", columns, units, first_data_line=None)


def read_csv_slowly(
    path: Path, show_progress: bool, wanted: Collection[str] | None = None
) -> Table:
    """The careful parser: every row is checked against the header, the ``wanted`` columns
    (None: all) are converted, and the first problem is named by row and column."""
    wanted = None if wanted is None else {nfc(w) for w in wanted}
    size = path.stat().st_size
    try:
        handle = open(path, newline="", encoding="utf-8-sig")  # noqa: SIM115 (closed below)
    except OSError as exc:
        raise RunError(f"cannot open {str(path)!r}: {exc.strerror or exc}.") from exc
    comment = DEFAULT_OPTIONS.comment

    def is_comment(line: str) -> bool:
        return bool(comment) and line.lstrip().startswith(comment)

    with handle:
        # comment lines (a logger's notes) read as blank lines: skipped like them, and the
        # line numbers in messages stay the file's
        rows: list[list[str]] = []
        try:
            first = handle.readline()
            while first and (is_comment(first) or not first.strip()):
                rows.append([])
                first = handle.readline()
        except UnicodeDecodeError as exc:
            raise RunError(
                f"{path.name} is not a UTF-8 text file ({exc.reason}); is it really a CSV file?"
            ) from exc
        delimiter = ","
        if "," not in first:
            for candidate in ("\t", ";"):
                if candidate in first:
                    delimiter = candidate
                    break
        lines = progress_lines(handle, size, path.name, show_progress)
        reader = csv.reader(("\n" if is_comment(x) else x for x in lines), delimiter=delimiter)
        before = len(rows) + 1  # file lines before the reader's first
        try:
            rows += list(csv.reader([first], delimiter=delimiter))
        except csv.Error as exc:
            raise RunError(_csv_error_text(path, exc, before)) from exc
        try:
            rows += list(reader)
        except UnicodeDecodeError as exc:
            raise RunError(
                f"{path.name} is not a UTF-8 text file ({exc.reason}); is it really a CSV file?"
            ) from exc
        except csv.Error as exc:
            raise RunError(_csv_error_text(path, exc, reader.line_num + before)) from exc

    # drop blank lines (often at the end of a file) but remember the file line numbers
    numbered = [(i + 1, row) for i, row in enumerate(rows) if any(cell.strip() for cell in row)]
    if not numbered:
        raise RunError(f"{path.name} holds no header row and no data.")
    header_line, header = numbered[0]
    names = [nfc(cell.strip()) for cell in header]
    for j, name in enumerate(names):
        if not name:
            raise RunError(
                f"{path.name}: column {j + 1} of the header (line {header_line}) has no name; "
                "give every column a name in the first row."
            )
        if is_number(name):
            raise RunError(
                f"{path.name}: the first row should be a header of column names, but column "
                f"{j + 1} holds the number {name!r}. Add a header row (e.g. t,acc_left,...)."
            )
    duplicates = sorted(n for n, count in Counter(names).items() if count > 1)
    if duplicates:
        raise RunError(
            f"{path.name}: duplicate column names in the header: "
            + ", ".join(repr(n) for n in duplicates)
            + "."
        )
    body = numbered[1:]
    units: dict[str, str] = {}
    if body:
        _, second = body[0]
        cells = [c.strip() for c in second]
        filled = [c for c in cells if c]
        if filled and not any(is_number(c) for c in filled):
            for name, cell in zip(names, cells, strict=False):
                if cell:
                    units[name] = clean_unit(cell)
            body = body[1:]
    if not body:
        raise RunError(f"{path.name} has a header but no data rows.")
    first_data_line = body[0][0]
    n_cols = len(names)
    for data_index, (line_no, row) in enumerate(body):
        if len(row) != n_cols:
            # a trailing delimiter gives one extra empty cell; tolerate that
            if len(row) == n_cols + 1 and not row[-1].strip():
                row.pop()
                continue
            raise RunError(
                f"{path.name}: data row {data_index + 1} (line {line_no}) has {len(row)} "
                f"cells but the header has {n_cols} columns ({', '.join(names)})."
            )
    columns: dict[str, np.ndarray] = {}
    for j, name in enumerate(names):
        if wanted is not None and name not in wanted:
            continue
        cells = [row[j] for _, row in body]
        try:
            values = np.asarray(cells).astype(np.float64)
        except ValueError:
            values = _parse_cells_slowly(path, name, cells, body)
        columns[name] = values
    table = Table(path, "csv", columns, units, first_data_line=first_data_line, names=names)
    # lines are only contiguous when no blank lines sit between data rows
    if body[-1][0] - first_data_line != len(body) - 1:
        table.first_data_line = None
    return table


def _csv_error_text(path: Path, exc: csv.Error, line: int) -> str:
    text = str(exc)
    if "field larger than field limit" in text:
        return (
            f"{path.name}: line {line} holds a cell of more than {csv.field_size_limit()} "
            "characters; a CSV of measurements has short numeric cells: is a line break or a "
            "closing quote missing, or is this not a CSV table?"
        )
    return f"{path.name}: malformed CSV at line {line}: {text}; fix that line."


def _parse_cells_slowly(
    path: Path,
    name: str,
    cells: list[str],
    body: list[tuple[int, list[str]]],
    decimal: str | None = None,
) -> np.ndarray:
    """Parse one column cell by cell: empty cells -> NaN; text -> error naming row and column.
    ``decimal``: the decimal sign of [run.csv] (None: the plain reader, which takes points
    only)."""
    values = np.empty(len(cells))
    for i, cell in enumerate(cells):
        text = cell.strip()
        if not text:
            values[i] = np.nan
            continue
        try:
            values[i] = float(text if decimal is None else text.replace(decimal, "."))
        except ValueError:
            hint = ""
            if decimal is not None:
                if "," in text and decimal == ".":
                    hint = ' (a decimal comma? set decimal = "," in [run.csv])'
            elif "," in text:
                hint = " (decimal commas are not supported; use a point)"
            elif i == 0:
                hint = (
                    " (if the second row holds units, every cell of it must be a unit or empty, "
                    "not a number)"
                )
            raise RunError(
                f"{path.name}: column {name!r} holds the non-numeric value {text!r} at data "
                f"row {i + 1} (line {body[i][0]} of the file){hint}."
            ) from None
    return values
