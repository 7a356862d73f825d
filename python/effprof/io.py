"""Reading measurement runs: data tables (CSV, MAT, NPZ, TDMS, HDF5) and run descriptions (TOML).

A *run* is one recording: the vertical accelerations at the two front-wheel centres, optionally the
axle-midpoint reference, the speed, and optionally profiles measured by a profiler. A TOML file
maps the columns of a data file to these roles (paths relative to the TOML file); every TOML
field can also be given as a keyword override, so a bare data file works as well::

    run = read_run("field-road.toml")
    run = read_run("run.csv", left="acc_l", right="acc_r", sample_rate_hz=1000, speed_kmh=3.58)

Everything returned is in SI units (m/s², m, s, m/s). Every problem with the data or the
description raises :class:`RunError` (a ``ValueError``) whose message names the file, the column
and, where it applies, the row, and says how to fix it.
"""

from __future__ import annotations

import csv
import difflib
import math
import os
import sys
import warnings
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ACCEL_UNITS",
    "PROFILE_UNITS",
    "OVERRIDE_KEYS",
    "STANDARD_GRAVITY",
    "Run",
    "RunError",
    "RunWarning",
    "MissingExtraError",
    "read_run",
    "read_table",
]

STANDARD_GRAVITY = 9.80665  # m/s² per g (ISO 80000-3)

# canonical unit -> factor to SI
ACCEL_UNITS: dict[str, float] = {"m/s2": 1.0, "g": STANDARD_GRAVITY}
PROFILE_UNITS: dict[str, float] = {"m": 1.0, "mm": 1e-3}
TIME_UNITS: dict[str, float] = {"s": 1.0, "ms": 1e-3}
SPEED_UNITS: dict[str, float] = {"m/s": 1.0, "km/h": 1.0 / 3.6}

# spellings seen in real files -> canonical unit
_UNIT_ALIASES = {
    "m/s2": "m/s2",
    "m/s^2": "m/s2",
    "m/s²": "m/s2",
    "m s-2": "m/s2",
    "m*s-2": "m/s2",
    "m/s/s": "m/s2",
    "ms-2": "m/s2",
    "ms^-2": "m/s2",
    "g": "g",
    "m": "m",
    "mm": "mm",
    "s": "s",
    "sec": "s",
    "ms": "ms",
    "m/s": "m/s",
    "km/h": "km/h",
    "kmh": "km/h",
    "kph": "km/h",
}

# roles of the [channels]/[reference]/[truth] sections and the keys each TOML section accepts
_SECTIONS: dict[str, tuple[str, ...]] = {
    "run": ("file", "sample_rate_hz", "time_column", "speed_kmh", "speed_column", "name"),
    "channels": ("left", "right", "noise", "units"),
    "reference": ("left", "right", "units"),
    "truth": ("left", "right", "units"),
}
_FREE_SECTIONS = ("vehicle", "simulation")

# override keyword -> (TOML section, key)
_OVERRIDE_TARGET: dict[str, tuple[str, str]] = {
    "file": ("run", "file"),
    "sample_rate_hz": ("run", "sample_rate_hz"),
    "time_column": ("run", "time_column"),
    "speed_kmh": ("run", "speed_kmh"),
    "speed_column": ("run", "speed_column"),
    "name": ("run", "name"),
    "left": ("channels", "left"),
    "right": ("channels", "right"),
    "noise": ("channels", "noise"),
    "units": ("channels", "units"),
    "reference_left": ("reference", "left"),
    "reference_right": ("reference", "right"),
    "reference_units": ("reference", "units"),
    "truth_left": ("truth", "left"),
    "truth_right": ("truth", "right"),
    "truth_units": ("truth", "units"),
}
OVERRIDE_KEYS: tuple[str, ...] = tuple(_OVERRIDE_TARGET)

# how each field is spelled on the command line (for messages that tell people what to type)
_CLI_OPTION = {
    "file": "--file",
    "sample_rate_hz": "--fs",
    "time_column": "--time-column",
    "speed_kmh": "--speed-kmh",
    "speed_column": "--speed-column",
    "name": "--name",
    "left": "--left",
    "right": "--right",
    "noise": "--noise",
    "units": "--units",
    "reference_left": "--reference-left",
    "reference_right": "--reference-right",
    "reference_units": "--reference-units",
    "truth_left": "--truth-left",
    "truth_right": "--truth-right",
    "truth_units": "--truth-units",
}

# keys that exclude each other: an override of one removes the other from the TOML description
_EXCLUSIVE = {
    "sample_rate_hz": "time_column",
    "time_column": "sample_rate_hz",
    "speed_kmh": "speed_column",
    "speed_column": "speed_kmh",
}

_NUMERIC_KEYS = {("run", "sample_rate_hz"), ("run", "speed_kmh")}

# above this a constant speed is implausible for a tractor on agricultural terrain
_PLAUSIBLE_SPEED_KMH = 60.0
# time stamps may deviate this much (relative to the median step) before a column counts as
# non-uniform; CSV exports round time stamps, hence not much tighter
_TIME_STEP_RTOL = 0.02
# files larger than this get a progress bar while reading (when progress is on/auto)
_PROGRESS_MIN_BYTES = 8 * 1024 * 1024

_TABLE_FORMATS = {
    ".csv": "csv",
    ".txt": "csv",
    ".tsv": "csv",
    ".mat": "mat",
    ".npz": "npz",
    ".tdms": "tdms",
    ".h5": "hdf5",
    ".hdf5": "hdf5",
    ".hdf": "hdf5",
}


class RunError(ValueError):
    """A problem with a run's data file or description (the message says what and how to fix)."""


class MissingExtraError(RunError):
    """An optional dependency needed for a file format is not installed."""


class RunWarning(UserWarning):
    """Something in a run looks suspicious but can still be processed."""


@dataclass
class Run:
    """One recorded run in SI units, as read by :func:`read_run`.

    Attributes:
        name: run name (TOML ``[run] name``, else the data file's stem).
        fs_hz: sampling rate in Hz.
        time_s: (T,) sample times in seconds, uniform (``time_s[0]`` is the first sample's time).
        accel: vertical accelerations in m/s² by role: ``"left"``, ``"right"`` and optionally
            ``"noise"`` (axle midpoint); each (T,) float64.
        speed_mps: (T,) forward speed in m/s (a constant speed is broadcast).
        reference: profiler profiles in metres (``"left"``, ``"right"``), or None.
        truth: true effective profiles in metres (simulated runs only), or None.
        vehicle: numeric vehicle parameters from the ``[vehicle]`` table (SI), ``{}`` when absent.
        meta: provenance: file, format, toml, channel names and units per role, the
            ``[simulation]`` table, and ``warnings`` (list of str).
    """

    name: str
    fs_hz: float
    time_s: np.ndarray
    accel: dict[str, np.ndarray]
    speed_mps: np.ndarray
    reference: dict[str, np.ndarray] | None = None
    truth: dict[str, np.ndarray] | None = None
    vehicle: dict[str, float] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        """Number of samples T."""
        return int(self.time_s.shape[0])

    @property
    def duration_s(self) -> float:
        """Record length in seconds (T / fs)."""
        return self.n_samples / self.fs_hz

    @property
    def distance_m(self) -> float:
        """Distance travelled over the record in metres (integral of the speed)."""
        return float(np.sum(self.speed_mps) / self.fs_hz)

    @property
    def warnings(self) -> list[str]:
        """Warnings found while reading (also in ``meta["warnings"]``)."""
        return list(self.meta.get("warnings", []))


# --------------------------------------------------------------------------------------------
# tables


@dataclass
class _Table:
    """Columns of a data file plus what is needed to point at a row in messages."""

    path: Path
    format: str
    columns: dict[str, np.ndarray]
    units: dict[str, str]
    first_data_line: int | None = None  # CSV: 1-based file line of the first data row
    sample_interval_s: float | None = None  # TDMS waveform increment, when the file states one

    def where(self, index: int) -> str:
        """Human wording for the 0-based sample ``index``."""
        if self.first_data_line is not None:
            return (
                f"data row {index + 1} (line {index + self.first_data_line} of {self.path.name} "
                "as a spreadsheet numbers it; data rows are counted from 1 below the header)"
            )
        return f"sample {index + 1} (counting from 1)"

    def column(self, name: str, what: str) -> np.ndarray:
        """The column ``name`` (used as ``what``), with a helpful error when it does not exist."""
        if name in self.columns:
            return self.columns[name]
        available = list(self.columns)
        message = f"{what}: no column {name!r} in {self.path.name}."
        close = difflib.get_close_matches(name, available, n=1, cutoff=0.5)
        if not close:
            lowered = {c.lower(): c for c in available}
            if name.lower() in lowered:
                close = [lowered[name.lower()]]
        if close:
            message += f" Did you mean {close[0]!r}?"
        message += f" Available columns: {', '.join(repr(c) for c in available) or '(none)'}."
        raise RunError(message)


def read_table(
    path: str | os.PathLike, *, progress: bool | None = None
) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Read a data file into columns.

    Formats by extension: ``.csv`` (comma separated, header row, optional units row detected
    when non-numeric; empty cells become NaN), ``.mat`` (MATLAB v5 via SciPy; v7.3 needs
    ``effprof[hdf5]``), ``.npz`` (one array per column), ``.tdms`` (``effprof[tdms]``),
    ``.h5``/``.hdf5`` (``effprof[hdf5]``). Two-dimensional variables become one column per
    channel, named ``NAME_1``, ``NAME_2``, ...

    Args:
        path: the data file.
        progress: show a progress bar on stderr for large files (None: only on a terminal).

    Returns:
        ``(columns, units)``: float64 arrays by column name (file order) and the unit given in
        the file per column (only for columns whose unit the file states).

    Raises:
        RunError: absent, unreadable, empty or malformed files (message names row and column).
    """
    table = _read_table(Path(path), progress=progress)
    return table.columns, table.units


def _read_table(path: Path, *, progress: bool | None = None) -> _Table:
    path = Path(os.path.expanduser(os.fspath(path)))
    if not path.exists():
        hint = ""
        if path.parent.is_dir():
            siblings = [p.name for p in path.parent.iterdir() if p.is_file()]
            close = difflib.get_close_matches(path.name, siblings, n=1, cutoff=0.6)
            if close:
                hint = f" Did you mean {close[0]!r}?"
        raise RunError(f"data file {str(path)!r} does not exist.{hint}")
    if path.is_dir():
        raise RunError(f"{str(path)!r} is a directory, not a data file.")
    fmt = _TABLE_FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise RunError(
            f"{path.name}: unknown data file type {path.suffix!r}; supported: "
            + ", ".join(sorted(_TABLE_FORMATS))
            + "."
        )
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise RunError(f"cannot read {str(path)!r}: {exc.strerror or exc}.") from exc
    if size == 0:
        raise RunError(f"data file {str(path)!r} is empty (0 bytes).")
    show = _want_progress(progress, size)
    try:
        if fmt == "csv":
            table = _read_csv(path, show)
        elif fmt == "mat":
            table = _read_mat(path)
        elif fmt == "npz":
            table = _read_npz(path)
        elif fmt == "tdms":
            table = _read_tdms(path)
        else:
            table = _read_hdf5(path)
    except RunError:
        raise
    except PermissionError as exc:
        raise RunError(f"cannot read {str(path)!r}: permission denied.") from exc
    except OSError as exc:
        raise RunError(
            f"cannot read {str(path)!r} as {fmt.upper()}: {exc}. Is it a {fmt.upper()} file?"
        ) from exc
    except (ValueError, TypeError, KeyError, EOFError) as exc:
        raise RunError(
            f"cannot read {str(path)!r} as {fmt.upper()} ({type(exc).__name__}: {exc}). "
            "The file may be truncated or not of this type."
        ) from exc
    if not table.columns:
        raise RunError(f"{path.name}: no numeric columns found.")
    return table


def _want_progress(progress: bool | None, size: int) -> bool:
    if progress is False:
        return False
    if size < _PROGRESS_MIN_BYTES:
        return False
    if progress is None:
        return bool(getattr(sys.stderr, "isatty", lambda: False)())
    return True


def _progress_lines(handle: Iterable[str], total: int, label: str, show: bool) -> Iterator[str]:
    """Yield lines from ``handle``, advancing a byte-based progress bar when ``show``."""
    if not show:
        yield from handle
        return
    from tqdm import tqdm

    with tqdm(
        total=total, unit="B", unit_scale=True, desc=f"reading {label}", file=sys.stderr
    ) as bar:
        for line in handle:
            bar.update(len(line))
            yield line


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _clean_unit(text: str) -> str:
    text = text.strip()
    if len(text) >= 2 and text[0] in "[(" and text[-1] in "])":
        text = text[1:-1].strip()
    return text


def _read_csv(path: Path, show_progress: bool) -> _Table:
    """Fast path through numpy.loadtxt; any irregularity goes to the cell-by-cell parser,
    which finds and names the offending row and column."""
    head = _csv_head(path)
    if head is None:
        return _read_csv_slowly(path, show_progress)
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
            lines = _progress_lines(handle, path.stat().st_size, path.name, show_progress)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
                data = np.loadtxt(
                    counted(lines), delimiter=delimiter, ndmin=2, dtype=np.float64, comments=None
                )
    except (ValueError, UnicodeDecodeError):
        return _read_csv_slowly(path, False)
    if data.shape[0] == 0 or data.shape[1] != len(names):
        return _read_csv_slowly(path, False)
    columns = {name: np.ascontiguousarray(data[:, j]) for j, name in enumerate(names)}
    first_line = None if state["gap"] else skip + 1
    return _Table(path, "csv", columns, units, first_data_line=first_line)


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
    if any(not n or _is_number(n) for n in names) or len(set(names)) != len(names):
        return None
    units: dict[str, str] = {}
    skip = 1
    if len(rows) > 1:
        cells = [c.strip() for c in rows[1]]
        filled = [c for c in cells if c]
        if filled and not any(_is_number(c) for c in filled):
            if len(cells) != len(names):
                return None
            units = {n: _clean_unit(c) for n, c in zip(names, cells, strict=True) if c}
            skip = 2
    return delimiter, names, units, skip


def _read_csv_slowly(path: Path, show_progress: bool) -> _Table:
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
        lines = _progress_lines(handle, size, path.name, show_progress)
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
        if _is_number(name):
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
        if filled and not any(_is_number(c) for c in filled):
            for name, cell in zip(names, cells, strict=False):
                if cell:
                    units[name] = _clean_unit(cell)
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
    table = _Table(path, "csv", columns, units, first_data_line=first_data_line)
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


def _numeric_columns(name: str, value: Any) -> dict[str, np.ndarray]:
    """Columns from one variable of an array file: 1-D -> itself, 2-D -> one per channel."""
    array = np.asarray(value)
    if array.dtype.kind not in "biuf" or array.size == 0:
        return {}
    array = np.squeeze(array)
    if array.ndim == 0:
        return {}  # a scalar (e.g. a stored sampling rate) is not a column
    if array.ndim == 1:
        return {name: array.astype(np.float64)}
    if array.ndim == 2:
        # samples run along the longer axis
        if array.shape[0] < array.shape[1]:
            array = array.T
        return {f"{name}_{j + 1}": array[:, j].astype(np.float64) for j in range(array.shape[1])}
    return {}


def _read_npz(path: Path) -> _Table:
    columns: dict[str, np.ndarray] = {}
    try:
        with np.load(path, allow_pickle=False) as archive:
            for name in archive.files:
                try:
                    value = archive[name]
                except ValueError:
                    continue  # object arrays need pickle; they are not numeric columns anyway
                columns.update(_numeric_columns(name, value))
    except (OSError, ValueError) as exc:
        # np.load raises these for files that are not zip archives
        raise RunError(f"cannot read {str(path)!r} as NPZ (not a NumPy .npz archive).") from exc
    return _Table(path, "npz", columns, {})


def _mat_columns(prefix: str, value: Any, out: dict[str, np.ndarray]) -> None:
    fieldnames = getattr(value, "_fieldnames", None)
    if fieldnames is not None:  # MATLAB struct: its fields become "struct.field" columns
        for name in fieldnames:
            _mat_columns(f"{prefix}.{name}", getattr(value, name), out)
        return
    out.update(_numeric_columns(prefix, value))


_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _is_hdf5(path: Path) -> bool:
    """HDF5 signature at offset 0 or after a user block (512, 1024, ... bytes; MATLAB: 512)."""
    with open(path, "rb") as handle:
        for offset in (0, 512, 1024, 2048, 4096):
            handle.seek(offset)
            if handle.read(8) == _HDF5_SIGNATURE:
                return True
    return False


def _read_mat(path: Path) -> _Table:
    import scipy.io

    if _is_hdf5(path):  # MATLAB v7.3 files are HDF5 containers
        return _read_hdf5(path, fmt="mat-v7.3")
    try:
        contents = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)
    except NotImplementedError:
        return _read_hdf5(path, fmt="mat-v7.3")
    except scipy.io.matlab.MatReadError as exc:
        raise RunError(f"cannot read {str(path)!r} as a MATLAB .mat file: {exc}.") from exc
    columns: dict[str, np.ndarray] = {}
    for name, value in contents.items():
        if name.startswith("__"):
            continue
        _mat_columns(name, value, columns)
    return _Table(path, "mat", columns, {})


def _import_extra(module: str, extra: str, what: str) -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(
            f"reading {what} needs the optional package {module!r}: pip install 'effprof[{extra}]'"
        ) from exc


def _read_hdf5(path: Path, fmt: str = "hdf5") -> _Table:
    what = "MATLAB v7.3 .mat files" if fmt == "mat-v7.3" else "HDF5 files"
    h5py = _import_extra("h5py", "hdf5", what)
    columns: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    try:
        handle = h5py.File(path, "r")
    except OSError as exc:
        raise RunError(f"cannot read {str(path)!r} as HDF5 ({exc}).") from exc
    with handle:

        def visit(name: str, node: Any) -> None:
            if not isinstance(node, h5py.Dataset) or name.startswith("#refs#"):
                return
            if node.dtype.names:  # a compound (table) dataset: each field is a column
                data = node[()]
                for field_name in node.dtype.names:
                    columns.update(_numeric_columns(f"{name}.{field_name}", data[field_name]))
                return
            if fmt == "mat-v7.3" and node.attrs.get("MATLAB_class", b"double") in (
                b"char",
                b"cell",
                b"struct",
            ):
                return
            found = _numeric_columns(name, node[()])
            columns.update(found)
            for key in ("units", "unit", "unit_string"):
                if key in node.attrs:
                    unit = node.attrs[key]
                    unit = unit.decode() if isinstance(unit, bytes) else str(unit)
                    for column in found:
                        units[column] = _clean_unit(unit)
                    break

        handle.visititems(visit)
    return _Table(path, fmt, columns, units)


def _read_tdms(path: Path) -> _Table:
    nptdms = _import_extra("nptdms", "tdms", "NI TDMS files")
    try:
        tdms = nptdms.TdmsFile.read(path)
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise RunError(f"cannot read {str(path)!r} as TDMS ({exc}).") from exc
    channels = [(group.name, ch) for group in tdms.groups() for ch in group.channels()]
    counts: dict[str, int] = {}
    for _, ch in channels:
        counts[ch.name] = counts.get(ch.name, 0) + 1
    columns: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    increments: set[float] = set()
    for group_name, ch in channels:
        name = ch.name if counts[ch.name] == 1 else f"{group_name}/{ch.name}"
        found = _numeric_columns(name, ch[:])
        columns.update(found)
        unit = ch.properties.get("unit_string")
        if unit and found:
            units[name] = _clean_unit(str(unit))
        increment = ch.properties.get("wf_increment")
        if increment and found:
            increments.add(float(increment))
    interval = increments.pop() if len(increments) == 1 else None
    return _Table(path, "tdms", columns, units, sample_interval_s=interval)


# --------------------------------------------------------------------------------------------
# run descriptions


def _load_toml(path: Path) -> dict:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - exercised on Python 3.10 only
        import tomli as tomllib
    try:
        with open(path, "rb") as handle:
            return tomllib.load(handle)
    except tomllib.TOMLDecodeError as exc:
        raise RunError(f"{path.name} is not valid TOML: {exc}.") from exc
    except OSError as exc:
        raise RunError(f"cannot read {str(path)!r}: {exc.strerror or exc}.") from exc


def _check_description(desc: dict, source: str) -> None:
    """Typo protection: unknown sections/keys, wrong types."""
    for section, content in desc.items():
        if section in _FREE_SECTIONS:
            if not isinstance(content, dict):
                raise RunError(f"{source}: [{section}] must be a table.")
            continue
        if section not in _SECTIONS:
            valid = list(_SECTIONS) + list(_FREE_SECTIONS)
            close = difflib.get_close_matches(section, valid, n=1)
            hint = f" Did you mean [{close[0]}]?" if close else ""
            raise RunError(
                f"{source}: unknown section [{section}].{hint} Valid sections: "
                + ", ".join(f"[{s}]" for s in valid)
                + "."
            )
        if not isinstance(content, dict):
            raise RunError(f"{source}: {section!r} must be a table ([{section}]), not a value.")
        allowed = _SECTIONS[section]
        for key, value in content.items():
            if key not in allowed:
                close = difflib.get_close_matches(key, allowed, n=1)
                hint = f" Did you mean {close[0]!r}?" if close else ""
                raise RunError(
                    f"{source}: unknown key {key!r} in [{section}].{hint} Valid keys: "
                    + ", ".join(allowed)
                    + "."
                )
            if (section, key) in _NUMERIC_KEYS:
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise RunError(
                        f"{source}: [{section}] {key} must be a number, got "
                        f"{type(value).__name__} {value!r}."
                    )
            elif not isinstance(value, str):
                raise RunError(
                    f"{source}: [{section}] {key} must be a string (a column name, unit or "
                    f"path), got {type(value).__name__} {value!r}."
                )


def _apply_overrides(desc: dict, overrides: Mapping[str, Any]) -> None:
    for key, value in overrides.items():
        if key not in _OVERRIDE_TARGET:
            close = difflib.get_close_matches(key, OVERRIDE_KEYS, n=1)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise RunError(
                f"unknown run option {key!r}.{hint} Valid options: {', '.join(OVERRIDE_KEYS)}."
            )
        if value is None:
            continue
        section, target = _OVERRIDE_TARGET[key]
        if isinstance(value, os.PathLike):
            value = os.fspath(value)
        if (section, target) in _NUMERIC_KEYS:
            if isinstance(value, bool) or not isinstance(
                value, (int, float, np.integer, np.floating)
            ):
                raise RunError(
                    f"option {_CLI_OPTION[key]} ({key}) must be a number, got {value!r}."
                )
            value = float(value)
        elif not isinstance(value, str):
            raise RunError(f"option {_CLI_OPTION[key]} ({key}) must be a string, got {value!r}.")
        table = desc.setdefault(section, {})
        table[target] = value
        other = _EXCLUSIVE.get(key)
        if other is not None:
            table.pop(other, None)


def _canonical_unit(text: str) -> str | None:
    """Canonical spelling of a unit, or None when it is not one effprof knows."""
    key = text.strip().lower()
    return _UNIT_ALIASES.get(key, _UNIT_ALIASES.get(key.replace(" ", "")))


def _resolve_unit(
    declared: str | None,
    file_unit: str | None,
    allowed: dict[str, float],
    default: str,
    what: str,
    declared_where: str,
    warns: list[str],
) -> str:
    """Pick the unit of a column: declared in the description, else stated by the file."""
    names = ", ".join(repr(u) for u in allowed)
    if declared is not None:
        unit = _canonical_unit(declared)
        if unit not in allowed:
            raise RunError(f"{declared_where}: unknown unit {declared!r} for {what}; use {names}.")
        if file_unit:
            in_file = _canonical_unit(file_unit)
            if in_file in allowed and in_file != unit:
                raise RunError(
                    f"{declared_where} says {what} is in {unit!r} but the file's units row says "
                    f"{file_unit!r}; fix one of them."
                )
            if in_file is None:
                warns.append(
                    f"the file gives unit {file_unit!r} for {what}; using {unit!r} as declared"
                )
        return unit
    if file_unit:
        in_file = _canonical_unit(file_unit)
        if in_file not in allowed:
            raise RunError(
                f"the file gives unit {file_unit!r} for {what}, which effprof does not know; "
                f"convert it to one of {names} or declare the unit ({declared_where})."
            )
        return in_file
    return default


def read_run(path: str | os.PathLike, *, progress: bool | None = None, **overrides: Any) -> Run:
    """Read a run from a TOML description or from a bare data file plus overrides.

    Args:
        path: a ``.toml`` run description (data path relative to it), or a data file
            (``.csv``/``.mat``/``.npz``/``.tdms``/``.h5``) described by the overrides.
        progress: progress bar on stderr while reading large files (None: only on a terminal).
        **overrides: any TOML field, replacing the TOML value (None values are ignored):
            ``file, sample_rate_hz, time_column, speed_kmh, speed_column, name, left, right,
            noise, units, reference_left, reference_right, reference_units, truth_left,
            truth_right, truth_units``. Giving ``sample_rate_hz`` drops a TOML ``time_column``
            (and vice versa); the same for ``speed_kmh``/``speed_column``.

    Returns:
        The :class:`Run`, in SI units.

    Raises:
        RunError: the file or description is wrong; the message says what to change.
    """
    path = Path(os.path.expanduser(os.fspath(path)))
    toml_path: Path | None = None
    if path.suffix.lower() == ".toml":
        if not path.exists():
            raise RunError(f"run description {str(path)!r} does not exist.")
        if path.is_dir():
            raise RunError(f"{str(path)!r} is a directory, not a run description.")
        toml_path = path
        desc = _load_toml(path)
        source = path.name
        _check_description(desc, source)
        desc = {k: dict(v) for k, v in desc.items()}
    else:
        desc = {}
        source = "options"
        if overrides.get("file") is not None:
            raise RunError(
                "give the data file either as the run argument or as the 'file' option, not both."
            )
        overrides = {**overrides, "file": os.fspath(path)}
    _apply_overrides(desc, overrides)
    run_section = desc.get("run", {})
    where = f"[run] in {source}" if toml_path else "options"

    # data file: relative to the TOML unless it came from an override (then: as typed)
    file_value = run_section.get("file")
    if not file_value:
        raise RunError(
            f'{source}: no data file: set file = "run.csv" in [run] (relative to the TOML), '
            "or give --file PATH."
        )
    data_path = Path(os.path.expanduser(file_value))
    from_toml_file = toml_path is not None and overrides.get("file") is None
    if from_toml_file and not data_path.is_absolute():
        data_path = toml_path.parent / data_path
    table = _read_table(data_path, progress=progress)
    warns: list[str] = []

    def used(column: str, what: str) -> np.ndarray:
        values = table.column(column, what)
        finite = np.isfinite(values)
        if not finite.all():
            bad = int(np.argmin(finite))
            kind = "a gap (empty cell or NaN)" if np.isnan(values[bad]) else "an infinite value"
            raise RunError(
                f"{table.path.name}: column {column!r} ({what}) has {kind} at "
                f"{table.where(bad)}; fill or cut the gap (all used columns must be complete)."
            )
        return values

    channels = desc.get("channels", {})
    roles = {}
    for role, option in (("left", "--left"), ("right", "--right")):
        if not channels.get(role):
            raise RunError(
                f'{source}: no {role}-wheel acceleration channel: set {role} = "COLUMN" in '
                f"[channels], or give {option} COLUMN. Available columns: "
                + ", ".join(repr(c) for c in table.columns)
                + "."
            )
        roles[role] = channels[role]
    if channels.get("noise"):
        roles["noise"] = channels["noise"]
    _check_distinct(roles, "channels", source)
    accel_unit_declared = channels.get("units")
    accel: dict[str, np.ndarray] = {}
    channel_units: dict[str, str] = {}
    for role, column in roles.items():
        values = used(column, f"{role} acceleration")
        unit = _resolve_unit(
            accel_unit_declared,
            table.units.get(column),
            ACCEL_UNITS,
            "m/s2",
            f"column {column!r}",
            "[channels] units" if toml_path else "--units",
            warns,
        )
        channel_units[role] = unit
        accel[role] = values * ACCEL_UNITS[unit]

    # profiles (reference and truth)
    def profiles(section: str, label: str) -> tuple[dict[str, np.ndarray] | None, dict, dict]:
        content = desc.get(section, {})
        names = {role: content[role] for role in ("left", "right") if content.get(role)}
        if not names:
            if content.get("units"):
                warns.append(f"[{section}] gives units but no columns; ignored")
            return None, {}, {}
        missing = [r for r in ("left", "right") if r not in names]
        if missing:
            option = f"--{section}-{missing[0]}"
            raise RunError(
                f"{source}: [{section}] names only the {', '.join(names)} {label}; give both "
                f'left and right ({missing[0]} = "COLUMN" in [{section}], or {option} COLUMN).'
            )
        _check_distinct(names, section, source)
        out: dict[str, np.ndarray] = {}
        units_out: dict[str, str] = {}
        for role, column in names.items():
            values = used(column, f"{role} {label}")
            unit = _resolve_unit(
                content.get("units"),
                table.units.get(column),
                PROFILE_UNITS,
                "m",
                f"column {column!r}",
                f"[{section}] units" if toml_path else f"--{section}-units",
                warns,
            )
            units_out[role] = unit
            out[role] = values * PROFILE_UNITS[unit]
        return out, names, units_out

    reference, reference_names, reference_units = profiles("reference", "reference profile")
    truth, truth_names, truth_units = profiles("truth", "true profile")

    # sampling
    n = len(accel["left"])
    lengths = {column: len(table.columns[column]) for column in roles.values()}
    for names in (reference_names, truth_names):
        lengths.update({column: len(table.columns[column]) for column in names.values()})
    fs_value = run_section.get("sample_rate_hz")
    time_column = run_section.get("time_column")
    speed_kmh = run_section.get("speed_kmh")
    speed_column = run_section.get("speed_column")
    if fs_value is not None and time_column:
        raise RunError(
            f"{where}: give either sample_rate_hz or time_column, not both "
            "(the time column defines the sampling rate)."
        )
    if speed_kmh is not None and speed_column:
        raise RunError(f"{where}: give either speed_kmh or speed_column, not both.")
    time_values = None
    if time_column:
        time_values = used(time_column, "time")
        lengths[time_column] = len(time_values)
    speed_values = None
    if speed_column:
        speed_values = used(speed_column, "speed")
        lengths[speed_column] = len(speed_values)
    if len(set(lengths.values())) > 1:
        detail = ", ".join(f"{c!r}: {m}" for c, m in lengths.items())
        raise RunError(
            f"{table.path.name}: the used columns have different lengths ({detail}); every "
            "channel must hold the same samples."
        )
    if n < 2:
        raise RunError(f"{table.path.name}: only {n} sample(s); a run needs many more.")

    if time_values is not None:
        time_unit = _resolve_unit(
            None,
            table.units.get(time_column),
            TIME_UNITS,
            "s",
            f"time column {time_column!r}",
            where,
            warns,
        )
        t = time_values * TIME_UNITS[time_unit]
        fs_hz = _fs_from_time(t, time_column, table)
        time_s = t[0] + np.arange(n) / fs_hz
    elif fs_value is not None:
        fs_hz = float(fs_value)
        if not math.isfinite(fs_hz) or fs_hz <= 0:
            raise RunError(f"{where}: sample_rate_hz must be a positive number, got {fs_value!r}.")
        time_s = np.arange(n) / fs_hz
    elif table.sample_interval_s:
        fs_hz = 1.0 / table.sample_interval_s
        warns.append(f"sampling rate {fs_hz:g} Hz taken from the TDMS waveform properties")
        time_s = np.arange(n) / fs_hz
    else:
        raise RunError(
            f"{source}: no sampling rate: set sample_rate_hz or time_column in [run], or give "
            "--fs HZ or --time-column COLUMN."
        )

    # speed
    if speed_values is not None:
        speed_unit = _resolve_unit(
            None,
            table.units.get(speed_column),
            SPEED_UNITS,
            "m/s",
            f"speed column {speed_column!r}",
            where,
            warns,
        )
        speed_mps = speed_values * SPEED_UNITS[speed_unit]
        negative = speed_mps < 0
        if negative.any():
            bad = int(np.argmax(negative))
            raise RunError(
                f"{table.path.name}: speed column {speed_column!r} is negative "
                f"({speed_values[bad]:g}) at {table.where(bad)}; effprof needs forward travel "
                "(speed >= 0)."
            )
        if not np.mean(speed_mps) > 0:
            raise RunError(
                f"{table.path.name}: speed column {speed_column!r} is zero throughout; the "
                "vehicle must move to measure a profile."
            )
        stopped = float(np.mean(speed_mps == 0))
        if stopped > 0.1:
            warns.append(
                f"the vehicle stands still for {100 * stopped:.0f} % of the samples; those "
                "samples add no distance"
            )
        if np.max(speed_mps) * 3.6 > _PLAUSIBLE_SPEED_KMH:
            warns.append(
                f"speed column {speed_column!r} reaches {np.max(speed_mps) * 3.6:.0f} km/h; the "
                "column must be in m/s (is it in km/h? then say so in the units row)"
            )
        speed_text = f"column {speed_column!r} ({speed_unit})"
    elif speed_kmh is not None:
        value = float(speed_kmh)
        if not math.isfinite(value) or value <= 0:
            raise RunError(
                f"{where}: speed_kmh must be a positive number of km/h, got {speed_kmh!r}."
            )
        if value > _PLAUSIBLE_SPEED_KMH:
            warns.append(
                f"speed {value:g} km/h is implausible for a tractor on agricultural terrain "
                f"(above {_PLAUSIBLE_SPEED_KMH:g} km/h); is the unit right (km/h, not m/h)?"
            )
        speed_mps = np.full(n, value / 3.6)
        speed_text = f"{value:g} km/h (constant)"
    else:
        raise RunError(
            f"{source}: no speed: set speed_kmh or speed_column in [run], or give --speed-kmh "
            "KMH or --speed-column COLUMN (m/s)."
        )

    vehicle: dict[str, float] = {}
    for key, value in desc.get("vehicle", {}).items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise RunError(f"{source}: [vehicle] {key} must be a number (SI units), got {value!r}.")
        if not math.isfinite(value):
            raise RunError(f"{source}: [vehicle] {key} must be finite, got {value!r}.")
        vehicle[key] = float(value)

    name = run_section.get("name") or data_path.stem
    meta = {
        "file": str(table.path.resolve()),
        "format": table.format,
        "toml": str(toml_path.resolve()) if toml_path else None,
        "channels": dict(roles),
        "units": dict(channel_units),
        "reference_channels": reference_names or None,
        "reference_units": reference_units or None,
        "truth_channels": truth_names or None,
        "truth_units": truth_units or None,
        "time_column": time_column or None,
        "speed": speed_text,
        "speed_column": speed_column or None,
        "simulation": desc.get("simulation", {}),
        "warnings": warns,
    }
    for message in warns:
        warnings.warn(f"{name}: {message}", RunWarning, stacklevel=2)
    return Run(
        name=str(name),
        fs_hz=float(fs_hz),
        time_s=np.asarray(time_s, dtype=np.float64),
        accel=accel,
        speed_mps=np.asarray(speed_mps, dtype=np.float64),
        reference=reference,
        truth=truth,
        vehicle=vehicle,
        meta=meta,
    )


def _check_distinct(names: dict[str, str], section: str, source: str) -> None:
    seen: dict[str, str] = {}
    for role, column in names.items():
        if column in seen:
            raise RunError(
                f"{source}: [{section}] {seen[column]} and {role} both name column {column!r}; "
                "each role needs its own channel."
            )
        seen[column] = role


def _fs_from_time(t: np.ndarray, column: str, table: _Table) -> float:
    """Sampling rate from a time column that must be strictly increasing and uniform."""
    steps = np.diff(t)
    not_increasing = steps <= 0
    if not_increasing.any():
        bad = int(np.argmax(not_increasing)) + 1
        raise RunError(
            f"{table.path.name}: time column {column!r} is not strictly increasing: "
            f"{t[bad]:g} s at {table.where(bad)} follows {t[bad - 1]:g} s; sort the rows or "
            "remove duplicates."
        )
    median = float(np.median(steps))
    deviation = np.abs(steps - median) / median
    if deviation.max() > _TIME_STEP_RTOL:
        bad = int(np.argmax(deviation)) + 1
        raise RunError(
            f"{table.path.name}: time column {column!r} is not uniformly sampled: the step to "
            f"{table.where(bad)} is {steps[bad - 1]:g} s but the median step is {median:g} s "
            "(missing samples?). Resample to a uniform rate first (e.g. numpy.interp or "
            "scipy.signal.resample_poly) and give the rate with --fs."
        )
    # least-squares slope: robust to rounding of individual time stamps
    index = np.arange(t.size)
    slope = float(np.polyfit(index, t, 1)[0])
    return 1.0 / slope
