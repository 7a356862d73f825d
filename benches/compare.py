"""Peer benchmark: effprof's RobustICA against its NumPy reference, FastICA and Picard.

Run as a script (not a test), with the optional benchmark extra installed::

    pip install '.[bench]'
    python benches/compare.py            # full table, JSON next to this file
    python benches/compare.py --quick    # smaller T, fewer repetitions

Every method sees the same data in the same process. Times are medians over repetitions run in a
shuffled order and are also given as "passes of X": the time of one read pass ``w @ X`` timed in
the same shuffled schedule (so it meets X in the same cache state as the methods do), so ratios
stay meaningful on a shared, noisy machine. Peak memory is measured in one extra call per method,
outside the medians: the resident set high-water mark above the level before the call (Linux
``/proc/self/clear_refs``, after returning freed heap memory to the OS), which also sees
allocations made by native code. That call runs on fresh pages; its time is reported as "first
call" (what a one-off call costs). The timed calls follow one more untimed call each and run
without that reset, as in a program that calls the method repeatedly. Separation quality is the
Amari index of the global matrix (estimated unmixing times true mixing). The NumPy reference
runs with BLAS limited to one thread (with threadpoolctl installed, part of the bench extra):
its result then does not depend on how BLAS splits its sums, so its Amari index, which the
targets compare effprof's with, is the same in every run.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import random
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import effprof
from effprof import reference


@dataclass
class Case:
    name: str
    n: int
    T: int
    kind: str  # "profile" (2 sub-Gaussian + 1 heavy-tailed) or "mixed" (sub/super alternating)


@dataclass
class Outcome:
    times_s: list[float] = field(default_factory=list)
    n_iter: int | None = None
    amari: float | None = None
    peak_mib: float | None = None
    first_call_s: float | None = None
    error: str | None = None


def make_sources(case: Case, rng: np.random.Generator) -> np.ndarray:
    """Independent unit-variance sources, ``n × T``."""
    t = np.arange(case.T)
    rows = []
    for k in range(case.n):
        if case.kind == "profile" and k == 2 or case.kind == "mixed" and k % 2 == 1:
            rows.append(rng.standard_t(5, case.T))  # heavy-tailed: noise bursts
        elif k % 3 == 0:
            # profile-like sub-Gaussian: a slowly phase-modulated oscillation
            phase = np.cumsum(rng.normal(0.0, 0.02, case.T))
            rows.append(np.sin(2 * np.pi * (0.003 + 0.001 * k) * t + phase))
        else:
            rows.append(rng.uniform(-1.0, 1.0, case.T))
    s = np.asarray(rows)
    s -= s.mean(axis=1, keepdims=True)
    s /= s.std(axis=1, keepdims=True)
    return s


def amari_index(g: np.ndarray) -> float:
    """Amari index of a global (unmixing · mixing) matrix: 0 for a scaled permutation."""
    p = np.abs(g)
    n = p.shape[0]
    if n < 2:
        return 0.0
    rows = (p.sum(axis=1) / p.max(axis=1) - 1).sum()
    cols = (p.sum(axis=0) / p.max(axis=0) - 1).sum()
    return float((rows + cols) / (2 * n * (n - 1)))


def unmixing_from_sources(x: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The linear map B with ``s = B (x - mean)``, by least squares (exact for linear methods)."""
    xc = x - x.mean(axis=1, keepdims=True)
    sc = s - s.mean(axis=1, keepdims=True)
    return np.linalg.solve(xc @ xc.T, xc @ sc.T).T


def _release_free_memory() -> None:
    """Return freed heap memory to the OS (glibc ``malloc_trim``), so that a method's allocations
    show up as new resident pages instead of silently reusing what an earlier call freed.
    effprof's idle output buffer (kept for reuse by the next call) is released too, so its
    sources count as new memory like everyone else's."""
    effprof.clear_buffer_cache()
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


def _rss_reset() -> int | None:
    _release_free_memory()
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return _status_kib("VmRSS")
    except OSError:
        return None


def _status_kib(key: str) -> int | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def _effprof(mode: str) -> Callable[[np.ndarray], tuple[np.ndarray, int]]:
    def run(x: np.ndarray) -> tuple[np.ndarray, int]:
        r = effprof.robustica(x, mode=mode)
        return r.sources, int(np.sum(r.n_iter))

    return run


def one_blas_thread() -> contextlib.AbstractContextManager:
    """BLAS limited to one thread (threadpoolctl, an optional bench dependency), so that the
    NumPy reference sums in the same order, and so gives the same result, in every run; without
    threadpoolctl, as NumPy is configured."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def run_reference(x: np.ndarray) -> tuple[np.ndarray, int]:
    with one_blas_thread():
        r = reference.robustica(x)
    return r.sources, int(np.sum(r.n_iter))


def _fastica(algorithm: str) -> Callable[[np.ndarray], tuple[np.ndarray, int]]:
    def run(x: np.ndarray) -> tuple[np.ndarray, int]:
        from sklearn.decomposition import FastICA

        model = FastICA(algorithm=algorithm, whiten="unit-variance", random_state=0)
        s = model.fit_transform(x.T).T
        return s, int(model.n_iter_)

    return run


def _picard(**options: bool) -> Callable[[np.ndarray], tuple[np.ndarray, int]]:
    def run(x: np.ndarray) -> tuple[np.ndarray, int]:
        from picard import picard

        _, _, y, n_iter = picard(x, random_state=0, return_n_iter=True, **options)
        return y, int(n_iter)

    return run


METHODS: dict[str, Callable[[np.ndarray], tuple[np.ndarray, int]]] = {
    "effprof.robustica": _effprof("auto"),
    "effprof datapass": _effprof("datapass"),
    "effprof.reference": run_reference,
    "FastICA parallel": _fastica("parallel"),
    "FastICA deflation": _fastica("deflation"),
    "Picard ortho": _picard(ortho=True),
    "Picard extended": _picard(ortho=True, extended=True),
}


def available(name: str) -> str | None:
    """None when the method can run, else why not."""
    module = {"FastICA": "sklearn", "Picard": "picard"}.get(name.split()[0])
    if module is None:
        return None
    try:
        __import__(module)
    except ImportError:
        return f"{module} not installed (pip install 'effprof[bench]')"
    return None


READ_PASS = "one read pass (w @ X)"


def read_pass(x: np.ndarray) -> None:
    """The unit of "passes of X": one read of the data, ``w @ X`` in NumPy."""
    np.ones(x.shape[0]) @ x


def read_pass_time(x: np.ndarray, reps: int) -> float:
    """Median of back-to-back read passes (X stays in the cache between them)."""
    times = []
    for _ in range(max(reps, 5)):
        t0 = time.perf_counter()
        read_pass(x)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_case(case: Case, reps: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    s = make_sources(case, rng)
    a = rng.normal(size=(case.n, case.n))
    x = np.ascontiguousarray(a @ s)
    outcomes = {name: Outcome() for name in METHODS}
    for name, outcome in outcomes.items():
        outcome.error = available(name)

    # One untimed warm-up call per method on an excerpt: imports, thread pools (and their
    # per-thread heaps) and caches are set up once per process, not charged to whichever call
    # happens to run first. The excerpt is long enough for effprof's chunked passes to run on
    # every thread (from 8 chunks of 4096 samples on).
    warm = np.ascontiguousarray(x[:, : min(case.T, 50_000)])
    for name, outcome in outcomes.items():
        if outcome.error is None:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    METHODS[name](warm)
            except Exception as exc:  # reported below, like a failure of the timed calls
                outcome.error = f"{type(exc).__name__}: {exc}"

    # Peak memory and separation quality: one call per method, not part of the medians. Freed
    # memory is returned to the OS before it, so it is also each method's first full-size call
    # on fresh pages (what a one-off call costs): reported as "first call".
    for name, outcome in outcomes.items():
        if outcome.error is not None:
            continue
        before = _rss_reset()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t0 = time.perf_counter()
                est, n_iter = METHODS[name](x)
                outcome.first_call_s = time.perf_counter() - t0
        except Exception as exc:  # a peer failing is a result to report, not a crash
            outcome.error = f"{type(exc).__name__}: {exc}"
            continue
        peak = _status_kib("VmHWM")
        if before is not None and peak is not None:
            outcome.peak_mib = max(peak - before, 0) / 1024
        outcome.n_iter = n_iter
        outcome.amari = amari_index(unmixing_from_sources(x, est) @ a)
        del est

    # The measurement above handed every method's memory back to the OS (and emptied effprof's
    # output-buffer cache): one more untimed full-size call each, so that the timed calls below
    # all run in the steady state of a program that calls the method repeatedly, not the first
    # of them on fresh pages again.
    for name, outcome in outcomes.items():
        if outcome.error is None:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                METHODS[name](x)

    # The read pass is timed inside the same shuffled schedule, so that it meets X in the same
    # cache state as the methods (after a peer's large allocations X is no longer cached).
    passes: list[float] = []
    schedule = [name for name in METHODS if outcomes[name].error is None] + [READ_PASS]
    schedule *= reps
    random.Random(seed).shuffle(schedule)
    previous = None
    for name in schedule:
        if os.environ.get("COMPARE_TRACE"):
            print(f"  after {previous}: {name}", end="", flush=True)
        if name == READ_PASS:
            t0 = time.perf_counter()
            read_pass(x)
            passes.append(time.perf_counter() - t0)
            if os.environ.get("COMPARE_TRACE"):
                print(f" {passes[-1] * 1e3:.1f} ms")
            previous = name
            continue
        outcome = outcomes[name]
        if outcome.error is not None:
            continue
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                METHODS[name](x)
        except Exception as exc:
            outcome.error = f"{type(exc).__name__}: {exc}"
            continue
        outcome.times_s.append(time.perf_counter() - t0)
        if os.environ.get("COMPARE_TRACE"):
            print(f" {outcome.times_s[-1] * 1e3:.1f} ms")
        previous = name

    one_pass = statistics.median(passes)
    warm_pass = read_pass_time(x, reps)
    rows = {}
    for name, o in outcomes.items():
        med = statistics.median(o.times_s) if o.times_s else None
        rows[name] = {
            "median_s": med,
            "passes_of_x": med / one_pass if med else None,
            "n_iter": o.n_iter,
            "amari": o.amari,
            "peak_mib": o.peak_mib,
            "first_call_s": o.first_call_s,
            "error": o.error,
            "repetitions": len(o.times_s),
            "times_s": o.times_s,
        }
    return {
        "case": case.__dict__,
        "input_mib": x.nbytes / 2**20,
        # every method returns the n x T sources
        "output_mib": x.nbytes / 2**20,
        "read_pass_s": one_pass,
        # back-to-back passes, X cached: for reference, not used in the ratios
        "read_pass_cached_s": warm_pass,
        "methods": rows,
    }


def fmt(value: float | None, spec: str) -> str:
    return "—" if value is None else format(value, spec)


def print_table(result: dict) -> None:
    c = result["case"]
    print(
        f"\n{c['name']}: n = {c['n']}, T = {c['T']:.0e}, input {result['input_mib']:.1f} MiB, "
        f"one read pass {result['read_pass_s'] * 1e3:.2f} ms in the schedule "
        f"({result['read_pass_cached_s'] * 1e3:.2f} ms back to back)"
    )
    base = result["methods"]["effprof.robustica"]["median_s"]
    header = (
        f"{'method':<20}{'median':>10}{'passes':>9}{'vs effprof':>12}{'iters':>7}"
        f"{'Amari':>9}{'peak MiB':>10}{'first call':>12}"
    )
    print(header)
    print("-" * len(header))
    for name, r in result["methods"].items():
        if r["error"]:
            print(f"{name:<20}  skipped: {r['error']}")
            continue
        ratio = r["median_s"] / base if base else None
        first_ms = None if r["first_call_s"] is None else r["first_call_s"] * 1e3
        print(
            f"{name:<20}{fmt(r['median_s'] * 1e3, '9.1f')}ms{fmt(r['passes_of_x'], '9.1f')}"
            f"{fmt(ratio, '11.1f')}×{fmt(r['n_iter'], '7d')}{fmt(r['amari'], '9.4f')}"
            f"{fmt(r['peak_mib'], '10.1f')}{fmt(first_ms, '10.1f')}ms"
        )


def check_targets(results: list[dict]) -> list[tuple[str, bool, str]]:
    """The performance targets of issue 5, evaluated on this run."""
    by_name = {r["case"]["name"]: r for r in results}
    checks = []

    def ratio(case: dict, peer: str) -> float | None:
        mine = case["methods"]["effprof.robustica"]["median_s"]
        other = case["methods"][peer]["median_s"]
        return other / mine if mine and other else None

    big = by_name.get("n3-T1e6")
    if big is not None:
        for peer in ("FastICA parallel", "effprof.reference"):
            r = ratio(big, peer)
            checks.append((f"n3-T1e6: >= 40x faster than {peer}", bool(r and r >= 40),
                           fmt(r, ".1f") + "x"))  # fmt: skip
        passes = big["methods"]["effprof.robustica"]["passes_of_x"]
        checks.append(("n3-T1e6: <= 5 read passes of X", bool(passes and passes <= 5),
                       fmt(passes, ".2f")))  # fmt: skip
    wide = by_name.get("n16-T1e5")
    if wide is not None:
        r = ratio(wide, "FastICA parallel")
        checks.append(("n16-T1e5: >= 3x faster than FastICA parallel", bool(r and r >= 3),
                       fmt(r, ".1f") + "x"))  # fmt: skip
    for case in results:
        name = case["case"]["name"]
        mine = case["methods"]["effprof.robustica"]
        ref = case["methods"]["effprof.reference"]
        if mine["amari"] is not None and ref["amari"] is not None:
            # Same algorithm: the last iterates differ at the level of the termination tolerance
            # (rounding-noise steps, docs/algorithm.md, "The published behaviour and the
            # reproducible stop"), so "no worse" is judged to 0.1 %.
            ok = mine["amari"] <= ref["amari"] * (1 + 1e-3)
            checks.append((f"{name}: Amari <= reference (to 0.1 %)", ok,
                           f"{mine['amari']:.5e} vs {ref['amari']:.5e}"))  # fmt: skip
        if mine["peak_mib"] is not None:
            # the input is resident before the call: peak above it vs output + 10 % of both
            budget = case["output_mib"] + 0.1 * (case["input_mib"] + case["output_mib"])
            value = f"+{mine['peak_mib']:.1f} MiB over the input (budget +{budget:.1f})"
            checks.append((f"{name}: peak memory <= input + output + 10 %",
                           mine["peak_mib"] <= budget, value))  # fmt: skip
    return checks


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="T up to 1e5, 3 repetitions")
    parser.add_argument("--reps", type=int, default=None, help="repetitions per method (≥ 5)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--case", action="append", help="run only this case (repeatable)")
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("compare.json"))
    args = parser.parse_args(argv)
    reps = args.reps or (3 if args.quick else 5)
    cases = [
        Case("n3-T1e4", 3, 10_000, "profile"),
        Case("n3-T1e5", 3, 100_000, "profile"),
        Case("n3-T1e6", 3, 1_000_000, "profile"),
        Case("n8-T1e5", 8, 100_000, "mixed"),
        Case("n16-T1e5", 16, 100_000, "mixed"),
    ]
    if args.quick:
        cases = [c for c in cases if c.T <= 100_000]
    if args.case:
        unknown = set(args.case) - {c.name for c in cases}
        if unknown:
            parser.error(f"unknown case {sorted(unknown)}; choose from {[c.name for c in cases]}")
        cases = [c for c in cases if c.name in args.case]
    results = []
    for case in cases:
        result = bench_case(case, reps, args.seed)
        print_table(result)
        results.append(result)
    checks = check_targets(results)
    print("\ntargets (issue 5):")
    for text, ok, value in checks:
        print(f"  [{'ok' if ok else 'MISSED'}] {text}: {value}")
    payload = {
        "targets": [{"target": t, "met": ok, "value": v} for t, ok, v in checks],
        "effprof_version": effprof.__version__,
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "repetitions": reps,
        "results": results,
    }
    args.out.write_text(json.dumps(payload, indent=2))
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
