"""`effprof stream` throughput (times real time) and peak memory on >= 4 GB of raw input.

1. In process: a 1 kHz 3-channel stream (a simulated 300 m run at 3.58 km/h, repeated) through
   ``StreamEstimator`` in chunks of 4096 samples, at the default latency and at 10 s; the batch
   ``effprof.estimate`` of one repetition is timed in the same process as the baseline.
2. The command: raw float64 frames generated on the fly and piped into
   ``effprof stream - --format f64`` until ``--gigabytes`` have gone through. The frames are
   those of a 1 kHz 32-channel logger of which three channels are the accelerometers (the
   others ``skip``), so 4 GB is 4.3 hours of driving (15.6 million samples per channel). The
   command's resident memory is sampled as the stream goes (``/proc/PID/status``) and its peak
   taken from ``getrusage``; nothing is kept on disk but the command's output, removed at the
   end.

    python benches/stream_throughput.py                 # 4 GB
    python benches/stream_throughput.py --gigabytes 0.5
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from effprof import io, pipeline, simulate
from effprof.streaming import DEFAULT_LATENCY_S, StreamEstimator

FS = 1000.0
KMH = 3.58
LOGGER_CHANNELS = 32


def _rss_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def in_process(accel: np.ndarray, run: io.Run, repeats: int) -> dict:
    t0 = time.perf_counter()
    pipeline.estimate(run)
    batch_s = time.perf_counter() - t0
    duration = accel.shape[1] / FS
    out = {"batch_x_rt": duration / batch_s}
    for latency in (DEFAULT_LATENCY_S, 10.0):
        est = StreamEstimator(sample_rate_hz=FS, speed_kmh=KMH, latency_s=latency)
        t0 = time.perf_counter()
        for _ in range(repeats):
            for i in range(0, accel.shape[1], 4096):
                est.push(*accel[:, i : i + 4096])
        elapsed = time.perf_counter() - t0
        out[f"stream_x_rt_latency_{latency:g}"] = repeats * duration / elapsed
        print(
            f"in process, latency {latency:g} s: {repeats * duration / elapsed:.0f}x real time "
            f"(batch estimate of {duration:.0f} s: {duration / batch_s:.0f}x)",
            flush=True,
        )
    return out


def through_command(accel: np.ndarray, gigabytes: float, out_dir: Path) -> dict:
    frames = np.zeros((accel.shape[1], LOGGER_CHANNELS), dtype="<f8")
    frames[:, :3] = accel.T
    frames[:, 3:] = np.random.default_rng(0).normal(size=(accel.shape[1], LOGGER_CHANNELS - 3))
    payload = memoryview(frames.tobytes())
    total = int(gigabytes * 1e9)
    channels = ",".join(["left", "right", "noise"] + ["skip"] * (LOGGER_CHANNELS - 3))
    cmd = [
        sys.executable, "-m", "effprof.cli", "stream", "-", "--format", "f64",
        "--channels", channels, "--fs", str(FS), "--speed-kmh", str(KMH),
        "-o", str(out_dir), "-q",
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    samples: list[tuple[float, float]] = []
    sent = 0
    done = threading.Event()

    def watch() -> None:
        while not done.wait(2.0):
            rss = _rss_mib(proc.pid)
            if rss is not None:
                samples.append((sent / 1e9, rss))

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    t0 = time.perf_counter()
    last = t0
    assert proc.stdin is not None
    try:
        while sent < total:
            piece = payload[: min(len(payload), total - sent)]
            piece = piece[: len(piece) - len(piece) % (8 * LOGGER_CHANNELS)]
            proc.stdin.write(piece)
            sent += len(piece)
            now = time.perf_counter()
            if now - last > 30:
                last = now
                rss = samples[-1][1] if samples else float("nan")
                print(
                    f"  {sent / 1e9:.2f} GB in {now - t0:.0f} s "
                    f"({sent / (8 * LOGGER_CHANNELS) / FS / (now - t0):.0f}x real time), "
                    f"RSS {rss:.0f} MiB",
                    flush=True,
                )
        proc.stdin.close()
        code = proc.wait()
    finally:
        done.set()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    elapsed = time.perf_counter() - t0
    err = proc.stderr.read().decode() if proc.stderr else ""
    if code != 0:
        raise RuntimeError(f"effprof stream failed ({code}): {err}")
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    report = json.loads((out_dir / "report.json").read_text())
    n = report["stream"]["n_samples"]
    by_gb = {}
    for gb, rss in samples:
        by_gb.setdefault(round(gb * 2) / 2, rss)
    return {
        "gigabytes": sent / 1e9,
        "samples": n,
        "hours_of_data": n / FS / 3600,
        "elapsed_s": elapsed,
        "x_rt": n / FS / elapsed,
        "peak_rss_mib": peak,
        "rss_mib_by_gb": by_gb,
        "profile_points": report["stream"]["n_points"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gigabytes", type=float, default=4.0)
    parser.add_argument("--repeats", type=int, default=2, help="in-process repetitions (2)")
    parser.add_argument("--json", default=str(Path(__file__).with_suffix(".json")))
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="effprof-stream-throughput-"))
    try:
        sim = simulate.simulate_run("hard_field_road", speed_kmh=KMH, length_m=300.0, seed=3)
        run = io.read_run(simulate.write_run(sim, tmp / "run"))
        accel = np.vstack([sim.acc_left, sim.acc_right, sim.acc_axle])
        result = {"in_process": in_process(accel, run, args.repeats)}
        print(f"piping {args.gigabytes:g} GB of raw float64 frames into effprof stream ...")
        result["command"] = through_command(accel, args.gigabytes, tmp / "out")
        c = result["command"]
        print(
            f"effprof stream: {c['gigabytes']:.2f} GB ({c['hours_of_data']:.1f} h of 1 kHz data) "
            f"in {c['elapsed_s']:.0f} s = {c['x_rt']:.0f}x real time; peak RSS "
            f"{c['peak_rss_mib']:.0f} MiB; RSS by GB {c['rss_mib_by_gb']}"
        )
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    main()
