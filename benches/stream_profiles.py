"""Streamed vs batch effective profiles, by latency (issue 14 §2; chooses DEFAULT_LATENCY_S).

Each simulated run (several terrain presets, 2-10 km/h, one with a varying speed) is estimated
once with ``effprof.estimate`` on the whole record and streamed through
``effprof.StreamEstimator`` in chunks of random length at every latency. After the first 20 m
the streamed profiles are compared with the batch ones: correlation and RMS difference relative
to the batch profile's RMS, worst of the two tracks. Target at the default latency: correlation
>= 0.99 and RMS difference <= 10 %. The smallest latency meeting both on every run is printed.

    python benches/stream_profiles.py            # all runs, latencies 60 30 20 10 3 1 s
    python benches/stream_profiles.py --quick    # three runs, latencies 30 10 3 s
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from effprof import io, pipeline, simulate
from effprof.streaming import DEFAULT_LATENCY_S, StreamEstimator

SKIP_M = 20.0
TARGET_CORR = 0.99
TARGET_RMS = 0.10
RUNS = (
    # preset, km/h, relative speed variation, seed
    ("hard_field_road", 2.0, 0.0, 11),
    ("hard_field_road", 3.58, 0.0, 12),
    ("hard_field_road", 10.0, 0.0, 13),
    ("grass_field", 3.58, 0.0, 21),
    ("grass_field", 6.0, 0.15, 22),
    ("corn_stubble_field", 2.56, 0.0, 31),
    ("corn_stubble_field", 8.0, 0.0, 32),
)
QUICK_RUNS = (RUNS[1], RUNS[4], RUNS[6])
SHORT_RUNS = (RUNS[1], RUNS[2], RUNS[4], RUNS[6])


def stream_run(run: io.Run, latency_s: float, rng: np.random.Generator) -> tuple:
    est = StreamEstimator(
        sample_rate_hz=run.fs_hz, latency_s=latency_s, vehicle=dict(run.vehicle or {})
    )
    a, v = run.accel, np.asarray(run.speed_mps, dtype=float)
    n = v.size
    blocks, pos = [], 0
    started = time.perf_counter()
    while pos < n:
        sl = slice(pos, min(n, pos + int(rng.integers(1, 8192))))
        blocks.append(est.push(a["left"][sl], a["right"][sl], a["noise"][sl], speed=v[sl]))
        pos = sl.stop
    blocks.append(est.flush())
    elapsed = time.perf_counter() - started
    d = np.concatenate([b.distance_m for b in blocks])
    left = np.concatenate([b.left_m for b in blocks])
    right = np.concatenate([b.right_m for b in blocks])
    return d, left, right, n / run.fs_hz / elapsed


def agreement(d: np.ndarray, streamed: np.ndarray, batch: np.ndarray) -> tuple[float, float]:
    sel = d >= SKIP_M
    y, yb = streamed[sel], batch[: d.size][sel]
    corr = float(np.corrcoef(y, yb)[0, 1])
    rel = float(np.sqrt(np.mean((y - yb) ** 2)) / np.sqrt(np.mean(yb**2)))
    return corr, rel


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--runs", choices=("all", "short"), default="all")
    parser.add_argument("--length", type=float, default=250.0, help="metres per run (250)")
    parser.add_argument("--latencies", type=float, nargs="+", default=None)
    parser.add_argument("--json", default=str(Path(__file__).with_suffix(".json")))
    args = parser.parse_args()
    runs = QUICK_RUNS if args.quick else (SHORT_RUNS if args.runs == "short" else RUNS)
    latencies = args.latencies or ([30.0, 10.0, 3.0] if args.quick else [60, 30, 20, 10, 3, 1])
    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="effprof-stream-bench-"))
    for preset, kmh, variation, seed in runs:
        sim = simulate.simulate_run(
            preset, speed_kmh=kmh, length_m=args.length, seed=seed, speed_variation=variation
        )
        run = io.read_run(simulate.write_run(sim, tmp / f"{preset}-{kmh:g}"))
        t0 = time.perf_counter()
        batch = pipeline.estimate(run)
        batch_xrt = v_size(run) / run.fs_hz / (time.perf_counter() - t0)
        label = f"{preset} {kmh:g} km/h" + (f" ±{variation:.0%}" if variation else "")
        for latency in latencies:
            rng = np.random.default_rng(seed)
            d, left, right, xrt = stream_run(run, float(latency), rng)
            if not np.allclose(d, batch.distance_m[: d.size]) or d.size != batch.distance_m.size:
                raise AssertionError(f"{label}: streamed grid differs from the batch grid")
            cl, rl = agreement(d, left, batch.left_m)
            cr, rr = agreement(d, right, batch.right_m)
            row = {
                "run": label,
                "latency_s": float(latency),
                "corr": min(cl, cr),
                "rms_diff": max(rl, rr),
                "stream_x_rt": xrt,
                "batch_x_rt": batch_xrt,
            }
            rows.append(row)
            print(
                f"{label:<30} latency {latency:>5g} s: corr {row['corr']:.4f}  RMS diff "
                f"{100 * row['rms_diff']:5.1f} %  stream {xrt:6.0f}x RT (batch {batch_xrt:.0f}x)",
                flush=True,
            )
    print()
    print(f"{'latency s':>9} {'worst corr':>10} {'worst RMS diff':>14} {'meets target':>12}")
    ok_latencies = []
    for latency in latencies:
        sel = [r for r in rows if r["latency_s"] == float(latency)]
        corr = min(r["corr"] for r in sel)
        rms = max(r["rms_diff"] for r in sel)
        ok = corr >= TARGET_CORR and rms <= TARGET_RMS
        if ok:
            ok_latencies.append(float(latency))
        print(f"{latency:>9g} {corr:>10.4f} {100 * rms:>13.1f}% {'yes' if ok else 'no':>12}")
    best = min(ok_latencies) if ok_latencies else None
    print(
        f"\nsmallest latency meeting the target on every run: {best} s "
        f"(DEFAULT_LATENCY_S = {DEFAULT_LATENCY_S:g} s)"
    )
    Path(args.json).write_text(
        json.dumps({"rows": rows, "smallest_ok_latency_s": best}, indent=1) + "\n"
    )


def v_size(run: io.Run) -> int:
    return int(np.asarray(run.speed_mps).size)


if __name__ == "__main__":
    main()
