"""Atomic output, and the output-folder contract every effprof writer follows.

Everything is built under a temporary sibling name (``.OUT.tmp-*``) and renamed into place, so
an interrupted run never leaves half an output behind. ``tempfile`` creates private (0600/0700)
entries; they get the permissions an ordinary new file or folder would have under the umask.

The contract (README, "Outputs"): an existing output folder ``OUT`` is replaced only when it is

* empty, or
* an earlier effprof output: it holds the marker file :data:`MARKER` (``.effprof-output``, a
  small JSON file with the effprof version and the list of entries effprof wrote) and nothing
  that is not listed there (a file a user added later is not deleted: the run refuses).

It is never replaced when it is, contains or lies inside an input file (resolved real paths,
symlinks followed, both directions). A symlink ``OUT`` is followed: the folder it points to is
the one replaced, the link stays. A regular file (or anything but a folder) at ``OUT`` is
refused. A refusal raises :class:`OutputRefused` (a ``ValueError``: exit 1 on the command line)
whose message names the folder and what to do. The old folder is moved aside under
``.OUT.old-*`` only once the new one is complete, checked again there (so a file saved into it
meanwhile is not lost) and then removed; nothing else is ever deleted.

A staging folder holds an exclusive ``flock`` on ``.effprof-lock`` inside it while its run is
alive; the next run into the same place removes staging folders whose lock it can take (left by
a killed run), never a live one and never a folder without that lock file.

Single files (``--csv``, figure files) follow the same idea with :func:`atomic_file`: never an
input, never anything but a regular file, and an existing file only when it carries the
writer's ``signature`` (e.g. the CSV header effprof writes, or "effprof" in a figure's
metadata).
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import IO, Any

try:
    import fcntl
except ImportError:  # pragma: no cover - not on Windows: stale staging folders are kept
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "MARKER",
    "OutputRefused",
    "atomic_directory",
    "atomic_file",
    "check_output_file",
    "check_output_folder",
    "prepare_output_folder",
]

#: name of the marker file that every effprof output folder holds
MARKER = ".effprof-output"
_LOCK = ".effprof-lock"
_MARKER_KEY = "effprof_output"
_MARKER_FORMAT = 1
_WHAT_TO_DO = "choose another output folder, or move or remove it yourself"


class OutputRefused(ValueError):
    """effprof will not write here: replacing the path could lose files it did not write."""


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _real(path: str | os.PathLike[str]) -> Path:
    return Path(os.path.realpath(os.path.expanduser(os.fspath(path))))


def _check_inputs(target: Path, inputs: Iterable[Any], what: str) -> None:
    """Refuse when ``target`` is, contains or lies inside one of the ``inputs`` (real paths)."""
    for item in inputs:
        if item is None:
            continue
        real = _real(item)
        if real == target or target in real.parents:
            raise OutputRefused(
                f"{what} {target} holds the input file {real}; writing there could delete it: "
                "choose an output path outside the input's folder"
            )
        if real in target.parents:
            raise OutputRefused(
                f"{what} {target} lies inside the input {real}: choose an output path outside it"
            )


def _read_marker(folder: Path) -> dict[str, Any] | None:
    marker = folder / MARKER
    try:
        if not stat.S_ISREG(os.lstat(marker).st_mode) or os.lstat(marker).st_size > 1 << 24:
            return None
        data = json.loads(marker.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get(_MARKER_KEY) else None


def _entries(folder: Path) -> set[str]:
    """Relative paths (POSIX) of everything under ``folder``, symlinks not followed."""
    found = set()
    for root, dirs, files in os.walk(folder, followlinks=False):
        rel = Path(root).relative_to(folder)
        for name in dirs + files:
            found.add((rel / name).as_posix())
    return found


def _check_replaceable(folder: Path, shown: Path) -> None:
    """Raise OutputRefused unless the real folder ``folder`` is empty or an effprof output."""
    try:
        st = os.lstat(folder)
    except FileNotFoundError:
        return
    if not stat.S_ISDIR(st.st_mode):
        raise OutputRefused(
            f"output path {shown} exists and is not a folder (a file is never replaced): "
            "choose another output folder"
        )
    with os.scandir(folder) as it:
        if next(it, None) is None:
            return
    marker = _read_marker(folder)
    if marker is None:
        raise OutputRefused(
            f"output folder {shown} exists, is not empty and is not an effprof output (no "
            f"{MARKER} file in it); effprof replaces only empty folders and its own earlier "
            f"outputs: {_WHAT_TO_DO}"
        )
    if marker.get("kind") == "batch":
        raise OutputRefused(
            f"output folder {shown} is an effprof batch folder, which is never replaced as a "
            f"whole: {_WHAT_TO_DO}"
        )
    listed = marker.get("entries")
    listed = set(listed) if isinstance(listed, list) else set()
    extra = sorted(_entries(folder) - listed - {MARKER})
    if extra:
        more = f" and {len(extra) - 5} more" if len(extra) > 5 else ""
        shown_extra = ", ".join(extra[:5]) + more
        raise OutputRefused(
            f"output folder {shown} is an earlier effprof output but also holds files effprof "
            f"did not write ({shown_extra}); they would be deleted: move them out, or "
            "choose another output folder"
        )


def check_output_folder(target: str | os.PathLike[str], *, inputs: Iterable[Any] = ()) -> Path:
    """Check up front that ``target`` may be (re)placed by an effprof output; its real path.

    Raises :class:`OutputRefused` with the reason and what to do (see the module docstring).
    """
    real = _real(target)
    _check_inputs(real, inputs, "output folder")
    _check_replaceable(real, Path(target))
    return real


def _write_marker(folder: Path, kind: str, entries: Iterable[str] | None) -> None:
    from effprof import __version__

    data: dict[str, Any] = {_MARKER_KEY: _MARKER_FORMAT, "kind": kind, "version": __version__}
    if entries is not None:
        data["entries"] = sorted(entries)
    with open(folder / MARKER, "w", encoding="utf-8") as fh:
        json.dump(data, fh, indent=1)
        fh.write("\n")


def prepare_output_folder(
    target: str | os.PathLike[str], *, inputs: Iterable[Any] = (), kind: str = "batch"
) -> Path:
    """Create (or reuse) a folder that effprof fills piece by piece (``batch``); its real path.

    Reused only when it is empty or an earlier effprof folder of the same ``kind``; its content
    is never replaced as a whole (each piece goes through :func:`atomic_directory`).
    """
    real = _real(target)
    _check_inputs(real, inputs, "output folder")
    if os.path.lexists(real):
        if not real.is_dir():
            raise OutputRefused(
                f"output path {target} exists and is not a folder: choose another output folder"
            )
        marker = _read_marker(real)
        if marker is not None and marker.get("kind") == kind:
            return real
        if any(real.iterdir()):
            raise OutputRefused(
                f"output folder {target} exists, is not empty and is not an effprof {kind} "
                f"folder (no {MARKER} file of that kind in it): {_WHAT_TO_DO}"
            )
    real.mkdir(parents=True, exist_ok=True)
    _write_marker(real, kind, None)
    return real


def _remove_stale_staging(parent: Path, name: str) -> None:
    """Remove ``.NAME.tmp-*`` folders of killed runs: those whose lock nobody holds."""
    if fcntl is None:
        return
    prefix = f".{name}.tmp-"
    try:
        candidates = [e for e in os.scandir(parent) if e.name.startswith(prefix)]
    except OSError:
        return
    for entry in candidates:
        if entry.is_symlink() or not entry.is_dir(follow_symlinks=False):
            continue
        try:
            fd = os.open(Path(entry.path) / _LOCK, os.O_RDONLY | os.O_NOFOLLOW)
        except OSError:  # no lock file: not a staging folder of this effprof, leave it
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:  # held: a live run
            os.close(fd)
            continue
        try:
            shutil.rmtree(entry.path, ignore_errors=True)
        finally:
            os.close(fd)


def _lock_staging(staging: Path) -> int | None:
    """Hold an exclusive lock on ``staging/.effprof-lock`` (taken before the name appears)."""
    if fcntl is None:
        return None
    pending = staging / f"{_LOCK}.new"
    fd = os.open(pending, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)
    fcntl.flock(fd, fcntl.LOCK_EX)
    os.replace(pending, staging / _LOCK)
    return fd


@contextmanager
def atomic_directory(
    target: str | os.PathLike[str], *, inputs: Iterable[Any] = (), kind: str = "estimate"
) -> Iterator[Path]:
    """Yield an empty staging folder; on success it replaces ``target`` (an old one last).

    The output-folder contract applies (module docstring): raises :class:`OutputRefused` (a
    ValueError) before anything is written when ``target`` may not be replaced.
    """
    inputs = list(inputs)
    shown = Path(target)
    real = check_output_folder(target, inputs=inputs)
    parent = real.parent
    parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_staging(parent, real.name)
    staging = Path(tempfile.mkdtemp(prefix=f".{real.name}.tmp-", dir=parent))
    lock = None
    try:
        lock = _lock_staging(staging)
        os.chmod(staging, 0o777 & ~_umask())
        yield staging
        (staging / _LOCK).unlink(missing_ok=True)  # the lock stays held through the open fd
        _write_marker(staging, kind, _entries(staging) | {MARKER})
        _replace_dir(staging, real, shown, inputs)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    finally:
        if lock is not None:
            os.close(lock)


def _replace_dir(new: Path, target: Path, shown: Path, inputs: list[Any]) -> None:
    """Move the finished folder ``new`` to ``target``; an existing ``target`` goes only then."""
    _check_inputs(target, inputs, "output folder")
    for _ in range(3):
        if not os.path.lexists(target):
            try:
                os.rename(new, target)
                return
            except OSError as exc:  # appeared meanwhile (a concurrent run, a user)
                if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                    raise
        backup = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
        backup.rmdir()
        try:
            os.rename(target, backup)
        except FileNotFoundError:  # gone meanwhile: try the plain rename again
            continue
        # checked again now that nobody can add to it under its name
        try:
            _check_replaceable(backup, shown)
        except BaseException:
            os.rename(backup, target)
            raise
        try:
            os.rename(new, target)
        except BaseException:
            os.rename(backup, target)  # put the old output back
            raise
        shutil.rmtree(backup, ignore_errors=True)
        return
    raise OutputRefused(f"output folder {shown} keeps changing while effprof replaces it: retry")


def _owned(path: Path, signature: Signature, size: int) -> bool:
    if callable(signature):
        return bool(signature(path))
    window = 1 << 16
    with open(path, "rb") as fh:
        head = fh.read(window)
        if signature in head:
            return True
        if size > window:
            fh.seek(max(size - window, 0))
            return signature in fh.read(window)
    return False


Signature = bytes | Callable[[Path], bool]


def check_output_file(
    path: str | os.PathLike[str],
    *,
    inputs: Iterable[Any] = (),
    signature: Signature | None = None,
) -> Path:
    """Check that a single output file may be written at ``path``; its real path.

    Refused: an input file, anything but a regular file, and (when ``signature`` is given) an
    existing non-empty file that does not carry it (not written by effprof). ``signature`` is
    bytes found in the first or last 64 KiB of every file of that kind effprof writes, or a
    predicate on the path.
    """
    real = _real(path)
    _check_inputs(real, inputs, "output file")
    try:
        st = os.stat(real)
    except FileNotFoundError:
        return real
    if not stat.S_ISREG(st.st_mode):
        raise OutputRefused(
            f"output path {path} exists and is not a regular file: choose another file name"
        )
    if signature is not None and st.st_size > 0 and not _owned(real, signature, st.st_size):
        raise OutputRefused(
            f"output file {path} exists and was not written by effprof; it is never replaced: "
            "choose another file name, or move or remove it yourself"
        )
    return real


@contextmanager
def atomic_file(
    path: str | os.PathLike[str],
    *,
    binary: bool = False,
    inputs: Iterable[Any] = (),
    signature: Signature | None = None,
) -> Iterator[IO[Any]]:
    """Open a temporary sibling of ``path`` for writing; rename it onto ``path`` on success.

    ``inputs`` and ``signature``: see :func:`check_output_file` (checked before and again just
    before the rename).
    """
    inputs = list(inputs)
    real = check_output_file(path, inputs=inputs, signature=signature)
    fd, tmp = tempfile.mkstemp(prefix=f".{real.name}.", dir=real.parent)
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        with os.fdopen(fd, "wb" if binary else "w", newline=None if binary else "") as f:
            yield f
        check_output_file(path, inputs=inputs, signature=signature)
        os.replace(tmp, real)
    except BaseException:
        with suppress(OSError):
            Path(tmp).unlink()
        raise
