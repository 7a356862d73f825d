"""Runs from data already in memory: a pandas DataFrame, an xarray Dataset or a mapping of arrays.

:func:`effprof.io.read_run` turns such an object into the same :class:`~effprof.io.table.Table`
a file reader returns, so every check and message of the file route applies (columns named in
messages, gaps, lengths, units, sampling, speed). What the object itself says is used as
defaults that keyword fields override:

* roles: columns called ``left``, ``right``, ``noise``, ``reference_left``, ... map themselves;
* a mapping may also carry the scalar fields ``sample_rate_hz``, ``speed_kmh``, ``name`` and
  ``units``, and the arrays ``speed`` (m/s per sample; a single number is refused: a constant
  speed is ``speed_kmh``) and ``time_s`` (seconds);
* a DataFrame's index is the time base when it holds date-times or time deltas (or is named
  ``time``/``time_s``/``t``), ``DataFrame.attrs["units"]`` (column -> unit) gives units;
* a Dataset's variables along its one dimension are the columns, the dimension's coordinate
  the time base (date-times, time deltas or seconds), each variable's ``attrs["units"]`` its
  unit.

pandas and xarray are not imported here: objects are recognised by their attributes.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

import numpy as np

from effprof.io.errors import RunError
from effprof.io.table import Table

__all__ = ["is_in_memory", "table_from_object"]

#: column names that map to a role without being named in a field
ROLE_COLUMNS: tuple[str, ...] = ("left", "right", "noise", "reference_left", "reference_right")
ROLE_COLUMNS += ("truth_left", "truth_right")
#: scalar fields a mapping may carry
_MAPPING_FIELDS = ("sample_rate_hz", "speed_kmh", "name", "units", "reference_units")
_TIME_NAMES = ("time", "time_s", "t")
_TIME_COLUMN = "time_s"


def is_in_memory(obj: Any) -> bool:
    """True for a DataFrame, Dataset or mapping (anything but a path)."""
    return isinstance(obj, Mapping) or _is_dataframe(obj) or _is_dataset(obj)


def _is_dataframe(obj: Any) -> bool:
    return hasattr(obj, "columns") and hasattr(obj, "index") and hasattr(obj, "iloc")


def _is_dataset(obj: Any) -> bool:
    return hasattr(obj, "data_vars") and hasattr(obj, "dims") and hasattr(obj, "coords")


def _seconds(values: Any, what: str) -> np.ndarray:
    """Times as float seconds from the first: datetime64/timedelta64 or numbers."""
    array = np.asarray(values)
    if array.dtype.kind == "M":
        return cast(
            "np.ndarray", (array - array[0]).astype("timedelta64[ns]").astype(np.int64) / 1e9
        )
    if array.dtype.kind == "m":
        return array.astype("timedelta64[ns]").astype(np.int64) / 1e9
    if array.dtype.kind in "biuf":
        return array.astype(np.float64)
    raise RunError(f"{what} holds {array.dtype} values; give seconds or date-times.")


def _column(name: str, values: Any, source: str) -> np.ndarray:
    array = np.asarray(values)
    if array.dtype == object:
        try:
            array = array.astype(np.float64)
        except (TypeError, ValueError):
            raise RunError(
                f"{source}: column {name!r} holds values that are not numbers "
                f"(e.g. {array.flat[0]!r}); give numeric arrays."
            ) from None
    if array.dtype.kind in "mM":
        return _seconds(array, f"{source}: column {name!r}")
    if array.dtype.kind not in "biuf":
        raise RunError(f"{source}: column {name!r} has dtype {array.dtype}; give numbers.")
    array = np.squeeze(array)
    if array.ndim != 1:
        raise RunError(
            f"{source}: column {name!r} has shape {np.shape(values)}; each column must be "
            "one-dimensional (one value per sample)."
        )
    return np.asarray(array, dtype=np.float64)


def table_from_object(obj: Any) -> tuple[Table, dict[str, Any]]:
    """The table of an in-memory run and the fields it implies (defaults for ``read_run``)."""
    if _is_dataframe(obj):
        return _from_dataframe(obj)
    if _is_dataset(obj):
        return _from_dataset(obj)
    if isinstance(obj, Mapping):
        return _from_mapping(obj)
    raise RunError(
        f"cannot read a run from a {type(obj).__name__}: give a path (.toml or a data file), a "
        "pandas DataFrame, an xarray Dataset or a mapping of arrays."
    )


def _role_fields(columns: Mapping[str, Any]) -> dict[str, Any]:
    return {name: name for name in ROLE_COLUMNS if name in columns}


def _from_mapping(obj: Mapping[str, Any]) -> tuple[Table, dict[str, Any]]:
    source = "the mapping"
    fields: dict[str, Any] = {}
    columns: dict[str, np.ndarray] = {}
    for key, value in obj.items():
        name = str(key)
        if name in _MAPPING_FIELDS:
            fields[name] = value
        elif name == "speed":
            if np.ndim(value) == 0:
                raise RunError(
                    f"{source}: 'speed' is a single number; a constant speed is given as "
                    "speed_kmh (km/h), an array 'speed' is the speed per sample in m/s."
                )
            columns["speed"] = _column("speed", value, source)
            fields["speed_column"] = "speed"
        elif name in ("time_s", "time"):
            columns[name] = _column(name, value, source)
            fields["time_column"] = name
        elif np.ndim(value) == 0:
            raise RunError(
                f"{source}: {name!r} is a single value, not a column; known fields are "
                + ", ".join(_MAPPING_FIELDS)
                + "."
            )
        else:
            columns[name] = _column(name, value, source)
    fields.update({k: v for k, v in _role_fields(columns).items() if k not in fields})
    return Table(Path("mapping"), "memory", columns, {}), fields


def _from_dataframe(frame: Any) -> tuple[Table, dict[str, Any]]:
    source = "the DataFrame"
    columns: dict[str, np.ndarray] = {}
    for name in frame.columns:
        series = frame[name]
        if getattr(series, "ndim", 1) != 1:
            raise RunError(f"{source}: column names must be unique; {name!r} appears twice.")
        columns[str(name)] = _column(str(name), series.to_numpy(), source)
    fields: dict[str, Any] = _role_fields(columns)
    index = frame.index
    kind = np.asarray(index).dtype.kind
    if kind in "mM" or (str(index.name) in _TIME_NAMES and kind in "iuf"):
        columns.setdefault(_TIME_COLUMN, _seconds(index, f"{source} index"))
        fields["time_column"] = _TIME_COLUMN
    units = {str(k): str(v) for k, v in dict(frame.attrs.get("units", {}) or {}).items()}
    if frame.attrs.get("name"):
        fields["name"] = str(frame.attrs["name"])
    return Table(Path("DataFrame"), "memory", columns, units), fields


def _from_dataset(dataset: Any) -> tuple[Table, dict[str, Any]]:
    source = "the Dataset"
    dims = [d for d in dataset.dims]
    if len(dims) != 1:
        raise RunError(
            f"{source} has dimensions {dims}; a run needs one (time or sample) dimension. "
            "Select one run first, e.g. ds.isel(run=0)."
        )
    dim = dims[0]
    columns: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    for name, variable in dataset.data_vars.items():
        if variable.dims != (dim,):
            continue
        columns[str(name)] = _column(str(name), variable.values, source)
        if variable.attrs.get("units"):
            units[str(name)] = str(variable.attrs["units"])
    fields: dict[str, Any] = _role_fields(columns)
    if dim in dataset.coords:
        coordinate = dataset.coords[dim]
        kind = coordinate.values.dtype.kind
        if kind in "mM" or kind in "iuf" and str(dim) in _TIME_NAMES:
            columns.setdefault(_TIME_COLUMN, _seconds(coordinate.values, f"{source} {dim!r}"))
            if coordinate.attrs.get("units") and kind in "iuf":
                units[_TIME_COLUMN] = str(coordinate.attrs["units"])
            fields["time_column"] = _TIME_COLUMN
    if dataset.attrs.get("name"):
        fields["name"] = str(dataset.attrs["name"])
    return Table(Path("Dataset"), "memory", columns, units), fields
