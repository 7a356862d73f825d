"""MATLAB .mat files: v5 through SciPy (struct fields become "struct.field" columns; only the
variables giving wanted columns are loaded, after ``whosmat`` declared their shapes); v7.3
files are HDF5 containers and go to the HDF5 reader."""

from __future__ import annotations

import math
from collections.abc import Collection
from pathlib import Path
from typing import Any

import numpy as np

from effprof.io.errors import RunError
from effprof.io.readers.hdf5 import read_hdf5
from effprof.io.table import (
    Table,
    check_declared_size,
    declared_names,
    nfc,
    numeric_columns,
    wanted_by,
)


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


_MAT_ITEMSIZE = {"double": 8, "single": 4, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2,
                 "int32": 4, "uint32": 4, "int64": 8, "uint64": 8, "logical": 1}  # fmt: skip


def read_mat(path: Path, wanted: Collection[str] | None = None) -> Table:
    """MATLAB v5: only the variables giving ``wanted`` columns are loaded (``variable_names``),
    after their declared shapes (``whosmat``) have been checked."""
    import scipy.io

    if _is_hdf5(path):  # MATLAB v7.3 files are HDF5 containers
        return read_hdf5(path, fmt="mat-v7.3", wanted=wanted)
    try:
        declared = scipy.io.whosmat(path)
    except NotImplementedError:
        return read_hdf5(path, fmt="mat-v7.3", wanted=wanted)
    except scipy.io.matlab.MatReadError as exc:
        raise RunError(f"cannot read {str(path)!r} as a MATLAB .mat file: {exc}.") from exc
    names: list[str] = []
    load: list[str] = []
    for name, shape, kind in declared:
        if name.startswith("__"):
            continue
        if kind in _MAT_ITEMSIZE:
            names.extend(declared_names(nfc(name), tuple(shape)))
        elif kind == "struct":
            names.append(f"{name}.<field>")
        if not wanted_by(nfc(name), wanted):
            continue
        if kind in _MAT_ITEMSIZE:
            n_bytes = math.prod(shape) * max(_MAT_ITEMSIZE[kind], 8)
            check_declared_size(path, name, n_bytes, "variable")
        load.append(name)
    columns: dict[str, np.ndarray] = {}
    if load:
        try:
            contents = scipy.io.loadmat(
                path, squeeze_me=True, struct_as_record=False, variable_names=load
            )
        except NotImplementedError:
            return read_hdf5(path, fmt="mat-v7.3", wanted=wanted)
        except scipy.io.matlab.MatReadError as exc:
            raise RunError(f"cannot read {str(path)!r} as a MATLAB .mat file: {exc}.") from exc
        for name, value in contents.items():
            if name.startswith("__"):
                continue
            _mat_columns(nfc(name), value, columns)
    known = set(names)
    names += [c for c in columns if c not in known]  # struct fields, now known
    names = [n for n in names if not n.endswith(".<field>") or n[: -len(".<field>")] not in load]
    return Table(path, "mat", columns, {}, names=names)
