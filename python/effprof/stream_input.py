"""A CSV or HDF5 run read block by block for ``effprof stream``: the run assembly of
:func:`effprof.io.read_run` done from the first block and then per block, so a recording far
longer than memory streams in bounded memory.

The description (TOML and overrides) is read as the batch reads it. The first block of the CSV
file (:func:`effprof.io.readers.csv_blocks.iter_blocks`) goes through the batch's own assembly
steps, with the same messages: the roles and their columns, the units (declared, from the
units row, assumed), the magnitude and gravity plausibility checks, the time column's rate
(least-squares slope, uniform steps), the speed (``speed_kmh``, a speed column, a ``[speed]``
file such as a 10 Hz GNSS log, or a distance column) and its plausibility. Every later block is
checked for what can be checked per block, with the batch's messages naming the file's row:
gaps and non-finite values in used columns, accelerations beyond the physical limit, time
stamps that are not increasing or not uniform (also across block boundaries, against the first
block's step), negative speeds, a distance column going back, a run outlasting its ``[speed]``
data.

What needs the whole record is decided on the first block instead (said in ``--help`` and the
README): the gravity check and the speed plausibility warnings look at the first block's mean;
the sampling rate is the first block's least-squares rate (the batch fits the whole column:
they differ by the rounding of the time stamps); "the vehicle stands still for N %" is the
stream report's ``stops`` entry; the ``[reference]`` and ``[truth]`` profiles are not read.
A distance column's speed is its derivative over 0.2 s as in the batch: the last samples of
each block wait for the next (0.1 s). A ``[speed]`` column of the run's own file (gappy, on its
own time base) is interpolated as the batch does: the samples after its last value so far wait
for the next one.

An HDF5 run (``.h5``/``.hdf5``/``.hdf``: the columns are its numeric datasets, the fields of a
compound dataset, the channels of a 2-D dataset, as :func:`effprof.io.readers.hdf5.read_hdf5`
names them) is read the same way, through h5py dataset slices of a block's rows
(:class:`Hdf5Blocks`). Other formats (NPZ, MAT, TDMS) are read whole, as before.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from effprof._limits import MAX_ACCEL_MPS2
from effprof.io import assembly
from effprof.io.errors import RunError
from effprof.io.schema import wanted_columns
from effprof.io.table import Table
from effprof.io.units import (
    ACCEL_UNITS,
    DISTANCE_UNITS,
    SPEED_UNITS,
    STANDARD_GRAVITY,
    TIME_UNITS,
    resolve_unit,
)

__all__ = ["CsvRunStream", "Hdf5Blocks", "RunStream", "streams_incrementally"]

#: data files read block by block, by suffix
BLOCK_FORMATS = {".csv": "csv", ".h5": "hdf5", ".hdf5": "hdf5", ".hdf": "hdf5"}
#: HDF5 datasets: the fewest rows one block reads
MIN_HDF5_BLOCK_ROWS = 1024

#: distance column: the batch's smoothing window (s) before the derivative
DISTANCE_SMOOTHING_S = 0.2
#: [speed] of the run's own file: values kept from earlier blocks for the interpolation
OWN_SPEED_KEPT = 4


def streams_incrementally(path: str, overrides: dict[str, Any]) -> bool:
    """Whether ``effprof stream PATH`` reads this run block by block (a CSV or HDF5 data
    file, see :data:`BLOCK_FORMATS`)."""
    if path == "-" or Path(path).suffix.lower() not in (".toml", *BLOCK_FORMATS):
        return False
    try:
        desc, source, toml_path, overrides = assembly._description(path, dict(overrides))
        data_path = assembly._data_path(desc, source, toml_path, overrides)
    except RunError:
        return False  # the batch reader names the problem
    channels = desc.get("channels", {})
    return (
        data_path.suffix.lower() in BLOCK_FORMATS
        and data_path.is_file()
        and bool(channels.get("left") and channels.get("right"))
    )


@dataclass
class _OwnSpeed:
    """[speed] of the run's own file: the last values, the samples waiting for the next."""

    t: np.ndarray
    v: np.ndarray
    held: dict[str, np.ndarray]
    first_t: float | None = None
    step: float | None = None
    moving: bool = False
    points: int = 0
    first_row_held: int = 0


class _BlockTable(Table):
    """A block of the file's rows: messages name the row in the whole file."""

    offset: int = 0

    def where(self, index: int) -> str:
        return super().where(index + self.offset)


class Hdf5Blocks:
    """The ``wanted`` columns of an HDF5 file, ``block_bytes`` of them at a time.

    Columns are named as :func:`effprof.io.readers.hdf5.read_hdf5` names them (a dataset's
    path, ``NAME_1``... for the channels of a 2-D dataset, whose samples run along its longer
    axis, ``NAME.FIELD`` for a compound dataset's fields) and read by h5py slices of the
    block's rows: a dataset giving several columns is read once per block. The file stays open
    while the blocks are read. ``units`` come from the datasets' ``units``/``unit``/
    ``unit_string`` attributes, ``names`` lists every column the file offers.
    """

    first_data_line = None

    def __init__(self, path: Path, wanted: Any, *, block_bytes: int) -> None:
        from effprof.io.readers.extras import import_extra
        from effprof.io.table import declared_names, nfc, wanted_by
        from effprof.io.units import clean_unit

        h5py = import_extra("h5py", "hdf5", "HDF5 files")
        self.path = path
        self.time_origins_ns: dict[str, int] = {}
        self.units: dict[str, str] = {}
        self.names: list[str] = []
        wanted = [nfc(w) for w in wanted]
        try:
            self._file = h5py.File(path, "r")
        except OSError as exc:
            raise RunError(f"cannot read {str(path)!r} as HDF5 ({exc}).") from exc
        # dataset -> (sample axis, index of the channel axis or None, {column: field/channel})
        self._reads: list[tuple[Any, int, int | None, dict[str, Any]]] = []

        def visit(name: str, node: Any) -> None:
            if not isinstance(node, h5py.Dataset) or name.startswith("#refs#"):
                return
            name = nfc(name)
            shape = tuple(node.shape)
            if node.dtype.names:  # a compound (table) dataset: each numeric field a column
                fields = {
                    f"{name}.{f}": f for f in node.dtype.names if node.dtype[f].kind in "biuf"
                }
                self.names.extend(f"{name}.{f}" for f in node.dtype.names)
                used = {c: f for c, f in fields.items() if wanted_by(c, wanted)}
                if used and len(shape) == 1:
                    self._check_stored(name, node)
                    self._reads.append((node, 0, None, used))
                return
            if node.dtype.kind not in "biuf":
                return
            self.names.extend(declared_names(name, shape))
            if not wanted_by(name, wanted):
                return
            axes = [i for i, d in enumerate(shape) if d != 1]
            if len(axes) == 1:
                used = {name: None}
                sample_axis, channel_axis = axes[0], None
            elif len(axes) == 2:
                # samples run along the longer axis (the whole-file reader's rule)
                first, second = axes
                sample_axis = first if shape[first] >= shape[second] else second
                channel_axis = second if sample_axis == first else first
                used = {f"{name}_{j + 1}": j for j in range(shape[channel_axis])}
                used = {c: j for c, j in used.items() if c in wanted}
            else:
                return
            if not used:
                return
            self._check_stored(name, node)
            self._reads.append((node, sample_axis, channel_axis, used))
            for key in ("units", "unit", "unit_string"):
                if key in node.attrs:
                    unit = node.attrs[key]
                    unit = unit.decode() if isinstance(unit, bytes) else str(unit)
                    for column in used:
                        self.units[column] = clean_unit(unit)
                    break

        self._file.visititems(visit)
        lengths = {node.name.lstrip("/"): node.shape[axis] for node, axis, _, _ in self._reads}
        if len(set(lengths.values())) > 1:
            listed = ", ".join(f"{n!r} {k}" for n, k in lengths.items())
            raise RunError(
                f"{path.name}: the datasets of the run's columns differ in length ({listed} "
                "samples); a run's columns need one length: cut them to the common part."
            )
        self.n_rows = next(iter(lengths.values()), 0)
        n_columns = sum(len(used) for *_, used in self._reads)
        self.block_rows = max(MIN_HDF5_BLOCK_ROWS, block_bytes // (8 * max(n_columns, 1)))

    def _check_stored(self, name: str, node: Any) -> None:
        if node.size and node.id.get_storage_size() == 0:
            raise RunError(
                f"{self.path.name}: dataset {name!r} declares shape {node.shape} but holds no "
                "stored data (never written); write the data or name another dataset."
            )

    def __iter__(self) -> Iterator[dict[str, np.ndarray]]:
        try:
            for lo in range(0, self.n_rows, self.block_rows):
                rows = slice(lo, min(lo + self.block_rows, self.n_rows))
                block: dict[str, np.ndarray] = {}
                for node, sample_axis, channel_axis, used in self._reads:
                    index: list[int | slice] = [0] * node.ndim
                    index[sample_axis] = rows
                    if channel_axis is not None:
                        index[channel_axis] = slice(None)
                    data = node[tuple(index)]
                    if channel_axis is not None and channel_axis < sample_axis:
                        data = data.T  # samples first
                    for column, part in used.items():
                        if part is None:
                            values = data
                        elif channel_axis is None:
                            values = data[part]  # a compound dataset's field
                        else:
                            values = data[:, part]
                        block[column] = np.asarray(values, dtype=np.float64)
                yield block
        finally:
            self._file.close()


class RunStream:
    """The run of a TOML description (or a bare CSV/HDF5 file plus overrides), block by block.

    ``fs_hz``, ``name``, ``vehicle``, ``roles`` (the acceleration roles and ``speed``),
    ``meta`` and ``warns`` are known when it is made (from the first block); ``blocks()`` yields
    ``{role: m/s², "speed": m/s}`` per block, checked. ``block_bytes``: about how much of the
    file's text one block covers (default the reader's).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        overrides: dict[str, Any],
        *,
        block_bytes: int | None = None,
    ) -> None:
        from effprof.io.readers.csv_blocks import DEFAULT_BLOCK_BYTES, iter_blocks

        desc, source, toml_path, overrides = assembly._description(path, dict(overrides))
        data_path = assembly._data_path(desc, source, toml_path, overrides)
        wanted_columns(desc)  # NFC names, as the batch
        self.desc, self.source, self.toml_path = desc, source, toml_path
        run_section = desc.get("run", {})
        channels = desc.get("channels", {})
        named = {}
        for role in ("left", "right", "noise"):
            if channels.get(role):
                named[channels[role]] = f"{role} acceleration"
        for key, what in (
            ("time_column", "time"),
            ("speed_column", "speed"),
            ("distance_column", "distance"),
        ):
            if run_section.get(key):
                named[run_section[key]] = what
        speed_section = desc.get("speed", {})
        if speed_section and not speed_section.get("file"):  # [speed] of the run's own file
            for key, what in (("time_column", "[speed] time"), ("column", "[speed] speed")):
                if speed_section.get(key):
                    named.setdefault(speed_section[key], what)
        self.format = BLOCK_FORMATS.get(data_path.suffix.lower(), "csv")
        reader: Any
        if self.format == "hdf5":
            reader = Hdf5Blocks(data_path, named, block_bytes=block_bytes or DEFAULT_BLOCK_BYTES)
        else:
            reader = iter_blocks(
                data_path,
                named,
                options=assembly._csv_options(desc),
                time_column=run_section.get("time_column"),
                block_bytes=block_bytes or DEFAULT_BLOCK_BYTES,
            )
        self._reader = reader
        reader = self._reader
        self._iter = iter(reader)
        first = next(self._iter, None)
        if first is None:
            raise RunError(
                f"{data_path.name} has no samples in the run's columns."
                if self.format == "hdf5"
                else f"{data_path.name} has a header but no data rows."
            )
        self.data_path = data_path
        self._units = dict(reader.units)
        table = self._table(first, 0)
        asm = assembly._Assembly(desc, source, toml_path, table)
        self._asm = asm
        roles, accel, channel_units = asm.accelerations()
        n, time_values, speed_values = asm.sampled_columns(roles, {}, {})
        fs_hz, time_s = asm.clock(n, time_values)
        try:
            speed_mps, speed_text = asm.speed(n, speed_values)
        except RunError as exc:
            # a stream may start at a standstill: what the batch says of the whole record
            # ("zero throughout", "never increases") is not said of the first block; nor that
            # the run outlasts [speed] data of its own file (later blocks hold more)
            known = ["zero throughout", "never increases"]
            if speed_section and not speed_section.get("file"):
                known += ["the [speed] data cover", "fewer than 2 values"]
            if not any(t in str(exc) for t in known):
                raise
            speed_mps, speed_text = None, "given per sample"
        # "stands still for N % of the samples" of the first block says nothing of the run:
        # the stream's report counts the stops of the whole stream
        asm.warns[:] = [w for w in asm.warns if "stands still" not in w]
        self.vehicle = asm.vehicle()
        self.fs_hz = float(fs_hz)
        self.columns = dict(roles)
        self._factors = {
            role: (
                STANDARD_GRAVITY / asm._sensitivity(role, column)
                if channel_units[role] == "mV"
                else ACCEL_UNITS[channel_units[role]]
            )
            for role, column in roles.items()
        }
        self._units_where = "[channels] units" if toml_path else "--units"
        self.roles = [*roles, "speed"]
        self.name = str(run_section.get("name") or data_path.stem)
        self.warns = asm.warns
        self.meta = {
            "file": str(data_path.resolve()),
            "format": self.format,
            "toml": str(toml_path.resolve()) if toml_path else None,
            "channels": dict(roles),
            "units": dict(channel_units),
            "time_column": asm.time_column or None,
            "speed": speed_text,
            "read": "block by block (effprof.stream_input): checks that need the whole record "
            "were done on the first block",
        }
        self._time_s0 = float(time_s[0])
        self._time_unit = None
        if time_values is not None:
            self._time_unit = TIME_UNITS[self._resolve(None, asm.time_column, TIME_UNITS, "s")]
            steps = np.diff(time_values * self._time_unit)
            self._median_step = float(np.median(steps))
            self._last_time = float(time_values[-1] * self._time_unit)
        self._speed_kind, self._speed_factor = self._speed_mode(speed_values)
        #: the top speed when known before the stream (constant, a [speed] file), else None
        self.top_speed_kmh: float | None = None
        if self._speed_kind == "constant":
            self.top_speed_kmh = self._speed_factor * 3.6
        elif self._speed_kind == "file" and self._speed_v.size:
            self.top_speed_kmh = float(self._speed_v.max()) * 3.6
        self._first = (first, accel, speed_mps, time_s)
        self._rows = 0
        # distance column: samples held back for the centred derivative
        self._held: dict[str, np.ndarray] | None = None
        self._x_hist: np.ndarray | None = None
        self._own: _OwnSpeed | None = None

    # ------------------------------------------------------------------------------- set-up

    def _table(self, block: dict[str, np.ndarray], offset: int) -> _BlockTable:
        reader = self._reader
        assert reader is not None
        table = _BlockTable(
            self.data_path,
            self.format,
            block,
            self._units,
            first_data_line=reader.first_data_line,
            names=list(reader.names),
            time_origins_ns=dict(reader.time_origins_ns),
        )
        table.offset = offset
        return table

    def _resolve(
        self, declared: Any, column: str | None, allowed: dict[str, float], default: str
    ) -> str:
        scratch: list[str] = []  # the first block's assembly already warned
        return resolve_unit(
            declared,
            self._units.get(column or ""),
            allowed,
            default,
            f"column {column!r}",
            self._asm.where,
            scratch,
        )

    def _speed_mode(self, speed_values: np.ndarray | None) -> tuple[str, float]:
        run_section = self.desc.get("run", {})
        if run_section.get("distance_column"):
            column = run_section["distance_column"]
            return "distance", DISTANCE_UNITS[self._resolve(None, column, DISTANCE_UNITS, "m")]
        section = self.desc.get("speed")
        if section and not section.get("file"):
            unit = resolve_unit(
                section.get("units"), self._units.get(section["column"]), SPEED_UNITS, "m/s",
                f"[speed] column {section['column']!r}", "[speed] units", [],
            )  # fmt: skip
            return "own", SPEED_UNITS[unit]
        if section:
            self._load_speed_file()
            return "file", 1.0
        if speed_values is not None:
            unit = self._resolve(
                run_section.get("speed_units"), self._asm.speed_column, SPEED_UNITS, "m/s"
            )
            return "column", SPEED_UNITS[unit]
        return "constant", float(run_section["speed_kmh"]) / 3.6

    def _load_speed_file(self) -> None:
        """[speed] in another file (a GNSS log): small, read whole as the batch reads it."""
        from effprof.io.readers import open_table

        section = self.desc["speed"]
        time_column, column = section["time_column"], section["column"]
        path = Path(os.path.expanduser(section["file"]))
        if self.toml_path is not None and not path.is_absolute():
            path = self.toml_path.parent / path
        table = open_table(path, columns=[time_column, column], time_column=time_column)
        t = np.asarray(table.column(time_column, "[speed] time"), dtype=np.float64)
        v = np.asarray(table.column(column, "[speed] speed"), dtype=np.float64)
        keep = np.isfinite(t) & np.isfinite(v)
        unit = resolve_unit(
            section.get("units"), table.units.get(column), SPEED_UNITS, "m/s",
            f"[speed] column {column!r}", "[speed] units", [],
        )  # fmt: skip
        t, v = t[keep], v[keep] * SPEED_UNITS[unit]
        run_origin = self._reader.time_origins_ns.get(self._asm.time_column or "")
        speed_origin = table.time_origins_ns.get(time_column)
        if run_origin is not None and speed_origin is not None:
            t = t + (speed_origin - run_origin) / 1e9
        self._speed_t, self._speed_v = t, v
        self._speed_step = float(np.median(np.diff(t)))
        self._speed_name = table.path.name

    # ------------------------------------------------------------------------------- blocks

    def blocks(self) -> Iterator[dict[str, np.ndarray]]:
        """``{role: acceleration m/s², "speed": m/s}`` per block of the file, checked."""
        first, accel, speed_mps, time_s = self._first
        del self._first
        n = len(time_s)
        if self._speed_kind in ("distance", "own"):
            speed_mps = None  # the first block's speed ends at the block: redone here
        elif speed_mps is None:
            speed_mps = self._block_speed(first, self._table(first, 0), self._time_s0, n)
        yield from self._emit(accel, speed_mps, first, n)
        for block in self._iter:
            m = len(next(iter(block.values())))
            if m == 0:
                continue
            table = self._table(block, self._rows)
            self._asm.table = table
            accel = {}
            for role, column in self.columns.items():
                values = self._asm.used(column, f"{role} acceleration")
                accel[role] = values * self._factors[role]
                assembly._check_magnitude(
                    accel[role], MAX_ACCEL_MPS2, "m/s²", column, f"{role} acceleration", table,
                    self._units_where,
                )  # fmt: skip
            start_s = self._time_s0 + self._rows / self.fs_hz
            if self._time_unit is not None:
                self._check_time(block, table)
            speed = self._block_speed(block, table, start_s, m)
            yield from self._emit(accel, speed, block, m)
        if self._held is not None and self._speed_kind == "distance":
            yield from self._distance_end()
        if self._speed_kind == "own":
            yield from self._own_end()
        if self._rows < 2:
            raise RunError(
                f"{self.data_path.name}: only {self._rows} sample(s); a run needs many more."
            )

    def _emit(
        self,
        accel: dict[str, np.ndarray],
        speed: np.ndarray | None,
        block: dict[str, np.ndarray],
        m: int,
    ) -> Iterator[dict[str, np.ndarray]]:
        start = self._rows
        self._rows += m
        if self._speed_kind == "distance":
            yield from self._distance_block(accel, block, start)
        elif self._speed_kind == "own":
            yield from self._own_block(accel, block, start)
        else:
            assert speed is not None
            yield {**accel, "speed": np.asarray(speed, dtype=float)}

    def _check_time(self, block: dict[str, np.ndarray], table: _BlockTable) -> None:
        """Increasing, uniform time stamps (the batch's messages), across the block boundary
        too; the step is the first block's median."""
        column = self._asm.time_column
        assert column is not None and self._time_unit is not None
        values = self._asm.used(column, "time")
        t = values * self._time_unit
        steps = np.diff(t, prepend=self._last_time)
        self._last_time = float(t[-1])
        name = self.data_path.name
        if np.any(steps <= 0):
            bad = int(np.argmax(steps <= 0))
            before = t[bad - 1] if bad else t[bad] - steps[bad]
            raise RunError(
                f"{name}: time column {column!r} is not strictly increasing: "
                f"{t[bad]:g} s at {table.where(bad)} follows {before:g} s; sort the rows or "
                "remove duplicates."
            )
        median = self._median_step
        deviation = np.abs(steps - median) / median
        if deviation.max() > assembly._TIME_STEP_RTOL:
            bad = int(np.argmax(deviation))
            raise RunError(
                f"{name}: time column {column!r} is not uniformly sampled: the step to "
                f"{table.where(bad)} is {steps[bad]:g} s but the median step is {median:g} s "
                "(missing samples?). Resample to a uniform rate first (e.g. numpy.interp or "
                "scipy.signal.resample_poly) and give the rate with --fs."
            )

    def _block_speed(
        self, block: dict[str, np.ndarray], table: _BlockTable, start_s: float, m: int
    ) -> np.ndarray | None:
        kind = self._speed_kind
        if kind == "constant":
            return np.full(m, self._speed_factor)
        if kind == "column":
            column = self._asm.speed_column
            assert column is not None
            values = self._asm.used(column, "speed")
            speed = values * self._speed_factor
            negative = speed < 0
            if negative.any():
                bad = int(np.argmax(negative))
                raise RunError(
                    f"{self.data_path.name}: speed column {column!r} is negative "
                    f"({values[bad]:g}) at {table.where(bad)}; effprof needs forward "
                    "travel (speed >= 0)."
                )
            return speed
        if kind == "file":
            time_s = start_s + np.arange(m) / self.fs_hz
            t, step = self._speed_t, self._speed_step
            if t[-1] < time_s[-1] - 1.5 * step:
                raise RunError(
                    f"{self._speed_name}: the [speed] data cover {t[0]:.3f}-{t[-1]:.3f} s but "
                    f"the run goes on to {time_s[-1]:.3f} s (on the run's clock); record the "
                    "speed over the whole run, or cut the run to the speed's span."
                )
            return np.interp(time_s, t, self._speed_v)
        return None  # distance: see _distance_block

    # ------------------------------------------------------------------- distance column

    def _distance_values(self, block: dict[str, np.ndarray], start: int) -> np.ndarray:
        column = self.desc["run"]["distance_column"]
        table = self._table(block, start)
        self._asm.table = table
        x = self._asm.used(column, "distance") * self._speed_factor
        prev = x[0] if self._x_hist is None else self._x_hist[-1]
        back = np.diff(x, prepend=prev) < 0
        if back.any():
            bad = int(np.argmax(back))
            before = x[bad - 1] if bad else prev
            raise RunError(
                f"{self.data_path.name}: distance column {column!r} goes back ({before:g} -> "
                f"{x[bad]:g} m) at {table.where(bad)}; effprof needs forward travel (a "
                "distance that never decreases: an encoder counting up)."
            )
        if self._x_hist is None:
            self._x_first = float(x[0])
        return x

    def _speed_from_distance(self, x: np.ndarray) -> np.ndarray:
        """The batch's speed from distance: smoothed over 0.2 s, np.gradient, clipped at 0."""
        from scipy.ndimage import uniform_filter1d

        window = max(1, int(round(DISTANCE_SMOOTHING_S * self.fs_hz)))
        speed: np.ndarray = np.gradient(
            uniform_filter1d(x, window, mode="nearest"), 1.0 / self.fs_hz
        )
        np.clip(speed, 0.0, None, out=speed)
        return speed

    def _distance_block(
        self, accel: dict[str, np.ndarray], block: dict[str, np.ndarray], start: int
    ) -> Iterator[dict[str, np.ndarray]]:
        """The speed from distance continued across blocks: a sample goes out once the
        samples its smoothed derivative needs have come; the last ones wait for the next
        block (or the end of the file, where the ends are treated as the batch treats them)."""
        window = max(1, int(round(DISTANCE_SMOOTHING_S * self.fs_hz)))
        reach = (window - 1) // 2 + 1  # samples after i that speed i depends on
        behind = window // 2 + 1  # samples before i
        x = self._distance_values(block, start)
        held = self._held or {r: v[:0] for r, v in accel.items()}
        n_held = next(iter(held.values())).size
        hist = x[:0] if self._x_hist is None else self._x_hist
        rows = {r: np.concatenate([held[r], accel[r]]) for r in accel}
        xs = np.concatenate([hist, x])
        first = hist.size - n_held  # position in xs of the first sample not yet out
        ready = max(0, xs.size - reach - first)
        if ready:
            speed = self._speed_from_distance(xs)
            yield {**{r: v[:ready] for r, v in rows.items()}, "speed": speed[first : first + ready]}
        self._held = {r: v[ready:].copy() for r, v in rows.items()}
        keep = min(xs.size, rows["left"].size - ready + behind + 1)
        self._x_hist = xs[-keep:].copy()

    def _distance_end(self) -> Iterator[dict[str, np.ndarray]]:
        assert self._held is not None and self._x_hist is not None
        column = self.desc["run"]["distance_column"]
        if not self._x_hist[-1] > self._x_first:
            raise RunError(f"{self.data_path.name}: distance column {column!r} never increases.")
        n_held = self._held["left"].size
        if n_held:
            speed = self._speed_from_distance(self._x_hist)
            yield {**self._held, "speed": speed[-n_held:]}
        self._held = None

    # ------------------------------------------------------- [speed] of the run's own file

    def _own_block(
        self, accel: dict[str, np.ndarray], block: dict[str, np.ndarray], start: int
    ) -> Iterator[dict[str, np.ndarray]]:
        """[speed] in the run's own file (a gappy column, e.g. GNSS every 100th row, on its own
        time column): the batch interpolates between its values; a sample goes out once the
        next value after it has come (the last ones wait, until the end of the file)."""
        section = self.desc["speed"]
        name = self.data_path.name
        time_column, column = section["time_column"], section["column"]
        table = self._table(block, start)
        t = np.asarray(table.column(time_column, "[speed] time"), dtype=np.float64)
        v = np.asarray(table.column(column, "[speed] speed"), dtype=np.float64)
        keep = np.isfinite(t) & np.isfinite(v)
        t, v = t[keep], v[keep] * self._speed_factor
        if self._own is None:
            self._own = _OwnSpeed(t[:0], v[:0], {r: a[:0] for r, a in accel.items()})
        state = self._own
        if t.size:
            prev = state.t[-1:] if state.t.size else t[:0]
            if np.any(np.diff(np.concatenate([prev, t])) <= 0):
                raise RunError(
                    f"{name}: [speed] time column {time_column!r} is not strictly "
                    "increasing; sort the rows or remove duplicates."
                )
            if np.any(v < 0):
                raise RunError(
                    f"{name}: [speed] column {column!r} is negative; effprof needs "
                    "forward travel (speed >= 0)."
                )
            if state.first_t is None:
                state.first_t = float(t[0])
            if state.step is None and state.points + t.size >= 2:
                both = np.concatenate([state.t, t])
                state.step = float(np.median(np.diff(both)))
                if both[0] > self._time_s0 + 1.5 * state.step:
                    raise RunError(
                        self._own_cover_message(
                            float(both[-1]), self._time_s0 + (start + len(v)) / self.fs_hz
                        )
                    )
            state.points += t.size
        # the points that interpolation needs: the last known ones (a value's time stamp may lie
        # after the rows that follow it) and the new ones
        pts_t = np.concatenate([state.t, t])
        pts_v = np.concatenate([state.v, v])
        held = state.held
        rows = {r: np.concatenate([held[r], accel[r]]) for r in accel}
        n_rows = rows["left"].size
        first_row = start + accel["left"].size - n_rows
        times = self._time_s0 + (first_row + np.arange(n_rows)) / self.fs_hz
        ready = int(np.searchsorted(times, pts_t[-1], side="right")) if pts_t.size else 0
        if ready and pts_t.size >= 2:
            speed = np.interp(times[:ready], pts_t, pts_v)
            state.moving |= bool(np.any(speed > 0))
            yield {**{r: a[:ready] for r, a in rows.items()}, "speed": speed}
        else:
            ready = 0
        state.held = {r: a[ready:].copy() for r, a in rows.items()}
        state.t, state.v = pts_t[-OWN_SPEED_KEPT:].copy(), pts_v[-OWN_SPEED_KEPT:].copy()
        state.first_row_held = first_row + ready

    def _own_cover_message(self, last_t: float, run_end: float) -> str:
        state = self._own
        assert state is not None
        return (
            f"{self.data_path.name}: the [speed] data cover {state.first_t:.3f}-"
            f"{last_t:.3f} s but the run spans {self._time_s0:.3f}-{run_end:.3f} s (on the "
            "run's clock); record the speed over the whole run, or cut the run to the speed's "
            "span."
        )

    def _own_end(self) -> Iterator[dict[str, np.ndarray]]:
        state = self._own
        section = self.desc["speed"]
        name = self.data_path.name
        if state is None or state.points < 2 or state.step is None:
            raise RunError(f"{name}: [speed] column {section['column']!r} has fewer than 2 values.")
        run_end = self._time_s0 + (self._rows - 1) / self.fs_hz
        last_t = float(state.t[-1])
        if last_t < run_end - 1.5 * state.step:
            raise RunError(self._own_cover_message(last_t, run_end))
        held = state.held
        n_rows = held["left"].size
        if n_rows:
            times = self._time_s0 + (state.first_row_held + np.arange(n_rows)) / self.fs_hz
            speed = np.interp(times, state.t, state.v)
            state.moving |= bool(np.any(speed > 0))
            yield {**held, "speed": speed}
        if not state.moving:
            raise RunError(f"{name}: [speed] column {section['column']!r} is zero throughout.")


#: the name this class had when it read CSV runs only
CsvRunStream = RunStream
