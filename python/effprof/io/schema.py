"""The run-description schema: TOML sections and keys, keyword overrides, loading and checking.

See docs/run-description.md for the reference of every section and key.
"""

from __future__ import annotations

import difflib
import os
import stat
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

import numpy as np

from effprof._limits import format_bytes
from effprof.io.cli_names import CLI_OPTION
from effprof.io.errors import RunError
from effprof.io.table import nfc

# roles of the [channels]/[reference]/[truth] sections and the keys each TOML section accepts
SECTIONS: dict[str, tuple[str, ...]] = {
    "run": (
        "file",
        "sample_rate_hz",
        "time_column",
        "speed_kmh",
        "speed_column",
        "speed_units",
        "distance_column",
        "name",
    ),
    "channels": ("left", "right", "noise", "units", "sensitivity_mv_per_g"),
    "reference": ("left", "right", "units"),
    "truth": ("left", "right", "units"),
    # speed from another source (e.g. GNSS), on its own time base
    "speed": ("file", "time_column", "column", "units"),
}
# [estimate]: EstimateConfig fields for this run (checked by effprof.pipeline.config_for)
FREE_SECTIONS = ("vehicle", "simulation", "estimate")

#: [vehicle] keys (SI): what the inverse filter and the exports read, and what the simulator
#: writes; anything else is a typo that would silently change nothing (or the result)
VEHICLE_KEYS = (
    "body_mass_kg",
    "body_pitch_inertia_kgm2",
    "body_roll_inertia_kgm2",
    "cg_behind_front_axle_m",
    "front_axle_mass_kg",
    "front_axle_roll_inertia_kgm2",
    "front_bounce_mass_kg",
    "front_mass_fraction",
    "front_static_wheel_load_n",
    "front_tyre_damping_ns_per_m",
    "front_tyre_radius_m",
    "front_tyre_stiffness_n_per_m",
    "front_tyre_width_m",
    "rear_static_wheel_load_n",
    "rear_tyre_damping_ns_per_m",
    "rear_tyre_radius_m",
    "rear_tyre_stiffness_n_per_m",
    "rear_tyre_width_m",
    "track_width_m",
    "wheelbase_m",
)


def close_match(name: str, candidates: Any) -> str | None:
    """The candidate ``name`` most likely means: the same name in another case first (``acc_fl``
    -> ``acc_FL``, not ``acc_axle``), else the closest spelling."""
    candidates = [str(c) for c in candidates]
    same_case = [c for c in candidates if c.lower() == name.lower()]
    if same_case:
        return cast("str | None", same_case[0])
    lowered = {c.lower(): c for c in candidates}
    close = difflib.get_close_matches(name.lower(), list(lowered), n=1, cutoff=0.5)
    return lowered[close[0]] if close else None


# override keyword -> (TOML section, key)
OVERRIDE_TARGET: dict[str, tuple[str, str]] = {
    "file": ("run", "file"),
    "sample_rate_hz": ("run", "sample_rate_hz"),
    "time_column": ("run", "time_column"),
    "speed_kmh": ("run", "speed_kmh"),
    "speed_column": ("run", "speed_column"),
    "speed_units": ("run", "speed_units"),
    "distance_column": ("run", "distance_column"),
    "name": ("run", "name"),
    "left": ("channels", "left"),
    "right": ("channels", "right"),
    "noise": ("channels", "noise"),
    "units": ("channels", "units"),
    "reference_left": ("reference", "left"),
    "reference_right": ("reference", "right"),
    "reference_units": ("reference", "units"),
    "truth_left": ("truth", "left"),
    "truth_right": ("truth", "right"),
    "truth_units": ("truth", "units"),
}
OVERRIDE_KEYS: tuple[str, ...] = tuple(OVERRIDE_TARGET)


# keys that exclude each other: an override of one removes the other from the TOML description
EXCLUSIVE = {
    "sample_rate_hz": "time_column",
    "time_column": "sample_rate_hz",
    "speed_kmh": "speed_column",
    "speed_column": "speed_kmh",
}

NUMERIC_KEYS = {("run", "sample_rate_hz"), ("run", "speed_kmh")}

# a run description is a few hundred bytes; anything beyond this is not one
_MAX_TOML_BYTES = 1 << 20

_COLUMN_KEYS = (
    ("run", "time_column"),
    ("run", "speed_column"),
    *((section, role) for section in ("channels", "reference", "truth") for role in
      ("left", "right", "noise")),
)  # fmt: skip


def wanted_columns(desc: dict[str, Any]) -> set[str]:
    """Every column a run description names (NFC-normalised in ``desc``, as the file's names
    are); only these are loaded from the data file."""
    wanted = set()
    for section, key in _COLUMN_KEYS:
        content = desc.get(section, {})
        if isinstance(content.get(key), str) and content[key]:
            content[key] = nfc(content[key])
            wanted.add(content[key])
    return wanted


def load_toml(path: Path) -> dict[str, Any]:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - exercised on Python 3.10 only
        import tomli as tomllib
    # never block (a FIFO opened without O_NONBLOCK waits for a writer) and never read more
    # than a run description can be (/dev/zero, a huge sparse file)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise RunError(f"cannot read {str(path)!r}: {exc.strerror or exc}.") from exc
    with os.fdopen(fd, "rb") as handle:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise RunError(
                f"{str(path)!r} is not a regular file (a FIFO, device or socket); a run "
                "description must be a .toml text file."
            )
        if info.st_size > _MAX_TOML_BYTES:
            raise RunError(_toml_too_large(path, info.st_size))
        try:
            data = handle.read(_MAX_TOML_BYTES + 1)
        except OSError as exc:
            raise RunError(f"cannot read {str(path)!r}: {exc.strerror or exc}.") from exc
    if len(data) > _MAX_TOML_BYTES:
        raise RunError(_toml_too_large(path, len(data)))
    if data.startswith(b"\xef\xbb\xbf"):  # a BOM, as some Windows editors write
        data = data[3:]
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RunError(
            f"{str(path)!r} is not UTF-8 text (byte {exc.start} is {data[exc.start]:#04x}); "
            "save the run description as UTF-8."
        ) from exc
    try:
        return cast("dict[str, Any]", tomllib.loads(text))
    except tomllib.TOMLDecodeError as exc:
        raise RunError(f"{path.name} is not valid TOML: {exc}.") from exc
    except RecursionError as exc:
        raise RunError(
            f"{path.name}: tables or arrays nested thousands of levels deep; a run "
            "description has [sections] of plain keys."
        ) from exc
    except ValueError as exc:  # e.g. an integer with more digits than Python converts
        raise RunError(f"{path.name} is not a usable run description: {exc}.") from exc


def _toml_too_large(path: Path, size: int) -> str:
    return (
        f"{str(path)!r} is {format_bytes(size)}; a run description is a small text file "
        f"(at most {format_bytes(_MAX_TOML_BYTES)}): is this the right file?"
    )


def _check_numbers(value: Any, where: str) -> None:
    """Integers too large for a float (1 followed by 400 zeros) are errors, wherever they are."""
    if isinstance(value, dict):
        for key, item in value.items():
            _check_numbers(item, f"{where} {key}")
    elif isinstance(value, list):
        for index, item in enumerate(value):
            _check_numbers(item, f"{where}[{index}]")
    elif isinstance(value, int) and not isinstance(value, bool):
        try:
            float(value)
        except OverflowError:
            raise RunError(
                f"{where} is an integer of {len(str(abs(value)))} digits, too large for a "
                "number effprof can use (at most about 1.8e308); fix the value."
            ) from None


def check_description(desc: dict[str, Any], source: str) -> None:
    """Typo protection: unknown sections/keys, wrong types; integers beyond a float's range."""
    for section, content in desc.items():
        _check_numbers(content, f"{source}: [{section}]")
        if section in FREE_SECTIONS:
            if not isinstance(content, dict):
                raise RunError(f"{source}: [{section}] must be a table.")
            if section == "vehicle":
                for key in content:
                    if key not in VEHICLE_KEYS:
                        close = close_match(key, VEHICLE_KEYS)
                        hint = f" Did you mean {close!r}?" if close else ""
                        raise RunError(
                            f"{source}: unknown key {key!r} in [vehicle].{hint} Valid keys: "
                            + ", ".join(VEHICLE_KEYS)
                            + "."
                        )
            continue
        if section not in SECTIONS:
            valid = list(SECTIONS) + list(FREE_SECTIONS)
            matches = difflib.get_close_matches(section, valid, n=1)
            hint = f" Did you mean [{matches[0]}]?" if matches else ""
            raise RunError(
                f"{source}: unknown section [{section}].{hint} Valid sections: "
                + ", ".join(f"[{s}]" for s in valid)
                + "."
            )
        if not isinstance(content, dict):
            raise RunError(f"{source}: {section!r} must be a table ([{section}]), not a value.")
        allowed = SECTIONS[section]
        for key, value in content.items():
            if section == "run" and key == "csv":
                check_csv_options(value, source)
                continue
            if section == "channels" and key == "sensitivity_mv_per_g":
                _check_sensitivity(value, source)
                continue
            if key not in allowed:
                matches = difflib.get_close_matches(key, allowed, n=1)
                hint = f" Did you mean {matches[0]!r}?" if matches else ""
                raise RunError(
                    f"{source}: unknown key {key!r} in [{section}].{hint} Valid keys: "
                    + ", ".join(allowed)
                    + "."
                )
            if (section, key) in NUMERIC_KEYS:
                if isinstance(value, bool) or not isinstance(value, (int, float)):
                    raise RunError(
                        f"{source}: [{section}] {key} must be a number, got "
                        f"{type(value).__name__} {value!r}."
                    )
            elif not isinstance(value, str):
                raise RunError(
                    f"{source}: [{section}] {key} must be a string (a column name, unit or "
                    f"path), got {type(value).__name__} {value!r}."
                )


def _check_sensitivity(value: Any, source: str) -> None:
    """[channels] sensitivity_mv_per_g: one number for all channels or a table by role."""
    values = value if isinstance(value, dict) else {"all": value}
    for role, number in values.items():
        if role not in ("all", "left", "right", "noise"):
            raise RunError(
                f"{source}: [channels] sensitivity_mv_per_g has an unknown role {role!r}; "
                "use left, right, noise (or one number for all)."
            )
        if isinstance(number, bool) or not isinstance(number, (int, float)) or not number > 0:
            raise RunError(
                f"{source}: [channels] sensitivity_mv_per_g must be a positive number of mV per "
                f"g (e.g. 100 for a 100 mV/g accelerometer), got {number!r}."
            )


_CSV_KEYS = ("delimiter", "decimal", "encoding", "skip_rows", "units_row", "comment")


def check_csv_options(content: Any, source: str) -> None:
    """[run.csv]: how the logger wrote its CSV (keys and types; did-you-mean for typos)."""
    if not isinstance(content, dict):
        raise RunError(f"{source}: [run.csv] must be a table of CSV options.")
    for key, value in content.items():
        if key not in _CSV_KEYS:
            close = close_match(key, _CSV_KEYS)
            hint = f" Did you mean {close!r}?" if close else ""
            raise RunError(
                f"{source}: unknown key {key!r} in [run.csv].{hint} Valid keys: "
                + ", ".join(_CSV_KEYS)
                + "."
            )
        if key == "skip_rows":
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 10_000:
                raise RunError(
                    f"{source}: [run.csv] skip_rows must be a whole number of lines (0-10000), "
                    f"got {value!r}."
                )
        elif key == "units_row":
            if not isinstance(value, bool):
                raise RunError(f"{source}: [run.csv] units_row must be true or false.")
        elif not isinstance(value, str):
            raise RunError(f"{source}: [run.csv] {key} must be a string, got {value!r}.")
        elif key == "decimal" and value not in (".", ","):
            raise RunError(f'{source}: [run.csv] decimal must be "." or ",", got {value!r}.')
        elif key == "delimiter" and len(value) != 1:
            raise RunError(
                f'{source}: [run.csv] delimiter must be one character (";", ",", "\\t"), '
                f"got {value!r}."
            )
    if content.get("delimiter") and content.get("delimiter") == content.get("decimal"):
        raise RunError(
            f"{source}: [run.csv] delimiter and decimal are both {content['decimal']!r}."
        )


def apply_overrides(desc: dict[str, Any], overrides: Mapping[str, Any]) -> None:
    for key, value in overrides.items():
        if key not in OVERRIDE_TARGET:
            close = difflib.get_close_matches(key, OVERRIDE_KEYS, n=1)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise RunError(
                f"unknown run option {key!r}.{hint} Valid options: {', '.join(OVERRIDE_KEYS)}."
            )
        if value is None:
            continue
        section, target = OVERRIDE_TARGET[key]
        if isinstance(value, os.PathLike):
            value = os.fspath(value)
        if (section, target) in NUMERIC_KEYS:
            if isinstance(value, bool) or not isinstance(
                value, (int, float, np.integer, np.floating)
            ):
                raise RunError(f"option {CLI_OPTION[key]} ({key}) must be a number, got {value!r}.")
            value = float(value)
        elif not isinstance(value, str):
            raise RunError(f"option {CLI_OPTION[key]} ({key}) must be a string, got {value!r}.")
        table = desc.setdefault(section, {})
        table[target] = value
        other = EXCLUSIVE.get(key)
        if other is not None:
            table.pop(other, None)
