"""Data-file readers, one module per format, chosen by the file's extension."""

from __future__ import annotations

import difflib
import os
import stat
from collections.abc import Collection
from csv import Error as CsvError
from pathlib import Path

import numpy as np

from effprof._limits import format_bytes
from effprof.io.errors import RunError
from effprof.io.progress import want_progress
from effprof.io.readers.csv import CsvOptions, read_csv
from effprof.io.readers.csv_blocks import CsvBlocks, iter_blocks
from effprof.io.readers.hdf5 import read_hdf5
from effprof.io.readers.mat import read_mat
from effprof.io.readers.npz import read_npz
from effprof.io.readers.tdms import read_tdms
from effprof.io.table import Table, nfc

__all__ = ["TABLE_FORMATS", "CsvBlocks", "CsvOptions", "iter_blocks", "open_table", "read_table"]

TABLE_FORMATS = {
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


def read_table(
    path: str | os.PathLike[str], *, progress: bool | None = None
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
    table = open_table(Path(path), progress=progress)
    return table.columns, table.units


def open_table(
    path: Path,
    *,
    progress: bool | None = None,
    csv_options: CsvOptions | None = None,
    columns: Collection[str] | None = None,
    time_column: str | None = None,
    wanted: Collection[str] | None = None,
) -> Table:
    """The table of a data file, read by the reader of its extension (errors as RunError).

    ``csv_options``: how a CSV is written (``[run.csv]``); ``columns``: the columns the run
    uses (CSV reads only these); ``time_column``: read as seconds or ISO 8601 date-times;
    ``wanted``: the columns array formats (NPZ, MAT, HDF5, TDMS) load (None: all; their
    declared sizes are checked first). ``Table.names`` lists every column the file offers;
    names compare in Unicode NFC."""
    path = Path(os.path.expanduser(os.fspath(path)))
    if wanted is not None:
        wanted = {nfc(w) for w in wanted}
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
    fmt = TABLE_FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise RunError(
            f"{path.name}: unknown data file type {path.suffix!r}; supported: "
            + ", ".join(sorted(TABLE_FORMATS))
            + "."
        )
    try:
        st = path.stat()
    except OSError as exc:
        raise RunError(f"cannot read {str(path)!r}: {exc.strerror or exc}.") from exc
    if not stat.S_ISREG(st.st_mode):
        raise RunError(
            f"{str(path)!r} is not a regular file (a FIFO, device or socket); give the "
            "recorded data file itself."
        )
    size = st.st_size
    if size == 0:
        raise RunError(f"data file {str(path)!r} is empty (0 bytes).")
    show = want_progress(progress, size)
    try:
        if fmt == "csv":
            table = read_csv(path, show, csv_options, columns, time_column)
        elif fmt == "mat":
            table = read_mat(path, wanted)
        elif fmt == "npz":
            table = read_npz(path, wanted)
        elif fmt == "tdms":
            table = read_tdms(path, wanted)
        else:
            table = read_hdf5(path, wanted=wanted)
    except RunError:
        raise
    except MemoryError as exc:
        raise RunError(
            f"not enough memory to read {str(path)!r} ({format_bytes(size)} on disk); free "
            "memory or cut the record into shorter runs."
        ) from exc
    except PermissionError as exc:
        raise RunError(f"cannot read {str(path)!r}: permission denied.") from exc
    except OSError as exc:
        raise RunError(
            f"cannot read {str(path)!r} as {fmt.upper()}: {exc}. Is it a {fmt.upper()} file?"
        ) from exc
    except (ValueError, TypeError, KeyError, EOFError, CsvError) as exc:
        raise RunError(
            f"cannot read {str(path)!r} as {fmt.upper()} ({type(exc).__name__}: {exc}). "
            "The file may be truncated or not of this type."
        ) from exc
    if not table.names:
        raise RunError(f"{path.name}: no numeric columns found.")
    return table
