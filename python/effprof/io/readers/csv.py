"""CSV (and TSV/semicolon) tables: a fast path through numpy.loadtxt, a careful cell-by-cell
parser that names the offending row and column."""

from __future__ import annotations

import csv
import warnings
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from effprof.io.errors import RunError
from effprof.io.progress import progress_lines
from effprof.io.table import Table, is_number
from effprof.io.units import clean_unit


def read_csv(path: Path, show_progress: bool) -> Table:
    """Fast path through numpy.loadtxt; any irregularity goes to the cell-by-cell parser,
    which finds and names the offending row and column."""
    head = _csv_head(path)
    if head is None:
        return read_csv_slowly(path, show_progress)
    delimiter, names, units, skip = head
    state = {"lines": skip, "blank": False, "gap": False}

    def counted(lines: Iterable[str]) -> Iterator[str]:
        for line in lines:
            state["lines"] += 1
            if line.strip():
                state["gap"] = state["gap"] or state["blank"]
            else:
                state["blank"] = True
            yield line

    try:
        with open(path, newline="", encoding="utf-8-sig") as handle:
            for _ in range(skip):
                handle.readline()
            lines = progress_lines(handle, path.stat().st_size, path.name, show_progress)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
                data = np.loadtxt(
                    counted(lines), delimiter=delimiter, ndmin=2, dtype=np.float64, comments=None
                )
    except (ValueError, UnicodeDecodeError):
        return read_csv_slowly(path, False)
    if data.shape[0] == 0 or data.shape[1] != len(names):
        return read_csv_slowly(path, False)
    columns = {name: np.ascontiguousarray(data[:, j]) for j, name in enumerate(names)}
    first_line = None if state["gap"] else skip + 1
    return Table(path, "csv", columns, units, first_data_line=first_line)


def _csv_head(path: Path) -> tuple[str, list[str], dict[str, str], int] | None:
    """Delimiter, column names, units and header line count; None when anything is unusual."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as handle:
            first = handle.readline()
            second = handle.readline()
    except (OSError, UnicodeDecodeError):
        return None
    if not first.strip():
        return None
    delimiter = ","
    if "," not in first:
        for candidate in ("\t", ";"):
            if candidate in first:
                delimiter = candidate
                break
    rows = list(csv.reader([first, second], delimiter=delimiter))
    names = [cell.strip() for cell in rows[0]]
    if any(not n or is_number(n) for n in names) or len(set(names)) != len(names):
        return None
    units: dict[str, str] = {}
    skip = 1
    if len(rows) > 1:
        cells = [c.strip() for c in rows[1]]
        filled = [c for c in cells if c]
        if filled and not any(is_number(c) for c in filled):
            if len(cells) != len(names):
                return None
            units = {n: clean_unit(c) for n, c in zip(names, cells, strict=True) if c}
            skip = 2
    return delimiter, names, units, skip


def read_csv_slowly(path: Path, show_progress: bool) -> Table:
    size = path.stat().st_size
    try:
        handle = open(path, newline="", encoding="utf-8-sig")  # noqa: SIM115 (closed below)
    except OSError as exc:
        raise RunError(f"cannot open {str(path)!r}: {exc.strerror or exc}.") from exc
    with handle:
        try:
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
        try:
            rows = list(csv.reader([first], delimiter=delimiter))
            rows += list(csv.reader(lines, delimiter=delimiter))
        except UnicodeDecodeError as exc:
            raise RunError(
                f"{path.name} is not a UTF-8 text file ({exc.reason}); is it really a CSV file?"
            ) from exc
        except csv.Error as exc:
            raise RunError(f"{path.name}: malformed CSV: {exc}.") from exc

    # drop blank lines (often at the end of a file) but remember the file line numbers
    numbered = [(i + 1, row) for i, row in enumerate(rows) if any(cell.strip() for cell in row)]
    if not numbered:
        raise RunError(f"{path.name} holds no header row and no data.")
    header_line, header = numbered[0]
    names = [cell.strip() for cell in header]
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
    duplicates = sorted({n for n in names if names.count(n) > 1})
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
        cells = [row[j] for _, row in body]
        try:
            values = np.asarray(cells).astype(np.float64)
        except ValueError:
            values = _parse_cells_slowly(path, name, cells, body)
        columns[name] = values
    table = Table(path, "csv", columns, units, first_data_line=first_data_line)
    # lines are only contiguous when no blank lines sit between data rows
    if body[-1][0] - first_data_line != len(body) - 1:
        table.first_data_line = None
    return table


def _parse_cells_slowly(
    path: Path, name: str, cells: list[str], body: list[tuple[int, list[str]]]
) -> np.ndarray:
    """Parse one column cell by cell: empty cells -> NaN; text -> error naming row and column."""
    values = np.empty(len(cells))
    for i, cell in enumerate(cells):
        text = cell.strip()
        if not text:
            values[i] = np.nan
            continue
        try:
            values[i] = float(text)
        except ValueError:
            hint = ""
            if "," in text:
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
