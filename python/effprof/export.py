"""An :class:`~effprof.pipeline.Estimate` in the formats other tools read.

* :func:`to_dataframe` / :func:`to_xarray`: labelled tables (pandas / xarray, optional extra
  ``effprof[dataframe]``) of the profiles over distance;
* :func:`psd_table`: the displacement PSD per track with its power-law fit, as columns;
* :func:`write_crg`: ASAM OpenCRG road surface (``.crg``) for vehicle-dynamics simulators;
* :func:`write_mat`: MATLAB ``.mat`` (SciPy);
* :func:`write_parquet`: Apache Parquet (optional extra ``effprof[parquet]``, pyarrow);
* :func:`save`: one of these chosen by the file extension;
* :func:`write_exports`: the ``--export`` files inside an output folder being built.

OpenCRG file written here (format rules of the ASAM OpenCRG 1.x file format): 80-character
header records (at most 72 used); a ``$CT`` comment block; a ``$ROAD_CRG`` block with the
straight reference line (``REFERENCE_LINE_START_U``, ``REFERENCE_LINE_END_U``,
``REFERENCE_LINE_INCREMENT``: u is the distance travelled in metres); a ``$KD_DEFINITION`` block
with format code ``#:KDBI`` (binary, big-endian IEEE double, cross sections one after the
other), the independent ``U:reference line u,m,START,INCREMENT`` and one ``D:long section at v =
V,m`` per wheel track, ascending in v (v is lateral, positive to the left: the right track at
``-track/2``, the left at ``+track/2``); each block closed by a ``$`` line, the header ended
by a line of ``$``; then the data. The payload must fill whole 80-byte records, and a padded
tail would read back as extra cross sections, so the grid is cut to a multiple of five cross
sections (at most four points, 8 cm at the default step, are left out; the header says so).
"""

from __future__ import annotations

import io
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "EXPORTS",
    "psd_table",
    "save",
    "to_dataframe",
    "to_xarray",
    "write_crg",
    "write_exports",
    "write_mat",
    "write_parquet",
    "write_psd_csv",
]

#: ``--export`` names and the file each writes inside the output folder
EXPORTS = {
    "crg": "profile.crg",
    "mat": "profiles.mat",
    "psd": "psd.csv",
    "parquet": "profiles.parquet",
}

_CRG_RECORD = 80
_CRG_HEADER_WIDTH = 72
_CRG_VALUE = np.dtype(">f8")


class MissingExtraError(ImportError):
    """An optional dependency of an export is not installed (the message names the extra)."""


def _require(module: str, extra: str, what: str) -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(
            f"{what} needs {module.split('.')[0]}, which is not installed: "
            f"pip install 'effprof[{extra}]'"
        ) from exc


def _columns(estimate: Any) -> dict[str, np.ndarray]:
    """The profiles on the distance grid, by column name (metres)."""
    n = np.asarray(estimate.distance_m).size
    columns = {
        "left_m": np.asarray(estimate.left_m, dtype=float),
        "right_m": np.asarray(estimate.right_m, dtype=float),
    }
    for prefix, profiles in (("reference", estimate.reference), ("truth", estimate.truth)):
        for role, y in (profiles or {}).items():
            columns[f"{prefix}_{role}_m"] = np.asarray(y, dtype=float)[:n]
    return columns


_DESCRIPTIONS = {
    "left_m": "effective profile height, left wheel track (estimated)",
    "right_m": "effective profile height, right wheel track (estimated)",
    "reference_left_m": "measured profile height, left track (profiler)",
    "reference_right_m": "measured profile height, right track (profiler)",
    "truth_left_m": "true effective profile height, left track (simulation)",
    "truth_right_m": "true effective profile height, right track (simulation)",
}


def _attrs(estimate: Any) -> dict[str, Any]:
    from effprof import __version__

    cfg = estimate.config
    return {
        "run": str(estimate.run_name),
        "method": str(estimate.method),
        "dx_m": float(cfg.dx_m),
        "band_cpm": [float(b) for b in cfg.band_cpm],
        "effprof_version": __version__,
    }


def to_dataframe(estimate: Any) -> Any:
    """The profiles as a pandas DataFrame indexed by ``distance_m`` (metres, columns
    ``left_m``, ``right_m`` and, when present, ``reference_*_m``/``truth_*_m``); run name,
    method, grid step and band in ``DataFrame.attrs``."""
    pd = _require("pandas", "dataframe", "Estimate.to_dataframe()")
    index = pd.Index(np.asarray(estimate.distance_m, dtype=float), name="distance_m")
    frame = pd.DataFrame(_columns(estimate), index=index)
    frame.attrs.update(_attrs(estimate))
    return frame


def to_xarray(estimate: Any) -> Any:
    """The profiles and PSDs as an xarray Dataset: profiles over coordinate ``distance_m``,
    each PSD over its own ``n_cpm_<profile>`` coordinate with the fit ``C n^-W`` beside it;
    units and descriptions in the attributes, roughness statistics in each PSD's attributes."""
    xr = _require("xarray", "dataframe", "Estimate.to_xarray()")
    distance = np.asarray(estimate.distance_m, dtype=float)
    data_vars: dict[str, Any] = {}
    for name, values in _columns(estimate).items():
        data_vars[name] = xr.Variable(
            "distance_m", values, attrs={"units": "m", "long_name": _DESCRIPTIONS.get(name, name)}
        )
    coords: dict[str, Any] = {
        "distance_m": xr.Variable(
            "distance_m", distance, attrs={"units": "m", "long_name": "distance travelled"}
        )
    }
    grids = [np.asarray(stats.n_cpm, dtype=float) for stats in estimate.roughness.values()]
    shared = all(g.shape == grids[0].shape and np.array_equal(g, grids[0]) for g in grids)
    for key, stats in estimate.roughness.items():
        # one n_cpm axis when the spectra share it (they do when they share the grid)
        dim = "n_cpm" if shared else f"n_cpm_{key}"
        n = np.asarray(stats.n_cpm, dtype=float)
        coords[dim] = xr.Variable(
            dim, n, attrs={"units": "cycles/m", "long_name": "spatial frequency"}
        )
        summary: dict[str, Any] = {
            k: v
            for k, v in stats.to_dict(include_spectrum=False).items()
            if isinstance(v, (int, float, str)) and not isinstance(v, bool)
        }
        summary["band_cpm"] = [float(b) for b in stats.band_cpm]
        data_vars[f"psd_{key}_m3"] = xr.Variable(
            dim,
            np.asarray(stats.psd_m3, dtype=float),
            attrs={"units": "m^3", "long_name": f"displacement PSD G(n), {key}", **summary},
        )
        data_vars[f"psd_fit_{key}_m3"] = xr.Variable(
            dim,
            _fit_line(stats, n),
            attrs={"units": "m^3", "long_name": f"fit C n^-W over the fit band, {key}"},
        )
    return xr.Dataset(data_vars, coords=coords, attrs=_attrs(estimate))


def _fit_line(stats: Any, n: np.ndarray) -> np.ndarray:
    lo, hi = stats.band_cpm
    with np.errstate(divide="ignore", invalid="ignore"):
        line = stats.C_m3 * np.where(n > 0, n, np.nan) ** (-stats.W)
    return np.where((n >= lo) & (n <= hi), line, np.nan)


def psd_table(estimate: Any) -> dict[str, np.ndarray]:
    """The PSD per profile as columns: ``n_cpm``, ``G_<profile>_m3``, ``fit_<profile>_m3``
    (``C n^-W`` inside that profile's fit band, NaN outside) and ``in_fit_band``.

    All profiles of an estimate share one grid, so one ``n_cpm`` column serves them all.
    """
    stats = estimate.roughness
    keys = list(stats)
    n = np.asarray(stats[keys[0]].n_cpm, dtype=float)
    table: dict[str, np.ndarray] = {"n_cpm": n}
    for key in keys:
        if not np.array_equal(np.asarray(stats[key].n_cpm, dtype=float), n):
            raise ValueError(f"the PSD of {key!r} has another frequency grid than {keys[0]!r}")
        table[f"G_{key}_m3"] = np.asarray(stats[key].psd_m3, dtype=float)
        table[f"fit_{key}_m3"] = _fit_line(stats[key], n)
    lo, hi = stats[keys[0]].band_cpm
    table["in_fit_band"] = ((n >= lo) & (n <= hi)).astype(np.int8)
    return table


def _psd_csv_text(estimate: Any) -> str:
    table = psd_table(estimate)
    names = list(table)
    buffer = io.StringIO()
    data = np.column_stack([table[name].astype(float) for name in names])
    np.savetxt(buffer, data, delimiter=",", header=",".join(names), comments="", fmt="%.9g")
    # the fit parameters, one line per profile, after a blank line would break CSV readers:
    # they are in report.json (roughness.*) and in psd_fit.csv
    return buffer.getvalue().replace("nan", "")


def _psd_fit_csv_text(estimate: Any) -> str:
    lines = ["profile,C_m3,W,r2,fit_band_low_cpm,fit_band_high_cpm,iso_class,Gd_n0_m3,rms_m"]
    for key, r in estimate.roughness.items():
        lines.append(
            f"{key},{r.C_m3:.9g},{r.W:.9g},{r.r2:.9g},{r.band_cpm[0]:g},{r.band_cpm[1]:g},"
            f"{r.iso_class},{r.Gd_n0_m3:.9g},{r.rms_m:.9g}"
        )
    return "\n".join(lines) + "\n"


def write_psd_csv(estimate: Any, path: str | os.PathLike[str]) -> list[Path]:
    """Write ``path`` (the :func:`psd_table` columns; empty cells outside a fit band) and
    ``<stem>_fit.csv`` beside it (C, W, R², band, ISO class per profile); returns both."""
    path = Path(path)
    fit_path = path.with_name(f"{path.stem}_fit.csv")
    _check_target(path, "psd.csv", estimate)
    _check_target(fit_path, "psd_fit.csv", estimate)
    path.write_text(_psd_csv_text(estimate), encoding="utf-8")
    fit_path.write_text(_psd_fit_csv_text(estimate), encoding="utf-8")
    return [path, fit_path]


def _vehicle(estimate_or_run: Any) -> dict[str, Any]:
    vehicle = getattr(estimate_or_run, "vehicle", None)
    if vehicle is None:
        vehicle = getattr(getattr(estimate_or_run, "run", None), "vehicle", None)
    return dict(vehicle or {})


def _track_width(estimate: Any, track_width_m: float | None) -> float:
    if track_width_m is None:
        track_width_m = _vehicle(estimate).get("track_width_m")
    if track_width_m is None:
        raise ValueError(
            "the OpenCRG export places the two profiles at ± track/2 and needs the front track "
            "width: set track_width_m = ... (metres) in the run description's [vehicle] section "
            "(or pass track_width_m= to write_crg)"
        )
    width = float(track_width_m)
    if not (np.isfinite(width) and 0.3 <= width <= 5.0):
        raise ValueError(
            f"track_width_m = {track_width_m!r} m is not a vehicle track width (0.3-5 m); "
            "give it in metres"
        )
    return width


def _crg_header(estimate: Any, u0: float, du: float, n: int, half: float, cut: int) -> bytes:
    from effprof import __version__

    band = estimate.config.band_cpm
    comment = [
        f"effprof {__version__}: effective terrain profile, run {estimate.run_name}",
        f"method {estimate.method}; band {band[0]:g}-{band[1]:g} cycles/m; heights in m",
        "u: distance travelled (m); v: lateral, positive left;",
        f"long sections: right track at v = {-half:.4f}, left at v = {half:.4f}",
    ]
    if cut:
        comment.append(f"last {cut} grid point(s) left out: payload in whole 80-byte records")
    lines = ["$CT", *comment, "$", "$ROAD_CRG"]
    lines += [
        f"REFERENCE_LINE_START_U   = {u0:.10g}",
        f"REFERENCE_LINE_END_U     = {u0 + (n - 1) * du:.10g}",
        f"REFERENCE_LINE_INCREMENT = {du:.10g}",
        "$",
        "$KD_DEFINITION",
        "#:KDBI",
        f"U:reference line u,m,{u0:.10g},{du:.10g}",
        f"D:long section at v = {-half:.4f},m",
        f"D:long section at v = {half:.4f},m",
        "$",
        "$" * _CRG_HEADER_WIDTH,
    ]
    out = []
    for line in lines:
        if len(line) > _CRG_HEADER_WIDTH:  # pragma: no cover - names are short
            line = line[:_CRG_HEADER_WIDTH]
        out.append(line.encode("ascii", "replace") + b"\n")
    return b"".join(out)


def crg_bytes(estimate: Any, track_width_m: float | None = None) -> bytes:
    """The OpenCRG file content of :func:`write_crg`."""
    half = _track_width(estimate, track_width_m) / 2
    distance = np.asarray(estimate.distance_m, dtype=float)
    per_record = _CRG_RECORD // (2 * _CRG_VALUE.itemsize)  # cross sections per 80-byte record
    n = (distance.size // per_record) * per_record
    if n < 2 * per_record:
        raise ValueError(f"the profile has only {distance.size} points; too short for OpenCRG")
    cut = distance.size - n
    du = float(estimate.config.dx_m)
    u0 = float(distance[0])
    grid = np.empty((n, 2), dtype=_CRG_VALUE)
    grid[:, 0] = np.asarray(estimate.right_m, dtype=float)[:n]  # v = -track/2
    grid[:, 1] = np.asarray(estimate.left_m, dtype=float)[:n]  # v = +track/2
    # readers skip line breaks after the header: the payload must not start with one (a
    # height below 1e-200 m, whose first big-endian byte could be 0x0A, is written as 0)
    grid[np.abs(grid) < 1e-200] = 0.0
    return _crg_header(estimate, u0, du, n, half, cut) + grid.tobytes()


def write_crg(
    estimate: Any, path: str | os.PathLike[str], *, track_width_m: float | None = None
) -> Path:
    """Write the two effective profiles as an OpenCRG road surface (module docstring).

    ``track_width_m``: distance between the wheel tracks (default: the run's ``[vehicle]
    track_width_m``; an error names it when neither is given). An existing file is replaced
    only when effprof wrote it (the output contract of :mod:`effprof._atomic`).
    """
    path = Path(path)
    content = crg_bytes(estimate, track_width_m)
    _check_target(path, ".crg", estimate)
    path.write_bytes(content)
    return path


def write_mat(estimate: Any, path: str | os.PathLike[str]) -> Path:
    """Write a MATLAB ``.mat`` (v5, compressed): ``distance_m`` and the profile columns as
    column vectors, the PSDs (``psd_<profile>_n_cpm``, ``psd_<profile>_m3``), and a struct
    ``roughness`` and the strings ``run``, ``method``, ``effprof_version``."""
    from scipy.io import savemat

    data: dict[str, Any] = {"distance_m": np.asarray(estimate.distance_m, dtype=float)}
    data.update(_columns(estimate))
    roughness = {}
    for key, stats in estimate.roughness.items():
        data[f"psd_{key}_n_cpm"] = np.asarray(stats.n_cpm, dtype=float)
        data[f"psd_{key}_m3"] = np.asarray(stats.psd_m3, dtype=float)
        roughness[key] = {
            "C_m3": float(stats.C_m3),
            "W": float(stats.W),
            "r2": float(stats.r2),
            "rms_m": float(stats.rms_m),
            "Gd_n0_m3": float(stats.Gd_n0_m3),
            "iso_class": str(stats.iso_class),
            "band_cpm": np.asarray(stats.band_cpm, dtype=float),
        }
    data["roughness"] = roughness
    attrs = _attrs(estimate)
    data.update({k: attrs[k] for k in ("run", "method", "effprof_version", "dx_m")})
    data["band_cpm"] = np.asarray(attrs["band_cpm"], dtype=float)
    path = Path(path)
    _check_target(path, ".mat", estimate)
    with open(path, "wb") as handle:
        savemat(handle, data, do_compression=True, oned_as="column")
    return path


def write_parquet(estimate: Any, path: str | os.PathLike[str]) -> Path:
    """Write the profiles as Apache Parquet (``distance_m`` and the profile columns, float64;
    run name, method, grid step and band in the schema metadata). Needs ``effprof[parquet]``."""
    import json

    pa = _require("pyarrow", "parquet", "the Parquet export")
    pq = _require("pyarrow.parquet", "parquet", "the Parquet export")
    columns = {"distance_m": np.asarray(estimate.distance_m, dtype=float), **_columns(estimate)}
    table = pa.table(columns)
    metadata = {b"effprof": json.dumps(_attrs(estimate)).encode("utf-8")}
    table = table.replace_schema_metadata(metadata)
    path = Path(path)
    _check_target(path, ".parquet", estimate)
    pq.write_table(table, path)
    return path


def _profiles_csv(estimate: Any, path: Path) -> Path:
    columns = {"distance_m": np.asarray(estimate.distance_m, dtype=float), **_columns(estimate)}
    data = np.column_stack(list(columns.values()))
    np.savetxt(path, data, delimiter=",", header=",".join(columns), comments="", fmt="%.9g")
    return path


def save(estimate: Any, path: str | os.PathLike[str], **options: Any) -> Path:
    """Write ``estimate`` to ``path`` in the format its extension names: ``.csv`` (profiles),
    ``.npz``, ``.mat``, ``.crg`` (OpenCRG; ``track_width_m=`` option), ``.parquet``, ``.nc``
    (netCDF via xarray) or ``.json`` (the report). Written under a temporary name and renamed
    into place, so ``path`` is complete or untouched. An existing file is replaced only when
    effprof wrote it, never when it is the run's input (:mod:`effprof._atomic`); a folder is
    never replaced."""
    import tempfile

    path = Path(path)
    suffix = path.suffix.lower()
    writers = {
        ".csv": lambda p: _profiles_csv(estimate, p),
        ".npz": lambda p: _npz(estimate, p),
        ".mat": lambda p: write_mat(estimate, p),
        ".crg": lambda p: write_crg(estimate, p, **options),
        ".parquet": lambda p: write_parquet(estimate, p),
        ".nc": lambda p: to_xarray(estimate).to_netcdf(p),
        ".json": lambda p: _report_json(estimate, p),
    }
    if suffix not in writers:
        raise ValueError(
            f"cannot tell the format of {path.name!r} from its extension; use one of "
            + ", ".join(sorted(writers))
        )
    if options and suffix != ".crg":
        raise TypeError(f"unexpected options {sorted(options)} for a {suffix} file")
    if path.is_dir():
        raise ValueError(
            f"{path} is a folder; give a file name such as {path / 'profiles'}{suffix}"
        )
    _check_target(path, suffix, estimate)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent or ".")
    os.close(fd)
    staged = Path(name)
    try:
        writers[suffix](staged)
        os.chmod(staged, 0o666 & ~_umask())
        os.replace(staged, path)
    except BaseException:
        staged.unlink(missing_ok=True)
        raise
    return path


def _is_effprof_mat(path: Path) -> bool:
    from scipy.io import whosmat

    try:
        return any(name == "effprof_version" for name, _, _ in whosmat(path))
    except Exception:  # noqa: BLE001 - unreadable: not a file effprof wrote
        return False


# how each kind of export file effprof writes can be recognised (its replacement is allowed)
_SIGNATURES: dict[str, Any] = {
    ".csv": b"distance_m,",
    ".npz": b"distance_m.npy",
    ".mat": _is_effprof_mat,
    ".crg": b"effprof",
    ".parquet": b"effprof",
    ".nc": b"effprof_version",
    ".json": b'"effprof_version"',
    "psd.csv": b"n_cpm,",
    "psd_fit.csv": b"profile,C_m3,W",
}


def _check_target(path: Path, kind: str, estimate: Any) -> None:
    """The output contract for one export file (raises effprof._atomic.OutputRefused)."""
    from effprof._atomic import check_output_file
    from effprof.report import input_files

    check_output_file(path, inputs=input_files(estimate), signature=_SIGNATURES[kind])


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _npz(estimate: Any, path: Path) -> Path:
    from effprof.report import _write_profiles_npz

    with open(path, "wb") as handle:
        _write_profiles_npz(handle, estimate)
    return path


def _report_json(estimate: Any, path: Path) -> Path:
    from effprof.serialize import dumps

    path.write_text(dumps(estimate.report), "utf-8")
    return path


def parse_exports(text: str | Iterable[str] | None) -> tuple[str, ...]:
    """``"crg,mat"`` (or a list of names) -> ``("crg", "mat")``, unknown names an error."""
    if text is None:
        return ()
    items = text.split(",") if isinstance(text, str) else [str(t) for t in text]
    names = tuple(dict.fromkeys(item.strip().lower() for item in items if item.strip()))
    unknown = [name for name in names if name not in EXPORTS]
    if unknown:
        raise ValueError(
            f"unknown export(s) {', '.join(map(repr, unknown))}; choose from " + ", ".join(EXPORTS)
        )
    return names


def check_exports(estimate_or_run: Any, names: Iterable[str]) -> None:
    """Fail early, before any work, when an export cannot be written (missing extra, no
    track width for OpenCRG)."""
    for name in names:
        if name == "parquet":
            _require("pyarrow.parquet", "parquet", "the Parquet export")
        if name == "crg":
            _track_width(estimate_or_run, None)


def write_exports(estimate: Any, folder: str | os.PathLike[str], names: Iterable[str]) -> list[str]:
    """Write the named exports (:data:`EXPORTS`) into ``folder``; returns the file names."""
    folder = Path(folder)
    written: list[str] = []
    for name in parse_exports(list(names)):
        target = folder / EXPORTS[name]
        if name == "crg":
            write_crg(estimate, target)
        elif name == "mat":
            write_mat(estimate, target)
        elif name == "psd":
            written += [p.name for p in write_psd_csv(estimate, target)]
            continue
        else:
            write_parquet(estimate, target)
        written.append(target.name)
    return written
