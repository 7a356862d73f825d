"""The campaign folder OUT: recognised before anything in it is touched, written safely.

Layout::

    OUT/.effprof-output        the output-folder marker of effprof._atomic (kind "batch")
    OUT/journal.jsonl          one JSON line per finished run (appended and fsynced as runs end)
    OUT/runs/<name>/           each run's estimate output (each folder written atomically)
    OUT/campaign.csv           the table (rewritten atomically after every finished run)
    OUT/campaign.json          table, parameters and summary
    OUT/campaign-summary.csv, OUT/campaign-summary.txt, OUT/figures/   grouped summary, figures

OUT follows the output-folder contract of :mod:`effprof._atomic`: it may be a new path, an
empty folder, or an earlier batch's folder (resumed, never replaced as a whole); anything else,
or a folder that holds or lies inside an input, is refused before anything is written. Files in
it are replaced only when effprof wrote them (each carries a signature effprof checks), run
folders only when they are effprof outputs; nothing else in OUT is touched. Only one
``effprof batch`` writes a campaign folder at a time (an exclusive lock on the marker).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from effprof._atomic import (
    MARKER,
    OutputRefused,
    atomic_directory,
    atomic_file,
    prepare_output_folder,
)

__all__ = ["CampaignFolder", "FolderError"]

JOURNAL = "journal.jsonl"
#: what an effprof journal line always holds (the journal's signature)
_JOURNAL_SIGNATURE = b'"params"'


class FolderError(ValueError):
    """OUT cannot be used as a campaign folder (the message says why and what to do)."""


class CampaignFolder:
    """An open (locked) campaign folder; use :meth:`open`, and :meth:`close` when done."""

    def __init__(self, root: Path, lock: Any, inputs: list[str]) -> None:
        self.root = root
        self.inputs = inputs
        self._lock = lock

    @classmethod
    def open(cls, root: str | os.PathLike[str], inputs: Iterable[str] = ()) -> CampaignFolder:
        """Create OUT, adopt an empty folder, or reopen an earlier batch's folder.

        ``inputs``: the files the campaign reads; OUT may not hold or lie inside one.
        """
        inputs = [str(p) for p in inputs]
        try:
            real = prepare_output_folder(root, inputs=inputs, kind="batch")
        except OutputRefused as exc:
            raise FolderError(str(exc)) from None
        lock = open(real / MARKER, "rb")  # noqa: SIM115 - held until close()
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no lock
            return cls(real, lock, inputs)
        try:
            fcntl.flock(lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            raise FolderError(
                f"another effprof batch is writing {root}; wait for it or choose another folder"
            ) from None
        return cls(real, lock, inputs)

    def close(self) -> None:
        """Release the lock."""
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    # ------------------------------------------------------------------------- journal

    def journal(self) -> dict[str, dict[str, Any]]:
        """The latest journal entry of every run key (a torn last line is ignored)."""
        entries: dict[str, dict[str, Any]] = {}
        try:
            with open(self.root / JOURNAL, encoding="utf-8") as handle:
                for line in handle:
                    try:
                        entry = json.loads(line)
                    except ValueError:
                        continue  # cut short by a crash while appending
                    if isinstance(entry, dict) and isinstance(entry.get("key"), str):
                        entries[entry["key"]] = entry
        except FileNotFoundError:
            pass
        except (OSError, UnicodeDecodeError) as exc:
            raise FolderError(f"cannot read {self.root / JOURNAL}: {exc}") from None
        return entries

    def record(self, entry: Mapping[str, Any]) -> None:
        """Append one entry and make it durable before returning."""
        from effprof.serialize import dumps_line

        line = dumps_line(dict(entry))
        fd = os.open(self.root / JOURNAL, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
        try:
            os.write(fd, line.encode("utf-8"))
            os.fsync(fd)
        finally:
            os.close(fd)

    def compact(self, entries: Iterable[Mapping[str, Any]]) -> None:
        """Rewrite the journal (atomically) with just these entries."""
        from effprof.serialize import dumps_line

        with atomic_file(self.root / JOURNAL, signature=_JOURNAL_SIGNATURE) as out:
            for entry in entries:
                out.write(dumps_line(dict(entry)))

    # ---------------------------------------------------------------------- run folders

    def run_folder(self, name: str) -> Path:
        return self.root / "runs" / name

    def has_run(self, name: str) -> bool:
        """True when the run's folder is complete (folders appear complete or not at all)."""
        return (self.run_folder(name) / "report.json").is_file()

    def write_run(self, name: str, files: Mapping[str, bytes], inputs: Iterable[str]) -> None:
        """Write a run's output folder atomically (an older effprof one is replaced when the
        new one is complete; anything else there is refused: OutputRefused). ``inputs``: the
        run's own files (OUT itself holds none: checked by :meth:`open`)."""
        (self.root / "runs").mkdir(exist_ok=True)
        target = self.run_folder(name)
        with atomic_directory(target, inputs=inputs, kind="estimate") as tmp:
            for relative, data in files.items():
                if relative == MARKER:
                    continue  # atomic_directory writes this folder's own
                path = tmp / relative
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(data)

    # --------------------------------------------------------------------------- files

    def write_csv(
        self, relative: str, rows: list[dict[str, Any]], columns: list[str], signature: bytes
    ) -> Path:
        """Write a table atomically; an existing file only when it carries ``signature``."""
        from effprof.batch import write_rows_csv

        return write_rows_csv(
            rows, self.root / relative, columns, inputs=self.inputs, signature=signature
        )

    def write_text(self, relative: str, text: str, signature: bytes) -> Path:
        """Write a text file atomically; an existing one only when it carries ``signature``."""
        path = self.root / relative
        with atomic_file(path, inputs=self.inputs, signature=signature) as out:
            out.write(text)
        return path
