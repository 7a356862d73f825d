"""Progress bars while reading large files."""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator

# files larger than this get a progress bar while reading (when progress is on/auto)
PROGRESS_MIN_BYTES = 8 * 1024 * 1024


def want_progress(progress: bool | None, size: int) -> bool:
    if progress is False:
        return False
    if size < PROGRESS_MIN_BYTES:
        return False
    if progress is None:
        return bool(getattr(sys.stderr, "isatty", lambda: False)())
    return True


def progress_lines(handle: Iterable[str], total: int, label: str, show: bool) -> Iterator[str]:
    """Yield lines from ``handle``, advancing a byte-based progress bar when ``show``."""
    if not show:
        yield from handle
        return
    from tqdm import tqdm

    with tqdm(
        total=total, unit="B", unit_scale=True, desc=f"reading {label}", file=sys.stderr
    ) as bar:
        for line in handle:
            bar.update(len(line))
            yield line
