"""StreamEstimator and `effprof stream`: agreement with the batch estimate, chunking, bad chunks,
the CLI on standard input, incremental output and the output-folder contract."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from effprof import io, pipeline, simulate
from effprof.streaming import DEFAULT_LATENCY_S, StreamEstimator

FS = 500.0


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    for preset, kmh, variation in (
        ("hard_field_road", 5.41, 0.0),
        ("grass_field", 3.58, 0.0),
        ("corn_stubble_field", 6.0, 0.15),  # varying speed: the detrend must be in time
    ):
        sim = simulate.simulate_run(
            preset, speed_kmh=kmh, length_m=110.0, seed=5, fs_hz=FS, speed_variation=variation
        )
        run = io.read_run(simulate.write_run(sim, tmp_path_factory.mktemp(preset)))
        out[preset] = (run, pipeline.estimate(run))
    return out


def _stream(run, chunks, latency_s=DEFAULT_LATENCY_S, **kwargs):
    est = StreamEstimator(
        sample_rate_hz=run.fs_hz, latency_s=latency_s, vehicle=run.vehicle, **kwargs
    )
    a, v = run.accel, run.speed_mps
    blocks, pos = [], 0
    for size in chunks:
        sl = slice(pos, pos + size)
        if sl.start >= v.size:
            break
        blocks.append(est.push(a["left"][sl], a["right"][sl], a["noise"][sl], speed=v[sl]))
        pos += size
    assert pos >= v.size
    blocks.append(est.flush())
    cat = [
        np.concatenate([getattr(b, f) for b in blocks]) for f in ("distance_m", "left_m", "right_m")
    ]
    return est, blocks, cat


def _random_chunks(n, seed, high=6000):
    rng = np.random.default_rng(seed)
    return list(rng.integers(1, high, size=n // 2 + 10))


@pytest.mark.parametrize("preset", ["hard_field_road", "grass_field", "corn_stubble_field"])
def test_streamed_profiles_agree_with_batch(runs, preset):
    run, batch = runs[preset]
    est, blocks, (d, left, right) = _stream(run, _random_chunks(run.speed_mps.size, 1))
    np.testing.assert_allclose(d, batch.distance_m, atol=1e-9)
    sel = d >= 20.0
    for y, yb in ((left, batch.left_m), (right, batch.right_m)):
        corr = np.corrcoef(y[sel], yb[sel])[0, 1]
        rel = np.sqrt(np.mean((y[sel] - yb[sel]) ** 2) / np.mean(yb[sel] ** 2))
        assert corr >= 0.99, corr
        assert rel <= 0.10, rel
    # points come out in order, each once, on the batch grid
    assert np.all(np.diff(d) > 0)
    rough = est.roughness()
    assert rough["left"] is not None and rough["left"].iso_class in "ABCDEFGH"
    ratio = rough["left"].rms_m / batch.roughness["left"].rms_m
    assert 0.8 < ratio < 1.25
    report = est.report()
    assert report["stream"]["finished"] and report["stream"]["n_points"] == d.size
    json.dumps(report)  # JSON-friendly


def test_latency_is_respected_and_shorter_latency_agrees_less(runs):
    run, batch = runs["hard_field_road"]
    v = float(run.speed_mps[0])
    lat = 5.0
    est = StreamEstimator(sample_rate_hz=run.fs_hz, latency_s=lat, vehicle=run.vehicle)
    a = run.accel
    step = 500
    blocks = []
    for i in range(0, run.speed_mps.size, step):
        sl = slice(i, i + step)
        blocks.append(
            est.push(a["left"][sl], a["right"][sl], a["noise"][sl], speed=run.speed_mps[sl])
        )
        if est.distance_m > est.min_block_m + v * lat:
            # every point the axle passed latency_s ago is final (after the first block)
            assert est.emitted_to_m >= est.distance_m - v * lat - 0.05
    blocks.append(est.flush())
    d = np.concatenate([b.distance_m for b in blocks])
    left = np.concatenate([b.left_m for b in blocks])
    _, _, (_, left_default, _) = _stream(run, [run.speed_mps.size])
    sel = d >= 20

    def corr(y):
        return np.corrcoef(y[sel], batch.left_m[sel])[0, 1]

    assert corr(left) < corr(left_default)


def test_chunking_does_not_change_the_profile(runs):
    run, _ = runs["grass_field"]
    n = run.speed_mps.size
    _, _, ref = _stream(run, [n])
    _, _, tiny = _stream(run, [1] * 3000 + [n], latency_s=DEFAULT_LATENCY_S)
    _, _, rand = _stream(run, _random_chunks(n, 7, high=900))
    # equal to rounding, except that the rounding of the samples' distances can move the last
    # point of the final block's fine resampling grid: the end of the profile then moves by
    # ~1e-5 of its amplitude (as a batch estimate's end would)
    for a, b, c in zip(ref, tiny, rand, strict=True):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-4 * np.abs(a).max())
        np.testing.assert_allclose(c, a, rtol=0, atol=1e-4 * np.abs(a).max())


def test_bad_chunk_leaves_the_state_unchanged(runs):
    run, _ = runs["hard_field_road"]
    a, v = run.accel, run.speed_mps
    n = v.size
    _, _, ref = _stream(run, [12345, n])
    est = StreamEstimator(sample_rate_hz=run.fs_hz, vehicle=run.vehicle)
    first = est.push(a["left"][:12345], a["right"][:12345], a["noise"][:12345], speed=v[:12345])
    seen = est.n_seen
    good = slice(12345, n)
    bad_left = a["left"][good].copy()
    bad_left[10] = np.nan
    bad = [
        ((bad_left, a["right"][good], a["noise"][good]), {"speed": v[good]}, "NaN or inf"),
        ((a["left"][good], a["right"][good][:-1], a["noise"][good]), {"speed": v[good]}, "differ"),
        ((a["left"][good], a["right"][good], a["noise"][good]), {"speed": -v[good]}, "negative"),
        ((a["left"][good], a["right"][good]), {"speed": v[good]}, "same channels"),
        ((a["left"][good], a["right"][good], a["noise"][good]), {"speed": v[good][:5]}, "speed"),
        ((a["left"][:0], a["right"][:0], a["noise"][:0]), {}, "empty"),
        ((np.ones((2, 5)), np.ones(5), np.ones(5)), {}, "1-D"),
    ]
    for positional, kwargs, match in bad:
        with pytest.raises(ValueError, match=match):
            est.push(*positional, **kwargs)
        assert est.n_seen == seen
    rest = est.push(a["left"][good], a["right"][good], a["noise"][good], speed=v[good])
    last = est.flush()
    got = [
        np.concatenate([getattr(b, f) for b in (first, rest, last)])
        for f in ("distance_m", "left_m", "right_m")
    ]
    for x, y in zip(got, ref, strict=True):
        np.testing.assert_array_equal(x, y)
    with pytest.raises(ValueError, match="flushed"):
        est.push([0.0], [0.0], [0.0], speed=1.0)


def test_memory_does_not_grow_with_the_stream(runs):
    run, _ = runs["hard_field_road"]
    a = np.vstack([run.accel[r] for r in ("left", "right", "noise")])
    est = StreamEstimator(sample_rate_hz=run.fs_hz, speed_kmh=5.41, latency_s=20.0)

    def buffers():
        parts = (vars(est), vars(est._core))  # the front (validation, stops) and the stages
        return sum(v.nbytes for p in parts for v in p.values() if isinstance(v, np.ndarray))

    sizes = []
    for _ in range(3):
        for i in range(0, a.shape[1], 40000):
            est.push(*a[:, i : i + 40000])
        sizes.append(buffers())
    assert sizes[0] == sizes[1] == sizes[2] > 1e5
    assert est.n_seen == 3 * a.shape[1] and est.report()["stream"]["blocks"] > 10


def test_unsupported_method_and_bad_arguments():
    with pytest.raises(ValueError, match="kinematic or integrate"):
        StreamEstimator(pipeline.EstimateConfig(method="sources"), sample_rate_hz=100)
    with pytest.raises(ValueError, match="latency_s"):
        StreamEstimator(sample_rate_hz=100, latency_s=0)
    est = StreamEstimator(sample_rate_hz=100)
    with pytest.raises(ValueError, match="no speed"):
        est.push([0.0], [0.0])
    with pytest.raises(ValueError, match="nothing was pushed"):
        est.flush()


# ------------------------------------------------------------------------------------- CLI


def _cli(*args, stdin=None, cwd=None):
    # the environment as it is: the installed package in CI, a PYTHONPATH tree in development
    env = dict(os.environ)
    return subprocess.run(
        [sys.executable, "-m", "effprof.cli", *args],
        input=stdin,
        capture_output=True,
        env=env,
        cwd=cwd,
        timeout=300,
    )


def _main(args, monkeypatch, stdin=b""):
    """The CLI in this process, standard input given as bytes."""
    import io as stdlib_io
    import types

    from effprof.cli import main

    monkeypatch.setattr(sys, "stdin", types.SimpleNamespace(buffer=stdlib_io.BytesIO(stdin)))
    return main(list(args))


def _raw(run, dtype=np.float32):
    return np.column_stack([run.accel[r] for r in ("left", "right", "noise")]).astype(dtype)


def test_cli_stream_on_standard_input(runs, tmp_path, monkeypatch):
    run, batch = runs["hard_field_road"]
    frames = _raw(run)
    out = tmp_path / "out"
    proc = _cli(
        "stream", "-", "--format", "f32", "--channels", "left,right,noise", "--fs", str(FS),
        "--speed-kmh", "5.41", "-o", str(out), "--sources", stdin=frames.tobytes(),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr.decode()
    lines = (out / "profiles.csv").read_text().splitlines()
    assert lines[0] == "distance_m,left_m,right_m"
    data = np.loadtxt(out / "profiles.csv", delimiter=",", skiprows=1)
    est = StreamEstimator(sample_rate_hz=FS, speed_kmh=5.41)
    f64 = frames.astype(float)
    blocks = [est.push(*f64[i : i + 65536].T) for i in range(0, len(f64), 65536)] + [est.flush()]
    left = np.concatenate([b.left_m for b in blocks])
    np.testing.assert_allclose(data[:, 1], left, rtol=0, atol=1e-4 * np.abs(left).max())
    np.testing.assert_allclose(data[:, 0], batch.distance_m, atol=1e-6)
    report = json.loads((out / "report.json").read_text())
    assert report["stream"]["n_samples"] == len(frames) and report["stream"]["finished"]
    assert report["roughness"]["left"]["iso_class"]
    assert (out / ".effprof-output").is_file()
    _check_sources(out, f64.T, FS)
    # the same run through its run description gives the same profile (speed per sample)
    out2 = tmp_path / "out2"
    assert _main(["stream", run.meta["toml"], "-o", str(out2), "-q", "--sources"], monkeypatch) == 0
    data2 = np.loadtxt(out2 / "profiles.csv", delimiter=",", skiprows=1)
    assert data2.shape == data.shape
    np.testing.assert_allclose(
        data2[:, 1], data[:, 1], rtol=0, atol=1e-3 * np.abs(data[:, 1]).max()
    )
    # --sources: the accelerations separated online, one row per input sample, exactly what
    # effprof.StreamSeparator gives in process (up to the 9 significant digits written)
    _check_sources(out2, np.vstack([run.accel[r] for r in ("left", "right", "noise")]), FS)


def _check_sources(out, accel, fs):
    from effprof import StreamSeparator

    with open(out / "sources.csv") as fh:
        assert fh.readline().strip() == "time_s,source_1,source_2,source_3"
    table = np.loadtxt(out / "sources.csv", delimiter=",", skiprows=1)
    assert table.shape == (accel.shape[1], 4)
    np.testing.assert_allclose(table[:, 0], np.arange(accel.shape[1]) / fs, rtol=1e-8)
    sep = StreamSeparator(3)
    expected = np.concatenate(
        [sep.push(accel[:, i : i + 4000]) for i in range(0, accel.shape[1], 4000)], axis=1
    )
    np.testing.assert_array_equal(np.isnan(table[:, 1:]), np.isnan(expected.T))
    assert np.isnan(table[:4096, 1:]).all() and np.isfinite(table[4096:, 1:]).all()
    np.testing.assert_allclose(table[4096:, 1:], expected.T[4096:], rtol=1e-8, atol=1e-8)
    report = json.loads((out / "report.json").read_text())["sources"]
    assert report["file"] == "sources.csv" and report["ready"]
    assert report["separated_channels"] == ["left", "right", "noise"]
    np.testing.assert_allclose(report["mixing"], sep.mixing)
    marker = json.loads((out / ".effprof-output").read_text())
    assert "sources.csv" in marker["entries"]


def test_cli_writes_profiles_block_by_block(runs, tmp_path):
    run, _ = runs["grass_field"]
    frames = _raw(run, np.float64).tobytes()
    out = tmp_path / "live"
    env = dict(os.environ)
    proc = subprocess.Popen(
        [sys.executable, "-m", "effprof.cli", "stream", "-", "--format", "f64", "--fs", str(FS),
         "--speed-kmh", "3.58", "--latency", "5", "-o", str(out), "-q"],
        stdin=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
    )  # fmt: skip
    try:
        half = (len(frames) // 2) // 24 * 24
        proc.stdin.write(frames[:half])
        proc.stdin.flush()
        deadline = time.monotonic() + 120
        rows = 0
        while time.monotonic() < deadline:
            path = out / "profiles.csv"
            rows = path.read_text().count("\n") - 1 if path.exists() else 0
            if rows > 0:
                break
            time.sleep(0.2)
        assert rows > 0, "no profile rows while the stream was still open"
        assert not (out / "report.json").exists()
        proc.stdin.write(frames[half:])
        proc.stdin.close()
        assert proc.wait(timeout=120) == 0, proc.stderr.read().decode()
    finally:
        if proc.poll() is None:
            proc.kill()
    final = (out / "profiles.csv").read_text().count("\n") - 1
    assert final > rows
    assert json.loads((out / "report.json").read_text())["stream"]["finished"]


def test_cli_stream_errors_and_output_contract(runs, tmp_path, monkeypatch, capsys):
    run, _ = runs["hard_field_road"]
    frames = _raw(run)[:20000].tobytes()
    base = ["stream", "-", "--format", "f32", "--fs", str(FS), "--speed-kmh", "5", "-q"]

    def err():
        return capsys.readouterr().err

    # a folder that is not an effprof output is never touched
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    assert _main([*base, "-o", str(foreign)], monkeypatch, frames) == 1
    assert "not an effprof output" in err()
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]
    # an earlier stream output is replaced
    out = tmp_path / "out"
    assert _main([*base, "-o", str(out), "--sources"], monkeypatch, frames) == 0
    (out / "profiles.csv").write_text("old")
    assert _main([*base, "-o", str(out)], monkeypatch, frames) == 0
    assert (out / "profiles.csv").read_text().startswith("distance_m,left_m,right_m\n")
    assert not (out / "sources.csv").exists()  # not asked for this time: the old one went
    # a truncated frame: clear error, the profile so far kept, the report says so
    assert _main([*base, "-o", str(out)], monkeypatch, frames[:-3]) == 1
    assert "middle of a sample frame" in err()
    assert "error" in json.loads((out / "report.json").read_text())
    # usage problems, found before anything is written
    assert (
        _main(
            ["stream", "-", "--fs", "500", "--speed-kmh", "5", "-o", str(tmp_path / "x")],
            monkeypatch,
        )
        == 1
    )
    assert "--format" in err()
    assert _main([*base, "--channels", "left,noise", "-o", str(tmp_path / "y")], monkeypatch) == 1
    assert "'right'" in err()
    assert _main([*base, "--method", "sources", "-o", str(tmp_path / "z")], monkeypatch) == 1
    assert "kinematic or integrate" in err()
    assert (
        _main(
            ["stream", "-", "--format", "f32", "--fs", "500", "-o", str(tmp_path / "v")],
            monkeypatch,
        )
        == 1
    )
    assert "no speed" in err()
    assert not any((tmp_path / n).exists() for n in "xyzv")
