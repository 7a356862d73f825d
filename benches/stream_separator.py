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

"Samples" are time samples (frames of ``n`` channel values: a chunk of 4096 samples is
``n x 4096`` values), as the chunk lengths are counted; channel-samples per second (``n`` times
as many) are reported beside them. Both the wall time (``perf_counter``) and the calling
thread's CPU time (``thread_time``, less disturbed by other processes on a shared machine) are
taken; ``--runs R`` repeats the whole sweep and reports the median and the range over the runs.
For n = 3, chunk 4096 the cost of the update at each block end is split out by a second
separator with ``update_every = 2**19`` (no update inside the timed pushes).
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
from effprof import mixtures  # noqa: E402


def mixture(n: int, T: int, seed: int = 0) -> np.ndarray:
    return np.ascontiguousarray(mixtures.mixture(n, T, seed)[0])


def measure(n: int, dtype, chunk: int, total: int, reps: int, update_every: int = 4096) -> dict:
    warm_len = update_every + 2 * 4096
    x = mixture(n, total + warm_len).astype(dtype)
    warm, data = x[:, :warm_len], x[:, warm_len:]
    sep = effprof.StreamSeparator(n, dtype=dtype, update_every=update_every)
    sep.push(warm)
    assert sep.ready
    w = sep.separating.astype(dtype)
    out = np.empty((n, chunk), dtype=dtype)
    ref = np.empty((n, chunk), dtype=dtype)
    chunks = [data[:, t : t + chunk] for t in range(0, total - chunk + 1, chunk)]
    push_times, pass_times, push_cpu, pass_cpu = [], [], [], []
    for _ in range(reps):
        c0, t0 = time.thread_time(), time.perf_counter()
        for c in chunks:
            sep.push(c, out=out)
        push_times.append((time.perf_counter() - t0) / len(chunks))
        push_cpu.append((time.thread_time() - c0) / len(chunks))
        c0, t0 = time.thread_time(), time.perf_counter()
        for c in chunks:
            np.matmul(w, c, out=ref)
        pass_times.append((time.perf_counter() - t0) / len(chunks))
        pass_cpu.append((time.thread_time() - c0) / len(chunks))
    # latency distribution of single calls (one sweep)
    lat = np.empty(len(chunks))
    for j, c in enumerate(chunks):
        t0 = time.perf_counter()
        sep.push(c, out=out)
        lat[j] = time.perf_counter() - t0
    push = statistics.median(push_times)
    read = statistics.median(pass_times)
    cpu_push, cpu_read = statistics.median(push_cpu), statistics.median(pass_cpu)
    return {
        "n": n,
        "dtype": np.dtype(dtype).name,
        "chunk": chunk,
        "update_every": update_every,
        "push_us": push * 1e6,
        "read_pass_us": read * 1e6,
        "passes": push / read,
        "msamples_per_s": chunk / push / 1e6,
        "mchannel_samples_per_s": n * chunk / push / 1e6,
        "cpu_push_us": cpu_push * 1e6,
        "cpu_read_pass_us": cpu_read * 1e6,
        "cpu_passes": cpu_push / cpu_read,
        "cpu_msamples_per_s": chunk / cpu_push / 1e6,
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
        best, cpu = [], []
        for _ in range(reps):
            c0, t0 = time.thread_time(), time.perf_counter()
            for _ in range(calls):
                sep.push(c, out=out)
            best.append((time.perf_counter() - t0) / calls)
            cpu.append((time.thread_time() - c0) / calls)
        result[f"push_{m}_us"] = statistics.median(best) * 1e6
        result[f"cpu_push_{m}_us"] = statistics.median(cpu) * 1e6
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


def spread(values: list[float]) -> dict:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def summarise(runs: list[list[dict]], keys: tuple[str, ...]) -> list[dict]:
    """Per configuration: the median and range over the runs of each of ``keys``."""
    out = []
    for rows in zip(*runs, strict=True):
        first = rows[0]
        entry = {k: v for k, v in first.items() if k in ("n", "dtype", "chunk", "update_every")}
        for key in keys:
            entry[key] = spread([r[key] for r in rows])
        out.append(entry)
    return out


def sweep(chunks: tuple[int, ...], total: int, reps: int, verbose: bool) -> list[dict]:
    rows = []
    configs = [(n, dt, c, 4096) for n in (3, 8) for dt in (np.float64, np.float32) for c in chunks]
    configs += [(3, np.float64, 4096, 1 << 19), (3, np.float32, 4096, 1 << 19)]
    for n, dtype, chunk, every in configs:
        r = measure(n, dtype, chunk, total, reps, every)
        rows.append(r)
        if verbose:
            print(
                f"n={n} {r['dtype']:7s} chunk {chunk:6d} update_every {every:6d}: push "
                f"{r['push_us']:9.2f} us = {r['passes']:5.2f} passes (cpu {r['cpu_passes']:5.2f})"
                f"  {r['msamples_per_s']:6.1f} M samples/s ({r['mchannel_samples_per_s']:6.1f} M "
                f"channel-samples/s; cpu {r['cpu_msamples_per_s']:6.1f})  p99 "
                f"{r['latency_p99_us']:.1f} us",
                flush=True,
            )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--runs", type=int, default=1, help="repeat the whole sweep (1)")
    args = parser.parse_args()
    chunks = (64, 4096, 65536) if args.quick else (64, 256, 1024, 4096, 16384, 65536)
    reps = 3 if args.quick else 7
    total = 1 << 19 if args.quick else 1 << 20
    runs, overheads, loads = [], [], []
    for i in range(args.runs):
        loads.append(os.getloadavg()[0])
        print(f"run {i + 1}/{args.runs} (load average {loads[-1]:.1f})", flush=True)
        runs.append(sweep(chunks, total, reps, verbose=True))
        overheads.append([overhead(n, reps) for n in (3, 8)])
        for o in overheads[-1]:
            print(
                f"n={o['n']}: per call, 1 sample {o['push_1_us']:.2f} us (cpu "
                f"{o['cpu_push_1_us']:.2f}), 8 samples {o['push_8_us']:.2f} us (new output "
                f"array: {o['push_1_new_array_us']:.2f} us); an empty Python call "
                f"{o['python_call_us']:.2f} us",
                flush=True,
            )
    keys = (
        "push_us", "read_pass_us", "passes", "msamples_per_s", "mchannel_samples_per_s",
        "cpu_push_us", "cpu_read_pass_us", "cpu_passes", "cpu_msamples_per_s", "latency_p99_us",
    )  # fmt: skip
    summary = summarise(runs, keys)
    over = summarise(overheads, ("push_1_us", "cpu_push_1_us", "push_8_us", "python_call_us"))
    print(f"\nmedian [range] over {args.runs} run(s):")
    for e in summary:
        p, c, m = e["passes"], e["cpu_passes"], e["msamples_per_s"]
        print(
            f"n={e['n']} {e['dtype']:7s} chunk {e['chunk']:6d} every {e['update_every']:6d}: "
            f"{p['median']:5.2f} [{p['min']:.2f}-{p['max']:.2f}] passes, cpu "
            f"{c['median']:5.2f} [{c['min']:.2f}-{c['max']:.2f}]; {m['median']:6.1f} "
            f"[{m['min']:.1f}-{m['max']:.1f}] M samples/s"
        )
    for o in over:
        q = o["cpu_push_1_us"]
        print(
            f"n={o['n']}: 1-sample push, cpu {q['median']:.2f} [{q['min']:.2f}-{q['max']:.2f}] us"
        )
    here = Path(__file__).with_suffix("")
    here.with_suffix(".json").write_text(
        json.dumps(
            {
                "machine": platform.platform(),
                "load_average": loads,
                "summary": summary,
                "overhead_summary": over,
                "runs": runs,
                "overhead": overheads,
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
