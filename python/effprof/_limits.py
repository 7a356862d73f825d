"""Bounds on what effprof allocates: the memory a declared size would need, checked first.

A file or an option can declare a size far beyond what the data hold (a zip member claiming
terabytes, an HDF5 dataset never written, a grid step of a nanometre); the readers and the
pipeline compare such sizes with the memory the machine has before they allocate, so the user
gets a clear error instead of a machine swapping or a MemoryError deep inside NumPy.
"""

from __future__ import annotations

import os

__all__ = ["MAX_ACCEL_MPS2", "MAX_PROFILE_M", "available_memory_bytes", "format_bytes", "too_large"]

# beyond these magnitudes a column is not a wheel acceleration (m/s²) or a profile (m) but a
# wrong unit or a counts column; refused before any arithmetic could overflow
MAX_ACCEL_MPS2 = 1e5
MAX_PROFILE_M = 1e3


def available_memory_bytes() -> int | None:
    """Memory available to this process now (Linux MemAvailable; else free pages), or None."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def too_large(n_bytes: float, share: float = 0.5) -> bool:
    """True when ``n_bytes`` exceeds ``share`` of the memory available now."""
    available = available_memory_bytes()
    if available is None:
        available = 1 << 40  # unknown: only sizes beyond a terabyte are refused
    return n_bytes > share * available


def format_bytes(n_bytes: float) -> str:
    """``1536`` -> ``'1.5 KiB'``."""
    value = float(n_bytes)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(value) < 1024 or unit == "PiB":
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024
    return f"{value:.1f} PiB"  # pragma: no cover - loop always returns
