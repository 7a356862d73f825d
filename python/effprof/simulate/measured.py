"""Measured profiles as terrain input: drive the simulated tractor over a profiler's data.

A measured profile is distance (m) and one or two track heights (m). It is read from an
array, a CSV file (columns distance, height[, height_right]; an optional header row and an
optional units row) or an NPZ file (arrays ``distance``, ``height`` or ``height_left``, and
optionally ``height_right``), checked, and resampled to the simulation grid with an anti-alias
low-pass when the data are finer than the grid. With one track the right track is a copy of
the left (the axle then never rolls: say so when interpreting roll-related results).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import signal

__all__ = ["MeasuredTerrain", "load_measured_terrain", "as_measured_terrain"]

#: unit names accepted for the heights and distances of a measured profile, and their scale to m
LENGTH_UNITS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2}
_DISTANCE_KEYS = ("distance", "distance_m", "x", "x_m")
_LEFT_KEYS = ("height", "height_left", "height_m", "left", "z")
_RIGHT_KEYS = ("height_right", "right")
#: most samples a measured profile may have (bounded reader)
MAX_POINTS = 50_000_000


@dataclass(frozen=True)
class MeasuredTerrain:
    """A measured profile: ``distance_m`` (strictly increasing) and track heights in metres."""

    distance_m: np.ndarray
    left_m: np.ndarray
    right_m: np.ndarray | None = None
    name: str = "measured"
    source: str = "array"
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        x = np.asarray(self.distance_m, dtype=float)
        left = np.asarray(self.left_m, dtype=float)
        if x.ndim != 1 or left.shape != x.shape:
            raise ValueError(
                "a measured profile needs 1-D distance and height arrays of equal length, got "
                f"{x.shape} and {left.shape}"
            )
        if x.size < 16:
            raise ValueError(f"a measured profile needs at least 16 points, got {x.size}")
        arrays = [("distance", x), ("height", left)]
        if self.right_m is not None:
            right = np.asarray(self.right_m, dtype=float)
            if right.shape != x.shape:
                raise ValueError(
                    f"height_right has {right.shape} points, distance {x.shape}: one per distance"
                )
            arrays.append(("height_right", right))
        for what, arr in arrays:
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise ValueError(
                    f"measured profile: {what} is NaN or inf at point {int(bad[0])}; fill or cut "
                    "the gap before using the profile as terrain"
                )
        steps = np.diff(x)
        if np.any(steps <= 0):
            i = int(np.flatnonzero(steps <= 0)[0])
            raise ValueError(
                f"measured profile: distance must increase strictly (point {i + 1}: "
                f"{x[i + 1]!r} after {x[i]!r}); sort the file or drop repeated positions"
            )

    @property
    def length_m(self) -> float:
        """Distance covered by the profile."""
        return float(self.distance_m[-1] - self.distance_m[0])

    @property
    def n_tracks(self) -> int:
        """1 or 2 measured tracks."""
        return 1 if self.right_m is None else 2

    def on_grid(self, dx_m: float) -> tuple[np.ndarray, np.ndarray]:
        """(x, tracks (2, N)) on a uniform grid of step ``dx_m`` from the first distance.

        Heights are first put on a uniform grid at the data's median spacing (linear
        interpolation), low-passed (zero phase) at 0.8 × the simulation grid's Nyquist
        wavenumber when that grid is coarser, then interpolated onto it. A linear trend is
        removed (grades are not roughness, and the tyre model treats profiles as periodic).
        """
        x = np.asarray(self.distance_m, dtype=float)
        rows = [np.asarray(self.left_m, dtype=float)]
        rows.append(rows[0] if self.right_m is None else np.asarray(self.right_m, dtype=float))
        native = float(np.median(np.diff(x)))
        n_fine = int(math.floor((x[-1] - x[0]) / native)) + 1
        fine_x = x[0] + native * np.arange(n_fine)
        fine = np.vstack([np.interp(fine_x, x, r) for r in rows])
        cutoff = 0.8 * 0.5 / dx_m
        if cutoff < 0.5 / native and n_fine > 64:
            sos = signal.butter(4, cutoff, fs=1.0 / native, output="sos")
            fine = signal.sosfiltfilt(sos, fine, axis=1)
        n_grid = int(math.floor((fine_x[-1] - fine_x[0]) / dx_m)) + 1
        grid = fine_x[0] + dx_m * np.arange(n_grid)
        tracks = np.vstack([np.interp(grid, fine_x, r) for r in fine])
        tracks = signal.detrend(tracks, axis=1, type="linear")
        return grid, tracks

    def to_dict(self) -> dict[str, Any]:
        """Plain-type description (for run metadata)."""
        return {
            "name": self.name,
            "kind": "measured",
            "source": self.source,
            "n_points": int(np.asarray(self.distance_m).size),
            "length_m": self.length_m,
            "tracks": self.n_tracks,
            "right_track": "measured" if self.right_m is not None else "copy of the left",
        }


def _scale(units: str) -> float:
    key = str(units).strip().lower()
    if key not in LENGTH_UNITS:
        raise ValueError(f"units must be one of {sorted(LENGTH_UNITS)}, got {units!r}")
    return LENGTH_UNITS[key]


def _from_columns(
    columns: np.ndarray, source: str, name: str, scale: float, what: str
) -> MeasuredTerrain:
    if columns.ndim != 2 or columns.shape[1] not in (2, 3):
        raise ValueError(
            f"{what} must have 2 or 3 columns (distance, height[, height_right]), got shape "
            f"{columns.shape}"
        )
    right = columns[:, 2] * scale if columns.shape[1] == 3 else None
    return MeasuredTerrain(
        columns[:, 0] * scale, columns[:, 1] * scale, right, name=name, source=source
    )


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _read_csv(path: Path, scale: float, name: str) -> MeasuredTerrain:
    header: list[str] | None = None
    skip = 0
    with open(path, encoding="utf-8", errors="replace") as f:
        for _ in range(2):
            line = f.readline()
            if not line:
                break
            cells = [c.strip() for c in line.replace(";", ",").split(",")]
            if all(_is_number(c) for c in cells if c):
                break
            skip += 1
            if header is None:
                header = [c.lower() for c in cells]
    try:
        table = np.loadtxt(path, delimiter=",", skiprows=skip, ndmin=2, max_rows=MAX_POINTS)
    except ValueError as exc:
        raise ValueError(
            f"{path}: not a numeric CSV of distance,height[,height_right] after {skip} header "
            f"row(s): {exc}"
        ) from None
    if header is not None and len(header) == table.shape[1]:
        order = [_pick(header, _DISTANCE_KEYS, path), _pick(header, _LEFT_KEYS, path)]
        right = [i for i, h in enumerate(header) if h in _RIGHT_KEYS]
        if right:
            order.append(right[0])
        table = table[:, order]
    return _from_columns(table, str(path), name, scale, f"{path}")


def _pick(header: list[str], keys: tuple[str, ...], path: Path) -> int:
    for i, h in enumerate(header):
        if h in keys:
            return i
    raise ValueError(f"{path}: no column named one of {list(keys)} in the header {header}")


def _read_npz(path: Path, scale: float, name: str) -> MeasuredTerrain:
    with np.load(path, allow_pickle=False) as data:
        keys = set(data.files)
        x_key = next((k for k in _DISTANCE_KEYS if k in keys), None)
        z_key = next((k for k in _LEFT_KEYS if k in keys), None)
        if x_key is None or z_key is None:
            raise ValueError(
                f"{path}: an NPZ profile needs arrays 'distance' and 'height' (or "
                f"'height_left'); it holds {sorted(keys)}"
            )
        r_key = next((k for k in _RIGHT_KEYS if k in keys), None)
        arrays = [np.asarray(data[k]) for k in (x_key, z_key) + ((r_key,) if r_key else ())]
    for a in arrays:
        if a.dtype.kind not in "biuf":
            raise ValueError(f"{path}: profile arrays must be numeric, got dtype {a.dtype}")
    x, left = arrays[0].astype(float) * scale, arrays[1].astype(float) * scale
    right = arrays[2].astype(float) * scale if len(arrays) == 3 else None
    return MeasuredTerrain(x, left, right, name=name, source=str(path))


def load_measured_terrain(
    source: str | os.PathLike[str] | np.ndarray,
    *,
    units: str = "m",
    name: str | None = None,
) -> MeasuredTerrain:
    """A measured profile from a CSV/NPZ file or an array (N, 2|3) of distance, height[s].

    ``units`` applies to distances and heights alike ("m", "mm", "cm").
    """
    scale = _scale(units)
    if isinstance(source, np.ndarray):
        arr = np.asarray(source)
        if arr.dtype.kind not in "biuf":
            raise TypeError(f"a terrain array must be numeric, got dtype {arr.dtype}")
        if arr.ndim == 2 and arr.shape[0] in (2, 3) and arr.shape[1] > 3:
            arr = arr.T  # rows distance, height[, height_right]
        return _from_columns(arr.astype(float), "array", name or "measured", scale, "array")
    if not isinstance(source, (str, os.PathLike)):
        raise TypeError(
            "terrain must be a TerrainSpec, a MeasuredTerrain, an array of distance/height or "
            f"a CSV/NPZ path, got {type(source).__name__}"
        )
    path = Path(source)
    if not path.is_file():
        raise FileNotFoundError(f"measured terrain file {path} does not exist")
    label = name or path.stem
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return _read_npz(path, scale, label)
    if suffix in (".csv", ".txt"):
        return _read_csv(path, scale, label)
    raise ValueError(f"{path}: measured terrain must be a .csv or .npz file, got '{suffix}'")


def as_measured_terrain(terrain: Any) -> MeasuredTerrain | None:
    """``terrain`` as a MeasuredTerrain if it is one, an array or a path; None otherwise."""
    if isinstance(terrain, MeasuredTerrain):
        return terrain
    if isinstance(terrain, (np.ndarray, str, os.PathLike)):
        return load_measured_terrain(terrain)
    return None
