"""The recorded run, in SI units, as :func:`effprof.io.read_run` returns it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Run:
    """One recorded run in SI units, as read by :func:`read_run`.

    Attributes:
        name: run name (TOML ``[run] name``, else the data file's stem).
        fs_hz: sampling rate in Hz.
        time_s: (T,) sample times in seconds, uniform (``time_s[0]`` is the first sample's time).
        accel: vertical accelerations in m/s² by role: ``"left"``, ``"right"`` and optionally
            ``"noise"`` (axle midpoint); each (T,) float64.
        speed_mps: (T,) forward speed in m/s (a constant speed is broadcast).
        reference: profiler profiles in metres (``"left"``, ``"right"``), or None.
        truth: true effective profiles in metres (simulated runs only), or None.
        vehicle: numeric vehicle parameters from the ``[vehicle]`` table (SI), ``{}`` when absent.
        meta: provenance: file, format, toml, channel names and units per role, the
            ``[simulation]`` table, and ``warnings`` (list of str).
    """

    name: str
    fs_hz: float
    time_s: np.ndarray
    accel: dict[str, np.ndarray]
    speed_mps: np.ndarray
    reference: dict[str, np.ndarray] | None = None
    truth: dict[str, np.ndarray] | None = None
    vehicle: dict[str, float] = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        """Number of samples T."""
        return int(self.time_s.shape[0])

    @property
    def duration_s(self) -> float:
        """Record length in seconds (T / fs)."""
        return self.n_samples / self.fs_hz

    @property
    def distance_m(self) -> float:
        """Distance travelled over the record in metres (integral of the speed)."""
        return float(np.sum(self.speed_mps) / self.fs_hz)

    @property
    def warnings(self) -> list[str]:
        """Warnings found while reading (also in ``meta["warnings"]``)."""
        return list(self.meta.get("warnings", []))
