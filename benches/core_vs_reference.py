"""Benchmark: the Rust core (effprof.robustica) against the pure-NumPy reference.

Times, on the same data with the same options:
  * one fit to convergence (default options: prewhitening, orthogonalization, tol = 1e-3);
  * one iteration, as the difference between fixed-trajectory fits (tol < 0) of 2m and m
    iterations per source divided by m·k, which removes the fixed costs (centering, whitening,
    mixing estimate);
for n = 3 channels with T = 1e4, 1e5, 1e6 samples and n = 16 with T = 1e5. Each time is the
median of several repetitions. Both implementations run in this process, one after the other,
so the speed-up ratio (reference / core) is measured against a baseline on the same machine
under the same load; a NumPy covariance pass (X X^T) is timed too, as a machine-speed yardstick.
The reference runs with one BLAS thread (threadpoolctl, when installed) unless --blas-threads
says otherwise: its small matrix-vector products are faster single-threaded (measured: n = 16,
T = 1e5 fit 0.74 s with one thread, 2.65 s with two on a loaded 2-core machine), so this is the
stronger baseline and the ratios are conservative.

Usage: python benches/core_vs_reference.py [--repeat N] [--quick] [--out results.json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import platform
import statistics
import time
import warnings
from pathlib import Path

import numpy as np

import effprof
from effprof import ica, reference

CASES = [(3, 10_000), (3, 100_000), (3, 1_000_000), (16, 100_000)]
QUICK_CASES = [(3, 10_000), (8, 20_000)]
ITERATIONS = 5  # m: per-iteration time from fits of 2m and m iterations per source


def mixture(n: int, n_samples: int, seed: int = 0) -> np.ndarray:
    """Well-conditioned mixture of alternately sub- and super-Gaussian unit-variance sources."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n):
        s = rng.uniform(-1, 1, n_samples) if i % 2 == 0 else rng.laplace(size=n_samples)
        rows.append((s - s.mean()) / s.std())
    q1, _ = np.linalg.qr(rng.standard_normal((n, n)))
    q2, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return q1 @ np.diag(np.linspace(1.0, 3.0, n)) @ q2 @ np.vstack(rows)


def median_time(function, repeat: int) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def blas_limit(threads: int | None):
    """Context manager limiting BLAS threads (a no-op without threadpoolctl or when None)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return contextlib.nullcontext()
    return threadpool_limits(threads, user_api="blas") if threads else contextlib.nullcontext()


def measure(n: int, n_samples: int, repeat: int, blas_threads: int | None = 1) -> dict:
    x = mixture(n, n_samples)
    # fewer repetitions of the slow reference on the largest inputs
    slow_repeat = max(1, repeat if n * n_samples <= 1_000_000 else repeat // 2)
    row: dict = {"n": n, "T": n_samples}
    row["numpy_covariance_s"], _ = median_time(lambda: x @ x.T, repeat)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ica.ConvergenceWarning)
        for name, module, reps in (("core", ica, repeat), ("reference", reference, slow_repeat)):
            with blas_limit(blas_threads if module is reference else None):
                fit_time, result = median_time(lambda m=module: m.robustica(x), reps)
                # Per-iteration cost of the data-pass iteration: in the default moment-tensor
                # mode an iteration costs microseconds and the difference would be noise.
                per_iter = {"mode": "datapass"} if module is ica else {}
                short, _ = median_time(
                    lambda m=module, o=per_iter: m.robustica(x, tol=-1, max_iter=ITERATIONS, **o),
                    reps,
                )
                long, _ = median_time(
                    lambda m=module, o=per_iter: m.robustica(
                        x, tol=-1, max_iter=2 * ITERATIONS, **o
                    ),
                    reps,
                )
            row[f"{name}_fit_s"] = fit_time
            row[f"{name}_iterations"] = int(np.sum(result.n_iter))
            row[f"{name}_per_iteration_s"] = max(long - short, 0.0) / (ITERATIONS * n)
    row["fit_speedup"] = row["reference_fit_s"] / row["core_fit_s"]
    row["iteration_speedup"] = row["reference_per_iteration_s"] / max(
        row["core_per_iteration_s"], 1e-12
    )
    row["core_iteration_in_covariance_passes"] = (
        row["core_per_iteration_s"] / row["numpy_covariance_s"]
    )
    return row


def print_table(rows: list[dict]) -> None:
    header = (
        f"{'n':>3} {'T':>9} | {'core fit':>10} {'ref fit':>10} {'ratio':>7} | "
        f"{'core/iter':>10} {'ref/iter':>10} {'ratio':>7} | {'iters c/r':>9} | {'iter/XXᵀ':>8}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        print(
            f"{r['n']:>3} {r['T']:>9} | {r['core_fit_s'] * 1e3:>8.2f}ms "
            f"{r['reference_fit_s'] * 1e3:>8.1f}ms {r['fit_speedup']:>6.1f}x | "
            f"{r['core_per_iteration_s'] * 1e3:>8.3f}ms "
            f"{r['reference_per_iteration_s'] * 1e3:>8.2f}ms "
            f"{r['iteration_speedup']:>6.1f}x | "
            f"{r['core_iterations']:>4}/{r['reference_iterations']:<4} | "
            f"{r['core_iteration_in_covariance_passes']:>8.2f}"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="repetitions per timing (median)")
    parser.add_argument(
        "--blas-threads",
        type=int,
        default=1,
        help="BLAS threads for the reference (0: library default); default 1, its fastest",
    )
    parser.add_argument("--quick", action="store_true", help="small sizes only (smoke test)")
    parser.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).with_name("core_vs_reference.json"),
        help="where to write the JSON results (default: next to this script)",
    )
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be at least 1")
    rows = []
    for n, n_samples in QUICK_CASES if args.quick else CASES:
        rows.append(measure(n, n_samples, args.repeat, args.blas_threads or None))
        print(f"measured n={n}, T={n_samples}", flush=True)
    print_table(rows)
    report = {
        "effprof": effprof.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "repeat": args.repeat,
        "reference_blas_threads": args.blas_threads or "default",
        "options": "defaults (prewhiten, orthogonalization, tol=1e-3, max_iter=1000)",
        "per_iteration": f"(t(max_iter={2 * ITERATIONS}) - t(max_iter={ITERATIONS})) / "
        f"({ITERATIONS} * n), tol=-1",
        "results": rows,
    }
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
