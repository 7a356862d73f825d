"""Memory freed by one stage of a long run goes back to the operating system.

glibc's malloc raises its mmap threshold each time a large block is freed, so after the first
stage the blocks of a long record come from the heap, and what one stage frees stays resident
under the next stage's arrays. Fixing the threshold (``mallopt(M_MMAP_THRESHOLD)``) keeps every
array above it in its own mapping, returned when freed. pyarrow's default pool (mimalloc or
jemalloc) keeps what it frees for later Arrow allocations, so the command line also points it at
the system allocator (``ARROW_DEFAULT_MEMORY_POOL=system``, read when pyarrow is imported).
The command line does this once per process; other allocators and platforms are left as they
are.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

__all__ = ["return_large_blocks_to_the_os"]

_M_MMAP_THRESHOLD = -3  # glibc malloc.h
#: arrays above this many bytes get their own mapping (glibc's initial default threshold)
_THRESHOLD_BYTES = 128 * 1024


def return_large_blocks_to_the_os() -> bool:
    """Fix glibc's mmap threshold (True when it was set; False elsewhere, nothing changed),
    and make pyarrow's default memory pool the system allocator unless the environment names
    one."""
    if "pyarrow" not in sys.modules:
        os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (e.g. musl has no mallopt)
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, _THRESHOLD_BYTES))
