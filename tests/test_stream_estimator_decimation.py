"""StreamEstimator's decimation and stops: the block-wise FIR against the batch decimation,
streamed profiles of high-rate runs against the batch estimate, and stop_speed_mps applied as
the batch applies it (stops straddling chunks, chunks entirely stopped)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from effprof import decimation, io, pipeline, simulate
from effprof.stream_decimation import BlockDecimator
from effprof.streaming import StreamEstimator


def _agreement(y, yb):
    corr = np.corrcoef(y, yb)[0, 1]
    rel = np.sqrt(np.mean((y - yb) ** 2) / np.mean(yb**2))
    return corr, rel


def _stream(run, chunks, config=None, **kwargs):
    est = StreamEstimator(config, sample_rate_hz=run.fs_hz, vehicle=run.vehicle, **kwargs)
    a, v = run.accel, run.speed_mps
    blocks, pos = [], 0
    for size in chunks:
        if pos >= v.size:
            break
        sl = slice(pos, pos + size)
        blocks.append(est.push(a["left"][sl], a["right"][sl], a["noise"][sl], speed=v[sl]))
        pos += size
    assert pos >= v.size
    blocks.append(est.flush())
    cat = [
        np.concatenate([getattr(b, f) for b in blocks]) for f in ("distance_m", "left_m", "right_m")
    ]
    return est, blocks, cat


@pytest.fixture(scope="module")
def high_rate(tmp_path_factory):
    out = {}
    for preset, kmh, fs, variation in (
        ("grass_field", 3.58, 1000.0, 0.0),
        ("hard_field_road", 5.41, 2000.0, 0.0),
        ("corn_stubble_field", 6.0, 2000.0, 0.15),
    ):
        sim = simulate.simulate_run(
            preset, speed_kmh=kmh, length_m=110.0, seed=3, fs_hz=fs, speed_variation=variation
        )
        run = io.read_run(simulate.write_run(sim, tmp_path_factory.mktemp(preset)))
        out[preset] = (run, pipeline.estimate(run))
    return out


@pytest.mark.parametrize("q", [6, 10, 17])
def test_block_decimator_matches_the_batch_decimation(q):
    rng = np.random.default_rng(q)
    x = np.cumsum(rng.standard_normal((3, 40_001)), axis=1)
    speed = rng.uniform(0, 2, size=x.shape[1])
    batch = decimation.decimate(x, q)
    for chunks in ([x.shape[1]], [1] * 700 + list(rng.integers(1, 9000, size=20)) + [x.shape[1]]):
        dec = BlockDecimator(3, 1, q)
        got, pos = [], 0
        for size in chunks:
            if pos >= x.shape[1]:
                break
            block = np.vstack([x[:, pos : pos + size], speed[pos : pos + size]])
            got += [piece.copy() for piece in dec.push(block)]
            pos += size
        got.append(dec.flush().copy())
        y = np.concatenate(got, axis=1)
        assert y.shape == (4, batch.shape[1])
        np.testing.assert_array_equal(y[3], speed[::q])  # picked at the centres, as speed[::q]
        # the same taps on the same centres: equal to rounding away from the two ends (where
        # the batch extends the record by a line, the stream by its end samples)
        edge = dec.delay // q + 1
        np.testing.assert_allclose(y[:3, edge:-edge], batch[:, edge:-edge], rtol=0, atol=1e-9)
        scale = np.abs(batch).max()
        assert np.abs(y[:3] - batch).max() < 1e-3 * scale


@pytest.mark.parametrize("preset", ["grass_field", "hard_field_road", "corn_stubble_field"])
def test_high_rate_streams_are_decimated_and_agree_with_batch(high_rate, preset):
    run, batch = high_rate[preset]
    assert batch.report["preprocessing"]["decimation"]["factor"] >= 6
    n = run.speed_mps.size
    rng = np.random.default_rng(2)
    est, _, (d, left, right) = _stream(run, list(rng.integers(1, 20_000, size=n // 2000 + 10)))
    dec = est.report()["stream"]["decimation"]
    assert est.decimation_factor == dec["factor"] >= 6
    assert est.analysis_rate_hz == pytest.approx(run.fs_hz / dec["factor"])
    np.testing.assert_allclose(d, batch.distance_m, atol=1e-6)
    sel = d >= 20.0
    for y, yb in ((left, batch.left_m), (right, batch.right_m)):
        corr, rel = _agreement(y[sel], yb[sel])
        assert corr >= 0.99, corr
        assert rel <= 0.10, rel
    report = est.report()
    assert report["stream"]["fs_hz"] == run.fs_hz and report["stream"]["n_samples"] == n
    json.dumps(report)


def test_decimation_follows_the_config_and_the_known_top_speed(high_rate):
    run, batch = high_rate["hard_field_road"]
    n = run.speed_mps.size
    # speed known up front: the batch's rule on it, the batch's factor
    est = StreamEstimator(sample_rate_hz=run.fs_hz, speed_kmh=5.41, vehicle=run.vehicle)
    assert est.decimation_factor == batch.report["preprocessing"]["decimation"]["factor"]
    off = StreamEstimator(
        pipeline.EstimateConfig(decimate=False), sample_rate_hz=run.fs_hz, speed_kmh=5.41
    )
    assert off.decimation_factor == 1 and off.report()["stream"]["decimation"] is None
    # 500 Hz can never be decimated: decided at once
    assert StreamEstimator(sample_rate_hz=500.0).decimation_factor == 1
    # planned on the first seconds: undecided until then
    est = StreamEstimator(sample_rate_hz=run.fs_hz, vehicle=run.vehicle)
    assert est.decimation_factor is None
    a, v = run.accel, run.speed_mps
    est.push(a["left"][:100], a["right"][:100], a["noise"][:100], speed=v[:100])
    assert est.decimation_factor is None and est.report()["stream"]["n_samples"] == 100
    est.push(a["left"][100:n], a["right"][100:n], a["noise"][100:n], speed=v[100:n])
    assert est.decimation_factor >= 6
    # chunking does not change the result (1-sample chunks through the plan and the FIR)
    _, _, ref = _stream(run, [n])
    _, _, tiny = _stream(run, [1] * 2500 + [7] * 500 + [n])
    for x, y in zip(ref, tiny, strict=True):
        np.testing.assert_allclose(y, x, rtol=0, atol=1e-4 * np.abs(x).max())


def _with_stops(run, rng):
    """The run with two stops: creeping (below stop_speed_mps, not 0) and an exact standstill."""
    v = np.array(run.speed_mps, dtype=float)
    n = v.size
    a, b = int(0.35 * n), int(0.35 * n) + int(6 * run.fs_hz)
    v[a:b] = rng.uniform(0.0, 0.08, size=b - a)  # creeping, GNSS jitter
    c, e = int(0.7 * n), int(0.7 * n) + int(4 * run.fs_hz)
    v[c:e] = 0.0
    return dataclasses.replace(run, speed_mps=v), (a, b, c, e)


def test_stops_are_dropped_as_the_batch_drops_them(high_rate):
    base, _ = high_rate["grass_field"]
    run, (a, b, c, e) = _with_stops(base, np.random.default_rng(4))
    batch = pipeline.estimate(run)
    stops = batch.report["preprocessing"]["stops"]
    assert stops["stretches"] == 2 and stops["creeping_samples"] > 0
    # chunks that cut through both stops, and chunks entirely inside them
    chunks = [a - 1000, 1500, 500, 500] + [1000] * 40 + [run.speed_mps.size]
    est, blocks, (d, left, right) = _stream(run, chunks)
    report = est.report()
    assert report["stream"]["stops"] == stops
    assert any("stop_speed_mps" in w and "dropped" in w for w in report["warnings"])
    np.testing.assert_allclose(d, batch.distance_m, atol=1e-6)
    sel = d >= 20.0
    for y, yb in ((left, batch.left_m), (right, batch.right_m)):
        corr, rel = _agreement(y[sel], yb[sel])
        assert corr >= 0.99 and rel <= 0.10, (corr, rel)


def test_a_chunk_entirely_stopped_returns_an_empty_block():
    fs = 200.0
    rng = np.random.default_rng(0)
    est = StreamEstimator(sample_rate_hz=fs, latency_s=2.0)
    moving = 1.2
    n = int(60 * fs)
    acc = rng.standard_normal((3, n)) * 0.3
    got = []
    for i in range(0, n, 400):
        sl = slice(i, i + 400)
        speed = moving if i < n // 2 else 0.05  # the second half creeps below stop_speed_mps
        block = est.push(acc[0, sl], acc[1, sl], acc[2, sl], speed=speed)
        if i >= n // 2 + 400 * 6:
            assert len(block) == 0  # nothing new: the stop adds no distance, no error
        got.append(block)
    distance = est.distance_m
    assert distance == pytest.approx(moving * (n // 2) / fs, rel=1e-3)
    got.append(est.flush())
    stops = est.report()["stream"]["stops"]
    assert stops["stretches"] == 1
    assert stops["stopped_samples"] == stops["creeping_samples"] == n - n // 2
    assert stops["stopped_s"] == pytest.approx((n - n // 2) / fs)
    d = np.concatenate([b.distance_m for b in got])
    assert d[-1] <= distance + 1e-9 and np.all(np.diff(d) > 0)


def test_driving_faster_than_planned_is_warned_about():
    fs = 2000.0
    rng = np.random.default_rng(1)
    n = int(40 * fs)
    acc = rng.standard_normal((3, n))
    speed = np.where(np.arange(n) < 15 * fs, 1.0, 3.0)  # the first 10 s plan for 1.25 m/s
    est = StreamEstimator(sample_rate_hz=fs, latency_s=5.0)
    for i in range(0, n, 5000):
        sl = slice(i, i + 5000)
        est.push(acc[0, sl], acc[1, sl], acc[2, sl], speed=speed[sl])
    dec = est.report()["stream"]["decimation"]
    assert dec["planned_from"] == "first samples"
    assert dec["planned_top_speed_mps"] == pytest.approx(1.25)
    faster = [w for w in est.report()["warnings"] if "faster than" in w]
    assert faster and faster[0].startswith(f"{int(np.count_nonzero(speed > 1.25))} samples")
    # the true top speed given up front: 3 m/s needs 375 Hz, under 6x at 2 kHz: no decimation
    est = StreamEstimator(sample_rate_hz=fs, latency_s=5.0, top_speed_kmh=3.0 * 3.6)
    assert est.decimation_factor == 1
