"""Early decimation: the same runs analysed at their full 1 kHz rate and decimated.

For every model family of benches/accuracy.py (vehicle, soil/tyre, terrain) and a few speeds,
one run is simulated at 1 kHz and estimated twice with the default configuration: with
``decimate=False`` (every sample) and with the default decimation to the analysis rate. The
same run simulated at 200 Hz (a DAQ at an ordinary rate, left as it is) is estimated too. The
table gives the RMSE against the true effective profile and the roughness C and W of each, and
the worst differences of the decimated estimate from the full-rate one.

    python benches/decimation.py [--length 120] [--speeds 2,5,10] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import accuracy  # noqa: E402  (the families and the simulation of benches/accuracy.py)

from effprof import io, pipeline, simulate  # noqa: E402


def _run(family: accuracy.Family, speed: float, fs: float, length: float, tmp: Path) -> Any:
    sim = accuracy._simulate(family, speed, 0, length, fs, tmp)
    run = io.read_run(simulate.write_run(sim, tmp / f"{family.name}-{speed:g}-{fs:g}"))
    if family.vehicle_table == "none":
        run.vehicle = {}
    elif family.vehicle_table == "nominal":
        run.vehicle = {k: v for k, v in run.vehicle.items() if k not in accuracy.VEHICLE_KEYS} | (
            simulate.get_vehicle("midsize").to_dict()
        )
    return run


def _figures(est: pipeline.Estimate, seconds: float) -> dict[str, Any]:
    truth = est.validation["truth"]
    rough = est.roughness
    decimation = est.report["preprocessing"].get("decimation")
    return {
        "rmse_mm": 1e3 * float(np.mean([truth[t]["rmse_m"] for t in ("left", "right")])),
        "C_m3": [rough[t].C_m3 for t in ("left", "right")],
        "W": [rough[t].W for t in ("left", "right")],
        "analysis_rate_hz": decimation["analysis_rate_hz"] if decimation else None,
        "seconds": seconds,
    }


def _estimate(run: Any, **config: Any) -> dict[str, Any]:
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est = pipeline.estimate(run, pipeline.EstimateConfig(**config))
    return _figures(est, time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--length", type=float, default=120.0, help="run length in m (120)")
    parser.add_argument("--speeds", default="2,5,10", help="speeds in km/h (2,5,10)")
    parser.add_argument("--json", type=Path, default=None, help="write the records here")
    args = parser.parse_args()
    speeds = [float(s) for s in args.speeds.split(",")]
    records = []
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        for family in accuracy.FAMILIES:
            for speed in speeds:
                run = _run(family, speed, 1000.0, args.length, tmp)
                full = _estimate(run, decimate=False)
                decimated = _estimate(run)
                native = _estimate(_run(family, speed, 200.0, args.length, tmp))
                records.append(
                    {
                        "family": family.name,
                        "speed_kmh": speed,
                        "full_1khz": full,
                        "decimated": decimated,
                        "native_200hz": native,
                    }
                )
                print(_row(records[-1]), flush=True)
    summary = _summary(records)
    print(json.dumps(summary, indent=2))
    if args.json:
        args.json.write_text(json.dumps({"records": records, "summary": summary}, indent=2))


def _row(r: dict[str, Any]) -> str:
    f, d, n = r["full_1khz"], r["decimated"], r["native_200hz"]
    return (
        f"| {r['family']} | {r['speed_kmh']:g} | {d['analysis_rate_hz']:g} | "
        f"{f['rmse_mm']:.3f} | {d['rmse_mm']:.3f} | {n['rmse_mm']:.3f} | "
        f"{max(abs(a / b - 1) for a, b in zip(d['C_m3'], f['C_m3'], strict=True)) * 100:.2f} % | "
        f"{max(abs(a - b) for a, b in zip(d['W'], f['W'], strict=True)):.3f} | "
        f"{f['seconds']:.2f} / {d['seconds']:.2f} s |"
    )


def _summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    def worst(key: str, relative: bool) -> float:
        out = 0.0
        for r in records:
            for a, b in zip(r["decimated"][key], r["full_1khz"][key], strict=True):
                out = max(out, abs(a / b - 1) if relative else abs(a - b))
        return out

    rmse = [r["decimated"]["rmse_mm"] / r["full_1khz"]["rmse_mm"] - 1 for r in records]
    return {
        "cells": len(records),
        "rmse_decimated_over_full_minus_1": {"worst": max(rmse, key=abs), "mean": np.mean(rmse)},
        "C_worst_relative_difference": worst("C_m3", True),
        "W_worst_difference": worst("W", False),
        "speedup_mean": float(
            np.mean([r["full_1khz"]["seconds"] / r["decimated"]["seconds"] for r in records])
        ),
    }


if __name__ == "__main__":
    main()
