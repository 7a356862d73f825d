"""``effprof demo``: the paper's experiment on built-in simulated data, end to end.

Simulates a mid-size tractor on a hard field road at 2.56, 3.58 and 5.41 km/h and on a grass
field (the speeds and terrains of Wang et al. 2021), writes each run as a TOML description plus
data file, reads them back through :mod:`effprof.io` like any recorded run, estimates and
validates them with :mod:`effprof.pipeline`, and writes per-run reports and figures plus the
Table-1 analogue (RMSE, E_f per speed and track) and the original-vs-effective roughness table.
The whole output folder is built under a temporary name and renamed into place at the end.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

from effprof._atomic import atomic_directory

__all__ = ["DEMO_RUNS", "DemoRun", "run_demo"]


@dataclass(frozen=True)
class DemoRun:
    """One simulated run of the demo."""

    preset: str
    speed_kmh: float
    seed: int

    @property
    def name(self) -> str:
        return f"{self.preset.replace('_', '-')}-{self.speed_kmh:.2f}kmh"


#: the paper's hard-field-road speeds plus one grass-field run
DEMO_RUNS = (
    DemoRun("hard_field_road", 2.56, 1),
    DemoRun("hard_field_road", 3.58, 2),
    DemoRun("hard_field_road", 5.41, 3),
    DemoRun("grass_field", 3.58, 4),
)


def _progress(total: int, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, desc="demo", unit="step", file=sys.stderr, disable=not enabled)


def run_demo(
    out_dir: str | os.PathLike[str] = "effprof-demo",
    *,
    quick: bool = False,
    length_m: float | None = None,
    figures: bool = True,
    progress: bool = True,
    runs: tuple[DemoRun, ...] = DEMO_RUNS,
) -> dict[str, Any]:
    """Simulate, estimate and validate the demo runs; write everything under ``out_dir``.

    ``quick`` shortens the runs (60 m instead of 200 m) for a fast check; ``length_m`` sets the
    record length explicitly; ``figures=False`` skips the per-run figures. Returns a
    JSON-serialisable summary with ``summary`` (the printed text), ``table1`` rows, ``roughness``
    rows and ``out_dir``.
    """
    from effprof import batch, report, serialize, simulate
    from effprof.pipeline import EstimateConfig

    length = float(length_m) if length_m is not None else (60.0 if quick else 200.0)
    if not (math.isfinite(length) and length > 0):
        raise ValueError(f"length_m must be a positive number of metres, got {length_m!r}")
    started = time.perf_counter()
    target = Path(out_dir).resolve()
    with atomic_directory(target, kind="demo") as staging:
        bar = _progress(3 * len(runs) + 1, progress)
        run_dir = staging / "runs"
        descriptions = []
        for demo_run in runs:
            bar.set_postfix_str(f"simulating {demo_run.name}")
            sim = simulate.simulate_run(
                demo_run.preset,
                speed_kmh=demo_run.speed_kmh,
                length_m=length,
                seed=demo_run.seed,
                name=demo_run.name,
            )
            descriptions.append(simulate.write_run(sim, run_dir, fmt="npz"))
            bar.update()

        config = EstimateConfig()
        results = []
        for path in descriptions:
            bar.set_postfix_str(f"estimating {path.stem}")
            (result,) = batch.run_batch([path], config, progress=False)
            if not result.ok:
                raise ValueError(f"demo run {path.stem} failed: {result.error}")
            results.append(result)
            bar.update()
            bar.set_postfix_str(f"writing {path.stem}")
            # the run files move with the folder: record where they will be, not the staging name
            result.estimate.report["run"]["file"] = str(
                target / Path(result.estimate.report["run"]["file"]).relative_to(staging)
            )
            report.write_outputs(result.estimate, staging / path.stem, figures=figures)
            bar.update()

        rows = batch.table1_rows(results)
        rough_rows = roughness_rows(results)
        text = summary_text(results, rows, rough_rows, config.method, length)
        batch.write_rows_csv(rows, staging / "table1.csv")
        batch.write_rows_csv(rough_rows, staging / "roughness.csv")
        (staging / "summary.txt").write_text(text + "\n")
        table_figures = _table1_figure(rows, staging) if figures else []
        payload: dict[str, Any] = {
            "method": config.method,
            "length_m": length,
            "runs": [r.name for r in results],
            "table1": rows,
            "roughness": rough_rows,
            "figures": [str(p.relative_to(staging)) for p in table_figures],
            "elapsed_s": time.perf_counter() - started,
        }
        (staging / "summary.json").write_text(serialize.dumps(payload))
        bar.update()
        bar.close()
    payload["out_dir"] = str(target)
    payload["summary"] = text
    return cast("dict[str, Any]", serialize.to_jsonable(payload))


def _table1_figure(rows: list[dict[str, Any]], staging: Path) -> list[Path]:
    """RMSE and E_f bars per speed and track (against the profiler, as in the paper)."""
    try:
        from effprof.plots import validation_figure
    except ImportError:
        return []
    reference_rows = [r for r in rows if r["against"] == "reference"]
    try:
        return validation_figure(reference_rows, staging / "table1", formats=("png", "svg"))
    except ImportError:  # matplotlib missing: the per-run reports already say so
        return []


#: the demo's roughness rows per track: the profiler's original profile, the estimate, the truth
ROUGHNESS_PROFILES = (
    ("reference", "original (profiler)"),
    ("", "effective (estimated)"),
    ("truth", "effective (true)"),
)


def roughness_rows(results: list[Any]) -> list[dict[str, Any]]:
    """Original (profiler) vs effective (estimated, and true when known) roughness per track."""
    from effprof.tables import roughness_records

    return [
        {"run": result.name, **record}
        for result in results
        for record in roughness_records(result.estimate.roughness, ROUGHNESS_PROFILES)
    ]


def summary_text(
    results: list[Any],
    rows: list[dict[str, Any]],
    rough_rows: list[dict[str, Any]],
    method: str,
    length: float,
) -> str:
    """The printed demo summary: Table-1 analogue and roughness comparison."""
    from effprof import batch
    from effprof.tables import format_roughness

    band = results[0].estimate.config.band_cpm
    lines = [
        f"effprof demo: simulated tractor runs of {length:g} m, method '{method}', "
        f"analysis band {band[0]:g}-{band[1]:g} cycles/m",
        "",
        "Validation (Table-1 analogue): estimate vs profiler ('reference') and vs the true",
        "effective profile ('truth'). Paper, hard field road: RMSE 3.7-5.4 mm, E_f 5.6-8.9 %.",
        batch.format_table1(rows),
        "",
        "Roughness, original vs effective (paper's grass field: C 1182/1254 -> 438/452 e-8 m3,",
        "W 1.78/1.95 -> 1.91/2.01, RMS 24.7/26 -> 19.8/20.7 mm):",
        format_roughness(rough_rows),
    ]
    warned = [(r.name, sorted(set(r.estimate.report.get("warnings", [])))) for r in results]
    if any(w for _, w in warned):
        lines += ["", "Warnings (also in each run's report.json):"]
        for name, warnings in warned:
            lines += [f"  {name}:"] + [f"    - {w}" for w in warnings]
    return "\n".join(lines)
