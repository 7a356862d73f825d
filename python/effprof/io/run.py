"""The recorded run, in SI units, as :func:`effprof.io.read_run` returns it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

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
    meta: dict[str, Any] = field(default_factory=dict[str, Any])

    @classmethod
    def from_arrays(
        cls,
        left: Any,
        right: Any,
        noise: Any = None,
        *,
        sample_rate_hz: float | None = None,
        time_s: Any = None,
        speed_kmh: float | None = None,
        speed_mps: Any = None,
        units: str | None = None,
        reference_left: Any = None,
        reference_right: Any = None,
        reference_units: str | None = None,
        name: str = "run",
    ) -> Run:
        """A run from arrays, checked like a file (:func:`effprof.io.read_run` on a mapping).

        ``left``/``right``/``noise``: accelerations (``units`` "m/s2" by default, or "g");
        the clock from ``sample_rate_hz`` or ``time_s`` (seconds); the speed from
        ``speed_kmh`` (constant) or ``speed_mps`` (one value per sample); optional profiler
        profiles ``reference_left``/``reference_right`` (``reference_units`` "m" or "mm").
        """
        from effprof.io.assembly import read_run

        columns: dict[str, Any] = {"left": left, "right": right}
        optional = {
            "noise": noise,
            "time_s": time_s,
            "speed": speed_mps,
            "reference_left": reference_left,
            "reference_right": reference_right,
        }
        columns.update({k: v for k, v in optional.items() if v is not None})
        fields = {
            "sample_rate_hz": sample_rate_hz,
            "speed_kmh": speed_kmh,
            "units": units,
            "reference_units": reference_units,
            "name": name,
        }
        given: dict[str, Any] = {k: v for k, v in fields.items() if v is not None}
        return read_run(columns, **given)

    def summary(self) -> str:
        """Record length, speed range, distance, channels and units, warnings."""
        from effprof.summary import run_summary

        return run_summary(self)

    def __repr__(self) -> str:
        from effprof.summary import run_repr

        return run_repr(self)

    def _repr_html_(self) -> str:
        from effprof.summary import run_html

        return run_html(self)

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
