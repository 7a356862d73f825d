"""``effprof stream``: effective profiles of a stream, written to OUT as they become final.

Input: raw interleaved samples (``--format f32|f64``, little-endian, one frame = one value per
``--channels`` entry) from standard input (``-``) or a file, read in fixed blocks; an ``.npy``
array (samples × channels, memory-mapped); or any run ``effprof estimate`` reads (TOML run
description, CSV, NPZ, ...): a CSV run block by block (:mod:`effprof.stream_input`), other
formats read whole, then streamed. Output: ``OUT/profiles.csv`` (the columns
``effprof estimate`` writes), appended and flushed block by block, with ``--sources`` also
``OUT/sources.csv`` (the acceleration channels separated online by
:class:`effprof.StreamSeparator`, one row per input sample, written the same way), and
``OUT/report.json`` at the end. OUT follows the output-folder contract of
:mod:`effprof._atomic`: it is created with the effprof marker before anything is written into
it; an existing OUT is used only when empty or an earlier effprof output (which is then
replaced at the start, since a stream writes in place).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import select
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

__all__ = ["add_arguments", "run_stream"]

ROLES = ("left", "right", "noise", "speed", "skip")
FORMATS = {"f32": np.dtype("<f4"), "f64": np.dtype("<f8")}
#: samples per block read from a raw or .npy input
READ_SAMPLES = 65536
ENTRIES = ("profiles.csv", "report.json", ".report.json.partial")
SOURCES_FILE = "sources.csv"
#: the channels --sources separates, in this order (those the input has)
SEPARATED = ("left", "right", "noise")
PROGRESS_EVERY_S = 2.0

EXAMPLES = """\
examples:
  effprof stream field-road.toml -o out/ --latency 10
  some-daq | effprof stream - --format f32 --channels left,right,noise --fs 1000 \\
      --speed-kmh 3.58 -o out/
  effprof stream log.f64 --format f64 --channels left,right,noise,speed --fs 500 -o out/
  effprof stream run.npy --channels left,right,noise --fs 1000 --speed-kmh 5 -o out/
  effprof stream field-road.toml -o out/ --sources

writes OUT/profiles.csv (distance_m,left_m,right_m) as the profile becomes final (flushed block
by block) and OUT/report.json at the end (roughness statistics, stream summary); with --sources
also OUT/sources.csv (time_s,source_1,...: the left/right/noise accelerations separated online,
one row per input sample, written block by block; NaN until the separator is ready).

a CSV or HDF5 run (TOML with a .csv/.h5 file, or a bare one with --left/--right/...) is read
block by block (HDF5: dataset slices), in memory that does not grow with the file; every block
is checked with the messages of 'effprof estimate' (gaps, limits, time steps, negative speed, a
distance going back). What needs the whole record is judged on the first block (~8 000 rows):
the gravity/unit warnings, the speed plausibility warnings and the rate from the time column
(the batch fits the whole column). [reference]/[truth] profiles are not read. NPZ/MAT/TDMS
runs are read whole.

--stop-speed-mps and --no-decimate act as in 'effprof estimate': speeds below the threshold
are stops (dropped from the grid; report.json stream.stops), and a stream sampled >= 6x above
the analysis rate is decimated block by block (report.json stream.decimation); the rate needs
the top speed: --top-speed-kmh, --speed-kmh, a run's constant or [speed]-file speed, else the
first 10 s' top speed x 1.25."""


def add_arguments(sub: argparse.ArgumentParser) -> None:
    """The options of ``effprof stream`` that are not run description or estimation options."""
    from effprof.streaming import DEFAULT_LATENCY_S

    sub.add_argument(
        "run",
        metavar="INPUT",
        help="'-' (raw samples on standard input), a raw sample file (with --format), an .npy "
        "array, or a run description / data file as for 'effprof estimate'",
    )
    sub.add_argument("-o", "--out", required=True, metavar="OUT", help="output directory")
    sub.add_argument(
        "--latency",
        type=float,
        default=DEFAULT_LATENCY_S,
        metavar="S",
        help="seconds after the front axle passed a point until its profile is final "
        f"({DEFAULT_LATENCY_S:g}; shorter agrees less with 'effprof estimate')",
    )
    sub.add_argument(
        "--top-speed-kmh",
        type=float,
        default=None,
        metavar="KMH",
        help="the highest speed the stream will reach: sets the analysis rate a high-rate "
        "stream is decimated to (as 'effprof estimate' does from the run's top speed); default "
        "--speed-kmh, a run's own speeds, or the first 10 s' top speed x 1.25",
    )
    sub.add_argument(
        "--sources",
        action="store_true",
        help="also separate the acceleration channels (left, right, noise) online with "
        "effprof.StreamSeparator at its defaults and write them to OUT/sources.csv "
        "(time_s,source_1,...; one row per input sample, block by block; NaN until the "
        "separator is ready, after its first 4096 samples)",
    )
    sub.add_argument(
        "--format",
        choices=sorted(FORMATS),
        default=None,
        help="raw input: little-endian float32 or float64 samples, interleaved by --channels",
    )
    sub.add_argument(
        "--channels",
        default=None,
        metavar="LIST",
        help="roles of the interleaved columns of raw/.npy input, comma separated, from "
        "left,right,noise,speed (m/s),skip (default left,right,noise)",
    )


def _channels(text: str | None) -> list[str]:
    roles = [r.strip() for r in (text or "left,right,noise").split(",")]
    bad = [r for r in roles if r not in ROLES]
    if bad:
        raise ValueError(f"--channels: unknown role(s) {bad}; roles are {', '.join(ROLES)}")
    for role in ("left", "right"):
        if role not in roles:
            raise ValueError(f"--channels needs a {role!r} column, got {','.join(roles)}")
    dup = sorted({r for r in roles if r != "skip" and roles.count(r) > 1})
    if dup:
        raise ValueError(f"--channels names {dup[0]!r} twice")
    return roles


def _raw_blocks(fh: IO[bytes], dtype: np.dtype, n_cols: int, source: str) -> Iterator[np.ndarray]:
    """Whole sample frames as they arrive (a pipe's data is processed when it comes, not when
    a full buffer has come); one buffer for the whole stream."""
    frame = dtype.itemsize * n_cols
    buffer = bytearray(frame * READ_SAMPLES)
    view = memoryview(buffer)
    read = getattr(fh, "readinto1", None) or fh.readinto  # type: ignore[attr-defined]
    try:
        fd: int | None = fh.fileno()
    except (AttributeError, OSError, ValueError):
        fd = None
    have = 0
    while True:
        got = read(view[have:])
        # a pipe hands over 64 KiB at a time: read on while more is already waiting, so a
        # fast producer is processed in large blocks and a slow one without delay
        while got and fd is not None and have + got < len(view) and _pending(fd):
            more = read(view[have + got :])
            if not more:
                break
            got += more
        if not got:
            if have:
                raise ValueError(
                    f"{source} ends in the middle of a sample frame ({have} bytes left over; "
                    f"a frame is {n_cols} x {dtype.itemsize} bytes): check --format and "
                    "--channels"
                )
            return
        have += got
        whole = have - have % frame
        if whole:
            yield np.frombuffer(buffer, dtype=dtype, count=whole // dtype.itemsize).reshape(
                -1, n_cols
            )
            rest = have - whole
            view[:rest] = view[whole:have]
            have = rest


def _pending(fd: int) -> bool:
    try:
        return bool(select.select([fd], [], [], 0)[0])
    except (OSError, ValueError):
        return False


def _npy_blocks(path: Path, n_cols: int) -> Iterator[np.ndarray]:
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable .npy array ({exc})") from exc
    if arr.ndim != 2 or arr.shape[1] != n_cols or arr.dtype.kind not in "biuf":
        raise ValueError(
            f"{path}: expected a real 2-D array of samples x {n_cols} columns (--channels), got "
            f"{arr.dtype} {arr.shape}"
        )
    for i in range(0, arr.shape[0], READ_SAMPLES):
        yield np.asarray(arr[i : i + READ_SAMPLES], dtype=float)


class _Source:
    """Where the samples come from: blocks of (role -> column), the sampling rate, metadata."""

    def __init__(self, args: argparse.Namespace, overrides: dict[str, Any]) -> None:
        self.vehicle: dict[str, Any] = {}
        self.inputs: list[Any] = []
        self.description: dict[str, Any] = {}
        self.top_speed_kmh: float | None = None
        source = args.run
        suffix = Path(source).suffix.lower() if source != "-" else ""
        if args.format is not None or source == "-" or suffix == ".npy":
            if source == "-" and args.format is None:
                raise ValueError("raw samples on standard input need --format f32 or f64")
            self.roles = _channels(args.channels)
            fs = overrides.get("sample_rate_hz")
            if fs is None:
                raise ValueError("raw and .npy input need the sampling rate: --fs HZ")
            self.fs_hz = float(fs)
            self.speed_kmh = overrides.get("speed_kmh")
            if self.speed_kmh is None and "speed" not in self.roles:
                raise ValueError(
                    "no speed: give --speed-kmh KMH or a 'speed' column (m/s) in --channels"
                )
            units = overrides.get("units") or "m/s2"
            from effprof.io import ACCEL_UNITS

            if units not in ACCEL_UNITS:
                raise ValueError(f"--units must be one of {sorted(ACCEL_UNITS)}, got {units!r}")
            self.scale = ACCEL_UNITS[units]
            if source != "-":
                self.inputs.append(source)
            self.description = {
                "input": "standard input" if source == "-" else str(source),
                "format": args.format or "npy",
                "columns": self.roles,
                "units": units,
            }
            self._kind = "npy" if args.format is None else "raw"
            self._dtype: Any = FORMATS.get(args.format or "f64")
            self._run = None
        else:
            if args.channels is not None:
                raise ValueError(
                    "--channels is for raw and .npy input; a run names its columns in "
                    "[channels] (or --left/--right/--noise)"
                )
            from effprof.stream_input import streams_incrementally

            if streams_incrementally(source, overrides):
                self._open_block_run(source, overrides)
                return
            from effprof.io import read_run

            run = read_run(source, progress=False, **overrides)
            self._run = run
            self._kind = "run"
            self.fs_hz = float(run.fs_hz)
            self.speed_kmh = None
            speeds = np.asarray(run.speed_mps, dtype=float)
            self.top_speed_kmh = float(speeds.max()) * 3.6 if speeds.size else None
            self.vehicle = dict(getattr(run, "vehicle", None) or {})
            self.inputs += [source, run.meta.get("file"), run.meta.get("toml")]
            self.roles = [r for r in ("left", "right", "noise") if r in run.accel] + ["speed"]
            self.scale = 1.0
            self.description = {"input": str(source), "format": run.meta.get("format")}
            self.name = run.name
        self._source = source

    def _open_block_run(self, source: str, overrides: dict[str, Any]) -> None:
        """A CSV or HDF5 run, read block by block (effprof.stream_input)."""
        import warnings

        from effprof.io import RunWarning
        from effprof.stream_input import RunStream

        run = RunStream(source, overrides)
        for message in run.warns:
            warnings.warn(f"{run.name}: {message}", RunWarning, stacklevel=2)
        self._block_run = run
        self._run = None
        self._kind = "blocks"
        self._source = source
        self.fs_hz = run.fs_hz
        self.speed_kmh = None
        self.top_speed_kmh = run.top_speed_kmh
        self.vehicle = dict(run.vehicle)
        self.inputs += [source, run.meta.get("file"), run.meta.get("toml")]
        self.roles = list(run.roles)
        self.scale = 1.0
        self.description = {
            "input": str(source),
            "format": run.meta["format"],
            "read": run.meta["read"],
            "speed": run.meta["speed"],
            "warnings": list(run.warns),
        }
        self.name = run.name

    def blocks(self) -> Iterator[dict[str, np.ndarray]]:
        if self._kind == "blocks":
            yield from self._block_run.blocks()
            return
        if self._kind == "run":
            run = self._run
            assert run is not None  # set with kind "run"
            n = int(np.asarray(run.time_s).size)
            for i in range(0, n, READ_SAMPLES):
                sl = slice(i, i + READ_SAMPLES)
                out = {r: np.asarray(run.accel[r][sl], dtype=float) for r in run.accel}
                out["speed"] = np.asarray(run.speed_mps[sl], dtype=float)
                yield out
            return
        if self._kind == "npy":
            it: Iterator[np.ndarray] = _npy_blocks(Path(self._source), len(self.roles))
            yield from (self._split(b) for b in it)
            return
        if self._source == "-":
            yield from (
                self._split(b)
                for b in _raw_blocks(sys.stdin.buffer, self._dtype, len(self.roles), "stdin")
            )
            return
        try:
            fh = open(self._source, "rb")
        except OSError as exc:
            raise ValueError(f"cannot read {self._source}: {exc.strerror}") from exc
        with fh:
            yield from (
                self._split(b) for b in _raw_blocks(fh, self._dtype, len(self.roles), self._source)
            )

    def _split(self, block: np.ndarray) -> dict[str, np.ndarray]:
        out = {}
        for i, role in enumerate(self.roles):
            if role == "skip":
                continue
            column = block[:, i]
            out[role] = column if role == "speed" else column * self.scale
        return out


# --------------------------------------------------------------------------- output folder


def open_stream_folder(
    out: str | os.PathLike[str], inputs: list[Any], extra: tuple[str, ...] = ()
) -> Path:
    """Create OUT (or take over an empty one / an earlier effprof output) for in-place writing.

    The effprof marker, listing what a stream writes (``ENTRIES`` plus ``extra``), is in place
    before anything else, so a stream killed half-way leaves a folder that the next run
    recognises as its own.
    """
    from effprof import _atomic

    real = _atomic.check_output_folder(out, inputs=inputs)
    if os.path.lexists(real) and any(real.iterdir()):
        # an earlier effprof output: moved aside under a temporary name, checked again there
        # (nothing added meanwhile), then removed; the stream's folder takes its place
        backup = Path(tempfile.mkdtemp(prefix=f".{real.name}.old-", dir=real.parent))
        backup.rmdir()
        os.rename(real, backup)
        try:
            _atomic.check_output_folder(backup)
        except BaseException:
            os.rename(backup, real)
            raise
        real.mkdir()
        import shutil

        shutil.rmtree(backup, ignore_errors=True)
    real.mkdir(parents=True, exist_ok=True)
    _atomic._write_marker(real, "stream", [*ENTRIES, *extra, _atomic.MARKER])
    return real


def _write_report(folder: Path, report: dict[str, Any]) -> None:
    from effprof.serialize import dumps

    partial = folder / ".report.json.partial"
    with open(partial, "w", encoding="utf-8") as fh:
        fh.write(dumps(report))
    os.replace(partial, folder / "report.json")


# -------------------------------------------------------------------------------- sources


class _SourcesWriter:
    """``--sources``: the acceleration channels through one :class:`effprof.StreamSeparator`,
    its output appended to ``OUT/sources.csv`` (``time_s,source_1,...``) block by block.

    The buffers (channels in, sources out, the table written) are allocated once, at the
    largest block the input delivers."""

    def __init__(self, roles: list[str], fs_hz: float, fh: IO[str]) -> None:
        from effprof import StreamSeparator

        self.channels = [r for r in SEPARATED if r in roles]
        self.fs_hz = fs_hz
        self.separator = StreamSeparator(len(self.channels))
        self.fh = fh
        k = self.separator.n_sources
        fh.write(",".join(["time_s", *(f"source_{j + 1}" for j in range(k))]) + "\n")
        fh.flush()
        self._fmt = ",".join(["%.9g"] * (k + 1))
        self._size = 0
        self._alloc(READ_SAMPLES)

    def _alloc(self, size: int) -> None:
        n, k = len(self.channels), self.separator.n_sources
        self._x = np.empty((n, size))
        self._y = np.empty((k, size))
        self._table = np.empty((size, k + 1))
        self._size = size

    def push(self, columns: dict[str, np.ndarray]) -> None:
        m = len(columns[self.channels[0]])
        if m == 0:
            return
        if m > self._size:
            self._alloc(m)
        x, y, table = self._x[:, :m], self._y[:, :m], self._table[:m]
        np.stack([columns[r] for r in self.channels], out=x)
        start = self.separator.n_seen
        self.separator.push(x, out=y)
        np.add(np.arange(m), start, out=table[:, 0])
        table[:, 0] /= self.fs_hz
        table[:, 1:] = y.T
        np.savetxt(self.fh, table, delimiter=",", fmt=self._fmt)
        self.fh.flush()

    def report(self) -> dict[str, Any]:
        sep = self.separator
        return {
            "file": SOURCES_FILE,
            "columns": ["time_s", *(f"source_{j + 1}" for j in range(sep.n_sources))],
            "time": "seconds from the stream's first sample",
            "separated_channels": self.channels,
            "separator": repr(sep),
            "n_seen": int(sep.n_seen),
            "ready": bool(sep.ready),
            "n_updates": int(sep.n_updates),
            "n_restarts": int(sep.n_restarts),
            "mixing": np.asarray(sep.mixing).tolist() if sep.ready else None,
            "separating": np.asarray(sep.separating).tolist() if sep.ready else None,
            "mean": np.asarray(sep.mean).tolist() if sep.ready else None,
            "last_error": sep.last_error,
        }


# ------------------------------------------------------------------------------------ run


def run_stream(args: argparse.Namespace, config: Any, overrides: dict[str, Any], say: Any) -> int:
    """The ``effprof stream`` command (returns the exit code; errors raise ValueError/OSError)."""
    from effprof.streaming import StreamEstimator

    source = _Source(args, overrides)
    estimator = StreamEstimator(
        config,
        sample_rate_hz=source.fs_hz,
        speed_kmh=source.speed_kmh,
        latency_s=args.latency,
        vehicle=source.vehicle,
        top_speed_kmh=getattr(args, "top_speed_kmh", None) or source.top_speed_kmh or None,
    )
    want_sources = bool(getattr(args, "sources", False))
    folder = open_stream_folder(
        args.out, [p for p in source.inputs if p], (SOURCES_FILE,) if want_sources else ()
    )
    show = not args.quiet
    started = last_shown = time.perf_counter()
    error: BaseException | None = None
    sources: _SourcesWriter | None = None
    with contextlib.ExitStack() as files:
        csv = files.enter_context(open(folder / "profiles.csv", "w", encoding="utf-8", newline=""))
        csv.write("distance_m,left_m,right_m\n")
        csv.flush()
        if want_sources:
            fh = files.enter_context(open(folder / SOURCES_FILE, "w", encoding="utf-8", newline=""))
            sources = _SourcesWriter(source.roles, source.fs_hz, fh)

        def write(block: Any) -> None:
            if len(block):
                data = np.column_stack([block.distance_m, block.left_m, block.right_m])
                np.savetxt(csv, data, delimiter=",", fmt="%.9g")
                csv.flush()

        try:
            for columns in source.blocks():
                write(
                    estimator.push(
                        columns["left"],
                        columns["right"],
                        columns.get("noise"),
                        columns.get("speed"),
                    )
                )
                if sources is not None:
                    sources.push(columns)
                now = time.perf_counter()
                if show and now - last_shown >= PROGRESS_EVERY_S:
                    last_shown = now
                    _progress(estimator, now - started)
            write(estimator.flush())
        except (ValueError, OSError, KeyboardInterrupt) as exc:
            error = exc
    elapsed = time.perf_counter() - started
    report = estimator.report()
    report["run"] = {**source.description, "fs_hz": source.fs_hz, "vehicle": source.vehicle}
    report["elapsed_s"] = elapsed
    report["times_real_time"] = estimator.n_seen / source.fs_hz / elapsed if elapsed > 0 else None
    if sources is not None:
        report["sources"] = sources.report()
    if error is not None:
        report["error"] = str(error) or type(error).__name__
    _write_report(folder, report)
    if show:
        print(file=sys.stderr) if sys.stderr.isatty() else None
    if error is not None:
        if isinstance(error, KeyboardInterrupt):
            raise error
        raise ValueError(
            f"{error} (the profile up to {estimator.emitted_to_m or 0:.2f} m is in "
            f"{Path(args.out) / 'profiles.csv'})"
        ) from error
    if args.json:
        from effprof.serialize import dumps

        sys.stdout.write(dumps({"out": str(args.out), "report": report}))
        return 0
    stream = report["stream"]
    say(
        args,
        f"streamed {stream['n_samples']} samples ({stream['duration_s']:.1f} s, "
        f"{stream['distance_m']:.1f} m) at {report['times_real_time'] or 0:.0f}x real time; "
        f"latency {estimator.latency_s:g} s",
    )
    if stream.get("decimation"):
        d = stream["decimation"]
        say(
            args,
            f"decimated {d['input_rate_hz']:g} -> {d['analysis_rate_hz']:.4g} Hz (x{d['factor']})",
        )
    if stream.get("stops", {}).get("stopped_samples"):
        st = stream["stops"]
        say(args, f"stops: {st['stretches']}, {st['stopped_s']:.1f} s dropped from the grid")
    written = f"profiles.csv ({stream['n_points']} points), "
    if sources is not None:
        separated = ",".join(sources.channels)
        written += f"{SOURCES_FILE} ({separated} separated), "
    say(args, f"wrote {args.out}: {written}report.json")
    for track, stats in report["roughness"].items():
        if stats:
            say(
                args,
                f"{track}: RMS {stats['rms_m'] * 1e3:.2f} mm, C {stats['C_m3'] * 1e8:.1f} "
                f"1e-8 m3, W {stats['W']:.2f}, ISO {stats['iso_class']}",
            )
    for w in report["warnings"]:
        say(args, f"warning: {w}")
    return 0


def _progress(estimator: Any, elapsed: float) -> None:
    seconds = estimator.n_seen / estimator.fs_hz
    text = (
        f"effprof stream: {seconds:,.0f} s of data, {estimator.distance_m:,.0f} m, final to "
        f"{estimator.emitted_to_m or 0:,.0f} m, {seconds / max(elapsed, 1e-9):,.0f}x real time"
    )
    if sys.stderr.isatty():
        print("\r" + text, end="", file=sys.stderr, flush=True)
    else:
        print(text, file=sys.stderr, flush=True)
