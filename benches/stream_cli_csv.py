"""`effprof stream RUN.toml` on long CSV runs: peak memory flat in the run's length (issue 14).

Writes (once, cached in --dir) field recordings like a logger's CSV (a time column and three
vertical accelerations at 1 kHz, ~230 MB per hour; ``benches/field_scale.py``'s recording) of
each --hours, then streams each through ``effprof stream RUN.toml -o OUT -q`` in a fresh
process (the CSV read block by block, ``effprof.stream_input``), sampling the child's resident
memory every 0.5 s and taking its own high-water mark (VmHWM, written at exit). Beside it: what
reading the same columns whole needs (4 columns x samples x 8 B), and the peak of a process
that only imports effprof's libraries (the fixed cost of Python, NumPy, SciPy, pyarrow).

    python benches/stream_cli_csv.py [--dir /tmp/effprof-stream-csv] [--hours 0.25 1 3]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from field_scale import _PEAK_WRAPPER, FS, write_recording  # noqa: E402


def _status_mib(pid: int, key: str) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as status:
            for line in status:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def stream_child(arguments: list[str], label: str) -> dict:
    peak_file = Path(os.environ.get("TMPDIR", "/tmp")) / f"stream-csv-peak-{os.getpid()}"
    peak_file.unlink(missing_ok=True)
    env = {**os.environ, "FIELD_SCALE_PEAK_FILE": str(peak_file)}
    started = time.perf_counter()
    child = subprocess.Popen(
        [sys.executable, "-c", _PEAK_WRAPPER, *arguments],
        env=env,
        stdin=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    samples = []
    while child.poll() is None:
        rss = _status_mib(child.pid, "VmRSS")
        if rss is not None:
            samples.append((round(time.perf_counter() - started, 2), round(rss, 1)))
        time.sleep(0.5)
    wall = time.perf_counter() - started
    err = child.stderr.read().decode() if child.stderr else ""
    if child.returncode:
        raise SystemExit(f"{label} failed ({child.returncode}): {err[-2000:]}")
    peak = int(peak_file.read_text()) / 1024
    peak_file.unlink()
    return {"wall_s": wall, "peak_mib": peak, "rss_mib_samples": samples}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", default="/tmp/effprof-stream-csv")
    parser.add_argument("--hours", type=float, nargs="+", default=[0.25, 1.0, 3.0])
    parser.add_argument("--json", default=str(Path(__file__).with_suffix(".json")))
    args = parser.parse_args()
    base = stream_child(
        ["import numpy, scipy.signal, pyarrow.csv, effprof.streaming, effprof.stream_input"],
        "import only",
    )
    print(f"imports only: peak {base['peak_mib']:.0f} MiB")
    rows = []
    for hours in args.hours:
        seconds = hours * 3600
        toml = write_recording(Path(args.dir) / f"{hours:g}h", seconds)
        csv = toml.parent / "field.csv"
        n = int(seconds * FS)
        out = toml.parent / "out"
        got = stream_child(
            ["-m", "effprof.cli", "stream", str(toml), "-o", str(out), "-q"], "stream"
        )
        report = json.loads((out / "report.json").read_text())
        rss = [r for _, r in got["rss_mib_samples"]]
        half = len(rss) // 2
        row = {
            "hours": hours,
            "samples": n,
            "csv_mb": csv.stat().st_size / 1e6,
            "whole_read_columns_mib": 4 * n * 8 / 2**20,
            "wall_s": got["wall_s"],
            "times_real_time": seconds / got["wall_s"],
            "peak_mib": got["peak_mib"],
            "rss_first_half_max_mib": max(rss[:half], default=float("nan")),
            "rss_second_half_max_mib": max(rss[half:], default=float("nan")),
            "rss_mib_samples": got["rss_mib_samples"][:: max(1, len(rss) // 40)],
            "n_points": report["stream"]["n_points"],
            "read": report["run"].get("read"),
        }
        rows.append(row)
        print(
            f"{hours:5g} h  CSV {row['csv_mb']:6.0f} MB  whole-read columns "
            f"{row['whole_read_columns_mib']:5.0f} MiB  stream peak {row['peak_mib']:4.0f} MiB "
            f"(RSS max 1st half {row['rss_first_half_max_mib']:.0f}, 2nd half "
            f"{row['rss_second_half_max_mib']:.0f})  {row['wall_s']:5.0f} s = "
            f"{row['times_real_time']:.0f}x real time"
        )
    Path(args.json).write_text(
        json.dumps({"imports_only_peak_mib": base["peak_mib"], "runs": rows}, indent=1)
    )


if __name__ == "__main__":
    main()
