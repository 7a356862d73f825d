"""Effective profiles of a stream, block by block, with a fixed latency (``effprof stream``).

:class:`StreamEstimator` runs the stages of :func:`effprof.pipeline.estimate` (the kinematic
method) on the stream: the double integration continues sample by sample (cumulative
trapezoid, after removing the mean acceleration of the first noise block as the batch removes
the record's mean); the moving samples go to the stream's one absolute distance grid through
:func:`~effprof.preprocess.resample_to_distance` on short overlapping blocks (the points the
anti-alias low-pass can no longer change); and every ``hop`` samples, at fixed absolute sample
positions, the last ``context_m`` metres of the grid before the first point still to be emitted
go through the same functions as a whole record does — :func:`~effprof.preprocess.detrend`
(in time, as the batch), the zero-phase :func:`~effprof.preprocess.bandpass`, the
noise-weighted rigid-axle projection with Wiener shrinkage and the inverse tyre/axle filter
where the batch would apply it (overlap-save). Only the stretch the front axle passed at least
``lookahead`` samples ago is kept, so each grid point is final (never revised) at most
``latency_s`` after the axle passed it, and the output does not depend on how the stream was
cut into chunks. Each block keeps its own mean (the stages centre their input; per block that
would put steps between blocks).

The sensor noise levels that weight the projection and the resonances of the inverse filter are
running means over fixed blocks (each sample used once). Roughness statistics (Welch PSD of the
final profile, C, W, ISO 8608 class, RMS) are updated from the emitted stretches with fixed
segments of ``psd_segment_m``.

Memory is bounded: every buffer is allocated at the first chunk with a size set by the rate,
the latency and ``max_window_s``, whatever the stream's length. Between block computations a
push allocates no array: the chunk is copied once into a staging buffer, the integration and
the distances run in work buffers sized by the longest chunk so far (grown geometrically), the
buffers are compacted in place; only a chunk with samples that do not advance (stops) allocates
the kept samples' indices. A block computation (every ``hop`` samples, every noise block) runs
the batch stages on one block, which allocate work arrays of that block's size and free them.
The arrays of a returned :class:`ProfileBlock` are new for every push that emits points (the
caller may keep and modify them); a push that emits nothing returns one shared block of
read-only empty arrays. ``tests/test_stream_estimator_alloc.py`` and
``benches/stream_estimator_alloc.py`` measure this with tracemalloc. ``benches/stream_profiles.py``
measures the agreement with the batch estimate by latency (``DEFAULT_LATENCY_S`` was chosen
there), ``benches/stream_throughput.py`` the speed and peak memory of ``effprof stream``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np

from effprof import decimation, dynamics, noise_model, preprocess, psd, roughness_stats, stages
from effprof.methods import kinematic
from effprof.methods.integrate import profiles_from_integration
from effprof.pipeline import EstimateConfig
from effprof.stream_decimation import BlockDecimator

__all__ = [
    "DEFAULT_LATENCY_S",
    "PLAN_S",
    "PLAN_SPEED_HEADROOM",
    "ProfileBlock",
    "RunningRoughness",
    "StreamEstimator",
]

#: default latency (s): the smallest latency tested (60, 30, 10, 3, 1 s) at which every run of
#: benches/stream_profiles.py (three presets, 2-10 km/h, one varying speed) met correlation
#: >= 0.99 and RMS difference <= 10 % vs batch; 30 s failed at 2 km/h (0.994, 12 %)
DEFAULT_LATENCY_S = 60.0
#: share of the latency between two block computations (the rest is the block's lookahead)
HOP_FRACTION = 0.25
#: history kept before the first point still to be emitted, in longest band wavelengths
CONTEXT_WAVELENGTHS = 3.0
#: noise levels are estimated over blocks of this many Welch segments of the batch estimator
NOISE_BLOCK_PERIODS = 16
#: most distinct warning texts kept (later ones are counted only)
MAX_WARNINGS = 20
#: resonances are identified over blocks of this many seconds (the batch's 20-s Welch segments, 4)
MODE_BLOCK_S = 80.0
#: grid points this many grid steps (over the anti-alias fraction) behind the newest sample are
#: final after the resampling's zero-phase low-pass
RESAMPLE_MARGIN_PERIODS = 20.0
#: fastest speed the grid buffer is sized for (faster driving shortens the history kept)
MAX_SPEED_MPS = 40.0 / 3.6
STREAM_METHODS = ("kinematic", "integrate")
#: without a known top speed, the decimation is planned on this many seconds of input: their
#: highest speed times PLAN_SPEED_HEADROOM (a stream later faster than that is warned about)
PLAN_S = 10.0
PLAN_SPEED_HEADROOM = 1.25
KEEP_BLOCK_MEAN = True


@dataclass(frozen=True)
class ProfileBlock:
    """A newly final stretch of the effective profiles on the uniform distance grid (metres)."""

    distance_m: np.ndarray
    left_m: np.ndarray
    right_m: np.ndarray

    def __len__(self) -> int:
        return int(self.distance_m.size)


def _read_only_empty() -> np.ndarray:
    empty = np.empty(0)
    empty.flags.writeable = False
    return empty


#: what a push returns when nothing became final: one shared block of read-only empty arrays
#: (nothing to write into, so sharing it is safe and a quiet push allocates nothing)
_EMPTY_BLOCK = ProfileBlock(_read_only_empty(), _read_only_empty(), _read_only_empty())


def _empty_block() -> ProfileBlock:
    return _EMPTY_BLOCK


def _grown(capacity: int, needed: int) -> int:
    """A buffer capacity of at least ``needed``, grown geometrically (so a stream of varying
    chunk lengths reallocates a bounded number of times, never per chunk)."""
    return max(needed, 2 * capacity, 256)


def _move_left(buffer: np.ndarray, src: int, n: int) -> None:
    """``buffer[..., :n] = buffer[..., src:src + n]`` row by row, in place: NumPy copies a 1-D
    slice onto an overlapping one of the same direction without a temporary (a 2-D assignment
    with overlapping bounds copies the source first)."""
    if buffer.ndim == 1:
        buffer[:n] = buffer[src : src + n]
        return
    for row in buffer:
        row[:n] = row[src : src + n]


class RunningRoughness:
    """Welch PSD, C/W fit, ISO 8608 class and RMS of a profile that arrives in pieces.

    Hann segments of ``nperseg`` points with 50 % overlap (as :func:`effprof.psd.welch_psd`),
    averaged as they complete; only the last segment's points are kept.
    """

    def __init__(self, dx_m: float, nperseg: int, config: EstimateConfig) -> None:
        self.dx_m = float(dx_m)
        self.nperseg = int(nperseg)
        self.config = config
        self._tail = np.empty(self.nperseg)
        self._n_tail = 0
        self._psd_sum: np.ndarray | None = None
        self._n_cpm: np.ndarray | None = None
        self.n_segments = 0
        self._sum_sq = 0.0
        self.n_points = 0

    def update(self, y: np.ndarray) -> None:
        step = self.nperseg - self.nperseg // 2
        self._sum_sq += float(np.dot(y, y))
        self.n_points += int(y.size)
        pos = 0
        while pos < y.size:
            take = min(self.nperseg - self._n_tail, y.size - pos)
            self._tail[self._n_tail : self._n_tail + take] = y[pos : pos + take]
            self._n_tail += take
            pos += take
            if self._n_tail == self.nperseg:
                n, g = psd.welch_psd(self._tail, self.dx_m, nperseg=self.nperseg)
                if self._psd_sum is None:
                    self._psd_sum, self._n_cpm = g.copy(), n
                else:
                    self._psd_sum += g
                self.n_segments += 1
                self._tail[: self.nperseg - step] = self._tail[step:]
                self._n_tail = self.nperseg - step

    def result(self, noise: noise_model.TrackNoise | None = None) -> psd.Roughness | None:
        """The statistics so far (None before the first complete segment), corrected for the
        estimate's noise (``noise``) and the band-pass like the batch's
        (:func:`effprof.roughness_stats.spectrum_roughness`)."""
        if self._psd_sum is None or self._n_cpm is None:
            return None
        cfg = self.config
        try:
            r = roughness_stats.spectrum_roughness(
                self._n_cpm,
                self._psd_sum / self.n_segments,
                self.n_segments,
                self.nperseg * self.dx_m,
                math.sqrt(self._sum_sq / max(self.n_points, 1)),
                cfg,
                noise,
            )
        except ValueError:
            return None
        if self.n_segments < cfg.psd_min_segments:
            r.warnings.append(
                f"only {self.n_segments} Welch segments so far (fewer than psd_min_segments = "
                f"{cfg.psd_min_segments}): the spectrum is still uncertain"
            )
        if noise is None:
            r.warnings.append(
                "not corrected for the estimate's noise (no sensor noise levels in the stream)"
            )
        r.extra.update({"streamed": True, "rms_note": "RMS of the emitted (band-limited) profile"})
        return r


def _positive(value: Any, name: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number, got {value!r}") from None
    if not (math.isfinite(out) and out > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return out


@dataclass
class _Counters:
    blocks: int = 0
    kinematic_blocks: int = 0
    integrate_blocks: int = 0
    inverse_applied_blocks: int = 0
    noise_blocks: int = 0
    noise_blocks_unresolved: int = 0
    mode_blocks: int = 0
    stationary_samples: int = 0
    dropped_for_memory: int = 0
    coarse_samples: bool = False
    warnings: dict[str, int] = field(default_factory=dict)
    extra_warnings: int = 0


class _ModeMean:
    """Running mean of the resonances found block by block (the batch finds them once)."""

    def __init__(self) -> None:
        self.sums: dict[str, list[float]] = {}
        self.origin = ""
        self.blocks = 0

    def add(self, modes: list[dynamics.Mode], origin: str) -> None:
        self.blocks += 1
        for m in modes:
            acc = self.sums.setdefault(m.name, [0.0, 0.0, 0.0])
            acc[0] += m.fn_hz
            acc[1] += m.zeta
            acc[2] += 1.0
        self.origin = origin

    def modes(self) -> list[dynamics.Mode]:
        return [
            dynamics.Mode(name, s[0] / s[2], s[1] / s[2], f"mean of {int(s[2])} blocks")
            for name, s in self.sums.items()
            if 2 * s[2] >= self.blocks  # a mode found in at least half of the blocks
        ]


class _GridStream:
    """The stages of the estimate on validated samples at the analysis rate (stops applied,
    decimated): :class:`StreamEstimator` validates, applies ``stop_speed_mps`` and decimates,
    then feeds this."""

    def __init__(
        self,
        config: EstimateConfig | None = None,
        *,
        sample_rate_hz: float,
        latency_s: float,
        vehicle: dict[str, Any],
        context_m: float,
        max_window_s: float,
    ) -> None:
        cfg = EstimateConfig() if config is None else config
        self.config = cfg
        self.fs_hz = float(sample_rate_hz)
        self.latency_s = float(latency_s)
        self.vehicle = vehicle
        longest = 1.0 / cfg.band_cpm[0]
        self.context_m = context_m
        self.min_block_m = 2.0 * longest
        dx = cfg.dx_m
        # the anti-alias low-pass before the grid: zero-phase, so points this far behind the
        # newest sample no longer change
        self.resample_margin_m = max(RESAMPLE_MARGIN_PERIODS * dx / cfg.antialias_fraction, 4 * dx)
        self.hop = max(1, int(round(HOP_FRACTION * self.latency_s * self.fs_hz)))
        self.lookahead = max(0, int(round(self.latency_s * self.fs_hz)) - self.hop)
        nperseg_noise = int(2 ** round(math.log2(max(self.fs_hz, 64.0))))
        self.noise_block = NOISE_BLOCK_PERIODS * nperseg_noise
        per_mode = int(math.ceil(MODE_BLOCK_S * self.fs_hz / self.noise_block))
        self.mode_block = self.noise_block * max(1, per_mode)
        window_s = max_window_s
        self._s_cap = self.hop + int(window_s * self.fs_hz)
        self._context_pts = int(math.ceil(self.context_m / dx))
        reach_m = (self.latency_s + 2 * HOP_FRACTION * self.latency_s) * MAX_SPEED_MPS
        self._g_cap = self._context_pts + int(math.ceil((reach_m + 2.0) / dx)) + 64
        psd_points = int(2 ** math.ceil(math.log2(2.0 * longest / dx)))
        self._rough = {t: RunningRoughness(dx, psd_points, cfg) for t in ("left", "right")}
        self._noise_weights: tuple[dict[str, Any], np.ndarray] | None = None
        self._inverse_info: dict[str, Any] = {"applied": False}
        self._names: list[str] | None = None
        self._ring = np.empty(self.lookahead + 1)  # distance of the last samples (the lag)
        self._total = 0
        self._x_last = 0.0
        self._v_last = 0.0
        self._next_end = self.hop
        self._count = _Counters()
        self._finished = False
        self._speed_min = math.inf
        self._speed_max = 0.0
        self._speed_sum = 0.0
        # time-domain block (noise levels, resonances, the samples waiting for the bias)
        self._t_fill = 0
        self._levels_sum: np.ndarray | None = None
        self._levels_count = 0
        self._modes = _ModeMean()
        self._early_modes: tuple[list[Any], str] | None = None
        # double integration
        self._bias: np.ndarray | None = None
        self._integrated = 0
        # moving samples awaiting the distance grid; the grid
        self._s_n = 0
        self._s_kept_x = -math.inf
        self._last_rk = -1  # last grid index resampled
        self._g_k0 = 0  # grid index of grid buffer position 0
        self._g_n = 0
        self._last_k = -1  # last grid index emitted

    def _allocate(self, n_channels: int) -> None:
        self._t_acc = np.empty((n_channels, self.mode_block))
        self._t_v = np.empty(self.mode_block)
        self._t_x = np.empty(self.mode_block)
        self._vel = np.zeros(n_channels)
        self._dis = np.zeros(n_channels)
        self._a_prev = np.zeros(n_channels)
        # displacements, speed, time (the batch detrends in time: with a varying speed a
        # polynomial in time is not one in distance)
        self._s_dv = np.empty((n_channels + 2, self._s_cap))
        self._s_x = np.empty(self._s_cap)
        self._g = np.empty((n_channels + 2, self._g_cap))  # the same on the grid
        self._w_cap = 0  # work buffers of one chunk, grown geometrically by _reserve
        self._reserve(1)

    def _reserve(self, m: int) -> None:
        """Work buffers for a chunk of ``m`` samples (the integration's terms, the samples'
        distances, the kept-sample mask): reused by every chunk, grown only for a longer one."""
        if m <= self._w_cap:
            return
        cap = _grown(self._w_cap, m)
        nch = self._t_acc.shape[0]
        # the trapezoid's time steps exactly as np.diff(np.arange(m + 1) / fs) gives them
        self._w_dt = np.diff(np.arange(cap + 1) / self.fs_hz)
        self._w_index = np.arange(cap, dtype=np.float64)
        self._w_x = np.empty(cap)
        self._w_term = np.empty(cap)
        self._w_keep = np.empty(cap, dtype=bool)
        self._w_a = np.empty((nch, cap + 1))
        self._w_vel = np.empty((nch, cap + 1))
        self._w_dis = np.empty((nch, cap + 1))
        self._w_trap = np.empty((nch, cap))
        self._w_cap = cap

    # ------------------------------------------------------------------------------ properties

    @property
    def n_seen(self) -> int:
        """Samples pushed so far."""
        return self._total

    @property
    def channel_names(self) -> list[str] | None:
        return None if self._names is None else list(self._names)

    @property
    def distance_m(self) -> float:
        """Distance travelled by the front axle so far."""
        return self._x_last

    @property
    def emitted_to_m(self) -> float | None:
        """Distance of the last emitted grid point (None before the first)."""
        return None if self._last_k < 0 else self._last_k * self.config.dx_m

    @property
    def finished(self) -> bool:
        return self._finished

    @property
    def psd_segment_m(self) -> float:
        """Length of the Welch segments of the running roughness statistics."""
        return self._rough["left"].nperseg * self.config.dx_m

    def feed(self, block: np.ndarray, v: np.ndarray, names: list[str]) -> ProfileBlock:
        """Add the next samples (channels x samples, speeds); return what became final."""
        if self._names is None:
            self._names = list(names)
            self._allocate(len(self._names))
        # distance of every new sample (trapezoidal, continuing from the previous sample):
        # the arithmetic of preprocess.distance_from_speed, in the reused buffers
        m = v.size
        self._reserve(m)
        first = self._v_last if self._total else v[0]
        x = self._w_x[:m]
        term = self._w_term[:m]
        term[0] = v[0] + first
        np.add(v[1:], v[:-1], out=term[1:])
        np.multiply(self._w_dt[:m], term, out=term)
        np.divide(term, 2.0, out=term)
        np.cumsum(term, out=x)
        np.add(self._x_last, x, out=x)
        if self._total == 0:
            x -= x[0]
        self._speed_min = min(self._speed_min, float(v.min()))
        self._speed_max = max(self._speed_max, float(v.max()))
        self._speed_sum += float(v.sum())
        out: list[ProfileBlock] = []
        pos = 0
        while pos < v.size:
            next_noise = self._total - self._t_fill % self.noise_block + self.noise_block
            take = min(v.size - pos, self._next_end - self._total, next_noise - self._total)
            self._append(block[:, pos : pos + take], x[pos : pos + take], v[pos : pos + take])
            pos += take
            if self._t_fill % self.noise_block == 0:
                self._time_block()
            if self._total == self._next_end:
                self._resample(final=False)
                out.append(self._emit(final=False))
                self._next_end += self.hop
        return _concat(out)

    def flush(self) -> ProfileBlock:
        """End of the stream: emit every remaining grid point (as the batch estimate would)."""
        if self._finished:
            return _empty_block()
        if self._total == 0:
            raise ValueError(
                "no sample reached the analysis (the stream is shorter than the decimation "
                "filter's delay)"
            )
        if self._bias is None:
            self._start_integration(self._t_fill)
        self._resample(final=True)
        out = self._emit(final=True)
        self._finished = True
        return out

    # ------------------------------------------------------------------------------- internals

    def _append(self, acc: np.ndarray, x: np.ndarray, v: np.ndarray) -> None:
        m = v.size
        sl = slice(self._t_fill, self._t_fill + m)
        self._t_acc[:, sl] = acc
        self._t_v[sl] = v
        self._t_x[sl] = x
        self._t_fill += m
        _ring_write(self._ring, self._total, x)
        self._total += m
        self._x_last, self._v_last = float(x[-1]), float(v[-1])
        if self._bias is not None:
            self._integrate(acc, x, v)

    def _start_integration(self, n: int) -> None:
        """The bias (mean acceleration of the first samples, as the batch removes the record's
        mean) is known: integrate the samples that waited for it."""
        self._bias = self._t_acc[:, :n].mean(axis=1)
        self._a_prev = self._t_acc[:, 0] - self._bias
        self._integrate(self._t_acc[:, :n], self._t_x[:n], self._t_v[:n])

    def _integrate(self, acc: np.ndarray, x: np.ndarray, v: np.ndarray) -> None:
        """Double integration continued from the previous sample (cumulative trapezoid)."""
        assert self._bias is not None
        m = v.size
        self._reserve(m)
        dt = 1.0 / self.fs_hz
        # the arithmetic of scipy's cumulative_trapezoid(y, dx=dt, initial=0), in the reused
        # buffers: y[0] is the previous sample's, the sums continue from the previous sample
        # (row by row: NumPy buffers a 2-D ufunc over strided views or a broadcast operand)
        a = self._w_a[:, : m + 1]
        vel = self._w_vel[:, : m + 1]
        dis = self._w_dis[:, : m + 1]
        for i in range(a.shape[0]):
            a[i, 0] = self._a_prev[i]
            np.subtract(acc[i], self._bias[i], out=a[i, 1:])
            for y, start, out in ((a[i], self._vel[i], vel[i]), (vel[i], self._dis[i], dis[i])):
                trap = self._w_trap[i, :m]
                np.add(y[1:], y[:-1], out=trap)
                np.multiply(dt, trap, out=trap)
                np.divide(trap, 2.0, out=trap)
                np.cumsum(trap, out=out[1:])
                np.add(start, out[1:], out=out[1:])
                out[0] = start + 0.0
        self._a_prev[:] = a[:, -1]
        self._vel[:] = vel[:, -1]
        self._dis[:] = dis[:, -1]
        first = self._integrated
        self._integrated += m
        # samples where the vehicle does not advance are dropped (as the batch resampling does)
        keep = self._w_keep[:m]
        keep[0] = x[0] > self._s_kept_x
        np.greater(x[1:], x[:-1], out=keep[1:])
        n_keep = int(np.count_nonzero(keep))
        self._count.stationary_samples += m - n_keep
        if n_keep == 0:
            return
        if self._s_n + n_keep > self._s_cap:
            self._compact_samples(n_keep)
        sl = slice(self._s_n, self._s_n + n_keep)
        times = self._s_dv[-1, sl]
        if n_keep == m:
            self._s_dv[:-2, sl] = dis[:, 1:]
            self._s_dv[-2, sl] = v
            np.add(self._w_index[:m], first, out=times)
            self._s_x[sl] = x
        else:
            for i in range(dis.shape[0]):
                np.compress(keep, dis[i, 1:], out=self._s_dv[i, sl])
            np.compress(keep, v, out=self._s_dv[-2, sl])
            np.compress(keep, self._w_index[:m], out=times)
            np.add(times, first, out=times)
            np.compress(keep, x, out=self._s_x[sl])
        np.divide(times, self.fs_hz, out=times)
        self._s_n += n_keep
        # x never decreases, so every sample after the last kept one has its distance
        self._s_kept_x = float(x[-1])

    def _compact_samples(self, incoming: int) -> None:
        first_needed = (self._last_rk + 1) * self.config.dx_m - 2 * self.resample_margin_m
        keep = int(np.searchsorted(self._s_x[: self._s_n], first_needed, side="left"))
        must = self._s_n + incoming - self._s_cap
        if keep < must:  # a very slow crawl: the oldest samples go
            self._count.dropped_for_memory += must - keep
            keep = must
        if keep <= 0:
            return
        n_left = self._s_n - keep
        _move_left(self._s_dv, keep, n_left)
        _move_left(self._s_x, keep, n_left)
        self._s_n = n_left

    def _time_block(self) -> None:
        """A noise block completed: its sensor noise levels join the running mean; the first
        one fixes the bias; a completed mode block adds its resonances."""
        assert self._names is not None
        end = self._t_fill
        lo = end - self.noise_block
        if self._bias is None:
            self._start_integration(end)
        if "noise" in self._names and self.config.method == "kinematic":
            levels, _ = kinematic.kinematic_noise_levels(
                self._t_acc[:, lo:end], self._names, self.fs_hz, self._t_v[lo:end], self.config
            )
            self._count.noise_blocks += 1
            if levels is None:
                self._count.noise_blocks_unresolved += 1
            elif self._levels_sum is None:
                self._levels_sum = levels.copy()
                self._levels_count = 1
            else:
                self._levels_sum += levels
                self._levels_count += 1
        if self.config.inverse_filter == "none":
            pass
        elif end == self.mode_block:
            modes, origin = self._find_modes(end)
            self._modes.add(modes, origin)
            self._count.mode_blocks += 1
        elif not self._count.mode_blocks:
            self._early_modes = self._find_modes(end)  # until the first mode block: so far
        if end == self.mode_block:
            self._t_fill = 0

    def _find_modes(self, n: int) -> tuple[list[Any], str]:
        assert self._names is not None
        block_run = SimpleNamespace(
            accel={
                "left": self._t_acc[self._names.index("left"), :n],
                "right": self._t_acc[self._names.index("right"), :n],
            },
            vehicle=self.vehicle,
        )
        warnings: list[str] = []
        try:
            found = dynamics.inverse_modes(
                block_run, self.config.inverse_filter, self.fs_hz, warnings
            )
        except ValueError as exc:  # "data": a block too short to identify resonances
            self._warn([f"inverse filter: {exc}"])
            return [], "none found"
        self._warn(warnings)
        if self.config.inverse_filter == "auto" and n >= 64:
            # the batch's last step of "auto": each mode checked against the spectra
            from effprof import mode_check

            modes, _ = mode_check.refine_modes(
                block_run.accel["left"],
                block_run.accel["right"],
                self.fs_hz,
                float(np.mean(self._t_v[:n])),
                found[0],
                self.config.inverse_max_gain,
            )
            found = (modes, found[1] + "; checked by spectral smoothness")
        return found

    def _current_modes(self) -> tuple[list[Any], str]:
        if self._count.mode_blocks:
            return self._modes.modes(), self._modes.origin + " (mean over blocks)"
        if self._early_modes is None:  # the stream ends before its first noise block
            self._early_modes = self._find_modes(self._t_fill)
        return self._early_modes

    def _levels(self) -> tuple[np.ndarray | None, str]:
        if self._levels_sum is not None:
            return self._levels_sum / self._levels_count, (
                f"running mean of the sensor noise levels of {self._levels_count} blocks of "
                f"{self.noise_block} samples"
            )
        assert self._names is not None
        n = self._t_fill
        return kinematic.kinematic_noise_levels(
            self._t_acc[:, :n], self._names, self.fs_hz, self._t_v[:n], self.config
        )

    def _resample(self, *, final: bool) -> None:
        """Moving samples -> the stream's distance grid, up to the points that no longer change."""
        cfg = self.config
        dx = cfg.dx_m
        n = self._s_n
        if n < 2:
            return
        x = self._s_x[:n]
        upto = float(x[-1]) if final else float(x[-1]) - self.resample_margin_m
        k_to = int(math.floor(upto / dx + 1e-9))
        if k_to <= self._last_rk or x[-1] - x[0] <= 8 * dx:
            return
        grid, values, info = preprocess.resample_to_distance(
            self._s_dv[:, :n],
            x,
            dx,
            antialias_fraction=cfg.antialias_fraction,
            filter_order=cfg.filter_order,
            origin_m=0.0,
        )
        if info.native_dx_m > dx:
            self._count.coarse_samples = True
        k = np.rint(grid / dx).astype(np.int64)
        sel = (k > self._last_rk) & (k <= k_to)
        m = int(np.count_nonzero(sel))
        if m == 0:
            return
        if self._g_n + m > self._g_cap:
            self._compact_grid(m)
        if self._g_n == 0:
            self._g_k0 = int(k[sel][0])
        self._g[:, self._g_n : self._g_n + m] = values[:, sel]
        self._g_n += m
        self._last_rk = int(k[sel][-1])

    def _compact_grid(self, incoming: int) -> None:
        keep = max(0, self._last_k + 1 - self._context_pts - self._g_k0)
        must = self._g_n + incoming - self._g_cap
        if keep < must:
            self._count.dropped_for_memory += must - keep
            keep = must
        if keep <= 0:
            return
        n_left = self._g_n - keep
        _move_left(self._g, keep, n_left)
        self._g_k0 += keep
        self._g_n = n_left

    def _warn(self, messages: list[str]) -> None:
        for text in messages:
            if text in self._count.warnings:
                self._count.warnings[text] += 1
            elif len(self._count.warnings) < MAX_WARNINGS:
                self._count.warnings[text] = 1
            else:
                self._count.extra_warnings += 1

    def _emit(self, *, final: bool) -> ProfileBlock:
        """The block of the grid around the points due: the batch's grid stages; keep those."""
        cfg = self.config
        dx = cfg.dx_m
        if final:
            k_to = self._last_rk
        else:
            lag = self._total - 1 - self.lookahead
            if lag < 0:
                return _empty_block()
            k_to = min(self._last_rk, int(math.floor(self._ring[lag % self._ring.size] / dx)))
        if k_to <= self._last_k:
            if final and self._last_k < 0:
                raise ValueError(
                    f"the stream covers only {self._x_last:.3g} m: too short to estimate a "
                    f"profile on a {dx:g} m grid"
                )
            return _empty_block()
        lo = max(0, self._last_k + 1 - self._context_pts - self._g_k0)
        hi = self._g_n
        if not final and (hi - lo) * dx < self.min_block_m:
            return _empty_block()  # the stream's first metres wait for a long enough block
        if hi - lo < 32:
            raise ValueError(
                f"the stream covers only {(hi - lo) * dx:.3g} m on the grid: too short to "
                "estimate a profile"
            )
        assert self._names is not None
        names = self._names
        nch = len(names)
        window = self._g[:, lo:hi]
        speed = window[nch]
        disp = preprocess.detrend(window[:nch], cfg.detrend_order, abscissa=window[nch + 1])
        disp = preprocess.bandpass(disp, 1.0 / dx, cfg.band_cpm, cfg.filter_order, cfg.pad_periods)
        warnings: list[str] = []
        unshrunk = None
        if cfg.method == "kinematic":
            levels, note = self._levels()
            left, right, info = kinematic.kinematic_from_levels(
                disp, names, levels, note, speed, cfg, warnings
            )
            unshrunk = info.get("_unshrunk")
            if "weights" in info and levels is not None:
                self._noise_weights = (info["weights"], np.asarray(levels, dtype=float))
            if info.get("fallback"):
                self._count.integrate_blocks += 1
                offsets = disp.mean(axis=1)[[names.index("left"), names.index("right")]]
            else:
                self._count.kinematic_blocks += 1
                w = info["weights"]
                offsets = np.array(
                    [np.dot(w["left"], disp.mean(axis=1)), np.dot(w["right"], disp.mean(axis=1))]
                )
        else:
            left, right, _ = profiles_from_integration(disp, names)
            self._count.integrate_blocks += 1
            offsets = disp.mean(axis=1)[[names.index("left"), names.index("right")]]
        if KEEP_BLOCK_MEAN:
            # the stages centre their input; per block that would put a step between blocks,
            # so the block's own mean goes back in (the band-limited profile's mean is ~0)
            left = left + offsets[0]
            right = right + offsets[1]
            if unshrunk is not None:
                unshrunk = (unshrunk[0] + offsets[0], unshrunk[1] + offsets[1])
        inverse: dict[str, Any] = {"applied": False}
        if cfg.inverse_filter != "none":
            inverse, left, right = dynamics.apply_inverse_filter(
                None, cfg, left, right, speed, self.fs_hz, warnings, self._current_modes()
            )
            self._count.inverse_applied_blocks += bool(inverse.get("applied"))
        self._inverse_info = inverse
        # the roughness statistics describe the unshrunk estimate, as the batch's
        for_stats = stages.statistics_profiles(left, right, unshrunk, inverse, cfg)
        self._count.blocks += 1
        self._warn(warnings)
        # the grid indices of the window are consecutive: the new points are one slice
        k_lo = self._g_k0 + lo
        sel = slice(max(0, self._last_k + 1 - k_lo), min(hi - lo, k_to + 1 - k_lo))
        distance = np.arange(k_lo + sel.start, k_lo + sel.stop, dtype=np.float64)
        distance *= dx
        out = ProfileBlock(distance, left[sel].copy(), right[sel].copy())
        self._last_k = k_lo + sel.stop - 1
        for track in ("left", "right"):
            self._rough[track].update(for_stats[track][sel])
        return out

    # -------------------------------------------------------------------------------- results

    def roughness(self) -> dict[str, psd.Roughness | None]:
        """Roughness statistics of the profiles emitted so far (None per track until a PSD
        segment of ``psd_segment_m`` metres is complete): the running Welch PSD of the
        unshrunk estimate, with the band-pass's response divided out and the noise PSD of the
        kinematic projection (running sensor noise levels, the latest block's weights and
        inverse filter) subtracted, fitted and given intervals as the batch's."""
        noises = self._track_noises()
        return {t: r.result(noises[t] if noises else None) for t, r in self._rough.items()}

    def _track_noises(self) -> dict[str, noise_model.TrackNoise] | None:
        if self._noise_weights is None or not self._total:
            return None
        weights, levels = self._noise_weights
        modes, residual = roughness_stats.track_modes(self._inverse_info)
        return {
            track: noise_model.TrackNoise(
                float(np.sum(np.asarray(weights[track], dtype=float) ** 2 * levels)),
                self._speed_sum / self._total,
                "kinematic projection (stream): running sensor noise levels, GLS weights",
                modes,
                self.config.inverse_max_gain,
                residual_modes=residual,
            )
            for track in ("left", "right")
        }

    def report(self) -> dict[str, Any]:
        """A JSON-friendly summary of the stream so far (``report.json`` of ``effprof stream``)."""
        from effprof import __version__

        cfg = self.config
        c = self._count
        warnings = list(c.warnings)
        if c.extra_warnings:
            warnings.append(f"{c.extra_warnings} further warnings not listed")
        if c.dropped_for_memory:
            warnings.append(
                f"{c.dropped_for_memory} samples/points of history were dropped to keep the "
                "buffers within max_window_s (very slow or very fast driving): blocks there had "
                "less context"
            )
        if c.coarse_samples:
            warnings.append(
                f"the samples are farther apart than dx_m = {cfg.dx_m:g} m: the grid "
                "interpolates between samples"
            )
        if c.stationary_samples:
            warnings.append(f"{c.stationary_samples} samples without forward motion were dropped")
        if c.integrate_blocks and cfg.method == "kinematic":
            warnings.append(
                f"{c.integrate_blocks} of {c.blocks} blocks fell back to plain integration"
            )
        mean_speed = self._speed_sum / self._total if self._total else float("nan")
        rough = self.roughness()
        return {
            "effprof_version": __version__,
            "mode": "stream",
            "method": cfg.method,
            "parameters": cfg.to_dict(),
            "stream": {
                "fs_hz": self.fs_hz,
                "channels": self.channel_names,
                "n_samples": self._total,
                "duration_s": self._total / self.fs_hz,
                "distance_m": self.distance_m,
                "emitted_to_m": self.emitted_to_m,
                "n_points": self._rough["left"].n_points,
                "finished": self._finished,
                "speed": {
                    "mean_mps": mean_speed,
                    "min_mps": self._speed_min if self._total else None,
                    "max_mps": self._speed_max if self._total else None,
                    "mean_kmh": mean_speed * 3.6,
                },
                "latency_s": self.latency_s,
                "hop_samples": self.hop,
                "lookahead_samples": self.lookahead,
                "context_m": self.context_m,
                "blocks": c.blocks,
                "kinematic_blocks": c.kinematic_blocks,
                "integrate_blocks": c.integrate_blocks,
                "inverse_filter_applied_blocks": c.inverse_applied_blocks,
                "inverse_filter_modes": [m.to_dict() for m in self._modes.modes()],
                "noise_level_blocks": c.noise_blocks,
                "noise_level_blocks_unresolved": c.noise_blocks_unresolved,
                "noise_levels": None
                if self._levels_sum is None
                else (self._levels_sum / self._levels_count).tolist(),
                "psd_segment_m": self.psd_segment_m,
                "description": "the batch stages run on overlapping blocks of the stream "
                "(overlap-save); each grid point is final at most latency_s after the front "
                "axle passed it",
            },
            "roughness": {
                t: (None if r is None else r.to_dict(include_spectrum=False))
                for t, r in rough.items()
            },
            "warnings": warnings,
        }


class StreamEstimator:
    """Left/right effective profiles of a stream of wheel accelerations, with fixed latency.

    ``push(left, right, noise=None, speed=None)`` takes the next samples of each channel
    (m/s², equal lengths, any length ≥ 1) and returns the :class:`ProfileBlock` that became
    final; ``flush()`` (alias ``finish()``) ends the stream and returns the rest. The first chunk
    decides whether there is an axle-midpoint (``noise``) channel. ``speed`` (m/s) is a number
    for the chunk or one value per sample; without it the constructor's ``speed_kmh`` is used.

    ``config`` is the :class:`~effprof.pipeline.EstimateConfig` of the batch estimate (method
    ``kinematic``, the default, or ``integrate``). ``latency_s`` (default
    :data:`DEFAULT_LATENCY_S`, chosen by ``benches/stream_profiles.py``) bounds the time between
    the front axle passing a grid point and the point being emitted; shorter latencies agree less
    with the batch estimate of the whole record (the first ``2 / band_cpm[0]`` metres of a
    stream wait until that much has been driven). ``vehicle`` holds the run's ``[vehicle]``
    parameters for the inverse tyre/axle filter. A bad chunk (lengths differ, NaN/inf, negative
    speed, other channels than before) raises ValueError and leaves the state unchanged.

    As the batch estimate (:func:`effprof.stages.analysis_run`), speeds below
    ``config.stop_speed_mps`` count as stops (set to 0: those samples add no distance and are
    dropped from the grid; a chunk entirely stopped returns an empty block), and with
    ``config.decimate`` a stream sampled at least :data:`effprof.decimation.MIN_FACTOR` times
    above the analysis rate is decimated to it block by block
    (:class:`effprof.stream_decimation.BlockDecimator`: the batch's linear-phase FIR, its delay
    compensated, so streamed profiles lie on the batch's grid). The analysis rate depends on the
    top speed: ``top_speed_kmh`` if given, else ``speed_kmh``, else the highest speed of the
    first :data:`PLAN_S` seconds times :data:`PLAN_SPEED_HEADROOM` (those samples wait until
    the rate is decided; the report warns if the stream later drives faster than planned).
    """

    def __init__(
        self,
        config: EstimateConfig | None = None,
        *,
        sample_rate_hz: float,
        speed_kmh: float | None = None,
        latency_s: float = DEFAULT_LATENCY_S,
        vehicle: dict[str, Any] | None = None,
        context_m: float | None = None,
        max_window_s: float = 120.0,
        top_speed_kmh: float | None = None,
    ) -> None:
        cfg = EstimateConfig() if config is None else config
        if not isinstance(cfg, EstimateConfig):
            raise TypeError(f"config must be an EstimateConfig, got {type(cfg).__name__}")
        if cfg.method not in STREAM_METHODS:
            raise ValueError(
                f"streamed estimation supports method {' or '.join(STREAM_METHODS)}, got "
                f"{cfg.method!r}; estimate ICA-based methods on the whole record"
            )
        self.config = cfg
        self.fs_hz = _positive(sample_rate_hz, "sample_rate_hz")
        self.speed_mps = None if speed_kmh is None else _positive(speed_kmh, "speed_kmh") / 3.6
        self.latency_s = _positive(latency_s, "latency_s")
        self.vehicle = dict(vehicle or {})
        if cfg.inverse_filter == "vehicle":
            dynamics.vehicle_modes(self.vehicle)  # the parameters' error now, not mid-stream
        longest = 1.0 / cfg.band_cpm[0]
        self.context_m = (
            CONTEXT_WAVELENGTHS * longest
            if context_m is None
            else _positive(context_m, "context_m")
        )
        self.min_block_m = 2.0 * longest
        self._max_window_s = _positive(max_window_s, "max_window_s")
        psd_points = int(2 ** math.ceil(math.log2(2.0 * longest / cfg.dx_m)))
        self.psd_segment_m = psd_points * cfg.dx_m
        if top_speed_kmh is not None:
            self.top_speed_mps: float | None = _positive(top_speed_kmh, "top_speed_kmh") / 3.6
            planned_from = "top_speed_kmh"
        else:
            self.top_speed_mps = self.speed_mps
            planned_from = "speed_kmh"
        self._mode_hz = stages._mode_frequencies(SimpleNamespace(vehicle=self.vehicle))
        self._names: list[str] | None = None
        self._core: _GridStream | None = None
        self._decimator: BlockDecimator | None = None
        self._decimation: dict[str, Any] | None = None
        self._finished = False
        self._total = 0
        self._speed_min = math.inf
        self._speed_max = 0.0
        self._speed_sum = 0.0
        self._stops = {"stretches": 0, "stopped_samples": 0, "creeping_samples": 0}
        self._was_stopped = False
        self._faster_than_planned = 0
        self._plan_n = max(1, int(round(PLAN_S * self.fs_hz)))
        self._plan_fill = 0
        self._stage: np.ndarray | None = None
        self._masks = np.empty((2, 0), dtype=bool)
        if not cfg.decimate or self._factor(0.0) == 1:
            self._start(1, None, "no decimation" if cfg.decimate else "decimate = false")
        elif self.top_speed_mps is not None:
            self._start(self._factor(self.top_speed_mps), self.top_speed_mps, planned_from)

    # ------------------------------------------------------------------------------ properties

    @property
    def n_seen(self) -> int:
        """Samples pushed so far (at the input rate)."""
        return self._total

    @property
    def channel_names(self) -> list[str] | None:
        return None if self._names is None else list(self._names)

    @property
    def distance_m(self) -> float:
        """Distance travelled by the front axle so far (of the samples analysed so far)."""
        return 0.0 if self._core is None else self._core.distance_m

    @property
    def emitted_to_m(self) -> float | None:
        """Distance of the last emitted grid point (None before the first)."""
        return None if self._core is None else self._core.emitted_to_m

    @property
    def finished(self) -> bool:
        return self._finished

    @property
    def analysis_rate_hz(self) -> float | None:
        """The rate the stages run at (the input rate / the decimation factor; None until
        decided, within the first :data:`PLAN_S` seconds)."""
        return None if self._core is None else self._core.fs_hz

    @property
    def decimation_factor(self) -> int | None:
        if self._core is None:
            return None
        return 1 if self._decimation is None else int(self._decimation["factor"])

    # ------------------------------------------------------------------------------ decimation

    def _factor(self, top_speed_mps: float) -> int:
        cfg = self.config
        rate, _ = decimation.analysis_rate_hz(cfg.band_cpm, top_speed_mps, self._mode_hz, cfg.dx_m)
        return decimation.decimation_factor(self.fs_hz, rate)

    def _start(self, q: int, top_speed_mps: float | None, planned_from: str) -> None:
        """The analysis rate is decided: the stages at fs / q (behind the FIR when q > 1)."""
        cfg = self.config
        delay_s = 0.0
        if q > 1:
            assert top_speed_mps is not None
            _, highest = decimation.analysis_rate_hz(
                cfg.band_cpm, top_speed_mps, self._mode_hz, cfg.dx_m
            )
            self._decimation = {
                **decimation.Decimation(
                    input_rate_hz=self.fs_hz,
                    analysis_rate_hz=self.fs_hz / q,
                    factor=q,
                    highest_frequency_used_hz=highest,
                    filter=decimation.filter_text(q),
                ).to_dict(),
                "planned_top_speed_mps": top_speed_mps,
                "planned_from": planned_from,
                "streamed": "block-wise polyphase FIR, history carried between chunks; its "
                "delay is taken from the latency",
            }
            delay_s = ((decimation._antialias_fir(q).size - 1) // 2) / self.fs_hz
        self._planned_top_mps = top_speed_mps if q > 1 else None
        fs = self.fs_hz / q
        self._core = _GridStream(
            cfg,
            sample_rate_hz=fs,
            latency_s=max(self.latency_s - delay_s, 1.0 / fs),
            vehicle=self.vehicle,
            context_m=self.context_m,
            max_window_s=self._max_window_s,
        )

    # ---------------------------------------------------------------------------------- input

    def _validate(self, left: Any, right: Any, noise: Any, speed: Any) -> np.ndarray:
        """The chunk as (channels + speed) x samples, checked; nothing changed yet."""
        if self._finished:
            raise ValueError("the stream was flushed (finished); start a new StreamEstimator")
        rows = []
        for name, value in (("left", left), ("right", right), ("noise", noise)):
            if value is None:
                if name != "noise":
                    raise ValueError(f"push() needs the {name} channel")
                continue
            arr = np.asarray(value)
            if arr.dtype.kind not in "biuf":
                raise ValueError(f"channel {name!r} must be real numbers, got dtype {arr.dtype}")
            if arr.ndim != 1:
                raise ValueError(f"channel {name!r} must be 1-D (samples), got shape {arr.shape}")
            rows.append((name, arr))
        names = [n for n, _ in rows]
        if self._names is not None and names != self._names:
            raise ValueError(
                f"this chunk has channels {names}, the stream has {self._names}: every chunk "
                "needs the same channels"
            )
        size = rows[0][1].size
        for name, arr in rows:
            if arr.size != size:
                raise ValueError(
                    f"channel lengths differ in this chunk: left has {size} samples, {name} "
                    f"{arr.size}"
                )
        if size == 0:
            raise ValueError("empty chunk: push at least one sample per channel")
        block, mask, _ = self._staging(len(rows) + 1, size)
        for i, (name, arr) in enumerate(rows):
            block[i] = arr
            if not np.isfinite(block[i], out=mask).all():
                j = int(np.argmax(~mask))
                raise ValueError(f"channel {name!r} has NaN or inf at chunk sample {j}")
        v = block[-1]
        if speed is None:
            if self.speed_mps is None:
                raise ValueError("no speed: give speed_kmh to the estimator or speed= to push()")
            v[:] = self.speed_mps
        else:
            try:
                given = np.asarray(speed, dtype=float)
            except (TypeError, ValueError):
                raise ValueError(f"speed must be numbers (m/s), got {speed!r}") from None
            if given.ndim != 0 and given.shape != (size,):
                raise ValueError(
                    f"speed must be one number or one value per sample ({size}), got shape "
                    f"{given.shape}"
                )
            v[:] = given
            if not np.isfinite(v, out=mask).all():
                raise ValueError("speed contains NaN or inf")
            if np.less(v, 0, out=mask).any():
                j = int(np.argmax(mask))
                raise ValueError(
                    f"speed is negative at chunk sample {j} ({v[j]:g} m/s): reversing is not "
                    "supported"
                )
        return block

    def _staging(self, rows: int, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The chunk's (rows x size) staging block and two masks of ``size``: views of buffers
        reused by every push (grown geometrically for a longer chunk), so a push copies the
        chunk once and allocates nothing. The block is scratch: every stage copies from it."""
        if self._stage is None or self._stage.shape[0] != rows or self._stage.shape[1] < size:
            cap = _grown(0 if self._stage is None else self._stage.shape[1], size)
            self._stage = np.empty((rows, cap))
            self._masks = np.empty((2, cap), dtype=bool)
        return self._stage[:, :size], self._masks[0, :size], self._masks[1, :size]

    def _apply_stops(self, v: np.ndarray) -> None:
        """Speeds below stop_speed_mps -> 0 (in place), counted as the batch counts them."""
        threshold = self.config.stop_speed_mps
        assert self._stage is not None  # push stages the chunk before its stops
        _, stopped, other = self._staging(self._stage.shape[0], v.size)
        if threshold > 0:
            np.less(v, threshold, out=stopped)
        else:
            np.less_equal(v, 0, out=stopped)
        n_stopped = int(np.count_nonzero(stopped))
        if n_stopped:
            starts_at = other[: v.size - 1]
            np.invert(stopped[:-1], out=starts_at)
            np.logical_and(stopped[1:], starts_at, out=starts_at)
            starts = int(np.count_nonzero(starts_at))
            starts += int(bool(stopped[0]) and not self._was_stopped)
            self._stops["stretches"] += starts
            self._stops["stopped_samples"] += n_stopped
            creeping = other
            np.greater(v, 0, out=creeping)
            np.logical_and(stopped, creeping, out=creeping)
            self._stops["creeping_samples"] += int(np.count_nonzero(creeping))
            np.copyto(v, 0.0, where=creeping)
        self._was_stopped = bool(stopped[-1])

    def push(self, left: Any, right: Any, noise: Any = None, speed: Any = None) -> ProfileBlock:
        """Add the next samples; return the stretch of the profiles that became final."""
        block = self._validate(left, right, noise, speed)
        if self._names is None:
            self._names = ["left", "right"] + (["noise"] if noise is not None else [])
        v = block[-1]
        self._apply_stops(v)
        self._total += v.size
        self._speed_min = min(self._speed_min, float(v.min()))
        self._speed_max = max(self._speed_max, float(v.max()))
        self._speed_sum += float(v.sum())
        out: list[ProfileBlock] = []
        if self._core is None:  # the first PLAN_S seconds: collected until the rate is decided
            if self._plan_fill == 0:
                self._plan = np.empty((block.shape[0], self._plan_n))
            take = min(block.shape[1], self._plan_n - self._plan_fill)
            self._plan[:, self._plan_fill : self._plan_fill + take] = block[:, :take]
            self._plan_fill += take
            block = block[:, take:]
            if self._plan_fill < self._plan_n:
                return _empty_block()
            out.append(self._decide())
        if block.shape[1]:
            out.append(self._analyse(block))
        return _concat(out)

    def _decide(self) -> ProfileBlock:
        """The first PLAN_S seconds are in: the rate from their top speed; analyse them."""
        plan = self._plan[:, : self._plan_fill]
        top = float(plan[-1].max()) * PLAN_SPEED_HEADROOM
        q = self._factor(top) if top > 0 else 1
        self._start(q, top, "first samples" if q > 1 else "no decimation")
        out = self._analyse(plan)
        del self._plan
        return out

    def _analyse(self, block: np.ndarray) -> ProfileBlock:
        core = self._core
        assert core is not None and self._names is not None
        nch = len(self._names)
        if self._decimation is None:
            return core.feed(block[:nch], block[nch], self._names)
        if self._decimator is None:
            self._decimator = BlockDecimator(nch, 1, self._decimation["factor"])
        if self._planned_top_mps is not None:
            n = block.shape[1]
            # the staging mask when it is long enough (the first PLAN_S seconds may not be)
            faster = self._masks[0, :n] if self._masks.shape[1] >= n else np.empty(n, bool)
            np.greater(block[nch], self._planned_top_mps, out=faster)
            self._faster_than_planned += int(np.count_nonzero(faster))
        return _concat(
            [core.feed(d[:nch], d[nch], self._names) for d in self._decimator.push(block)]
        )

    def flush(self) -> ProfileBlock:
        """End of the stream: emit every remaining grid point (as the batch estimate would)."""
        if self._finished:
            return _empty_block()
        if self._total == 0:
            raise ValueError("nothing was pushed: the stream has no samples")
        out = []
        if self._core is None:
            out.append(self._decide())
        core = self._core
        assert core is not None and self._names is not None
        if self._decimator is not None:
            rest = self._decimator.flush()
            if rest is not None and rest.shape[1]:
                nch = len(self._names)
                out.append(core.feed(rest[:nch], rest[nch], self._names))
        out.append(core.flush())
        self._finished = True
        return _concat(out)

    finish = flush

    # -------------------------------------------------------------------------------- results

    def roughness(self) -> dict[str, psd.Roughness | None]:
        """Roughness statistics of the profiles emitted so far (None per track until a PSD
        segment of ``psd_segment_m`` metres is complete): the running Welch PSD of the
        unshrunk estimate, with the band-pass's response divided out and the noise PSD of the
        kinematic projection (running sensor noise levels, the latest block's weights and
        inverse filter) subtracted, fitted and given intervals as the batch's."""
        if self._core is None:
            return {"left": None, "right": None}
        return self._core.roughness()

    def stops(self) -> dict[str, Any]:
        """The stops so far, as the batch report's ``preprocessing.stops``."""
        n = self._stops["stopped_samples"]
        return {
            "stop_speed_mps": float(self.config.stop_speed_mps),
            "stretches": self._stops["stretches"],
            "stopped_samples": n,
            "stopped_s": n / self.fs_hz,
            "creeping_samples": self._stops["creeping_samples"],
        }

    def report(self) -> dict[str, Any]:
        """A JSON-friendly summary of the stream so far (``report.json`` of ``effprof stream``)."""
        core = self._core
        if core is None:  # still within the first PLAN_S seconds
            core = _GridStream(
                self.config,
                sample_rate_hz=self.fs_hz,
                latency_s=self.latency_s,
                vehicle=self.vehicle,
                context_m=self.context_m,
                max_window_s=self._max_window_s,
            )
        report = core.report()
        stream = report["stream"]
        mean_speed = self._speed_sum / self._total if self._total else float("nan")
        stops = self.stops()
        stream.update(
            {
                "fs_hz": self.fs_hz,
                "analysis_rate_hz": self.analysis_rate_hz,
                "n_samples": self._total,
                "duration_s": self._total / self.fs_hz,
                "finished": self._finished,
                "latency_s": self.latency_s,
                "speed": {
                    "mean_mps": mean_speed,
                    "min_mps": self._speed_min if self._total else None,
                    "max_mps": self._speed_max if self._total else None,
                    "mean_kmh": mean_speed * 3.6,
                },
                "decimation": self._decimation,
                "stops": stops,
            }
        )
        warnings = report["warnings"]
        if stops["creeping_samples"]:
            warnings.insert(
                0,
                f"{stops['creeping_samples']} samples move at less than stop_speed_mps = "
                f"{stops['stop_speed_mps']:g} m/s but not at 0 (creeping, or GNSS jitter at a "
                f"standstill): counted as stopped; {stops['stretches']} stop(s), "
                f"{stops['stopped_s']:.1f} s in all, are dropped from the distance grid",
            )
        if self._faster_than_planned and self._decimation is not None:
            d = self._decimation
            planned = (
                f"the first {PLAN_S:g} s' top speed x {PLAN_SPEED_HEADROOM:g}"
                if d["planned_from"] == "first samples"
                else d["planned_from"]
            )
            warnings.append(
                f"{self._faster_than_planned} samples are faster than the "
                f"{d['planned_top_speed_mps']:.3g} m/s the decimation to "
                f"{d['analysis_rate_hz']:g} Hz was planned for ({planned}): fewer samples per "
                "grid step there; give a higher top_speed_kmh (--top-speed-kmh) or decimate = "
                "false"
            )
        return report


def _ring_write(ring: np.ndarray, position: int, values: np.ndarray) -> None:
    """Write ``values`` at absolute positions ``position, position + 1, ...`` of a ring buffer
    (position modulo its size; of more values than fit, the last ones stay)."""
    size = ring.size
    if values.size > size:
        position += values.size - size
        values = values[-size:]
    start = position % size
    head = min(size - start, values.size)
    ring[start : start + head] = values[:head]
    ring[: values.size - head] = values[head:]


def _concat(blocks: list[ProfileBlock]) -> ProfileBlock:
    blocks = [b for b in blocks if len(b)]
    if not blocks:
        return _empty_block()
    if len(blocks) == 1:
        return blocks[0]
    return ProfileBlock(
        np.concatenate([b.distance_m for b in blocks]),
        np.concatenate([b.left_m for b in blocks]),
        np.concatenate([b.right_m for b in blocks]),
    )
