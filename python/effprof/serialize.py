"""The one JSON encoding of effprof's reports: report.json and every ``--json`` output.

:func:`to_jsonable` turns NumPy scalars and arrays, tuples, paths, complex numbers and objects
with a ``to_dict`` method into JSON types (NaN and infinities become ``null``);
:func:`dumps` gives the text written (two-space indent, strict JSON, final newline), and
:func:`dumps_line` one JSON Lines record (a campaign's journal).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["dumps", "dumps_line", "to_jsonable"]


def to_jsonable(value: Any) -> Any:
    """Convert numpy scalars/arrays, tuples and Paths to JSON types; NaN/inf -> None."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, (np.complexfloating, complex)):
        return {"re": to_jsonable(value.real), "im": to_jsonable(value.imag)}
    if isinstance(value, Path):
        return str(value)
    if value is None or isinstance(value, (str, int)):
        return value
    if hasattr(value, "to_dict"):
        return to_jsonable(value.to_dict())
    return str(value)


def dumps(data: Any) -> str:
    """The JSON text of ``data`` as effprof writes it (report.json, ``--json``)."""
    return json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n"


def dumps_line(data: Any) -> str:
    """``data`` as one JSON Lines record: compact strict JSON on one line, final newline."""
    return json.dumps(to_jsonable(data), allow_nan=False) + "\n"
