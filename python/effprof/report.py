"""Writing an Estimate to an output directory (profiles CSV/NPZ, report JSON, figures), atomically.

The directory is built under a temporary sibling name and renamed into place only when complete;
an existing output directory is replaced only after the new one is finished, so a failure
mid-write leaves the previous output untouched. The output-folder contract of
:mod:`effprof._atomic` applies: an existing folder is replaced only when it is empty or an earlier
effprof output, never when it holds the run's input files.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from effprof._atomic import atomic_directory, check_output_folder
from effprof.serialize import dumps, to_jsonable
from effprof.tables import format_number, format_table, roughness_table

__all__ = [
    "check_output",
    "format_summary",
    "input_files",
    "roughness_comparison",
    "to_jsonable",
    "write_outputs",
]


def _write_profiles_csv(path: Path, est: Any) -> None:
    cols = [("distance_m", est.distance_m), ("left_m", est.left_m), ("right_m", est.right_m)]
    data = np.column_stack([c for _, c in cols])
    header = ",".join(name for name, _ in cols)
    np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.9g")


def _write_profiles_npz(path: Path | BinaryIO, est: Any) -> None:
    arrays = {
        "distance_m": est.distance_m,
        "left_m": est.left_m,
        "right_m": est.right_m,
        "displacements": est.displacements,
        "channel_names": np.array(est.channel_names),
    }
    for prefix, d in (("reference", est.reference), ("truth", est.truth)):
        for role, y in (d or {}).items():
            arrays[f"{prefix}_{role}_m"] = y
    if est.separation is not None:
        arrays["sources"] = est.separation["sources"]
        arrays["mixing"] = est.separation["mixing"]
    for key, r in est.roughness.items():
        arrays[f"psd_{key}_n_cpm"] = r.n_cpm
        arrays[f"psd_{key}_m3"] = r.psd_m3
    np.savez(path, **arrays)


def write_outputs(
    estimate: Any,
    out_dir: str | os.PathLike[str],
    *,
    figures: bool = True,
    formats: tuple[str, ...] = ("png", "svg"),
    inputs: Sequence[str | os.PathLike[str]] | None = None,
    exports: tuple[str, ...] = (),
) -> dict[str, Any]:
    """Write OUT/profiles.csv, OUT/profiles.npz, OUT/report.json and OUT/figures/*, plus the
    ``exports`` named (see :data:`effprof.export.EXPORTS`: ``crg``, ``mat``, ``psd``, ``parquet``).

    Returns the report dict that was written (with the ``figures`` entry filled in: a list of
    paths relative to OUT, or ``{"skipped": reason}``). Raises
    :class:`effprof._atomic.OutputRefused` (a ValueError) when ``out_dir`` exists and is neither
    empty nor an earlier effprof output, is a file, or holds one of ``inputs`` (default: the
    run's data file and description, see :func:`input_files`).
    """
    if inputs is None:
        inputs = input_files(estimate)
    with atomic_directory(out_dir, inputs=inputs, kind="estimate") as tmp:
        _write_profiles_csv(tmp / "profiles.csv", estimate)
        _write_profiles_npz(tmp / "profiles.npz", estimate)
        report = dict(estimate.report)
        if exports:  # OpenCRG, MATLAB, PSD table, Parquet (effprof.export)
            from effprof.export import write_exports

            report["exports"] = write_exports(estimate, tmp, exports)
        if figures:
            report["figures"] = _write_figures(estimate, tmp / "figures", tuple(formats), tmp)
        else:
            report["figures"] = {"skipped": "figures not requested"}
        with open(tmp / "report.json", "w", encoding="utf-8") as fh:
            fh.write(dumps(report))
    estimate.report["figures"] = report["figures"]
    return report


def input_files(estimate: Any) -> tuple[str, ...]:
    """The files an estimate was read from (data file, run description), as far as known."""
    meta = getattr(getattr(estimate, "run", None), "meta", None) or {}
    if meta.get("format") == "memory":  # arrays given in memory: no file behind "file"
        return (meta["toml"],) if meta.get("toml") else ()
    found = [meta.get("file"), meta.get("toml"), (estimate.report.get("run") or {}).get("file")]
    return tuple(dict.fromkeys(str(p) for p in found if p))


def check_output(out_dir: str | os.PathLike[str], inputs: Any = ()) -> None:
    """Refuse early (before estimating) an ``out_dir`` that :func:`write_outputs` would refuse."""
    check_output_folder(out_dir, inputs=inputs)


def _write_figures(estimate: Any, fig_dir: Path, formats: tuple[str, ...], root: Path) -> Any:
    try:
        from effprof.plots import write_figures
    except ImportError as exc:
        return {"skipped": f"effprof.plots unavailable: {exc}"}
    fig_dir.mkdir()
    try:
        paths = write_figures(estimate, fig_dir, formats=formats)
    except ImportError as exc:  # PlotsUnavailable subclasses ImportError
        shutil.rmtree(fig_dir, ignore_errors=True)
        return {"skipped": str(exc)}
    return [str(Path(p).resolve().relative_to(root.resolve())) for p in paths]


def format_summary(estimate: Any) -> str:
    """A printed summary: method, roughness table, validation (when present), warnings."""
    lines = [f"run {estimate.run_name}: method {estimate.method}"]
    lines.append(roughness_table(estimate.roughness))
    band = estimate.config.psd_band_cpm
    lines.append(f"(fit band {band[0]:g}-{band[1]:g} cycles/m; RMS in the analysis band)")
    val = estimate.validation or {}
    rows = [(k, v) for k, v in val.items() if k in ("left", "right")]
    rows += [(f"truth {k}", v) for k, v in (val.get("truth") or {}).items()]
    if rows:
        body = [
            [
                k,
                format_number(v["rmse_m"], 2, 1e3),
                format_number(v["ef_percent"], 2),
                str(v["ef_excluded"]),
                format_number(v["nrmse"], 3),
                format_number(v["correlation"], 3),
                format_number(v["lag_m"], 2),
            ]
            for k, v in rows
        ]
        headers = ["vs", "RMSE mm", "E_f %", "excl.", "nRMSE", "corr", "lag m"]
        lines.append(format_table(headers, body, align="lrrrrrr"))
    for w in estimate.report.get("warnings", []):
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def roughness_comparison(estimate: Any) -> str:
    """Original (profiler) vs effective comparison of RMS, C and W (paper's grass-field table)."""
    return roughness_table(
        estimate.roughness, profiles=(("reference", "original"), ("", "effective"))
    )
