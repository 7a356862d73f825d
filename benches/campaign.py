"""Campaign throughput: runs per minute with 1 and 2 local workers and on a Dask LocalCluster.

Simulates a campaign (default 24 runs of 100 m at 500 Hz: two terrains, three speeds), then
processes it with ``effprof.campaign.run_campaign`` into fresh folders, the three set-ups
interleaved and repeated (``--repeat``), all in this process. Reported per set-up (median over
repeats): wall time including worker start-up, runs per minute on that wall time, and the
steady rate (runs per minute between the first and the last finished run, i.e. without
start-up). Ratios against one local worker are what count on a shared machine. The Dask
overhead per run is measured two ways: (wall time on the cluster - wall time with 2 local
workers) / runs, and the round trip of a trivial task on the same cluster.

    python benches/campaign.py                 # writes benches/campaign.json
    python benches/campaign.py --runs 12 --repeat 1 --length 60

Target (issue 17): 2 local workers >= 1.8x one worker on a 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

from effprof import __version__, simulate
from effprof.campaign import run_campaign


def make_campaign(root: Path, n: int, length_m: float, fs_hz: float) -> Path:
    rows = ["run,field,speed_kmh,repeat"]
    for i in range(n):
        field = ("road", "grass")[i % 2]
        speed = (2.56, 3.58, 5.41)[(i // 2) % 3]
        sim = simulate.simulate_run(
            "hard_field_road" if field == "road" else "grass_field",
            speed_kmh=speed,
            length_m=length_m,
            seed=i,
            fs_hz=fs_hz,
            name=f"run{i:03d}",
        )
        toml = simulate.write_run(sim, root / "runs", fmt="npz")
        rows.append(f"runs/{toml.name},{field},{speed},{i // 6}")
    manifest = root / "campaign.csv"
    manifest.write_text("\n".join(rows) + "\n")
    return manifest


def timed(manifest: Path, out: Path, **kwargs) -> dict:
    finished: list[float] = []
    start = time.perf_counter()
    result = run_campaign(
        manifest,
        out,
        figures=False,
        progress=False,
        on_outcome=lambda _: finished.append(time.perf_counter()),
        **kwargs,
    )
    wall = time.perf_counter() - start
    assert result.counts == {"ok": len(result.rows)}, result.counts
    n = len(result.rows)
    steady = (n - 1) / (finished[-1] - finished[0]) * 60 if n > 1 else float("nan")
    return {"wall_s": wall, "runs_per_min": n / wall * 60, "steady_runs_per_min": steady}


def trivial(x):
    return x


def dask_round_trip(client, n: int) -> float:
    """Seconds per trivial task, submitted and gathered like the campaign's tasks."""
    from distributed import as_completed

    client.submit(trivial, -1, pure=False).result()
    start = time.perf_counter()
    futures = [client.submit(trivial, i, pure=False) for i in range(n)]
    for future in as_completed(futures, loop=client.loop):
        future.result()
    return (time.perf_counter() - start) / n


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=24)
    parser.add_argument("--length", type=float, default=100.0, help="metres per run")
    parser.add_argument("--fs", type=float, default=500.0, help="sampling rate, Hz")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--no-dask", action="store_true")
    parser.add_argument("--json", default=str(Path(__file__).with_suffix(".json")))
    args = parser.parse_args()

    root = Path(tempfile.mkdtemp(prefix="effprof-campaign-bench-"))
    cluster = client = None
    try:
        t0 = time.perf_counter()
        manifest = make_campaign(root, args.runs, args.length, args.fs)
        print(f"simulated {args.runs} runs in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        setups = {"local-1": {"workers": 1}, "local-2": {"workers": 2}}
        if not args.no_dask:
            from distributed import Client, LocalCluster

            cluster = LocalCluster(
                n_workers=2,
                processes=True,
                threads_per_worker=1,
                host="127.0.0.1",
                dashboard_address=None,
            )
            client = Client(cluster, set_as_default=False)
            client.run(lambda: __import__("effprof.batch"))  # worker imports: start-up, once
            setups["dask-2"] = {"scheduler": client}
        samples: dict[str, list[dict]] = {name: [] for name in setups}
        for k in range(args.repeat):
            for name, kwargs in setups.items():
                out = root / f"out-{name}-{k}"
                samples[name].append(timed(manifest, out, **kwargs))
                shutil.rmtree(out)
                s = samples[name][-1]
                print(
                    f"repeat {k + 1} {name}: {s['wall_s']:.1f} s, {s['runs_per_min']:.1f} runs/min "
                    f"(steady {s['steady_runs_per_min']:.1f})",
                    file=sys.stderr,
                )
        summary = {
            name: {key: statistics.median(s[key] for s in runs) for key in runs[0]}
            for name, runs in samples.items()
        }
        base = summary["local-1"]
        for values in summary.values():
            values["speedup_vs_1"] = values["runs_per_min"] / base["runs_per_min"]
            values["steady_speedup_vs_1"] = (
                values["steady_runs_per_min"] / base["steady_runs_per_min"]
            )
        document = {
            "effprof_version": __version__,
            "runs": args.runs,
            "length_m": args.length,
            "fs_hz": args.fs,
            "repeat": args.repeat,
            "cores": len(os.sched_getaffinity(0)),
            "load_average": os.getloadavg(),
            "median": summary,
            "samples": samples,
        }
        if client is not None:
            extra = (summary["dask-2"]["wall_s"] - summary["local-2"]["wall_s"]) / args.runs
            document["dask_overhead_per_run_s"] = extra
            # in steady state (the cluster's workers are warm, the local ones start per batch)
            document["dask_steady_overhead_per_run_s"] = (
                60 / summary["dask-2"]["steady_runs_per_min"]
                - 60 / summary["local-2"]["steady_runs_per_min"]
            )
            document["dask_trivial_task_s"] = dask_round_trip(client, 200)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        shutil.rmtree(root, ignore_errors=True)

    print(
        f"{'set-up':<9} {'wall s':>7} {'runs/min':>9} {'x 1 worker':>10} {'steady/min':>11} "
        f"{'x 1 worker':>10}"
    )
    for name, v in summary.items():
        print(
            f"{name:<9} {v['wall_s']:>7.1f} {v['runs_per_min']:>9.1f} {v['speedup_vs_1']:>10.2f} "
            f"{v['steady_runs_per_min']:>11.1f} {v['steady_speedup_vs_1']:>10.2f}"
        )
    if "dask_overhead_per_run_s" in document:
        print(
            f"Dask overhead per run: {document['dask_overhead_per_run_s'] * 1e3:.0f} ms vs 2 local "
            f"workers (wall), {document['dask_steady_overhead_per_run_s'] * 1e3:.0f} ms steady; "
            f"trivial task round trip {document['dask_trivial_task_s'] * 1e3:.1f} ms"
        )
    print(f"load average during the benchmark: {document['load_average']}")
    Path(args.json).write_text(json.dumps(document, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
