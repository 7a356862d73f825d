"""MATLAB .mat files: v5 through SciPy (struct fields become "struct.field" columns); v7.3
files are HDF5 containers and go to the HDF5 reader."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from effprof.io.errors import RunError
from effprof.io.readers.hdf5 import read_hdf5
from effprof.io.table import Table, numeric_columns


def _mat_columns(prefix: str, value: Any, out: dict[str, np.ndarray]) -> None:
    fieldnames = getattr(value, "_fieldnames", None)
    if fieldnames is not None:  # MATLAB struct: its fields become "struct.field" columns
        for name in fieldnames:
            _mat_columns(f"{prefix}.{name}", getattr(value, name), out)
        return
    out.update(numeric_columns(prefix, value))


_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _is_hdf5(path: Path) -> bool:
    """HDF5 signature at offset 0 or after a user block (512, 1024, ... bytes; MATLAB: 512)."""
    with open(path, "rb") as handle:
        for offset in (0, 512, 1024, 2048, 4096):
            handle.seek(offset)
            if handle.read(8) == _HDF5_SIGNATURE:
                return True
    return False


def read_mat(path: Path) -> Table:
    import scipy.io

    if _is_hdf5(path):  # MATLAB v7.3 files are HDF5 containers
        return read_hdf5(path, fmt="mat-v7.3")
    try:
        contents = scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)
    except NotImplementedError:
        return read_hdf5(path, fmt="mat-v7.3")
    except scipy.io.matlab.MatReadError as exc:
        raise RunError(f"cannot read {str(path)!r} as a MATLAB .mat file: {exc}.") from exc
    columns: dict[str, np.ndarray] = {}
    for name, value in contents.items():
        if name.startswith("__"):
            continue
        _mat_columns(name, value, columns)
    return Table(path, "mat", columns, {})
