"""National Instruments TDMS files through npTDMS: one column per channel (the file is opened
lazily and only the channels giving wanted columns are read)."""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Collection
from pathlib import Path

import numpy as np

from effprof.io.errors import RunError
from effprof.io.readers.extras import import_extra
from effprof.io.table import Table, check_declared_size, nfc, numeric_columns, wanted_by
from effprof.io.units import clean_unit


def read_tdms(path: Path, wanted: Collection[str] | None = None) -> Table:
    """Only the channels giving ``wanted`` columns are read (the file is opened lazily)."""
    nptdms = import_extra("nptdms", "tdms", "NI TDMS files")
    failures = (OSError, ValueError, KeyError, EOFError, IndexError, struct.error)
    columns: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    names: list[str] = []
    increments: set[float] = set()
    try:
        with nptdms.TdmsFile.open(path) as tdms:
            channels = [(group.name, ch) for group in tdms.groups() for ch in group.channels()]
            counts = Counter(ch.name for _, ch in channels)
            for group_name, ch in channels:
                name = nfc(ch.name if counts[ch.name] == 1 else f"{group_name}/{ch.name}")
                dtype = getattr(ch, "dtype", None)
                if dtype is None or np.dtype(dtype).kind not in "biuf":
                    continue
                names.append(name)
                if not wanted_by(name, wanted):
                    continue
                check_declared_size(path, name, len(ch) * 8.0, "channel")
                found = numeric_columns(name, ch[:])
                columns.update(found)
                unit = ch.properties.get("unit_string")
                if unit and found:
                    units[name] = clean_unit(str(unit))
                increment = ch.properties.get("wf_increment")
                if increment is not None and found:
                    increments.add(float(increment))
    except failures as exc:
        raise RunError(f"cannot read {str(path)!r} as TDMS ({exc}).") from exc
    interval = increments.pop() if len(increments) == 1 else None
    return Table(path, "tdms", columns, units, sample_interval_s=interval, names=names)
