"""Write a simulated run as a data file (CSV or NPZ) plus its TOML run description.

The TOML follows the run-description contract read by ``effprof.io.read_run`` ([run],
[channels], [reference], [truth], [vehicle], [simulation]); this module deliberately does not
import the reader, so the simulator and the pipeline meet only through files.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from effprof._atomic import Signature, atomic_file, check_output_file
from effprof.simulate.scenario import SimulatedRun

__all__ = ["write_run", "toml_dumps"]

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")
_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


def _toml_string(text: str) -> str:
    out = ['"']
    for ch in text:
        code = ord(ch)
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ch == "\r":
            out.append("\\r")
        elif code < 0x20 or code == 0x7F:
            out.append(f"\\u{code:04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_key(key: str) -> str:
    if not isinstance(key, str) or not key:
        raise TypeError(f"TOML keys must be non-empty strings, got {key!r}")
    return key if _BARE_KEY.match(key) else _toml_string(key)


def _toml_value(value: Any) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        text = repr(v)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} value {value!r} to TOML")


def toml_dumps(document: dict[str, Any]) -> str:
    """Serialise nested dicts of str/int/float/bool/lists to TOML (tables for dict values).

    ``None`` values are left out. Top-level non-table values come first, as TOML requires.
    """

    lines: list[str] = []

    def emit_table(prefix: list[str], table: dict[str, Any]) -> None:
        scalars = [(k, v) for k, v in table.items() if not isinstance(v, dict) and v is not None]
        tables = [(k, v) for k, v in table.items() if isinstance(v, dict)]
        if prefix:
            if lines:
                lines.append("")
            lines.append("[" + ".".join(_toml_key(p) for p in prefix) + "]")
        for key, value in scalars:
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
        for key, value in tables:
            emit_table([*prefix, key], value)

    emit_table([], document)
    return "\n".join(lines) + "\n"


#: in every run description write_run writes ([simulation] generator)
_SIGNATURE = b'generator = "effprof.simulate"'


def _atomic_write(path: Path, write: Any, binary: bool, signature: Signature) -> None:
    """Write through a temporary sibling file, then rename, so readers never see half a file;
    an existing file is replaced only when it carries ``signature`` (effprof wrote it)."""
    with atomic_file(path, binary=binary, signature=signature) as f:
        write(f)


def _data_signature(toml_path: Path) -> Callable[[Path], bool]:
    """A data file is effprof's when the run description next to it is and names it."""

    def written_by_effprof(data_path: Path) -> bool:
        try:
            text = toml_path.read_bytes()
        except OSError:
            return False
        return _SIGNATURE in text and f'file = "{data_path.name}"'.encode() in text

    return written_by_effprof


def _description(run: SimulatedRun, data_name: str) -> dict[str, Any]:
    run_table: dict[str, Any] = {"file": data_name, "sample_rate_hz": float(run.fs_hz)}
    if run.speed_varies:
        run_table["speed_column"] = "v"
    else:
        run_table["speed_kmh"] = float(run.speed_kmh)
    run_table["name"] = run.name
    p = run.vehicle
    vehicle = p.to_dict()
    vehicle["cg_behind_front_axle_m"] = p.cg_behind_front_axle_m
    vehicle["front_static_wheel_load_n"] = float(p.static_wheel_loads_n[0])
    vehicle["rear_static_wheel_load_n"] = float(p.static_wheel_loads_n[2])
    simulation: dict[str, Any] = {
        "generator": "effprof.simulate",
        "preset": run.preset,
        "seed": run.seed if isinstance(run.seed, (int, np.integer)) else str(run.seed),
        "speed_kmh": float(run.speed_kmh),
        "mean_speed_mps": float(np.mean(run.speed_mps)),
        "duration_s": run.duration_s,
        "n_samples": run.n_samples,
        "solver": run.solver,
        "contact_lost": run.contact_lost,
        **run.options,
        "terrain": run.terrain.spec.to_dict(),
        "soil": run.soil.to_dict(),
        "tyre_front": {k: float(v) for k, v in run.tyre_info.get("front", {}).items()},
        "tyre_rear": {k: float(v) for k, v in run.tyre_info.get("rear", {}).items()},
        "columns": {
            "orig_left": "original profile, left front track (m)",
            "orig_right": "original profile, right front track (m)",
        },
    }
    return {
        "run": run_table,
        "channels": {
            "left": "acc_left",
            "right": "acc_right",
            "noise": "acc_axle",
            "units": "m/s2",
        },
        "reference": {"left": "prof_left", "right": "prof_right", "units": "m"},
        "truth": {"left": "eff_left", "right": "eff_right", "units": "m"},
        "vehicle": vehicle,
        "simulation": simulation,
    }


def write_run(
    sim_result: SimulatedRun,
    directory: str | os.PathLike[str],
    fmt: str = "npz",
    name: str | None = None,
    *,
    overwrite: bool = True,
) -> Path:
    """Write ``sim_result`` into ``directory`` as ``<name>.<fmt>`` plus ``<name>.toml``.

    ``fmt`` is ``"npz"`` (one 1-D float64 array per column) or ``"csv"`` (header row, units row,
    then numbers with 12 significant digits). ``name`` defaults to the run's name. Returns the
    path of the TOML run description (the file to give to ``effprof.io.read_run``).
    ``overwrite`` replaces only the files of an earlier ``write_run`` (the README's output
    contract): an existing file effprof did not write raises ``effprof._atomic.OutputRefused``.
    """
    if not isinstance(sim_result, SimulatedRun):
        raise TypeError(f"sim_result must be a SimulatedRun, got {type(sim_result).__name__}")
    fmt = str(fmt).lower().lstrip(".")
    if fmt not in ("npz", "csv"):
        raise ValueError(f"fmt must be 'npz' or 'csv', got {fmt!r}")
    stem = sim_result.name if name is None else str(name)
    if not _SAFE_NAME.match(stem):
        raise ValueError(
            f"run name {stem!r} is not usable as a file name: use letters, digits, '.', '_', '-'"
        )
    out_dir = Path(directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    data_path = out_dir / f"{stem}.{fmt}"
    toml_path = out_dir / f"{stem}.toml"
    if not overwrite:
        for p in (data_path, toml_path):
            if p.exists():
                raise FileExistsError(f"{p} exists; pass overwrite=True or choose another name")
    data_signature = _data_signature(toml_path)
    check_output_file(toml_path, signature=_SIGNATURE)  # both before anything is written
    check_output_file(data_path, signature=data_signature)
    columns: dict[str, Any] = {
        k: np.ascontiguousarray(v, dtype=np.float64) for k, v in sim_result.columns().items()
    }
    units = sim_result.units()
    if fmt == "npz":
        _atomic_write(data_path, lambda f: np.savez(f, **columns), True, data_signature)
    else:
        names = list(columns)
        table = np.column_stack([columns[n] for n in names])

        def write_csv(f: Any) -> None:
            f.write(",".join(names) + "\n")
            f.write(",".join(units[n] for n in names) + "\n")
            np.savetxt(f, table, fmt="%.12g", delimiter=",")

        _atomic_write(data_path, write_csv, False, data_signature)
    description = _description(sim_result, data_path.name)
    description["run"]["name"] = stem
    _atomic_write(toml_path, lambda f: f.write(toml_dumps(description)), False, _SIGNATURE)
    return toml_path
