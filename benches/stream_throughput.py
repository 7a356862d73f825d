"""`effprof stream` throughput (times real time) and peak memory on >= 4 GB of raw input.

1. In process: a 1 kHz 3-channel stream (a simulated 300 m run at 3.58 km/h, repeated) through
   ``StreamEstimator`` in chunks of 4096 samples, at the default latency and at 10 s; the batch
   ``effprof.estimate`` of one repetition is timed in the same process as the baseline.
2. The command: raw float64 frames generated on the fly and piped into
   ``effprof stream - --format f64`` until ``--gigabytes`` have gone through. By default the
   frames are pure 3-channel frames (left, right, midpoint: 24 bytes per sample), so 4 GB at
   1 kHz is 46 hours of driving; ``--logger-channels 32`` pads each frame to a 32-channel
   logger's (the other channels ``skip``), ``--fs`` sets the sampling rate of the whole run (a
   faster rate puts more frames through in the same time). The command's resident memory is
   sampled as the stream goes (``/proc/PID/status``) and its peak is the command's own high-water
   mark: ``VmHWM`` of its last sample and the maximum resident set that ``/usr/bin/time``
   reports for it. (Not ``getrusage(RUSAGE_CHILDREN)`` of this process, the earlier method: a
   child forked from a large process starts with the parent's resident set as its high-water
   mark, which Linux carries over the ``exec``; the 1.6 GB this process holds after simulating
   at 10 kHz showed up as the command's "peak".) Nothing is kept on disk but the command's
   output, removed at the end.

    python benches/stream_throughput.py                          # 4 GB, 1 kHz, 3 channels
    python benches/stream_throughput.py --gigabytes 0.5
    python benches/stream_throughput.py --fs 10000 --skip-in-process  # 4 GB sooner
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


def _status_mib(pid: int, key: str = "VmRSS") -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def _child_of(pid: int) -> int | None:
    """The (one) child of ``pid``: the command that ``/usr/bin/time`` runs."""
    try:
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return None
    return int(children[0]) if children else None


def in_process(accel: np.ndarray, run: io.Run, repeats: int, fs: float) -> dict:
    """Times real time of StreamEstimator and of the batch estimate, by wall and CPU time."""
    c0, t0 = time.process_time(), time.perf_counter()
    pipeline.estimate(run)
    batch_s, batch_cpu = time.perf_counter() - t0, time.process_time() - c0
    duration = accel.shape[1] / fs
    out = {"batch_x_rt": duration / batch_s, "batch_x_rt_cpu": duration / batch_cpu}
    for latency in (DEFAULT_LATENCY_S, 10.0):
        est = StreamEstimator(sample_rate_hz=fs, speed_kmh=KMH, latency_s=latency)
        c0, t0 = time.process_time(), time.perf_counter()
        for _ in range(repeats):
            for i in range(0, accel.shape[1], 4096):
                est.push(*accel[:, i : i + 4096])
        elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
        out[f"stream_x_rt_latency_{latency:g}"] = repeats * duration / elapsed
        out[f"stream_x_rt_cpu_latency_{latency:g}"] = repeats * duration / cpu
        print(
            f"in process, latency {latency:g} s: {repeats * duration / elapsed:.0f}x real time "
            f"(CPU time: {repeats * duration / cpu:.0f}x); batch estimate of {duration:.0f} s: "
            f"{duration / batch_s:.0f}x (CPU {duration / batch_cpu:.0f}x)",
            flush=True,
        )
    return out


def through_command(
    accel: np.ndarray, gigabytes: float, out_dir: Path, fs: float, logger_channels: int
) -> dict:
    frames = np.zeros((accel.shape[1], logger_channels), dtype="<f8")
    frames[:, :3] = accel.T
    frames[:, 3:] = np.random.default_rng(0).normal(size=(accel.shape[1], logger_channels - 3))
    frame_bytes = 8 * logger_channels
    payload = memoryview(frames.tobytes())
    total = int(gigabytes * 1e9) // frame_bytes * frame_bytes  # whole frames
    channels = ",".join(["left", "right", "noise"] + ["skip"] * (logger_channels - 3))
    cmd = [
        sys.executable, "-m", "effprof.cli", "stream", "-", "--format", "f64",
        "--channels", channels, "--fs", str(fs), "--speed-kmh", str(KMH),
        "-o", str(out_dir), "-q",
    ]  # fmt: skip
    timer = Path(shutil.which("time") or "/usr/bin/time")
    peak_file = out_dir.parent / "peak-kib.txt"
    if timer.is_file():
        cmd = [str(timer), "-f", "%M", "-o", str(peak_file), *cmd]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    target: list[int | None] = [None if timer.is_file() else proc.pid]
    hwm: list[float] = []
    samples: list[tuple[float, float]] = []
    sent = 0
    done = threading.Event()

    def watch() -> None:
        while not done.wait(2.0):
            if target[0] is None:
                target[0] = _child_of(proc.pid)
            if target[0] is None:
                continue
            rss = _status_mib(target[0])
            if rss is not None:
                samples.append((sent / 1e9, rss))
            high = _status_mib(target[0], "VmHWM")
            if high is not None:
                hwm.append(high)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    t0 = time.perf_counter()
    last = t0
    assert proc.stdin is not None
    try:
        while sent < total:
            piece = payload[: min(len(payload), total - sent)]
            piece = piece[: len(piece) - len(piece) % frame_bytes]
            proc.stdin.write(piece)
            sent += len(piece)
            now = time.perf_counter()
            if now - last > 30:
                last = now
                rss = samples[-1][1] if samples else float("nan")
                print(
                    f"  {sent / 1e9:.2f} GB in {now - t0:.0f} s "
                    f"({sent / frame_bytes / fs / (now - t0):.0f}x real time), "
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
    peaks = hwm[-1:]
    if peak_file.is_file():
        peaks.append(int(peak_file.read_text().split()[-1]) / 1024)
    peak = max(peaks) if peaks else float("nan")
    report = json.loads((out_dir / "report.json").read_text())
    n = report["stream"]["n_samples"]
    by_gb = {}
    for gb, rss in samples:
        by_gb.setdefault(round(gb * 2) / 2, rss)
    return {
        "gigabytes": sent / 1e9,
        "fs_hz": fs,
        "frame_channels": logger_channels,
        "samples": n,
        "hours_of_data": n / fs / 3600,
        "elapsed_s": elapsed,
        "x_rt": n / fs / elapsed,
        "frames_per_s": n / elapsed,
        "cpu_s": resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime
        + resource.getrusage(resource.RUSAGE_CHILDREN).ru_stime,
        "peak_rss_mib": peak,
        "peak_rss_method": "max of the last VmHWM sample and /usr/bin/time's %M"
        if peak_file.is_file()
        else "last VmHWM sample (every 2 s)",
        "rss_mib_by_gb": by_gb,
        "profile_points": report["stream"]["n_points"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gigabytes", type=float, default=4.0)
    parser.add_argument("--repeats", type=int, default=2, help="in-process repetitions (2)")
    parser.add_argument("--fs", type=float, default=FS, help="sampling rate, Hz (1000)")
    parser.add_argument(
        "--logger-channels", type=int, default=3, help="values per frame, >= 3 (3: pure)"
    )
    parser.add_argument("--skip-in-process", action="store_true")
    parser.add_argument("--json", default=str(Path(__file__).with_suffix(".json")))
    args = parser.parse_args()
    if args.logger_channels < 3:
        parser.error("--logger-channels must be at least 3 (left, right, noise)")
    tmp = Path(tempfile.mkdtemp(prefix="effprof-stream-throughput-"))
    try:
        sim = simulate.simulate_run(
            "hard_field_road", speed_kmh=KMH, length_m=300.0, seed=3, fs_hz=args.fs
        )
        accel = np.vstack([sim.acc_left, sim.acc_right, sim.acc_axle])
        result: dict = {"load_average_start": os.getloadavg()}
        if not args.skip_in_process:
            run = io.read_run(simulate.write_run(sim, tmp / "run"))
            result["in_process"] = in_process(accel, run, args.repeats, args.fs)
        print(
            f"piping {args.gigabytes:g} GB of raw float64 {args.logger_channels}-channel frames "
            f"at {args.fs:g} Hz into effprof stream ..."
        )
        result["command"] = through_command(
            accel, args.gigabytes, tmp / "out", args.fs, args.logger_channels
        )
        result["load_average_end"] = os.getloadavg()
        c = result["command"]
        print(
            f"effprof stream: {c['gigabytes']:.2f} GB ({c['samples']} frames, "
            f"{c['hours_of_data']:.1f} h at {args.fs:g} Hz) in {c['elapsed_s']:.0f} s = "
            f"{c['x_rt']:.0f}x real time ({c['frames_per_s'] / 1e3:.0f} k frames/s; CPU "
            f"{c['cpu_s']:.0f} s); peak RSS {c['peak_rss_mib']:.0f} MiB; RSS by GB "
            f"{c['rss_mib_by_gb']}"
        )
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    main()
