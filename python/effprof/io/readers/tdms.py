"""National Instruments TDMS files through npTDMS: one column per channel."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from effprof.io.errors import RunError
from effprof.io.readers.extras import import_extra
from effprof.io.table import Table, numeric_columns
from effprof.io.units import clean_unit


def read_tdms(path: Path) -> Table:
    nptdms = import_extra("nptdms", "tdms", "NI TDMS files")
    try:
        tdms = nptdms.TdmsFile.read(path)
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise RunError(f"cannot read {str(path)!r} as TDMS ({exc}).") from exc
    channels = [(group.name, ch) for group in tdms.groups() for ch in group.channels()]
    counts: dict[str, int] = {}
    for _, ch in channels:
        counts[ch.name] = counts.get(ch.name, 0) + 1
    columns: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    increments: set[float] = set()
    for group_name, ch in channels:
        name = ch.name if counts[ch.name] == 1 else f"{group_name}/{ch.name}"
        found = numeric_columns(name, ch[:])
        columns.update(found)
        unit = ch.properties.get("unit_string")
        if unit and found:
            units[name] = clean_unit(str(unit))
        increment = ch.properties.get("wf_increment")
        if increment and found:
            increments.add(float(increment))
    interval = increments.pop() if len(increments) == 1 else None
    return Table(path, "tdms", columns, units, sample_interval_s=interval)
