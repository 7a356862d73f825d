"""A whole field recording: `effprof estimate` on 1 hour at 1 kHz (3.6 million samples).

Writes (once, cached in --dir) a CSV like a logger's: a time column and the three vertical
accelerations of a tractor at 4 km/h over a 4 km field (about 230 MB), plus its run
description; then runs `effprof estimate RUN -o OUT --no-figures` in a fresh process, timing
the wall clock and reading the child's peak resident memory, and, as the baseline in the same
process, a plain read of the same columns with numpy.loadtxt (what reading cost before).

Targets (issue 16 §5): wall <= 8 s with reading included; peak memory <= 3x the raw float64
size of the columns used (4 x 3.6e6 x 8 B = 115 MB -> 346 MB).

    python benches/field_scale.py [--dir /tmp/effprof-field] [--seconds 3600] [--repeat 1]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

FS = 1000.0
SPEED_KMH = 4.0


def write_recording(directory: Path, seconds: float) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    csv_path = directory / "field.csv"
    toml_path = directory / "field.toml"
    n = int(seconds * FS)
    if not csv_path.exists() or csv_path.stat().st_size < n * 30:
        rng = np.random.default_rng(0)
        t = np.arange(n) / FS
        # smooth terrain-like motion plus sensor noise, in m/s²
        kernel = np.hanning(401)
        kernel /= kernel.sum()
        base = [np.convolve(rng.standard_normal(n), kernel, "same") * 20 for _ in range(2)]
        left = base[0] + 0.05 * rng.standard_normal(n)
        right = base[1] + 0.05 * rng.standard_normal(n)
        mid = 0.5 * (base[0] + base[1]) + 0.05 * rng.standard_normal(n)
        try:
            import pyarrow as pa
            from pyarrow import csv as pacsv

            table = pa.table({"t": t, "acc_l": left, "acc_r": right, "acc_mid": mid})
            tmp = csv_path.with_suffix(".tmp")
            pacsv.write_csv(table, tmp)
            os.replace(tmp, csv_path)
        except ImportError:
            np.savetxt(
                csv_path,
                np.column_stack([t, left, right, mid]),
                delimiter=",",
                header="t,acc_l,acc_r,acc_mid",
                comments="",
                fmt="%.9g",
            )
    toml_path.write_text(
        '[run]\nfile = "field.csv"\ntime_column = "t"\n'
        f"speed_kmh = {SPEED_KMH}\n"
        '[channels]\nleft = "acc_l"\nright = "acc_r"\nnoise = "acc_mid"\n',
        encoding="utf-8",
    )
    return toml_path


def run_estimate(toml: Path, out: Path) -> dict:
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    start = time.perf_counter()
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "effprof",
            "estimate",
            str(toml),
            "-o",
            str(out),
            "--no-figures",
            "--quiet",
        ],
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - start
    peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    if result.returncode != 0:
        raise SystemExit(f"effprof estimate failed:\n{result.stderr}")
    del before  # the children peak is a maximum over every child so far
    return {"wall_s": wall, "peak_rss_mb": peak_kib / 1024}


def baseline_loadtxt(csv_path: Path) -> float:
    start = time.perf_counter()
    np.loadtxt(csv_path, delimiter=",", skiprows=1, usecols=(0, 1, 2, 3))
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", default="/tmp/effprof-field", type=Path)
    parser.add_argument("--seconds", default=3600.0, type=float)
    parser.add_argument("--repeat", default=1, type=int)
    parser.add_argument("--no-baseline", action="store_true")
    args = parser.parse_args()
    toml = write_recording(args.dir, args.seconds)
    csv_path = args.dir / "field.csv"
    n = int(args.seconds * FS)
    raw_mb = 4 * n * 8 / 2**20  # time + three channels, float64
    runs = [run_estimate(toml, args.dir / f"out-{k}") for k in range(args.repeat)]
    best = min(r["wall_s"] for r in runs)
    report = {
        "samples": n,
        "csv_mb": csv_path.stat().st_size / 2**20,
        "raw_float64_mb_of_used_columns": raw_mb,
        "estimate_wall_s": [round(r["wall_s"], 2) for r in runs],
        "estimate_peak_rss_mb": round(max(r["peak_rss_mb"] for r in runs), 1),
        "peak_over_raw": round(max(r["peak_rss_mb"] for r in runs) / raw_mb, 2),
        "targets": {"wall_s": 8.0, "peak_over_raw": 3.0},
    }
    if not args.no_baseline:
        loadtxt = baseline_loadtxt(csv_path)
        report["baseline_numpy_loadtxt_read_s"] = round(loadtxt, 2)
        report["estimate_over_loadtxt_read"] = round(best / loadtxt, 2)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
