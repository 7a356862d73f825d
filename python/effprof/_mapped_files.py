"""Which bytes of which file an array's memory maps: catches ``X`` and ``out`` over one file.

Two ``np.memmap`` (or ``np.frombuffer`` of two ``mmap.mmap``) of the same file have different
addresses, so the core's address-range overlap check cannot see that writing the sources into
one changes the data read through the other. Here each array's first and last byte are looked up
in the process's memory map (``/proc/self/maps`` on Linux), which names the file (device and
inode) and the offset in it. Arrays not backed by an ``mmap.mmap`` are answered without reading
anything, so ordinary calls pay nothing.
"""

from __future__ import annotations

import mmap
import os
from typing import NamedTuple

import numpy as np

__all__ = ["FileBytes", "mapped_file_bytes", "refuse_file_overlap"]

_MAPS = "/proc/self/maps"


class FileBytes(NamedTuple):
    """The half-open byte range ``[start, stop)`` of file ``(device, inode)`` an array maps."""

    device: str
    inode: int
    path: str
    start: int
    stop: int


def _backed_by_mmap(array: np.ndarray) -> bool:
    base: object = array
    while base is not None:
        if isinstance(base, mmap.mmap):
            return True
        if isinstance(base, memoryview):
            base = base.obj
        elif isinstance(base, np.ndarray):
            base = base.base
        else:
            return False
    return False


def _byte_bounds(array: np.ndarray) -> tuple[int, int]:
    """Address of the first byte and one past the last byte of ``array`` (strides of any sign)."""
    low = high = array.__array_interface__["data"][0]
    for extent, stride in zip(array.shape, array.strides, strict=True):
        if extent == 0:
            return low, low
        reach = (extent - 1) * stride
        if reach < 0:
            low += reach
        else:
            high += reach
    return low, high + array.itemsize


def _file_position(address: int, maps: list[str]) -> tuple[str, int, str, int] | None:
    for line in maps:
        fields = line.split(maxsplit=5)
        if len(fields) < 5:
            continue
        start_text, _, stop_text = fields[0].partition("-")
        start, stop = int(start_text, 16), int(stop_text, 16)
        if start <= address < stop:
            inode = int(fields[4])
            if inode == 0:  # anonymous memory: no file behind it
                return None
            path = fields[5].strip() if len(fields) > 5 else ""
            return fields[3], inode, path, int(fields[2], 16) + address - start
    return None


def mapped_file_bytes(array: np.ndarray) -> FileBytes | None:
    """The file bytes ``array`` maps, or None (not a file mapping, empty, or not on Linux)."""
    if array.size == 0 or not _backed_by_mmap(array) or not os.path.exists(_MAPS):
        return None
    low, high = _byte_bounds(array)
    try:
        with open(_MAPS, encoding="ascii", errors="replace") as handle:
            maps = handle.read().splitlines()
    except OSError:
        return None
    first = _file_position(low, maps)
    last = _file_position(high - 1, maps)
    if first is None or last is None or first[:2] != last[:2]:
        return None
    return FileBytes(first[0], first[1], first[2], first[3], last[3] + 1)


def refuse_file_overlap(x: np.ndarray, out: np.ndarray) -> None:
    """Raise ValueError when ``out`` and ``x`` map overlapping bytes of one file."""
    if not (_backed_by_mmap(x) and _backed_by_mmap(out)):
        return
    data, target = mapped_file_bytes(x), mapped_file_bytes(out)
    if data is None or target is None or (data.device, data.inode) != (target.device, target.inode):
        return
    if data.start < target.stop and target.start < data.stop:
        raise ValueError(
            f"out overlaps x: both map bytes {max(data.start, target.start)} to "
            f"{min(data.stop, target.stop) - 1} of the file {data.path or '(unnamed)'} "
            "(two memory maps of one file); pass an out of its own (in memory, or mapping "
            "another file or another part of this one)"
        )
