"""StreamEstimator's steady state allocates nothing per chunk (tracemalloc, not timing).

A push that completes no block computation (none of the fixed positions every ``hop`` samples
or every noise block, where the batch stages run on one block) copies the chunk into reused
buffers and returns the shared empty block: what tracemalloc sees it hold at its peak is a few
Python objects (views, scalars), the same for a chunk of 1 000 or 4 000 samples. Before the
buffers were reused the same push held ~50 kB at 1 000 samples, growing with the chunk.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from effprof.pipeline import EstimateConfig
from effprof.streaming import StreamEstimator

#: the most a quiet push may hold at its peak (Python objects only: no chunk-sized array)
QUIET_PEAK_BYTES = 8192


def _signals(n, fs, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    left = 0.5 * rng.normal(size=n) + np.sin(2 * np.pi * 2.0 * t)
    right = 0.5 * rng.normal(size=n) + np.cos(2 * np.pi * 2.3 * t)
    return left, right, 0.3 * rng.normal(size=n)


def _quiet(est, n0):
    """True if the analysis samples of the last push (from ``n0``, after any decimation)
    reached none of the fixed positions of a block computation (a hop's profile block, a noise
    block)."""
    core = est._core
    n1 = core.n_seen
    return all(n0 // step == n1 // step for step in (core.hop, core.noise_block))


def _peaks(est, chunks, signals, pos, speed=None):
    """Per push: (bytes held at the peak above the start, the returned block's bytes, quiet?)."""
    left, right, noise = signals
    out = []
    tracemalloc.start()
    try:
        for m in chunks:
            n0 = est._core.n_seen
            sl = slice(pos, pos + m)
            sp = None if speed is None else speed[sl]
            before = tracemalloc.get_traced_memory()[0]
            tracemalloc.reset_peak()
            block = est.push(left[sl], right[sl], noise[sl], speed=sp)
            peak = tracemalloc.get_traced_memory()[1] - before
            quiet = _quiet(est, n0)
            out.append((peak, 3 * len(block) * 8, quiet))
            del block
            pos += m
    finally:
        tracemalloc.stop()
    return out, pos


@pytest.mark.parametrize("m", [1000, 4000])
def test_a_quiet_push_allocates_nothing_per_sample(m):
    fs = 1000.0  # a hop of 15 000 samples, noise blocks of 16 384
    n_warm, n_meas = 60, 40
    signals = _signals((n_warm + n_meas) * m, fs)
    est = StreamEstimator(sample_rate_hz=fs, speed_kmh=5.0)
    pos = 0
    for _ in range(n_warm):  # past the first blocks and buffer compactions
        est.push(*(s[pos : pos + m] for s in signals))
        pos += m
    peaks, _ = _peaks(est, [m] * n_meas, signals, pos)
    quiet = [p for p, _, q in peaks if q]
    assert len(quiet) >= n_meas // 4
    assert max(quiet) <= QUIET_PEAK_BYTES, quiet
    # a push that emits points holds the returned block plus the block computation's work
    # arrays (the batch stages); it keeps nothing beyond what it returns
    assert all(p > b for p, b, q in peaks if not q)


def test_varying_chunk_lengths_reuse_the_buffers():
    fs = 500.0
    rng = np.random.default_rng(3)
    sizes = [int(s) for s in rng.integers(1, 5000, size=120)]
    signals = _signals(sum(sizes) + 5000 * 40, fs, seed=1)
    est = StreamEstimator(sample_rate_hz=fs, speed_kmh=4.0)
    pos = 0
    for m in [5000] + sizes:  # the longest chunk first: the buffers are then large enough
        est.push(*(s[pos : pos + m] for s in signals))
        pos += m
    later = [int(s) for s in rng.integers(1, 5000, size=40)]
    peaks, _ = _peaks(est, later, signals, pos)
    quiet = [p for p, _, q in peaks if q]
    assert quiet and max(quiet) <= QUIET_PEAK_BYTES, quiet


def test_decimated_stream_and_stops_allocate_nothing_per_chunk():
    fs = 4000.0  # decimated to the analysis rate; per-sample speeds with stops
    m = 4000
    n_warm, n_meas = 25, 30
    n = (n_warm + n_meas) * m
    signals = _signals(n, fs, seed=2)
    speed = np.full(n, 1.2)
    speed[::97] = 0.05  # creeping under stop_speed_mps: counted as stops, set to 0
    est = StreamEstimator(
        EstimateConfig(stop_speed_mps=0.1), sample_rate_hz=fs, top_speed_kmh=6.0, latency_s=20.0
    )
    pos = 0
    for _ in range(n_warm):
        sl = slice(pos, pos + m)
        est.push(*(s[sl] for s in signals), speed=speed[sl])
        pos += m
    assert est.decimation_factor and est.decimation_factor > 1
    peaks, _ = _peaks(est, [m] * n_meas, signals, pos, speed=speed)
    quiet = [p for p, _, q in peaks if q]
    assert len(quiet) >= n_meas // 3
    assert max(quiet) <= QUIET_PEAK_BYTES, quiet
