"""A whole field recording: `effprof estimate` on 1 hour at 1 kHz (3.6 million samples).

Writes (once, cached in --dir) a CSV like a logger's: a time column and the three vertical
accelerations of a tractor at 4 km/h over a 4 km field (about 230 MB), plus its run
description; then runs `effprof estimate RUN -o OUT --no-figures` in a fresh process, timing
the wall clock and reading the child's peak resident memory (and that of a process that only
imports the same libraries, the fixed cost of Python, NumPy, SciPy and pyarrow), with the load
average beside every timing, and, as the baseline in the same process, a plain read of the same
columns with numpy.loadtxt (what reading cost before). ``--full-rate`` also times the run with
``--no-decimate`` (every one of the 3.6 million samples analysed).

Targets (issue 16 §5): wall <= 8 s with reading included; peak memory <= 3x the raw float64
size of the columns used (4 x 3.6e6 x 8 B = 115 MB -> 346 MB).

    python benches/field_scale.py [--dir /tmp/effprof-field] [--seconds 3600] [--repeat 1]
"""

from __future__ import annotations

import argparse
import json
import os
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


#: run in the child: its own VmHWM (the high-water mark of the memory the command itself
#: mapped) written at exit. ``ru_maxrss`` from wait4 is not that: exec records the forked
#: copy of the parent's high-water mark into it, so a parent that ever held more than the
#: command (e.g. after writing the recording) would be reported instead.
_PEAK_WRAPPER = """
import atexit, os, runpy, sys
def _peak():
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmHWM:"):
                with open(os.environ["FIELD_SCALE_PEAK_FILE"], "w") as out:
                    out.write(line.split()[1])
atexit.register(_peak)
sys.argv = sys.argv[1:]
if sys.argv[0] == "-m":
    sys.argv = sys.argv[1:]
    runpy.run_module(sys.argv[0], run_name="__main__", alter_sys=True)
else:
    exec(compile(sys.argv[0], "<command>", "exec"))
"""


def _child_peak_mb(
    arguments: list[str],
) -> tuple[float, float, float, subprocess.CompletedProcess]:
    """Wall time, the child's own peak resident memory (VmHWM, MB) and wait4's ru_maxrss (MB)
    of ``python ARGUMENTS`` run in a fresh process."""
    peak_file = Path(os.environ.get("TMPDIR", "/tmp")) / f"field-scale-peak-{os.getpid()}"
    peak_file.unlink(missing_ok=True)
    command = [sys.executable, "-c", _PEAK_WRAPPER, *arguments]
    env = {**os.environ, "FIELD_SCALE_PEAK_FILE": str(peak_file)}
    start = time.perf_counter()
    pid = os.fork()
    if pid == 0:  # the child: exec the command with stdin from /dev/null
        with open(os.devnull, "rb") as null_in:
            os.dup2(null_in.fileno(), 0)
        os.execve(command[0], command, env)
    _, status, usage = os.wait4(pid, 0)
    wall = time.perf_counter() - start
    code = os.waitstatus_to_exitcode(status)
    done = subprocess.CompletedProcess(command, code)
    try:
        own_peak = int(peak_file.read_text()) / 1024
        peak_file.unlink()
    except (OSError, ValueError):
        own_peak = float("nan")
    return wall, own_peak, usage.ru_maxrss / 1024, done


def run_estimate(toml: Path, out: Path, *extra: str) -> dict:
    load = os.getloadavg()[0]
    command = ["-m", "effprof", "estimate", str(toml), "-o", str(out)]
    wall, peak, maxrss, done = _child_peak_mb([*command, "--no-figures", "--quiet", *extra])
    if done.returncode != 0:
        raise SystemExit(f"effprof estimate failed (exit {done.returncode})")
    report = json.loads((out / "report.json").read_text())
    return {
        "wall_s": wall,
        "peak_rss_mb": peak,
        "wait4_maxrss_mb": maxrss,
        "load_average_1min": round(load, 2),
        "decimation": report["preprocessing"].get("decimation"),
    }


def libraries_peak_mb() -> float:
    """Peak memory of a process that only imports what `effprof estimate` imports."""
    code = "import effprof.cli, effprof.pipeline, scipy.signal, scipy.optimize, pyarrow.csv"
    _, peak, _, _ = _child_peak_mb([code])
    return peak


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
    parser.add_argument(
        "--full-rate", action="store_true", help="also run with --no-decimate (every sample)"
    )
    args = parser.parse_args()
    toml = write_recording(args.dir, args.seconds)
    csv_path = args.dir / "field.csv"
    n = int(args.seconds * FS)
    raw_mb = 4 * n * 8 / 2**20  # time + three channels, float64
    libraries = libraries_peak_mb()
    runs = [run_estimate(toml, args.dir / f"out-{k}") for k in range(args.repeat)]
    best = min(r["wall_s"] for r in runs)
    peak = max(r["peak_rss_mb"] for r in runs)
    report = {
        "samples": n,
        "csv_mb": round(csv_path.stat().st_size / 2**20, 1),
        "raw_float64_mb_of_used_columns": round(raw_mb, 1),
        "runs": [
            {k: (round(v, 2) if isinstance(v, float) else v) for k, v in r.items()} for r in runs
        ],
        "estimate_wall_s_best": round(best, 2),
        "estimate_peak_rss_mb": round(peak, 1),
        "peak_over_raw": round(peak / raw_mb, 2),
        "imports_only_peak_rss_mb": round(libraries, 1),
        "peak_above_imports_over_raw": round((peak - libraries) / raw_mb, 2),
        "targets": {"wall_s": 8.0, "peak_over_raw": 3.0},
    }
    if args.full_rate:
        full = run_estimate(toml, args.dir / "out-full", "--no-decimate")
        report["full_rate_run"] = {
            k: round(v, 2) if isinstance(v, float) else v for k, v in full.items()
        }
        report["full_rate_over_decimated_wall"] = round(full["wall_s"] / best, 2)
    if not args.no_baseline:
        load = os.getloadavg()[0]
        loadtxt = baseline_loadtxt(csv_path)
        report["baseline_numpy_loadtxt_read_s"] = round(loadtxt, 2)
        report["baseline_load_average_1min"] = round(load, 2)
        report["estimate_over_loadtxt_read"] = round(best / loadtxt, 2)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
