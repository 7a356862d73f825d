"""Early decimation: a recording sampled far above what the analysis uses is brought down to
an analysis rate, anti-aliased and zero-phase, before anything else touches it.

What the analysis uses, in time, at the run's top speed ``v``:

* the band: the highest spatial frequency analysed, ``band_cpm[1] · v`` Hz;
* the kinematic noise floor, estimated from ``4 · band_cpm[1] · v`` Hz up (at least 10 Hz);
* the vehicle's resonances: the modes of ``[vehicle]``, and the highest frequency at which
  effprof looks for resonances in the data (:data:`HIGHEST_MODE_HZ`).

The analysis rate is :data:`RATE_MARGIN` times the highest of these (the anti-alias filter
keeps everything below 0.45 of the analysis rate, so the highest frequency used lies at most
at 0.2 of it, and the noise floor keeps a stretch above it). A recording is decimated by the
integer factor ``q = floor(fs / rate)`` only when ``q >= MIN_FACTOR``; runs sampled near the
analysis rate are left exactly as they are.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from functools import lru_cache
from typing import Any

import numpy as np

__all__ = [
    "HIGHEST_MODE_HZ",
    "MIN_FACTOR",
    "GRID_MARGIN",
    "NOISE_MARGIN",
    "RATE_MARGIN",
    "Decimation",
    "analysis_rate_hz",
    "decimate",
    "decimation_factor",
]

#: the highest resonance effprof looks for in the data (effprof.mode_check searches up to
#: 20 Hz; tractor wheel-hop and axle-roll modes lie below it)
HIGHEST_MODE_HZ = 20.0
#: analysis rate / the highest vehicle mode (the mode at 0.2 of the rate, well inside the
#: anti-alias filter's flat band)
RATE_MARGIN = 5.0
#: analysis rate / where the kinematic noise-floor estimate starts: the floor is the median
#: cross-spectrum from there to 0.45 of the rate, so it needs a stretch of 4.5x above its start
#: where terrain-driven motion has died out
NOISE_MARGIN = 10.0
#: analysis rate / the grid's rate in time (speed / dx_m): samples stay closer than the grid
#: step, so the resampling to distance low-passes them as it does at the full rate
GRID_MARGIN = 2.5
#: decimate only by at least this factor: a recording within 6x of the analysis rate (every
#: DAQ rate up to 500 Hz at field speeds) stays untouched, bit for bit
MIN_FACTOR = 6
#: anti-alias filter: flat to 0.45, stop band from 0.6 of the analysis rate (what folds back
#: lands above 0.4 of it, beyond the band and the vehicle modes), this attenuation
_PASS_EDGE, _STOP_EDGE, _ATTENUATION_DB = 0.45, 0.6, 70.0


@dataclass(frozen=True)
class Decimation:
    """What the decimation did (the report's ``preprocessing.decimation``)."""

    input_rate_hz: float
    analysis_rate_hz: float
    factor: int
    highest_frequency_used_hz: float
    filter: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def analysis_rate_hz(
    band_cpm: tuple[float, float],
    top_speed_mps: float,
    mode_frequencies_hz: list[float],
    dx_m: float,
) -> tuple[float, float]:
    """``(rate, highest frequency used)`` in Hz for a band, the run's top speed, the vehicle's
    mode frequencies and the distance grid's step (see the module docstring)."""
    speed = max(float(top_speed_mps), 0.0)
    band_top = float(band_cpm[1]) * speed
    noise_floor = max(10.0, 4.0 * band_top)
    highest = max([HIGHEST_MODE_HZ, noise_floor, *mode_frequencies_hz])
    rate = max(
        RATE_MARGIN * max([HIGHEST_MODE_HZ, *mode_frequencies_hz]),
        NOISE_MARGIN * noise_floor,
        GRID_MARGIN * speed / dx_m,
    )
    return rate, highest


def decimation_factor(fs_hz: float, rate_hz: float) -> int:
    """The integer factor to bring ``fs_hz`` down to at least ``rate_hz`` (1: leave it)."""
    if not (math.isfinite(fs_hz) and math.isfinite(rate_hz) and rate_hz > 0):
        return 1
    q = int(math.floor(fs_hz / rate_hz))
    return q if q >= MIN_FACTOR else 1


@lru_cache(maxsize=8)
def _antialias_fir(q: int) -> np.ndarray:
    """Linear-phase Kaiser low-pass for decimation by ``q`` (edges relative to the input
    Nyquist frequency), unit gain."""
    from scipy import signal

    width = 2.0 * (_STOP_EDGE - _PASS_EDGE) / q
    numtaps, beta = signal.kaiserord(_ATTENUATION_DB, width)
    numtaps |= 1  # odd: a whole-sample delay, compensated exactly by resample_poly
    cutoff = (_PASS_EDGE + _STOP_EDGE) / q
    taps = np.asarray(signal.firwin(numtaps, cutoff, window=("kaiser", beta)), dtype=np.float64)
    taps.setflags(write=False)
    return taps


def decimate(x: np.ndarray, q: int) -> np.ndarray:
    """Every ``q``-th sample of ``x`` (last axis) after the zero-phase anti-alias low-pass;
    sample ``k`` of the result lies at sample ``k q`` of the input. The ends are extended by a
    line (not zeros), so an offset such as gravity leaves no transient at the ends."""
    from scipy import signal

    taps = np.array(_antialias_fir(q))
    return np.asarray(signal.resample_poly(x, 1, q, axis=-1, window=taps, padtype="line"))


def filter_text(q: int) -> str:
    taps = _antialias_fir(q).size
    return (
        f"zero-phase Kaiser FIR ({taps} taps, {_ATTENUATION_DB:g} dB stop band), flat to "
        f"{_PASS_EDGE:g} and stopping from {_STOP_EDGE:g} of the analysis rate; "
        "scipy.signal.resample_poly"
    )
