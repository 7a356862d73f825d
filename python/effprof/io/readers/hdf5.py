"""HDF5 files (and MATLAB v7.3 .mat files) through h5py: every numeric dataset is a column."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from effprof.io.errors import RunError
from effprof.io.readers.extras import import_extra
from effprof.io.table import Table, numeric_columns
from effprof.io.units import clean_unit


def read_hdf5(path: Path, fmt: str = "hdf5") -> Table:
    what = "MATLAB v7.3 .mat files" if fmt == "mat-v7.3" else "HDF5 files"
    h5py = import_extra("h5py", "hdf5", what)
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
                    columns.update(numeric_columns(f"{name}.{field_name}", data[field_name]))
                return
            if fmt == "mat-v7.3" and node.attrs.get("MATLAB_class", b"double") in (
                b"char",
                b"cell",
                b"struct",
            ):
                return
            found = numeric_columns(name, node[()])
            columns.update(found)
            for key in ("units", "unit", "unit_string"):
                if key in node.attrs:
                    unit = node.attrs[key]
                    unit = unit.decode() if isinstance(unit, bytes) else str(unit)
                    for column in found:
                        units[column] = clean_unit(unit)
                    break

        handle.visititems(visit)
    return Table(path, fmt, columns, units)
