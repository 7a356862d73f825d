"""A table read from a data file: its columns plus what is needed to point at a row in messages."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from effprof.io.errors import RunError


@dataclass
class Table:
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
        from effprof.io.schema import close_match

        available = list(self.columns)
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
