"""StreamEstimator: allocations per push (tracemalloc) and throughput, against an older tree.

The baseline is ``python/effprof/streaming.py`` and ``stream_decimation.py`` of another commit
(``--baseline``, default the tree before the streaming buffers were reused), loaded from git
into this process beside the current modules, so both run on the same machine state, in turns.

1. Same output: both stream the same run (1 kHz, 3 channels, simulated ``hard_field_road`` at
   3.58 km/h, repeated) and their profiles are compared bit for bit.
2. Allocations: after a warm-up, ``--pushes`` pushes of ``--chunk`` samples each under
   tracemalloc: per push the bytes held at the peak above its start (the work arrays it
   allocated and the block it returned), split into quiet pushes (no block computation) and
   pushes that complete one (every ``hop`` samples and every noise block, where the batch stages
   run on one block); and what stayed allocated after all of them.
3. Throughput, without tracemalloc: times real time by wall and CPU time, the two trees in
   alternating repetitions (medians), for each ``--chunks`` length.

    python benches/stream_estimator_alloc.py
    python benches/stream_estimator_alloc.py --pushes 300 --reps 3 --chunks 256,4096
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
import tracemalloc
import types
from pathlib import Path

import numpy as np

from effprof import simulate, streaming

ROOT = Path(__file__).resolve().parents[1]
FS = 1000.0
KMH = 3.58
#: main before the streaming buffers were reused (streamio's last commit)
DEFAULT_BASELINE = "6851bfb"


def baseline_module(rev: str) -> types.ModuleType:
    """``effprof.streaming`` as it was at ``rev`` (with that tree's block decimator)."""

    def load(name: str, path: str, replace: tuple[str, str] | None = None) -> types.ModuleType:
        src = subprocess.run(
            ["git", "-C", str(ROOT), "show", f"{rev}:{path}"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        if replace is not None:
            assert replace[0] in src, f"{path} at {rev} does not import {replace[0]!r}"
            src = src.replace(*replace)
        mod = types.ModuleType(name)
        mod.__file__ = f"{rev}:{path}"
        sys.modules[name] = mod  # dataclasses look their module up
        exec(compile(src, mod.__file__, "exec"), mod.__dict__)
        return mod

    load("_baseline_stream_decimation", "python/effprof/stream_decimation.py")
    return load(
        "_baseline_streaming",
        "python/effprof/streaming.py",
        (
            "from effprof.stream_decimation import BlockDecimator",
            "from _baseline_stream_decimation import BlockDecimator",
        ),
    )


def signals(repeats: int) -> np.ndarray:
    sim = simulate.simulate_run("hard_field_road", speed_kmh=KMH, length_m=300.0, seed=3, fs_hz=FS)
    accel = np.vstack([sim.acc_left, sim.acc_right, sim.acc_axle])
    return np.tile(accel, repeats)


def stream(module: types.ModuleType, accel: np.ndarray, chunk: int) -> list[np.ndarray]:
    est = module.StreamEstimator(sample_rate_hz=FS, speed_kmh=KMH)
    blocks = [est.push(*accel[:, i : i + chunk]) for i in range(0, accel.shape[1], chunk)]
    blocks.append(est.flush())
    return [np.concatenate([getattr(b, f) for b in blocks]) for f in ("distance_m", "left_m")]


def quiet_push(core, n0: int) -> bool:
    """True if the analysis samples a push added (from ``n0``, after any decimation) reached
    none of the fixed positions of a block computation (every hop, every noise block)."""
    n1 = core.n_seen
    return all(n0 // step == n1 // step for step in (core.hop, core.noise_block))


def allocations(module: types.ModuleType, accel: np.ndarray, chunk: int, pushes: int) -> dict:
    est = module.StreamEstimator(sample_rate_hz=FS, speed_kmh=KMH)
    warm = max(200_000 // chunk, 20)  # past the first blocks and buffer compactions
    need = (warm + pushes) * chunk
    reps = -(-need // accel.shape[1])
    data = np.tile(accel, reps) if reps > 1 else accel
    pos = 0
    for _ in range(warm):
        est.push(*data[:, pos : pos + chunk])
        pos += chunk
    core = est._core
    quiet_peaks, loud_peaks, returned = [], [], 0
    tracemalloc.start()
    start = tracemalloc.get_traced_memory()[0]
    for _ in range(pushes):
        n0 = core.n_seen
        before = tracemalloc.get_traced_memory()[0]
        tracemalloc.reset_peak()
        block = est.push(*data[:, pos : pos + chunk])
        peak = tracemalloc.get_traced_memory()[1] - before
        quiet = quiet_push(core, n0)
        (quiet_peaks if quiet else loud_peaks).append(peak)
        returned += 3 * 8 * len(block)
        del block
        pos += chunk
    retained = tracemalloc.get_traced_memory()[0] - start
    tracemalloc.stop()
    every = quiet_peaks + loud_peaks
    return {
        "chunk": chunk,
        "pushes": pushes,
        "quiet_pushes": len(quiet_peaks),
        "quiet_peak_bytes_median": statistics.median(quiet_peaks) if quiet_peaks else None,
        "quiet_peak_bytes_max": max(quiet_peaks) if quiet_peaks else None,
        "block_push_peak_bytes_median": statistics.median(loud_peaks) if loud_peaks else None,
        "peak_bytes_mean_per_push": sum(every) / len(every),
        "returned_bytes_mean_per_push": returned / pushes,
        "retained_bytes_after_all": retained,
    }


def throughput(modules: dict, accel: np.ndarray, chunk: int, reps: int) -> dict:
    duration = accel.shape[1] / FS
    cpu: dict[str, list[float]] = {name: [] for name in modules}
    wall: dict[str, list[float]] = {name: [] for name in modules}
    for _ in range(reps):
        for name, module in modules.items():  # alternating: the same machine state for both
            est = module.StreamEstimator(sample_rate_hz=FS, speed_kmh=KMH)
            c0, t0 = time.process_time(), time.perf_counter()
            for i in range(0, accel.shape[1], chunk):
                est.push(*accel[:, i : i + chunk])
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
    out: dict = {"chunk": chunk, "stream_s": duration, "reps": reps}
    for name in modules:
        out[f"{name}_x_rt_cpu"] = duration / statistics.median(cpu[name])
        out[f"{name}_x_rt_wall"] = duration / statistics.median(wall[name])
    out["speedup_cpu"] = statistics.median(cpu["before"]) / statistics.median(cpu["after"])
    out["speedup_wall"] = statistics.median(wall["before"]) / statistics.median(wall["after"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default=DEFAULT_BASELINE, help="git revision to compare with")
    ap.add_argument("--chunk", type=int, default=4096, help="chunk of the allocation pass")
    ap.add_argument("--pushes", type=int, default=1000, help="pushes under tracemalloc")
    ap.add_argument("--chunks", default="256,4096,65536", help="chunk lengths timed")
    ap.add_argument("--reps", type=int, default=5, help="alternating repetitions timed")
    ap.add_argument("--repeats", type=int, default=4, help="copies of the 300 m run timed")
    ap.add_argument("--json", type=Path, default=ROOT / "benches" / "stream_estimator_alloc.json")
    args = ap.parse_args()
    modules = {"before": baseline_module(args.baseline), "after": streaming}
    accel = signals(args.repeats)
    result: dict = {"baseline": args.baseline, "fs_hz": FS, "speed_kmh": KMH}

    same = [
        all(
            np.array_equal(a, b)
            for a, b in zip(
                stream(modules["before"], accel, c), stream(modules["after"], accel, c), strict=True
            )
        )
        for c in (1000, 4096)
    ]
    result["bit_identical"] = all(same)
    print(f"profiles bit-identical to {args.baseline}: {all(same)}", flush=True)

    result["allocations"] = {}
    for name, module in modules.items():
        a = allocations(module, accel, args.chunk, args.pushes)
        result["allocations"][name] = a
        print(
            f"{name:6s} chunk {a['chunk']}: quiet pushes {a['quiet_pushes']}/{a['pushes']} peak "
            f"median {a['quiet_peak_bytes_median']} B (max {a['quiet_peak_bytes_max']}); pushes "
            f"with a block computation {a['block_push_peak_bytes_median']} B median; mean "
            f"{a['peak_bytes_mean_per_push']:.0f} B/push (returned "
            f"{a['returned_bytes_mean_per_push']:.0f}); "
            f"retained {a['retained_bytes_after_all']} B",
            flush=True,
        )
    result["throughput"] = []
    for chunk in (int(c) for c in args.chunks.split(",")):
        t = throughput(modules, accel, chunk, args.reps)
        result["throughput"].append(t)
        print(
            f"chunk {chunk}: before {t['before_x_rt_cpu']:.0f}x real time (CPU; wall "
            f"{t['before_x_rt_wall']:.0f}x), after {t['after_x_rt_cpu']:.0f}x (wall "
            f"{t['after_x_rt_wall']:.0f}x): {t['speedup_cpu']:.2f}x by CPU, "
            f"{t['speedup_wall']:.2f}x by wall",
            flush=True,
        )
    args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
