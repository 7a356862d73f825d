"""A run assembled from its description and its table: roles, units, sampling, speed, vehicle.

:func:`read_run` reads in steps, each a function of :class:`_Assembly` below: the description
(TOML plus overrides), the data table, the accelerations, the profiles (reference and truth),
the sampling clock, the speed, the vehicle parameters and the provenance.
"""

from __future__ import annotations

import math
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from effprof._limits import MAX_ACCEL_MPS2, MAX_PROFILE_M
from effprof.io.errors import RunError, RunWarning
from effprof.io.memory import is_in_memory, table_from_object
from effprof.io.readers import open_table
from effprof.io.readers.csv import CsvOptions
from effprof.io.run import Run
from effprof.io.schema import apply_overrides, check_description, load_toml, wanted_columns
from effprof.io.table import Table
from effprof.io.units import (
    ACCEL_UNITS,
    DISTANCE_UNITS,
    PROFILE_UNITS,
    RAW_ACCEL_UNITS,
    SPEED_UNITS,
    STANDARD_GRAVITY,
    TIME_UNITS,
    resolve_unit,
)

__all__ = ["read_run"]

# above this a constant speed is implausible for a tractor on agricultural terrain
_PLAUSIBLE_SPEED_KMH = 60.0
# field work runs at about 2-12 km/h: outside [_SLOW_KMH, _FAST_FIELD_KMH] a unit mistake
# (km/h read as m/s, m/s given as km/h) is the likely cause, and is named
_SLOW_KMH = 1.5
_FAST_FIELD_KMH = 15.0
# time stamps may deviate this much (relative to the median step) before a column counts as
# non-uniform; CSV exports round time stamps, hence not much tighter
_TIME_STEP_RTOL = 0.02
# files larger than this get a progress bar while reading (when progress is on/auto)


def read_run(
    path: Any,
    *,
    progress: bool | None = None,
    stop_speed_mps: float | None = None,
    **overrides: Any,
) -> Run:
    """Read a run from a TOML description, a bare data file plus overrides, or data in memory.

    Args:
        path: a ``.toml`` run description (data path relative to it), a data file
            (``.csv``/``.mat``/``.npz``/``.tdms``/``.h5``) described by the overrides, or a
            pandas DataFrame, xarray Dataset or mapping of arrays (columns by name; see
            :mod:`effprof.io.memory` for what they imply), checked like a file.
        progress: progress bar on stderr while reading large files (None: only on a terminal).
        stop_speed_mps: the ``[estimate] stop_speed_mps`` of the run (replacing the TOML's):
            below it the vehicle counts as stopped, in the reader's standing-still warnings and
            in the estimate (e.g. the command line's ``--stop-speed-mps``).
        **overrides: any TOML field, replacing the TOML value (None values are ignored):
            ``file, sample_rate_hz, time_column, speed_kmh, speed_column, name, left, right,
            noise, units, reference_left, reference_right, reference_units, truth_left,
            truth_right, truth_units``. Giving ``sample_rate_hz`` drops a TOML ``time_column``
            (and vice versa); the same for ``speed_kmh``/``speed_column``.

    Returns:
        The :class:`Run`, in SI units.

    Raises:
        RunError: the file or description is wrong; the message says what to change.
    """
    if is_in_memory(path) or not isinstance(path, (str, os.PathLike)):
        # a DataFrame, Dataset or mapping: its table goes through the same steps as a file's
        table, implied = table_from_object(path)
        desc: dict[str, Any] = {}
        apply_overrides(desc, {**implied, **overrides})
        _set_stop_speed(desc, stop_speed_mps)
        source, toml_path, data_path = f"the {table.path.name}", None, None
        run = _Assembly(desc, source, None, table)
    else:
        desc, source, toml_path, overrides = _description(path, overrides)
        _set_stop_speed(desc, stop_speed_mps)
        data_path = _data_path(desc, source, toml_path, overrides)
        wanted = wanted_columns(desc)  # NFC-normalises the names in desc
        table = open_table(
            data_path,
            progress=progress,
            csv_options=_csv_options(desc),
            columns=_named_columns(desc),
            time_column=desc.get("run", {}).get("time_column"),
            wanted=wanted,
        )
        run = _Assembly(desc, source, toml_path, table)
    roles, accel, channel_units = run.accelerations()
    reference, reference_names, reference_units = run.profiles("reference", "reference profile")
    truth, truth_names, truth_units = run.profiles("truth", "true profile")
    n, time_values, speed_values = run.sampled_columns(roles, reference_names, truth_names)
    fs_hz, time_s = run.clock(n, time_values)
    speed_mps, speed_text = run.speed(n, speed_values)
    vehicle = run.vehicle()

    name = run.run_section.get("name") or (data_path.stem if data_path else "run")
    table = run.table
    meta = {
        "file": str(table.path.resolve()) if data_path else None,
        "format": table.format,
        "toml": str(toml_path.resolve()) if toml_path else None,
        "channels": dict(roles),
        "units": dict(channel_units),
        "reference_channels": reference_names or None,
        "reference_units": reference_units or None,
        "truth_channels": truth_names or None,
        "truth_units": truth_units or None,
        "time_column": run.time_column or None,
        "speed": speed_text,
        "speed_column": run.speed_column or None,
        "simulation": desc.get("simulation", {}),
        "estimate": dict(desc.get("estimate", {})),
        "warnings": run.warns,
    }
    for message in run.warns:
        warnings.warn(f"{name}: {message}", RunWarning, stacklevel=2)
    return Run(
        name=str(name),
        fs_hz=float(fs_hz),
        time_s=np.asarray(time_s, dtype=np.float64),
        accel=accel,
        speed_mps=np.asarray(speed_mps, dtype=np.float64),
        reference=reference,
        truth=truth,
        vehicle=vehicle,
        meta=meta,
    )


def _description(
    path: str | os.PathLike[str], overrides: dict[str, Any]
) -> tuple[dict[str, Any], str, Path | None, dict[str, Any]]:
    """The description with the overrides applied, where it came from (for messages), the TOML
    path (None for a bare data file) and the overrides (a bare file's path added as 'file')."""
    path = Path(os.path.expanduser(os.fspath(path)))
    toml_path: Path | None = None
    if path.suffix.lower() == ".toml":
        if not path.exists():
            raise RunError(f"run description {str(path)!r} does not exist.{_sibling_hint(path)}")
        if path.is_dir():
            raise RunError(f"{str(path)!r} is a directory, not a run description.")
        toml_path = path
        desc = load_toml(path)
        source = path.name
        check_description(desc, source)
        desc = {k: dict(v) for k, v in desc.items()}
    else:
        desc = {}
        source = "options"
        if overrides.get("file") is not None:
            raise RunError(
                "give the data file either as the run argument or as the 'file' option, not both."
            )
        overrides = {**overrides, "file": os.fspath(path)}
    apply_overrides(desc, overrides)
    return desc, source, toml_path, overrides


def _csv_options(desc: dict[str, Any]) -> CsvOptions | None:
    options = desc.get("run", {}).get("csv")
    return CsvOptions(**options) if options else None


def _named_columns(desc: dict[str, Any]) -> list[str] | None:
    """Every column the description names: readers load only these. None when a role is not
    mapped yet (the messages then list the file's columns)."""
    run_section = desc.get("run", {})
    channels = desc.get("channels", {})
    if not (channels.get("left") and channels.get("right")):
        return None
    names = [channels.get(role) for role in ("left", "right", "noise")]
    for section in ("reference", "truth"):
        names += [desc.get(section, {}).get(role) for role in ("left", "right")]
    names += [run_section.get("time_column"), run_section.get("speed_column")]
    names.append(run_section.get("distance_column"))
    speed = desc.get("speed", {})
    if speed and not speed.get("file"):  # [speed] columns of the run's own file
        names += [speed.get("time_column"), speed.get("column")]
    return [n for n in names if isinstance(n, str) and n]


def _sibling_hint(path: Path) -> str:
    """' Did you mean ...?' naming the closest run description next to ``path``, if any."""
    from effprof.io.schema import close_match

    try:
        siblings = [p.name for p in path.parent.iterdir() if p.suffix.lower() == ".toml"]
    except OSError:
        return ""
    close = close_match(path.name, siblings)
    if close:
        return f" Did you mean {close!r}?"
    if siblings:
        return f" Run descriptions there: {', '.join(sorted(siblings)[:5])}."
    return ""


def _data_path(
    desc: dict[str, Any], source: str, toml_path: Path | None, overrides: dict[str, Any]
) -> Path:
    """The data file: relative to the TOML unless it came from an override (then: as typed)."""
    file_value = desc.get("run", {}).get("file")
    if not file_value:
        raise RunError(
            f'{source}: no data file: set file = "run.csv" in [run] (relative to the TOML), '
            "or give --file PATH."
        )
    data_path = Path(os.path.expanduser(file_value))
    from_toml_file = toml_path is not None and overrides.get("file") is None
    if from_toml_file and not data_path.is_absolute():
        assert toml_path is not None
        data_path = toml_path.parent / data_path
    return data_path


class _Assembly:
    """The steps of :func:`read_run` on one description and its table; collects warnings."""

    def __init__(
        self, desc: dict[str, Any], source: str, toml_path: Path | None, table: Table
    ) -> None:
        self.desc = desc
        self.source = source
        self.toml_path = toml_path
        self.table = table
        self.warns: list[str] = []
        self.run_section: dict[str, Any] = desc.get("run", {})
        self.where = f"[run] in {source}" if toml_path else "options"
        self.time_column: str | None = self.run_section.get("time_column")
        self.speed_column: str | None = self.run_section.get("speed_column")

    def used(self, column: str, what: str) -> np.ndarray:
        """A column the run uses: it must exist and be complete."""
        table = self.table
        values = table.column(column, what)
        finite = np.isfinite(values)
        if not finite.all():
            bad = int(np.argmin(finite))
            kind = "a gap (empty cell or NaN)" if np.isnan(values[bad]) else "an infinite value"
            raise RunError(
                f"{table.path.name}: column {column!r} ({what}) has {kind} at "
                f"{table.where(bad)}; fill or cut the gap (all used columns must be complete)."
            )
        return values

    def accelerations(self) -> tuple[dict[str, str], dict[str, np.ndarray], dict[str, str]]:
        """Columns by role, accelerations in m/s² by role and the unit each was given in."""
        source, table = self.source, self.table
        channels = self.desc.get("channels", {})
        roles = {}
        for role, option in (("left", "--left"), ("right", "--right")):
            if not channels.get(role):
                raise RunError(
                    f'{source}: no {role}-wheel acceleration channel: set {role} = "COLUMN" in '
                    f"[channels], or give {option} COLUMN. Available columns: "
                    + ", ".join(repr(c) for c in table.names or table.columns)
                    + "."
                )
            roles[role] = channels[role]
        if channels.get("noise"):
            roles["noise"] = channels["noise"]
        _check_distinct(roles, "channels", source)
        accel_unit_declared = channels.get("units")
        accel: dict[str, np.ndarray] = {}
        channel_units: dict[str, str] = {}
        for role, column in roles.items():
            values = self.used(column, f"{role} acceleration")
            unit = resolve_unit(
                accel_unit_declared,
                table.units.get(column),
                RAW_ACCEL_UNITS,
                "m/s2",
                f"column {column!r}",
                "[channels] units" if self.toml_path else "--units",
                self.warns,
            )
            channel_units[role] = unit
            if unit == "mV":
                accel[role] = values * (STANDARD_GRAVITY / self._sensitivity(role, column))
                continue
            factor = ACCEL_UNITS[unit]
            # a file's column is ours: used as it is in m/s² (no copy of a long record); an
            # array in memory is the caller's, so the run gets its own copy
            owned = table.format != "memory"
            accel[role] = values if factor == 1.0 and owned else values * factor
            units_where = "[channels] units" if self.toml_path else "--units"
            _check_magnitude(
                accel[role], MAX_ACCEL_MPS2, "m/s²", column, f"{role} acceleration", table,
                units_where,
            )  # fmt: skip
            self._check_gravity(column, values, unit, accel_unit_declared, table.units.get(column))
        return roles, accel, channel_units

    def _sensitivity(self, role: str, column: str) -> float:
        """mV per g of the accelerometer on ``role`` ([channels] sensitivity_mv_per_g)."""
        value = self.desc.get("channels", {}).get("sensitivity_mv_per_g")
        if isinstance(value, dict):
            value = value.get(role)
        if value is None:
            raise RunError(
                f"{self.source}: column {column!r} ({role} acceleration) is in mV: give the "
                "accelerometer's sensitivity, sensitivity_mv_per_g = 100 in [channels] (one "
                "number, or a table by role: left, right, noise)."
            )
        return float(value)

    def _check_gravity(
        self, column: str, values: np.ndarray, unit: str, declared: Any, in_file: Any
    ) -> None:
        """A channel that carries gravity tells its unit by its mean: about 1 in g, about 9.81
        in m/s². Said when that contradicts the unit it is read in."""
        mean = float(np.mean(values))
        option = "units" if self.toml_path else "--units"
        given = "declared" if declared or in_file else "assumed (no unit given)"
        if unit == "m/s2" and 0.8 <= abs(mean) <= 1.2:
            self.warns.append(
                f"column {column!r} has mean {mean:.3g}, gravity in g, but is read as m/s² "
                f'({given}); if the sensor reports g, set {option} = "g"'
            )
        elif unit == "g" and 8.0 <= abs(mean) <= 11.6:
            self.warns.append(
                f"column {column!r} has mean {mean:.3g}, gravity in m/s², but is read as g "
                f'({given}); if the sensor reports m/s², set {option} = "m/s2"'
            )

    def profiles(
        self, section: str, label: str
    ) -> tuple[dict[str, np.ndarray] | None, dict[str, Any], dict[str, Any]]:
        """Profiles of [reference] or [truth] in metres, their columns and units (None, {}, {}
        when the section names no columns)."""
        source = self.source
        content = self.desc.get(section, {})
        names = {role: content[role] for role in ("left", "right") if content.get(role)}
        if not names:
            if content.get("units"):
                self.warns.append(f"[{section}] gives units but no columns; ignored")
            return None, {}, {}
        missing = [r for r in ("left", "right") if r not in names]
        if missing:
            option = f"--{section}-{missing[0]}"
            raise RunError(
                f"{source}: [{section}] names only the {', '.join(names)} {label}; give both "
                f'left and right ({missing[0]} = "COLUMN" in [{section}], or {option} COLUMN).'
            )
        _check_distinct(names, section, source)
        out: dict[str, np.ndarray] = {}
        units_out: dict[str, str] = {}
        for role, column in names.items():
            values = self.used(column, f"{role} {label}")
            unit = resolve_unit(
                content.get("units"),
                self.table.units.get(column),
                PROFILE_UNITS,
                "m",
                f"column {column!r}",
                f"[{section}] units" if self.toml_path else f"--{section}-units",
                self.warns,
            )
            units_out[role] = unit
            out[role] = values * PROFILE_UNITS[unit]
            units_where = f"[{section}] units" if self.toml_path else f"--{section}-units"
            _check_magnitude(
                out[role], MAX_PROFILE_M, "m", column, f"{role} {label}", self.table, units_where
            )
        return out, names, units_out

    def sampled_columns(
        self, roles: dict[str, str], reference_names: dict[str, Any], truth_names: dict[str, Any]
    ) -> tuple[int, np.ndarray | None, np.ndarray | None]:
        """The sample count, the time and speed columns when used; every used column must have
        the same length."""
        table, where = self.table, self.where
        n = len(table.columns[roles["left"]])
        lengths = {column: len(table.columns[column]) for column in roles.values()}
        for names in (reference_names, truth_names):
            lengths.update({column: len(table.columns[column]) for column in names.values()})
        fs_value = self.run_section.get("sample_rate_hz")
        time_column = self.time_column
        speed_kmh = self.run_section.get("speed_kmh")
        speed_column = self.speed_column
        if fs_value is not None and time_column:
            raise RunError(
                f"{where}: give either sample_rate_hz or time_column, not both "
                "(the time column defines the sampling rate)."
            )
        if speed_kmh is not None and speed_column:
            raise RunError(f"{where}: give either speed_kmh or speed_column, not both.")
        time_values = None
        if time_column:
            time_values = self.used(time_column, "time")
            lengths[time_column] = len(time_values)
        speed_values = None
        if speed_column:
            speed_values = self.used(speed_column, "speed")
            lengths[speed_column] = len(speed_values)
        if len(set(lengths.values())) > 1:
            detail = ", ".join(f"{c!r}: {m}" for c, m in lengths.items())
            raise RunError(
                f"{table.path.name}: the used columns have different lengths ({detail}); every "
                "channel must hold the same samples."
            )
        if n < 2:
            raise RunError(f"{table.path.name}: only {n} sample(s); a run needs many more.")
        return n, time_values, speed_values

    def _named_twice(self, column: str) -> bool:
        """Whether the description names ``column`` for more than one use."""
        named = [
            value
            for section in ("run", "channels", "reference", "truth", "speed")
            for key, value in (self.desc.get(section) or {}).items()
            if isinstance(value, str) and key != "file"
        ]
        return named.count(column) > 1

    def clock(self, n: int, time_values: np.ndarray | None) -> tuple[float, np.ndarray]:
        """Sampling rate and uniform sample times: from the time column, the stated rate or
        the TDMS waveform increment."""
        table, where, source = self.table, self.where, self.source
        fs_value = self.run_section.get("sample_rate_hz")
        time_column = self.time_column
        if time_values is not None:
            assert time_column is not None
            time_unit = resolve_unit(
                None,
                table.units.get(time_column),
                TIME_UNITS,
                "s",
                f"time column {time_column!r}",
                where,
                self.warns,
            )
            factor = TIME_UNITS[time_unit]
            t = time_values if factor == 1.0 else time_values * factor
            fs_hz = _fs_from_time(t, time_column, table)
            # the uniform times replace the read ones in their own array when that is ours
            # and nothing else reads it (no second copy of a long record)
            reuse = t is not time_values or (
                table.format != "memory"
                and t.flags.writeable
                and not self._named_twice(time_column)
            )
            time_s = _uniform_times(float(t[0]), n, fs_hz, out=t if reuse else None)
            del t
        elif fs_value is not None:
            fs_hz = float(fs_value)
            if not math.isfinite(fs_hz) or fs_hz <= 0:
                raise RunError(
                    f"{where}: sample_rate_hz must be a positive number, got {fs_value!r}."
                )
            time_s = _uniform_times(0.0, n, fs_hz)
        elif table.sample_interval_s is not None:
            interval = table.sample_interval_s
            if not (math.isfinite(interval) and interval > 0):
                raise RunError(
                    f"{table.path.name}: the TDMS waveform increment (wf_increment) is "
                    f"{interval:g} s, not a positive sampling interval; give the sampling rate "
                    "with --fs HZ or sample_rate_hz in [run]."
                )
            fs_hz = 1.0 / interval
            self.warns.append(f"sampling rate {fs_hz:g} Hz taken from the TDMS waveform properties")
            time_s = _uniform_times(0.0, n, fs_hz)
        else:
            raise RunError(
                f"{source}: no sampling rate: set sample_rate_hz or time_column in [run], or "
                "give --fs HZ or --time-column COLUMN."
            )
        self.time_s = time_s
        return fs_hz, time_s

    def speed(self, n: int, speed_values: np.ndarray | None) -> tuple[np.ndarray, str]:
        """Forward speed in m/s per sample (a constant broadcast) and how it was given."""
        table, where, source = self.table, self.where, self.source
        speed_kmh = self.run_section.get("speed_kmh")
        speed_column = self.speed_column
        distance_column = self.run_section.get("distance_column")
        if distance_column:
            if speed_kmh is not None or speed_column or self.desc.get("speed"):
                raise RunError(
                    f"{where}: give the travel once: distance_column, or a speed (speed_kmh, "
                    "speed_column or [speed]), not both."
                )
            return self._speed_from_distance(n, distance_column)
        if self.desc.get("speed"):
            if speed_kmh is not None or speed_column:
                raise RunError(
                    f"{source}: the speed is given twice: a [speed] section and "
                    f"{'speed_kmh' if speed_kmh is not None else 'speed_column'} in [run]; "
                    "keep one."
                )
            return self._speed_from_source(n)
        if speed_values is not None:
            assert speed_column is not None
            speed_unit = resolve_unit(
                self.run_section.get("speed_units"),
                table.units.get(speed_column),
                SPEED_UNITS,
                "m/s",
                f"speed column {speed_column!r}",
                where,
                self.warns,
            )
            speed_mps = speed_values * SPEED_UNITS[speed_unit]
            negative = speed_mps < 0
            if negative.any():
                bad = int(np.argmax(negative))
                raise RunError(
                    f"{table.path.name}: speed column {speed_column!r} is negative "
                    f"({speed_values[bad]:g}) at {table.where(bad)}; effprof needs forward "
                    "travel (speed >= 0)."
                )
            if not np.mean(speed_mps) > 0:
                raise RunError(
                    f"{table.path.name}: speed column {speed_column!r} is zero throughout; the "
                    "vehicle must move to measure a profile."
                )
            stopped = float(np.mean(speed_mps == 0))
            if stopped > 0.1:
                self.warns.append(
                    f"the vehicle stands still for {100 * stopped:.0f} % of the samples; those "
                    "samples add no distance"
                )
            self._check_speed_column(speed_column, speed_mps, speed_unit, table)
            return speed_mps, f"column {speed_column!r} ({speed_unit})"
        if speed_kmh is not None:
            value = float(speed_kmh)
            if not math.isfinite(value) or value <= 0:
                raise RunError(
                    f"{where}: speed_kmh must be a positive number of km/h, got {speed_kmh!r}."
                )
            if value > _PLAUSIBLE_SPEED_KMH:
                self.warns.append(
                    f"speed {value:g} km/h is implausible for a tractor on agricultural terrain "
                    f"(above {_PLAUSIBLE_SPEED_KMH:g} km/h); is the unit right (km/h, not m/h)?"
                )
            elif value < _SLOW_KMH:
                self.warns.append(
                    f"speed_kmh = {value:g} km/h is slow for a tractor on a field (below "
                    f"{_SLOW_KMH:g} km/h); is it in m/s? {value:g} m/s = {value * 3.6:.3g} km/h"
                )
            # a constant speed is one value broadcast over the samples (read-only, no memory)
            return np.broadcast_to(np.float64(value / 3.6), (n,)), f"{value:g} km/h (constant)"
        raise RunError(
            f"{source}: no speed: set speed_kmh or speed_column in [run], or give --speed-kmh "
            "KMH or --speed-column COLUMN (m/s)."
        )

    def _stop_speed_mps(self) -> float:
        """The speed below which the estimate counts the vehicle as stopped (the run's
        [estimate] stop_speed_mps, else the default)."""
        from effprof.config import DEFAULT_STOP_SPEED_MPS

        value = self.desc.get("estimate", {}).get("stop_speed_mps", DEFAULT_STOP_SPEED_MPS)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return DEFAULT_STOP_SPEED_MPS  # EstimateConfig names the bad value
        return float(value)

    def _note_stops(self, speed_mps: np.ndarray) -> None:
        """Warn of the samples below stop_speed_mps, which the estimate drops from its grid."""
        threshold = self._stop_speed_mps()
        stopped = int(np.count_nonzero(speed_mps < threshold))
        if stopped:
            self.warns.append(
                f"the vehicle stands still (below stop_speed_mps = {threshold:g} m/s) for "
                f"{_share_text(stopped, speed_mps.size)}; those stretches add "
                "no distance and are dropped from the distance grid"
            )

    def _speed_from_distance(self, n: int, column: str) -> tuple[np.ndarray, str]:
        """A distance (encoder) column: the speed is its smoothed time derivative (over 0.2 s,
        so an encoder's counting steps do not read as stops)."""
        from scipy.ndimage import uniform_filter1d

        table = self.table
        values = self.used(column, "distance")
        if values.size != n:
            raise RunError(
                f"{table.path.name}: distance column {column!r} has {values.size} values, the "
                f"channels {n}; every column must hold the same samples."
            )
        unit = resolve_unit(
            None,
            table.units.get(column),
            DISTANCE_UNITS,
            "m",
            f"distance column {column!r}",
            self.where,
            self.warns,
        )
        x = values * DISTANCE_UNITS[unit]
        back = np.diff(x) < 0
        if back.any():
            bad = int(np.argmax(back)) + 1
            raise RunError(
                f"{table.path.name}: distance column {column!r} goes back ({x[bad - 1]:g} -> "
                f"{x[bad]:g} m) at {table.where(bad)}; effprof needs forward travel (a "
                "distance that never decreases: an encoder counting up)."
            )
        if not x[-1] > x[0]:
            raise RunError(f"{table.path.name}: distance column {column!r} never increases.")
        fs_hz = 1.0 / float(np.median(np.diff(self.time_s)))
        window = max(1, int(round(0.2 * fs_hz)))
        speed_mps = np.gradient(uniform_filter1d(x, window, mode="nearest"), self.time_s)
        np.clip(speed_mps, 0.0, None, out=speed_mps)
        self._note_stops(speed_mps)
        self._check_speed_column(column, speed_mps, "m/s", table)
        return speed_mps, (
            f"from distance column {column!r} ({unit}), {x[-1] - x[0]:.1f} m: its time "
            "derivative over 0.2 s"
        )

    def _speed_from_source(self, n: int) -> tuple[np.ndarray, str]:
        """[speed]: a speed column on its own time base (another file, e.g. a GNSS log at
        10 Hz, or a gappy column of the run's own file), interpolated onto the run's samples."""
        source, section = self.source, self.desc["speed"]
        for key in ("time_column", "column"):
            if not section.get(key):
                raise RunError(f'{source}: [speed] needs {key} = "COLUMN".')
        time_column, column = section["time_column"], section["column"]
        if section.get("file"):
            path = Path(os.path.expanduser(section["file"]))
            if self.toml_path is not None and not path.is_absolute():
                path = self.toml_path.parent / path
            table = open_table(path, columns=[time_column, column], time_column=time_column)
        else:
            table = self.table
        t = np.asarray(table.column(time_column, "[speed] time"), dtype=np.float64)
        v = np.asarray(table.column(column, "[speed] speed"), dtype=np.float64)
        keep = np.isfinite(t) & np.isfinite(v)  # a speed column with gaps is fine
        t, v = t[keep], v[keep]
        if t.size < 2:
            raise RunError(f"{table.path.name}: [speed] column {column!r} has fewer than 2 values.")
        if np.any(np.diff(t) <= 0):
            raise RunError(
                f"{table.path.name}: [speed] time column {time_column!r} is not strictly "
                "increasing; sort the rows or remove duplicates."
            )
        unit = resolve_unit(
            section.get("units"),
            table.units.get(column),
            SPEED_UNITS,
            "m/s",
            f"[speed] column {column!r}",
            "[speed] units",
            self.warns,
        )
        v = v * SPEED_UNITS[unit]
        run_origin = self.table.time_origins_ns.get(self.time_column or "")
        speed_origin = table.time_origins_ns.get(time_column)
        if (run_origin is None) != (speed_origin is None) and table is not self.table:
            raise RunError(
                f"{source}: the run's time column and [speed] time column {time_column!r} are "
                "not on the same kind of clock (one holds date-times, the other seconds); give "
                "both as date-times or both as seconds of one clock."
            )
        if run_origin is not None and speed_origin is not None:
            t = t + (speed_origin - run_origin) / 1e9
        time_s = self.time_s
        step = float(np.median(np.diff(t)))
        if t[0] > time_s[0] + 1.5 * step or t[-1] < time_s[-1] - 1.5 * step:
            raise RunError(
                f"{table.path.name}: the [speed] data cover {t[0]:.3f}-{t[-1]:.3f} s but the "
                f"run spans {time_s[0]:.3f}-{time_s[-1]:.3f} s (on the run's clock); record "
                "the speed over the whole run, or cut the run to the speed's span."
            )
        if np.any(v < 0):
            raise RunError(
                f"{table.path.name}: [speed] column {column!r} is negative; effprof needs "
                "forward travel (speed >= 0)."
            )
        speed_mps = np.interp(time_s, t, v)
        if not np.mean(speed_mps) > 0:
            raise RunError(f"{table.path.name}: [speed] column {column!r} is zero throughout.")
        self._note_stops(speed_mps)
        self._check_speed_column(column, speed_mps, unit, table)
        rate = 1.0 / step
        return speed_mps, (
            f"[speed] column {column!r} ({unit}) of {table.path.name}, {rate:.3g} Hz, "
            "interpolated onto the run's samples"
        )

    def _check_speed_column(
        self, column: str, speed_mps: np.ndarray, unit: str, table: Table
    ) -> None:
        """Speeds a tractor on a field does not drive name the likely unit mistake."""
        moving = speed_mps[speed_mps > 0]
        mean_kmh = float(np.mean(moving)) * 3.6 if moving.size else 0.0
        max_kmh = float(np.max(speed_mps)) * 3.6
        option = "speed_units" if self.toml_path else "--speed-units"
        if max_kmh > _PLAUSIBLE_SPEED_KMH:
            self.warns.append(
                f"speed column {column!r} reaches {max_kmh:.0f} km/h read as {unit}; is it in "
                f'km/h? then set {option} = "km/h" (or say so in the units row)'
            )
        elif unit == "m/s" and mean_kmh > _FAST_FIELD_KMH:
            self.warns.append(
                f"speed column {column!r} is read as m/s: mean {mean_kmh:.1f} km/h while "
                f"moving, fast for a tractor on a field (above {_FAST_FIELD_KMH:g} km/h); is "
                f'it in km/h? then set {option} = "km/h" ({mean_kmh / 3.6:.2f} km/h)'
            )
        elif unit == "km/h" and 0 < mean_kmh < _SLOW_KMH:
            self.warns.append(
                f"speed column {column!r} is read as km/h: mean {mean_kmh:.2f} km/h while "
                f"moving, slow for a tractor on a field; is it in m/s? then set {option} = "
                f'"m/s" ({mean_kmh * 3.6:.2f} km/h)'
            )

    def vehicle(self) -> dict[str, float]:
        """The numeric [vehicle] parameters (SI)."""
        source = self.source
        vehicle: dict[str, float] = {}
        for key, value in self.desc.get("vehicle", {}).items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise RunError(
                    f"{source}: [vehicle] {key} must be a number (SI units), got {value!r}."
                )
            if not math.isfinite(value):
                raise RunError(f"{source}: [vehicle] {key} must be finite, got {value!r}.")
            vehicle[key] = float(value)
        return vehicle


def _set_stop_speed(desc: dict[str, Any], value: Any) -> None:
    """``read_run``'s ``stop_speed_mps`` as the description's [estimate] stop_speed_mps."""
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise RunError(f"stop_speed_mps must be a number of m/s, got {value!r}.")
    estimate = desc.get("estimate")
    if not isinstance(estimate, dict):
        estimate = desc["estimate"] = {}
    estimate["stop_speed_mps"] = float(value)


def _check_magnitude(
    values: np.ndarray, limit: float, unit: str, column: str, what: str, table: Table, where: str
) -> None:
    # the extremes first (no |values| copy of a long record); the index only for the message
    if values.size == 0 or max(float(values.max()), -float(values.min())) <= limit:
        return
    bad = int(np.argmax(np.abs(values)))
    if abs(values[bad]) > limit:
        raise RunError(
            f"{table.path.name}: column {column!r} ({what}) reaches {values[bad]:.3g} {unit} at "
            f"{table.where(bad)}, beyond {limit:g} {unit}: is the unit right ({where}), or is "
            "this a raw counts column?"
        )


def _check_distinct(names: dict[str, str], section: str, source: str) -> None:
    seen: dict[str, str] = {}
    for role, column in names.items():
        if column in seen:
            raise RunError(
                f"{source}: [{section}] {seen[column]} and {role} both name column {column!r}; "
                "each role needs its own channel."
            )
        seen[column] = role


def _fs_from_time(t: np.ndarray, column: str, table: Table) -> float:
    """Sampling rate from a time column that must be strictly increasing and uniform.

    The steps are judged in chunks (their extremes exactly) and kept only in float32 for
    their median, the reference of the 2 % uniformity check (half a copy of a long record);
    the index of a bad step is looked for only when there is one."""
    n = t.size
    steps = np.empty(max(n - 1, 0), dtype=np.float32)
    largest, smallest = -math.inf, math.inf
    for start in range(0, n - 1, _CHUNK):
        stop = min(n - 1, start + _CHUNK)
        chunk = t[start + 1 : stop + 1] - t[start:stop]
        largest, smallest = max(largest, float(chunk.max())), min(smallest, float(chunk.min()))
        with np.errstate(over="ignore"):  # beyond float32: the float64 steps below
            steps[start:stop] = chunk
    if steps.size and smallest <= 0:
        bad = int(np.argmax(np.diff(t) <= 0)) + 1
        raise RunError(
            f"{table.path.name}: time column {column!r} is not strictly increasing: "
            f"{t[bad]:g} s at {table.where(bad)} follows {t[bad - 1]:g} s; sort the rows or "
            "remove duplicates."
        )
    if not _FLOAT32_SAFE[0] < smallest <= largest < _FLOAT32_SAFE[1]:
        steps = np.diff(t)  # steps float32 would round to 0 or inf (no real clock's)
    median = float(np.median(steps, overwrite_input=True))
    del steps
    # |step - median| / median is largest at the largest or the smallest step
    if max(abs(largest - median), abs(smallest - median)) / median > _TIME_STEP_RTOL:
        deviation = np.abs(np.diff(t) - median) / median
        bad = int(np.argmax(deviation)) + 1
        step = float(t[bad] - t[bad - 1])
        raise RunError(
            f"{table.path.name}: time column {column!r} is not uniformly sampled: the step to "
            f"{table.where(bad)} is {step:g} s but the median step is {median:g} s "
            "(missing samples?). Resample to a uniform rate first (e.g. numpy.interp or "
            "scipy.signal.resample_poly) and give the rate with --fs."
        )
    # least-squares slope: robust to rounding of individual time stamps (closed form: the
    # Vandermonde matrix of polyfit cost several copies of a long record)
    n = t.size
    mean = t.mean()
    centre = (n - 1) / 2.0
    products, squares = [], []
    for start in range(0, n, _CHUNK):  # in chunks: no index or centred copy of the record
        index = np.arange(start, min(n, start + _CHUNK), dtype=np.float64)
        index -= centre
        products.append(float(np.dot(index, t[start : start + _CHUNK] - mean)))
        squares.append(float(np.dot(index, index)))
    return 1.0 / (math.fsum(products) / math.fsum(squares))


#: step sizes (s) float32 holds with its full relative precision
_FLOAT32_SAFE = (1e-30, 1e30)
#: samples per chunk where a long record is worked through in pieces
_CHUNK = 1 << 18


def _uniform_times(start: float, n: int, fs_hz: float, out: np.ndarray | None = None) -> np.ndarray:
    """``start + arange(n) / fs_hz``, the same values, computed chunk by chunk (into ``out``
    when given)."""
    out = np.empty(n) if out is None else out
    for first in range(0, n, _CHUNK):
        piece = out[first : first + _CHUNK]
        np.divide(np.arange(first, first + piece.size), fs_hz, out=piece)
        piece += start
    return out


def _share_text(part: int, whole: int) -> str:
    """``part`` of ``whole`` samples in words that never read 0 % or 100 % when it is not."""
    percent = 100.0 * part / whole
    if 0 < percent < 0.1:
        return f"{part} of the {whole} samples (< 0.1 %)"
    if 99.9 < percent < 100:
        return f"all but {whole - part} of the {whole} samples (> 99.9 %)"
    return f"{percent:.1f} % of the samples"
