"""The input files of a run, wherever they are: a local path or a URL that fsspec can open.

A run is a TOML run description plus the data file its ``[run] file`` names (relative to the
TOML), or a bare data file described by overrides. :func:`fingerprint` hashes the bytes of both,
so a campaign knows whether a stored result is still current; :func:`local_copy` gives a worker
local files to read, downloading them first when the run lives behind a URL
(``s3://``, ``gcs://``, ``http://``, ``file://``... through ``fsspec``, in ``effprof[dask]``).
"""

from __future__ import annotations

import hashlib
import os
import posixpath
import shutil
import sys
import tempfile
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any, cast

__all__ = ["data_location", "fingerprint", "is_url", "join", "local_copy", "run_name"]

_CHUNK = 1 << 20


def is_url(location: str) -> bool:
    """True for ``protocol://...`` locations (local paths, also Windows ones, are not URLs)."""
    head, sep, _ = location.partition("://")
    return bool(sep) and len(head) > 1 and head.replace("+", "").replace("-", "").isalnum()


def join(base: str, relative: str) -> str:
    """``relative`` (a path or URL) resolved against the folder of ``base`` (a path or URL)."""
    if is_url(relative) or os.path.isabs(relative):
        return relative
    if is_url(base):
        protocol, _, rest = base.partition("://")
        return (
            f"{protocol}://{posixpath.normpath(posixpath.join(posixpath.dirname(rest), relative))}"
        )
    return os.path.normpath(os.path.join(os.path.dirname(base), os.path.expanduser(relative)))


@contextmanager
def _open(location: str) -> Iterator[IO[bytes]]:
    if not is_url(location):
        with open(os.path.expanduser(location), "rb") as handle:
            yield handle
        return
    try:
        import fsspec
    except ImportError as exc:
        raise OSError(
            f"{location}: reading runs from URLs needs fsspec: pip install 'effprof[dask]'"
        ) from exc
    with fsspec.open(location, "rb") as handle:
        yield handle


def _toml_loads(data: bytes, location: str) -> dict[str, Any]:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10 only
        import tomli as tomllib
    try:
        return cast("dict[str, Any]", tomllib.loads(data.decode("utf-8")))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{location} is not valid TOML: {exc}") from exc


def data_location(location: str, overrides: Mapping[str, Any] | None = None) -> str | None:
    """Where the data file of the run at ``location`` is (None when the description names none).

    An override ``file`` wins (as typed); a bare data file is its own data.
    """
    overrides = overrides or {}
    if overrides.get("file"):
        return str(overrides["file"])
    if not location.lower().endswith(".toml"):
        return location
    with _open(location) as handle:
        description = _toml_loads(handle.read(), location)
    run = description.get("run")
    name = run.get("file") if isinstance(run, dict) else None
    return join(location, name) if isinstance(name, str) and name else None


def fingerprint(location: str, overrides: Mapping[str, Any] | None = None) -> str:
    """SHA-256 over the bytes of the run description and of the data file it names.

    Files that cannot be read enter as their error text, so the fingerprint exists for every
    run (failed runs are retried regardless).
    """
    digest = hashlib.sha256()
    files = [location]
    try:
        data = data_location(location, overrides)
    except (OSError, ValueError) as exc:
        data = None
        digest.update(f"unreadable description: {exc}".encode())
    if data is not None and data != location:
        files.append(data)
    for path in files:
        digest.update(b"\0file\0" + path.encode())
        try:
            with _open(path) as handle:
                while chunk := handle.read(_CHUNK):
                    digest.update(chunk)
        except OSError as exc:
            digest.update(f"\0unreadable: {exc}".encode())
    return digest.hexdigest()


@contextmanager
def local_copy(
    location: str, overrides: Mapping[str, Any] | None = None
) -> Iterator[tuple[Path, dict[str, Any]]]:
    """Local files of a run: ``(path to read, overrides)``; URLs are downloaded to a temporary
    folder (removed afterwards) and the data file is passed as the ``file`` override."""
    overrides = dict(overrides or {})
    try:
        data = data_location(location, overrides)
    except (OSError, ValueError):
        if is_url(location):
            raise
        data = None  # read_run reports the problem in its own words
    if not is_url(location) and not (data and is_url(data)):
        yield Path(os.path.expanduser(location)), overrides
        return
    folder = Path(tempfile.mkdtemp(prefix="effprof-run-"))
    try:
        local = folder / (posixpath.basename(location.split("?")[0]) or "run")
        _download(location, local)
        if data is not None and data != location:
            local_data = folder / "data" / (posixpath.basename(data.split("?")[0]) or "data")
            local_data.parent.mkdir()
            _download(data, local_data)
            overrides["file"] = str(local_data)
        yield local, overrides
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _download(location: str, target: Path) -> None:
    with _open(location) as source, open(target, "wb") as sink:
        shutil.copyfileobj(source, sink, _CHUNK)


def run_name(location: str, overrides: Mapping[str, Any] | None = None) -> str:
    """The run's name as :func:`effprof.io.read_run` gives it: ``name`` override, ``[run]
    name``, else the data file's stem (the description's own stem when unreadable)."""
    overrides = overrides or {}
    if overrides.get("name"):
        return str(overrides["name"])
    stem = Path(posixpath.basename(location.split("?")[0])).stem
    if not location.lower().endswith(".toml"):
        return stem
    try:
        with _open(location) as handle:
            description = _toml_loads(handle.read(), location)
    except (OSError, ValueError):
        return stem
    run = description.get("run")
    if not isinstance(run, dict):
        return stem
    if isinstance(run.get("name"), str) and run["name"]:
        return cast("str", run["name"])
    data = overrides.get("file") or run.get("file")
    if isinstance(data, str) and data:
        return Path(posixpath.basename(data)).stem
    return stem
