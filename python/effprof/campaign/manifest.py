"""Campaign manifests: which runs to process, with the metadata to carry into the results.

A manifest is a CSV file with a header row. Its column ``run`` holds the path of each run
description (TOML) or data file, relative to the manifest (absolute paths and URLs work too);
every other column is metadata (field, speed_kmh, tyre_pressure_kpa, repeat, ...) copied as
text into the campaign table. A list of run paths on the command line is a manifest without
metadata.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from effprof.campaign.inputs import is_url, join
from effprof.campaign.table import RESERVED_COLUMNS

__all__ = ["Manifest", "ManifestError", "RunSpec", "is_manifest", "manifest_from_paths"]


class ManifestError(ValueError):
    """The manifest cannot be used (the message names the line and the fix)."""


@dataclass(frozen=True)
class RunSpec:
    """One manifest row: ``run`` as written, where it resolves to, and its metadata."""

    row: int  # 0-based position in the manifest
    run: str
    location: str  # absolute local path or URL
    metadata: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Manifest:
    """The runs of a campaign in manifest order, and the names of the metadata columns."""

    source: str
    metadata_columns: tuple[str, ...]
    runs: tuple[RunSpec, ...]


def _locate(base: str | None, run: str) -> str:
    if is_url(run):
        return run
    if base is None:
        return os.path.abspath(os.path.expanduser(run))
    resolved = join(base, run)
    return resolved if is_url(resolved) else os.path.abspath(resolved)


def is_manifest(path: str) -> bool:
    """True for a ``.csv`` file whose header row has a ``run`` column (a data CSV has none)."""
    if not path.lower().endswith(".csv"):
        return False
    try:
        header = _read_text(path).partition("\n")[0]
    except (OSError, UnicodeDecodeError, ManifestError):
        return False
    names = next(csv.reader([header]), [])
    return "run" in [name.strip() for name in names]


def _read_text(path: str) -> str:
    if is_url(path):
        from effprof.campaign.inputs import _open

        with _open(path) as handle:
            return handle.read().decode("utf-8-sig")
    return Path(path).read_text(encoding="utf-8-sig")


def read_manifest(path: str | os.PathLike[str]) -> Manifest:
    """Read a manifest CSV; raises :class:`ManifestError` naming the problem."""
    source = os.fspath(path)
    try:
        text = _read_text(source)
    except FileNotFoundError:
        raise ManifestError(f"manifest {source!r} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ManifestError(f"cannot read manifest {source!r}: {exc}") from None
    rows = list(csv.reader(io.StringIO(text)))
    while rows and not any(cell.strip() for cell in rows[-1]):
        rows.pop()
    if not rows:
        raise ManifestError(f"manifest {source!r} is empty; it needs a header row with 'run'")
    header = [name.strip() for name in rows[0]]
    if "run" not in header:
        raise ManifestError(
            f"manifest {source!r} has no 'run' column (header: {', '.join(header)}); the column "
            "'run' must hold each run's TOML path relative to the manifest"
        )
    seen = set()
    for name in header:
        if not name:
            raise ManifestError(f"manifest {source!r}: a header cell is empty; name every column")
        if name in seen:
            raise ManifestError(f"manifest {source!r}: column {name!r} appears twice")
        seen.add(name)
    metadata = tuple(name for name in header if name != "run")
    clash = sorted(set(metadata) & RESERVED_COLUMNS)
    if clash:
        raise ManifestError(
            f"manifest {source!r}: metadata column(s) {', '.join(clash)} collide with result "
            "columns of the campaign table; rename them"
        )
    base = source if is_url(source) else os.path.abspath(source)
    specs: list[RunSpec] = []
    for line, cells in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in cells):
            continue
        if len(cells) != len(header):
            raise ManifestError(
                f"manifest {source!r} line {line}: {len(cells)} cells, the header has {len(header)}"
            )
        values = dict(zip(header, cells, strict=True))
        run = values.pop("run").strip()
        if not run:
            raise ManifestError(f"manifest {source!r} line {line}: the 'run' cell is empty")
        specs.append(RunSpec(len(specs), run, _locate(base, run), values))
    if not specs:
        raise ManifestError(f"manifest {source!r} lists no runs")
    return Manifest(source, metadata, tuple(specs))


def manifest_from_paths(paths: Sequence[str]) -> Manifest:
    """The manifest of runs given as paths (relative to the working folder) or URLs."""
    specs = tuple(RunSpec(i, p, _locate(None, p), {}) for i, p in enumerate(paths))
    if not specs:
        raise ManifestError("no runs given")
    return Manifest("command line", (), specs)
