"""HDF5 files (and MATLAB v7.3 .mat files) through h5py: every numeric dataset is a column.

Only the datasets giving wanted columns are read, after their declared shapes (and the storage
actually written for them) have been checked.
"""

from __future__ import annotations

from collections.abc import Collection
from pathlib import Path
from typing import Any

import numpy as np

from effprof._limits import format_bytes
from effprof.io.errors import RunError
from effprof.io.readers.extras import import_extra
from effprof.io.table import (
    Table,
    check_declared_size,
    declared_names,
    nfc,
    numeric_columns,
    wanted_by,
)
from effprof.io.units import clean_unit


def read_hdf5(path: Path, fmt: str = "hdf5", wanted: Collection[str] | None = None) -> Table:
    """Only the datasets giving ``wanted`` columns are read, after their declared shapes (and
    the storage actually written for them) have been checked."""
    what = "MATLAB v7.3 .mat files" if fmt == "mat-v7.3" else "HDF5 files"
    h5py = import_extra("h5py", "hdf5", what)
    columns: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    names: list[str] = []

    def read(name: str, node: Any) -> Any:
        n_bytes = float(node.size) * node.dtype.itemsize
        stored = node.id.get_storage_size()
        if n_bytes > 0 and stored == 0:
            raise RunError(
                f"{path.name}: dataset {name!r} declares shape {node.shape} but holds no "
                "stored data (never written); write the data or name another dataset."
            )
        if n_bytes > 10_000 * max(stored, 1):
            raise RunError(
                f"{path.name}: dataset {name!r} declares {format_bytes(n_bytes)} but only "
                f"{format_bytes(stored)} are stored; the file is corrupt or mostly unwritten."
            )
        check_declared_size(path, name, n_bytes, "dataset")
        return node[()]

    try:
        handle = h5py.File(path, "r")
    except OSError as exc:
        raise RunError(f"cannot read {str(path)!r} as HDF5 ({exc}).") from exc
    with handle:

        def visit(name: str, node: Any) -> None:
            if not isinstance(node, h5py.Dataset) or name.startswith("#refs#"):
                return
            name = nfc(name)
            if node.dtype.names:  # a compound (table) dataset: each field is a column
                fields = [f"{name}.{field_name}" for field_name in node.dtype.names]
                names.extend(fields)
                if not any(wanted_by(f, wanted) for f in fields):
                    return
                data = read(name, node)
                for field_name in node.dtype.names:
                    columns.update(numeric_columns(f"{name}.{field_name}", data[field_name]))
                return
            if fmt == "mat-v7.3" and node.attrs.get("MATLAB_class", b"double") in (
                b"char",
                b"cell",
                b"struct",
            ):
                return
            if node.dtype.kind not in "biuf":
                return
            names.extend(declared_names(name, tuple(node.shape)))
            if not wanted_by(name, wanted):
                return
            found = numeric_columns(name, read(name, node))
            columns.update(found)
            for key in ("units", "unit", "unit_string"):
                if key in node.attrs:
                    unit = node.attrs[key]
                    unit = unit.decode() if isinstance(unit, bytes) else str(unit)
                    for column in found:
                        units[column] = clean_unit(unit)
                    break

        handle.visititems(visit)
    return Table(path, fmt, columns, units, names=names)
