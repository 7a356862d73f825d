"""A table read from a data file: its columns plus what is needed to point at a row in messages."""

from __future__ import annotations

import unicodedata
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from effprof._limits import format_bytes, too_large
from effprof.io.errors import RunError

# an array file's 2-D variable with more channels than this is not listed column by column
_MAX_LISTED_CHANNELS = 1000


@dataclass
class Table:
    """Columns of a data file plus what is needed to point at a row in messages."""

    path: Path
    format: str
    columns: dict[str, np.ndarray]
    units: dict[str, str]
    first_data_line: int | None = None  # CSV: 1-based file line of the first data row
    sample_interval_s: float | None = None  # TDMS waveform increment, when the file states one
    # every column the file offers (``columns`` holds only those that were asked for)
    names: list[str] | None = None
    # date-time columns (read as seconds from their first value): that first value, ns since
    # the epoch, so two files' clocks can be aligned
    time_origins_ns: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.names is None:
            self.names = list(self.columns)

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
        name = nfc(name)
        if name in self.columns:
            return self.columns[name]
        from effprof.io.schema import close_match

        available = list(self.names or self.columns)
        message = f"{what}: no column {name!r} in {self.path.name}."
        close = close_match(name, available)
        if close:
            message += f" Did you mean {close!r}?"
        message += f" Available columns: {', '.join(repr(c) for c in available) or '(none)'}."
        raise RunError(message)


def is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def numeric_columns(name: str, value: Any) -> dict[str, np.ndarray]:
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


def nfc(name: str) -> str:
    """Column names compare in Unicode NFC ('é' typed or decomposed is the same name)."""
    return unicodedata.normalize("NFC", name)


def wanted_by(member: str, wanted: Collection[str] | None) -> bool:
    """Whether a file variable ``member`` provides one of the ``wanted`` columns.

    A variable gives the column of its own name, ``NAME_1``, ``NAME_2``, ... (2-D) and
    ``NAME.FIELD`` (structs, compound datasets); None wants everything.
    """
    if wanted is None:
        return True
    for column in wanted:
        if column == member:
            return True
        if column.startswith(member) and len(column) > len(member):
            rest = column[len(member) :]
            if rest[0] == "." or (rest[0] == "_" and rest[1:].isdigit()):
                return True
    return False


def declared_names(name: str, shape: tuple[int, ...]) -> list[str]:
    """Column names a numeric variable of ``shape`` gives (as :func:`numeric_columns`)."""
    dims = [d for d in shape if d != 1]
    if any(d == 0 for d in shape) or not dims:
        return []
    if len(dims) == 1:
        return [name]
    if len(dims) == 2:
        channels = min(dims)
        if channels > _MAX_LISTED_CHANNELS:
            return [f"{name}_1 ... {name}_{channels}"]
        return [f"{name}_{j + 1}" for j in range(channels)]
    return []


def check_declared_size(path: Path, member: str, n_bytes: float, what: str) -> None:
    """Refuse to allocate a variable whose declared size the machine cannot hold."""
    if too_large(n_bytes):
        raise RunError(
            f"{path.name}: {what} {member!r} declares {format_bytes(n_bytes)}, more than half "
            "the memory available now; is the file corrupt? Otherwise cut the record into "
            "shorter runs."
        )
