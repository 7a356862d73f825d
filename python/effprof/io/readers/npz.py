"""NumPy .npz archives: one column per array (2-D arrays: one per channel)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from effprof.io.errors import RunError
from effprof.io.table import Table, numeric_columns


def read_npz(path: Path) -> Table:
    columns: dict[str, np.ndarray] = {}
    try:
        with np.load(path, allow_pickle=False) as archive:
            for name in archive.files:
                try:
                    value = archive[name]
                except ValueError:
                    continue  # object arrays need pickle; they are not numeric columns anyway
                columns.update(numeric_columns(name, value))
    except (OSError, ValueError) as exc:
        # np.load raises these for files that are not zip archives
        raise RunError(f"cannot read {str(path)!r} as NPZ (not a NumPy .npz archive).") from exc
    return Table(path, "npz", columns, {})
