"""Decimation in the streaming path (issue 14 §2): agreement with the batch and the speed-up.

High-rate simulated runs (1, 2 and 4 kHz; three terrain presets, one with a varying speed) are
estimated once with ``effprof.estimate`` (which decimates them, ``effprof.decimation``) and
streamed through ``effprof.StreamEstimator`` in 4096-sample chunks three ways, timed in the
same process: decimated with the top speed planned from the first seconds (the default when
the speed comes per chunk), decimated at the batch's own factor (``top_speed_kmh`` given), and
``decimate=False`` (every sample analysed). After the first 20 m the streamed profiles are
compared with the batch ones (correlation, RMS difference relative to the batch RMS, worst
track; target >= 0.99 and <= 10 %). Speed-up = time without decimation / time with it.

    python benches/stream_estimator_decimation.py            # 600 m runs
    python benches/stream_estimator_decimation.py --quick    # 150 m runs
    python benches/stream_estimator_decimation.py --latencies 30 10 3   # + agreement by latency

``--latencies`` also streams each run (decimated, planned factor) at those latencies.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from effprof import io, pipeline, simulate
from effprof.streaming import StreamEstimator

SKIP_M = 20.0
CHUNK = 4096
RUNS = (
    # preset, km/h, speed variation, fs, seed
    ("grass_field", 3.58, 0.0, 1000.0, 41),
    ("hard_field_road", 5.41, 0.0, 2000.0, 42),
    ("corn_stubble_field", 6.0, 0.15, 3000.0, 43),
    ("hard_field_road", 3.58, 0.0, 4000.0, 44),
)


def stream(run: io.Run, config: pipeline.EstimateConfig | None, **kwargs) -> tuple:
    est = StreamEstimator(
        config, sample_rate_hz=run.fs_hz, vehicle=dict(run.vehicle or {}), **kwargs
    )
    a, v = run.accel, np.asarray(run.speed_mps, dtype=float)
    blocks = []
    started = time.perf_counter()
    cpu = time.process_time()
    for i in range(0, v.size, CHUNK):
        sl = slice(i, i + CHUNK)
        blocks.append(est.push(a["left"][sl], a["right"][sl], a["noise"][sl], speed=v[sl]))
    blocks.append(est.flush())
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu
    cat = [
        np.concatenate([getattr(b, f) for b in blocks]) for f in ("distance_m", "left_m", "right_m")
    ]
    return est, cat, wall, cpu


def agreement(cat: list[np.ndarray], batch: pipeline.Estimate) -> tuple[float, float]:
    d, left, right = cat
    n = min(d.size, batch.distance_m.size)
    sel = d[:n] >= SKIP_M
    corr, rel = 1.0, 0.0
    for y, yb in ((left, batch.left_m), (right, batch.right_m)):
        y, yb = y[:n][sel], yb[:n][sel]
        corr = min(corr, float(np.corrcoef(y, yb)[0, 1]))
        rel = max(rel, float(np.sqrt(np.mean((y - yb) ** 2) / np.mean(yb**2))))
    return corr, rel


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--latencies", type=float, nargs="*", default=[])
    parser.add_argument("--json", default=str(Path(__file__).with_suffix(".json")))
    args = parser.parse_args()
    length = 150.0 if args.quick else 600.0
    rows = []
    for preset, kmh, variation, fs, seed in RUNS:
        sim = simulate.simulate_run(
            preset, speed_kmh=kmh, length_m=length, seed=seed, fs_hz=fs, speed_variation=variation
        )
        with tempfile.TemporaryDirectory() as tmp:
            run = io.read_run(simulate.write_run(sim, tmp))
        started = time.perf_counter()
        batch = pipeline.estimate(run)
        batch_s = time.perf_counter() - started
        factor = (batch.report["preprocessing"]["decimation"] or {}).get("factor", 1)
        top_kmh = float(np.max(run.speed_mps)) * 3.6
        row = {
            "preset": preset,
            "kmh": kmh,
            "speed_variation": variation,
            "fs_hz": fs,
            "duration_s": run.speed_mps.size / fs,
            "batch_factor": factor,
            "batch_s": batch_s,
        }
        for name, cfg, kwargs in (
            ("planned", None, {}),
            ("batch_factor", None, {"top_speed_kmh": top_kmh}),
            ("no_decimate", pipeline.EstimateConfig(decimate=False), {}),
        ):
            est, cat, wall, cpu = stream(run, cfg, **kwargs)
            corr, rel = agreement(cat, batch)
            row[name] = {
                "factor": est.decimation_factor,
                "wall_s": wall,
                "cpu_s": cpu,
                "times_real_time": row["duration_s"] / wall,
                "corr": corr,
                "rms_rel": rel,
            }
        row["by_latency"] = {}
        for latency in args.latencies:
            _, cat, _, _ = stream(run, None, latency_s=latency)
            corr, rel = agreement(cat, batch)
            row["by_latency"][f"{latency:g}"] = {"corr": corr, "rms_rel": rel}
        for name in ("planned", "batch_factor"):
            row[name]["speedup_cpu"] = row["no_decimate"]["cpu_s"] / row[name]["cpu_s"]
        rows.append(row)
        duration = row["duration_s"]
        print(f"{preset:20s} {kmh:5.2f} km/h {fs:6.0f} Hz {duration:6.0f} s  batch q={factor}")
        for name in ("planned", "batch_factor", "no_decimate"):
            r = row[name]
            extra = f" speed-up x{r['speedup_cpu']:.2f} (CPU)" if "speedup_cpu" in r else ""
            print(
                f"   {name:13s} q={r['factor']:<3d} {r['times_real_time']:7.0f}x real time  "
                f"corr {r['corr']:.4f}  RMS diff {100 * r['rms_rel']:5.2f} %{extra}"
            )
        for latency, r in row["by_latency"].items():
            rms = 100 * r["rms_rel"]
            print(f"   latency {latency:>4s} s  corr {r['corr']:.4f}  RMS diff {rms:5.2f} %")
    Path(args.json).write_text(
        json.dumps({"chunk": CHUNK, "length_m": length, "runs": rows}, indent=1)
    )


if __name__ == "__main__":
    main()
