"""Throughput and per-chunk latency of effprof.StreamSeparator, in read passes of the same chunk.

Run as a script (one core: the stream never uses threads, and NumPy's BLAS is limited to one
thread here)::

    python benches/stream_separator.py           # n = 3 and 8, chunks 64 ... 65 536, f32/f64
    python benches/stream_separator.py --quick   # fewer chunk sizes and repetitions

Each configuration pushes a stationary mixture (after two warm-up blocks, so the separator is
``ready`` and updating every 4096 samples as at its defaults) chunk by chunk with ``out=`` (the
steady state: no allocation). The baseline is one read pass of the same chunk, ``W @ chunk``
into a preallocated array (NumPy, the same dtype), timed interleaved with the pushes in the same
run, so the ratio "push / read pass" stays meaningful on a loaded machine. Times are medians over
repetitions of a sweep over the record; per-chunk latency percentiles come from timing every
call of one sweep. Tiny chunks (1 and 8 samples) give the per-call overhead.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import effprof  # noqa: E402


def mixture(n: int, T: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    s = np.concatenate([rng.uniform(-1, 1, (n - n // 2, T)), rng.laplace(size=(n // 2, T))], axis=0)
    a = rng.normal(size=(n, n)) + 2 * np.eye(n)
    return np.ascontiguousarray(a @ s + 1.0)


def measure(n: int, dtype, chunk: int, total: int, reps: int) -> dict:
    x = mixture(n, total + 2 * 4096).astype(dtype)
    warm, data = x[:, : 2 * 4096], x[:, 2 * 4096 :]
    sep = effprof.StreamSeparator(n, dtype=dtype)
    sep.push(warm)
    assert sep.ready
    w = sep.separating.astype(dtype)
    out = np.empty((n, chunk), dtype=dtype)
    ref = np.empty((n, chunk), dtype=dtype)
    chunks = [data[:, t : t + chunk] for t in range(0, total - chunk + 1, chunk)]
    push_times, pass_times = [], []
    for _ in range(reps):
        t0 = time.perf_counter()
        for c in chunks:
            sep.push(c, out=out)
        push_times.append((time.perf_counter() - t0) / len(chunks))
        t0 = time.perf_counter()
        for c in chunks:
            np.matmul(w, c, out=ref)
        pass_times.append((time.perf_counter() - t0) / len(chunks))
    # latency distribution of single calls (one sweep)
    lat = np.empty(len(chunks))
    for j, c in enumerate(chunks):
        t0 = time.perf_counter()
        sep.push(c, out=out)
        lat[j] = time.perf_counter() - t0
    push = statistics.median(push_times)
    read = statistics.median(pass_times)
    return {
        "n": n,
        "dtype": np.dtype(dtype).name,
        "chunk": chunk,
        "push_us": push * 1e6,
        "read_pass_us": read * 1e6,
        "passes": push / read,
        "msamples_per_s": chunk / push / 1e6,
        "latency_p50_us": float(np.percentile(lat, 50) * 1e6),
        "latency_p99_us": float(np.percentile(lat, 99) * 1e6),
        "latency_max_us": float(lat.max() * 1e6),
    }


def overhead(n: int, reps: int) -> dict:
    """Per-call cost of tiny chunks (1 and 8 samples) with out=, and of an empty Python call."""
    x = mixture(n, 3 * 4096)
    sep = effprof.StreamSeparator(n)
    sep.push(x[:, : 2 * 4096])
    result = {"n": n}
    for m in (1, 8):
        c = np.ascontiguousarray(x[:, -m:])
        out = np.empty((n, m))
        calls = 20_000
        best = []
        for _ in range(reps):
            t0 = time.perf_counter()
            for _ in range(calls):
                sep.push(c, out=out)
            best.append((time.perf_counter() - t0) / calls)
        result[f"push_{m}_us"] = statistics.median(best) * 1e6
        t0 = time.perf_counter()
        for _ in range(calls):
            sep.push(c)
        result[f"push_{m}_new_array_us"] = (time.perf_counter() - t0) / calls * 1e6

    def nothing(c, out=None):
        return out

    t0 = time.perf_counter()
    for _ in range(20_000):
        nothing(c, out=out)
    result["python_call_us"] = (time.perf_counter() - t0) / 20_000 * 1e6
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    chunks = (64, 4096, 65536) if args.quick else (64, 256, 1024, 4096, 16384, 65536)
    reps = 3 if args.quick else 7
    total = 1 << 19 if args.quick else 1 << 20
    rows = []
    for n in (3, 8):
        for dtype in (np.float64, np.float32):
            for chunk in chunks:
                r = measure(n, dtype, chunk, total, reps)
                rows.append(r)
                print(
                    f"n={n} {r['dtype']:7s} chunk {chunk:6d}: push {r['push_us']:9.2f} us  "
                    f"read pass {r['read_pass_us']:8.2f} us  = {r['passes']:5.2f} passes  "
                    f"{r['msamples_per_s']:7.1f} Msamples/s  p99 {r['latency_p99_us']:.1f} us",
                    flush=True,
                )
    over = [overhead(n, reps) for n in (3, 8)]
    for o in over:
        print(
            f"n={o['n']}: per call, 1 sample {o['push_1_us']:.2f} us, 8 samples "
            f"{o['push_8_us']:.2f} us (new output array: {o['push_1_new_array_us']:.2f} us); "
            f"an empty Python call {o['python_call_us']:.2f} us"
        )
    here = Path(__file__).with_suffix("")
    here.with_suffix(".json").write_text(
        json.dumps({"machine": platform.platform(), "rows": rows, "overhead": over}, indent=1)
    )


if __name__ == "__main__":
    main()
