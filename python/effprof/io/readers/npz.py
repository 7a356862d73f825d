"""NumPy .npz archives: one column per array (2-D arrays: one per channel).

Only the members that give wanted columns are decompressed, after their declared sizes (zip
directory and .npy header) have been checked against each other and against memory: a zip-bomb
member, or one whose header claims terabytes, never gets allocated.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from pathlib import Path
from typing import Any

import numpy as np

from effprof._limits import format_bytes
from effprof.io.errors import RunError
from effprof.io.table import (
    Table,
    check_declared_size,
    declared_names,
    nfc,
    numeric_columns,
    wanted_by,
)

# deflate cannot expand data by more than ~1032x: a zip member claiming more is corrupt or a bomb
_MAX_DEFLATE_RATIO = 1100


def _npy_header(handle: Any) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype from the header of a .npy stream (the data are not read)."""
    fmt = np.lib.format
    version = fmt.read_magic(handle)
    if version == (1, 0):
        shape, _, dtype = fmt.read_array_header_1_0(handle)
    else:
        shape, _, dtype = fmt.read_array_header_2_0(handle)
    return tuple(int(d) for d in shape), np.dtype(dtype)


def read_npz(path: Path, wanted: Collection[str] | None = None) -> Table:
    """Only the members providing ``wanted`` columns are decompressed, after their declared
    sizes (zip directory and .npy header) have been checked against each other and memory."""
    import zipfile
    import zlib

    columns: dict[str, np.ndarray] = {}
    names: list[str] = []
    broken = (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError, KeyError)
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise RunError(
            f"cannot read {str(path)!r} as NPZ: not a zip archive, or truncated ({exc}); "
            "write it again with numpy.savez."
        ) from exc
    with archive:
        for info in archive.infolist():
            if not info.filename.endswith(".npy") or info.is_dir():
                continue
            member = nfc(info.filename[: -len(".npy")])
            try:
                with archive.open(info) as handle:
                    shape, dtype = _npy_header(handle)
            except broken as exc:
                raise RunError(
                    f"{path.name}: member {member!r} is corrupt or truncated ({exc}); write "
                    "the file again with numpy.savez."
                ) from exc
            if dtype.kind not in "biuf":
                continue  # object/text arrays are not numeric columns
            names.extend(declared_names(member, shape))
            if not wanted_by(member, wanted):
                continue
            n_bytes = math.prod(shape) * dtype.itemsize
            if info.file_size < n_bytes or (
                info.compress_type != zipfile.ZIP_STORED
                and info.file_size > _MAX_DEFLATE_RATIO * max(info.compress_size, 1)
            ):
                raise RunError(
                    f"{path.name}: member {member!r} declares {format_bytes(n_bytes)} of data "
                    f"in {format_bytes(info.compress_size)} on disk (zip entry "
                    f"{format_bytes(info.file_size)}): the archive is corrupt or not a plain "
                    "numpy.savez file; write it again."
                )
            check_declared_size(path, member, n_bytes, "array")
            try:
                with archive.open(info) as handle:
                    value = np.lib.format.read_array(handle, allow_pickle=False)
            except broken as exc:
                raise RunError(
                    f"{path.name}: member {member!r} is corrupt or truncated ({exc}); write "
                    "the file again with numpy.savez."
                ) from exc
            columns.update(numeric_columns(member, value))
    return Table(path, "npz", columns, {}, names=names)
