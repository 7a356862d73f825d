"""Accuracy benchmark: estimation methods across simulator model families.

Run as a script (not a test)::

    python benches/accuracy.py            # 6 families x 5 speeds x 2 seeds, 200 m (~25 min)
    python benches/accuracy.py --quick    # 6 families x 3 speeds x 1 seed, 100 m (~3.5 min)
    python benches/accuracy.py --random-vehicles 20   # held-out random vehicles (~10 min)
    python benches/accuracy.py --random-vehicles 20 --vehicle-seed 7   # another draw

The first two write benches/accuracy.json and benches/accuracy.txt (``--out``, ``--text``);
``--variants`` runs only some methods (the default and plain integration always run).
``--random-vehicles N`` draws N vehicles (bounce 1.8-4 Hz, axle roll 4-11 Hz, damping, masses,
tyres) that no threshold was chosen on, drives each over random terrain (W 1.5-3.5) on both soil
models at a random speed, and reports how often the inverse filter's spectral check
(``effprof.mode_check``) makes the wrong call with and without the vehicle's [vehicle] table,
and what that costs against the ceiling (benches/accuracy_random.json/.txt).

A method is judged on every *model family* (vehicle x soil/tyre model x terrain), never on the
one it was tuned on alone: the ranking uses the worst case and the mean over all families and
speeds 2-10 km/h. The families differ the way real vehicles and soils differ (see FAMILIES):
three vehicles (bounce 1.7-3.9 Hz, axle roll 4.8-10.5 Hz), two soil/tyre models (the
elasto-plastic radial-spring model the project was developed on, and a plain contact-patch
average with crest flattening), terrain with W 1.5-3.3, potholes, tramlines and rough patches,
and one family driven over a profile *file* (the measured-terrain input path).

Each simulated run is written to files (``effprof.simulate.write_run``) and read back with
``effprof.io.read_run``; every method goes through ``effprof.pipeline.estimate``. Errors are
RMSE in the analysis band (0.05-2 cycles/m) against the true effective profiles, mean of the
two tracks, then over seeds. Beside each cell: the *ceiling*, the best linear filter of the
three channel displacements fitted to the truth on the same run (per-frequency least squares,
smoothed over neighbouring frequencies) — what no linear estimator of these channels beats.

Roughness: for the default method, C and W of the estimate (noise-corrected, on its reported
fit band) against the truth's, computed the same way (same band, same corrections) on the true
effective profile; and whether the 90 % intervals contain the truth's values.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import effprof
from effprof import io, pipeline, psd, simulate

#: targets of issue 15 for the default method over every family and speed
TARGET_VS_INTEGRATE = 1.0  # RMSE / plain integration's, on every cell
TARGET_VS_CEILING = 1.3  # mean RMSE / mean ceiling RMSE
TARGET_W_ERROR = 0.15
TARGET_C_FACTOR = 1.3
BAND_CPM = (0.05, 2.0)

#: estimation variants: label -> EstimateConfig fields
VARIANTS: dict[str, dict[str, Any]] = {
    "kinematic/auto": {"method": "kinematic", "inverse_filter": "auto"},
    "kinematic/none": {"method": "kinematic", "inverse_filter": "none"},
    "kinematic-unshrunk/auto": {
        "method": "kinematic",
        "noise_shrinkage": "none",
        "inverse_filter": "auto",
    },
    "integrate/auto": {"method": "integrate", "inverse_filter": "auto"},
    "subspace/auto": {"method": "subspace", "inverse_filter": "auto"},
    "sources/none": {"method": "sources", "inverse_filter": "none"},
    "integrate": {"method": "integrate", "inverse_filter": "none"},
}
BASELINE = "integrate"  # plain double integration, no inverse filter
VEHICLE_KEYS = set(simulate.TractorParameters().to_dict())
QUICK_SKIP = ("sources/none",)  # the paper's method: 3-7x worse everywhere, and slow


def default_variant() -> str:
    """Label of the variant that equals the pipeline's default configuration."""
    default = pipeline.EstimateConfig()
    for label, fields_ in VARIANTS.items():
        if pipeline.EstimateConfig(**fields_) == default:
            return label
    VARIANTS["default"] = {}
    return "default"


def _hard_road() -> simulate.TerrainSpec:
    return simulate.get_preset("hard_field_road").terrain


def _stretches(length: float, *kinds: str) -> tuple[simulate.Stretch, ...]:
    out = []
    if "potholes" in kinds:
        out.append(
            simulate.Stretch(
                "potholes", 0.15 * length, 0.45 * length, depth_m=0.03, length_m=0.4, spacing_m=6
            )
        )
    if "tramline" in kinds:
        out.append(
            simulate.Stretch(
                "tramline", 0.55 * length, 0.75 * length, depth_m=0.04, length_m=2.0, gain=0.6
            )
        )
    if "rough" in kinds:
        out.append(simulate.Stretch("rough", 0.3 * length, 0.5 * length, length_m=3.0, gain=2.2))
    return tuple(out)


@dataclass(frozen=True)
class Family:
    """A model family: vehicle, soil/tyre model and terrain (a spec, or a profile file)."""

    name: str
    description: str
    vehicle: str
    soil: Any
    terrain: Callable[[float], simulate.TerrainSpec]
    profile_file: bool = False  # drive over the terrain written to a CSV profile file
    tuned: bool = False  # the family the current default was developed on
    # what the run description says about the vehicle: "given" (its own parameters), "none"
    # (no [vehicle] table: the user does not know them) or "nominal" (the mid-size tractor's
    # parameters, i.e. wrong ones)
    vehicle_table: str = "given"


def _spec(**kw: Any) -> Callable[[float], simulate.TerrainSpec]:
    base = {
        "n_low_cpm": 0.012,
        "coherence": "exponential",
        "coherence_cutoff_cpm": 0.35,
        "excess_kurtosis": -0.3,
        "kurtosis_band_cpm": BAND_CPM,
    }
    stretch_kinds = kw.pop("stretch_kinds", ())
    base.update(kw)
    return lambda length: simulate.TerrainSpec(**base, stretches=_stretches(length, *stretch_kinds))


GRASS = simulate.get_preset("grass_field")
FAMILIES: tuple[Family, ...] = (
    Family(
        "A hard/midsize/elastic",
        "hard field road (W 2.1), mid-size tractor, radial-spring tyre on rigid ground",
        "midsize",
        simulate.RIGID_GROUND,
        lambda length: _hard_road(),
        tuned=True,
    ),
    Family(
        "B grass/midsize/elastic",
        "grass field (W 1.8-2.0), mid-size tractor, elasto-plastic sod",
        "midsize",
        GRASS.soil,
        lambda length: GRASS.terrain,
        tuned=True,
    ),
    Family(
        "C road/light/patch",
        "hard road (W 2.1), light tractor on stiff tyres, patch average + 20 % crest flattening; "
        "no [vehicle] table",
        "light_stiff",
        simulate.PatchAverageSoil(crest_flattening=0.2),
        lambda length: _hard_road(),
        vehicle_table="none",
    ),
    Family(
        "D rough/heavy/patch",
        "rough field W 1.5 with potholes and a tramline, heavy tractor on soft tyres, patch "
        "average + 40 % crest flattening",
        "heavy_soft",
        simulate.PatchAverageSoil(crest_flattening=0.4),
        _spec(C_m3=1.2e-5, W=1.5, excess_kurtosis=-0.6, stretch_kinds=("potholes", "tramline")),
    ),
    Family(
        "E smooth-file/mid/patch",
        "smooth road W 3.3 read from a profile file (CSV, mm), mid-size tractor, patch average",
        "midsize",
        simulate.PatchAverageSoil(crest_flattening=0.0),
        _spec(C_m3=5e-8, W=3.3, excess_kurtosis=0.0),
        profile_file=True,
    ),
    Family(
        "F patchy/light/elastic",
        "field W 2.5 with a rough patch and a tramline, light tractor, elasto-plastic grass sod; "
        "[vehicle] table of the mid-size tractor (wrong)",
        "light_stiff",
        GRASS.soil,
        _spec(C_m3=1e-6, W=2.5, stretch_kinds=("rough", "tramline")),
        vehicle_table="nominal",
    ),
)


def ceiling(est: pipeline.Estimate, smooth_bins: int = 8) -> dict[str, float]:
    """RMSE (m) per track of the best linear filter of the channels fitted to the truth.

    Per group of ``smooth_bins`` frequency bins, complex least-squares weights of the channel
    spectra on the truth spectrum, fitted over the group and its neighbours (3 × smooth_bins
    bins, so the fit cannot simply copy the truth), applied to the group.
    """
    X = est.displacements
    F = np.fft.rfft(X, axis=1)
    k = F.shape[1]
    out = {}
    for track in ("left", "right"):
        s = est.truth[track]
        S = np.fft.rfft(s)
        Y = np.zeros_like(S)
        for i0 in range(0, k, smooth_bins):
            fit = slice(max(0, i0 - smooth_bins), min(k, i0 + 2 * smooth_bins))
            w, *_ = np.linalg.lstsq(F[:, fit].T, S[fit], rcond=None)
            Y[i0 : i0 + smooth_bins] = F[:, i0 : i0 + smooth_bins].T @ w
        y = np.fft.irfft(Y, X.shape[1])
        out[track] = float(np.sqrt(np.mean((y - s) ** 2)))
    return out


def roughness_check(est: pipeline.Estimate) -> dict[str, Any]:
    """Estimate's C, W (and intervals) vs the truth's, computed the same way on its fit band."""
    out: dict[str, Any] = {}
    cfg = est.config
    for track in ("left", "right"):
        r = est.report["roughness"][track]
        band = tuple(r["fit_band_cpm"])
        truth = psd.roughness(
            est.truth[track],
            cfg.dx_m,
            band,
            rms_band_cpm=cfg.band_cpm,
            min_segments=cfg.psd_min_segments,
            bins_per_decade=cfg.psd_bins_per_decade,
            filter_order=cfg.filter_order,
            passband_cpm=cfg.band_cpm,
        )
        out[track] = {
            "fit_band_cpm": list(band),
            "C_m3": r["C_m3"],
            "W": r["W"],
            "C_truth_m3": truth.C_m3,
            "W_truth": truth.W,
            "C_factor": max(r["C_m3"] / truth.C_m3, truth.C_m3 / r["C_m3"]),
            "W_error": r["W"] - truth.W,
            "C_in_ci": bool(r["C_m3_ci"][0] <= truth.C_m3 <= r["C_m3_ci"][1]),
            "W_in_ci": bool(r["W_ci"][0] <= truth.W <= r["W_ci"][1]),
        }
    return out


def _simulate(family: Family, speed: float, seed: int, length: float, fs: float, tmp: Path):
    spec = family.terrain(length)
    terrain: Any = spec
    if family.profile_file:
        # a profile file as a user's profiler would give: distance and two heights in mm
        vehicle = simulate.get_vehicle(family.vehicle)
        extra = vehicle.wheelbase_m + 2 * (2.0 + vehicle.rear_tyre_radius_m) + 1.0
        made = simulate.synthesize_terrain(spec, length + extra, dx_m=0.01, seed=1000 + seed)
        path = tmp / f"profile-{seed}.csv"
        table = np.column_stack([made.x_m - made.x_m[0], made.left_m, made.right_m]) * 1e3
        np.savetxt(path, table, delimiter=",", header="distance,height,height_right", comments="")
        terrain = simulate.load_measured_terrain(path, units="mm")
    return simulate.simulate_run(
        "hard_field_road",
        speed_kmh=speed,
        length_m=length,
        seed=seed,
        fs_hz=fs,
        vehicle=family.vehicle,
        terrain=terrain,
        soil=family.soil,
    )


def run_cell(
    family: Family,
    speed: float,
    seed: int,
    length: float,
    fs: float,
    tmp: Path,
    variants: tuple[str, ...],
    default: str,
) -> list[dict]:
    """Simulate one run, write/read it, estimate with every variant; one record each."""
    sim = _simulate(family, speed, seed, length, fs, tmp)
    run = io.read_run(simulate.write_run(sim, tmp, name=f"run-{seed}"))
    if family.vehicle_table == "none":
        run.vehicle = {}
    elif family.vehicle_table == "nominal":
        run.vehicle = {k: v for k, v in run.vehicle.items() if k not in VEHICLE_KEYS} | (
            simulate.get_vehicle("midsize").to_dict()
        )
    records = []
    for label in variants:
        t0 = time.perf_counter()
        est = pipeline.estimate(run, pipeline.EstimateConfig(**VARIANTS[label]))
        truth = est.validation["truth"]
        rec: dict[str, Any] = {
            "family": family.name,
            "speed_kmh": speed,
            "seed": seed,
            "variant": label,
            "seconds": time.perf_counter() - t0,
            "rmse_m": float(np.mean([truth[t]["rmse_m"] for t in ("left", "right")])),
            "correlation": float(np.mean([truth[t]["correlation"] for t in ("left", "right")])),
            "rms_ratio": float(
                np.mean(
                    [
                        truth[t]["rms_estimate_m"] / truth[t]["rms_measured_m"]
                        for t in ("left", "right")
                    ]
                )
            ),
            "inverse_applied": bool(est.report["preprocessing"]["inverse_filter"]["applied"]),
        }
        if label == BASELINE:
            rec["ceiling_rmse_m"] = float(np.mean(list(ceiling(est).values())))
        if label == default:
            rec["roughness"] = roughness_check(est)
        records.append(rec)
    return records


def aggregate(records: list[dict]) -> dict[tuple, dict]:
    """Mean over seeds per (family, speed, variant); the ceiling attached to every variant."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["family"], r["speed_kmh"], r["variant"]), []).append(r)
    ceilings = {(r["family"], r["speed_kmh"]): [] for r in records if "ceiling_rmse_m" in r}  # type: dict[tuple, list[float]]
    for r in records:
        if "ceiling_rmse_m" in r:
            ceilings[(r["family"], r["speed_kmh"])].append(r["ceiling_rmse_m"])
    out = {}
    for key, rs in groups.items():
        agg: dict[str, Any] = {
            "n_seeds": len(rs),
            "rmse_m": float(np.mean([r["rmse_m"] for r in rs])),
            "correlation": float(np.mean([r["correlation"] for r in rs])),
            "rms_ratio": float(np.mean([r["rms_ratio"] for r in rs])),
            "inverse_applied": float(np.mean([r["inverse_applied"] for r in rs])),
        }
        if key[:2] in ceilings:
            agg["ceiling_rmse_m"] = float(np.mean(ceilings[key[:2]]))
        rough = [r["roughness"] for r in rs if "roughness" in r]
        if rough:
            per_track = [rr[t] for rr in rough for t in ("left", "right")]
            agg["roughness"] = {
                "W_error_max_abs": float(max(abs(p["W_error"]) for p in per_track)),
                "W_error_mean": float(np.mean([p["W_error"] for p in per_track])),
                "C_factor_max": float(max(p["C_factor"] for p in per_track)),
                "C_in_ci": float(np.mean([p["C_in_ci"] for p in per_track])),
                "W_in_ci": float(np.mean([p["W_in_ci"] for p in per_track])),
                "fit_band_cpm": per_track[0]["fit_band_cpm"],
            }
        out[key] = agg
    return out


def rank(agg: dict[tuple, dict], families: list[str] | None = None) -> list[dict]:
    """Every variant's worst case and mean over the cells (family x speed), best first.

    Ranked by the worst RMSE ratio to plain integration (a method worse than integrating on
    any cell is ranked below every method that is not), then by the mean ratio to the ceiling.
    """
    cells = sorted({k[:2] for k in agg if families is None or k[0] in families})
    out = []
    for variant in sorted({k[2] for k in agg}):
        vs_int, vs_ceil, rmse, ceil = [], [], [], []
        worst_cell = None
        for cell in cells:
            a = agg.get(cell + (variant,))
            base = agg.get(cell + (BASELINE,))
            if a is None or base is None:
                continue
            ratio = a["rmse_m"] / base["rmse_m"]
            if worst_cell is None or ratio > max(vs_int):
                worst_cell = cell
            vs_int.append(ratio)
            vs_ceil.append(a["rmse_m"] / a["ceiling_rmse_m"])
            rmse.append(a["rmse_m"])
            ceil.append(a["ceiling_rmse_m"])
        if not vs_int:
            continue
        out.append(
            {
                "variant": variant,
                "cells": len(vs_int),
                "worst_vs_integrate": max(vs_int),
                "worst_cell": list(worst_cell) if worst_cell else None,
                "mean_vs_integrate": float(np.mean(vs_int)),
                "cells_worse_than_integrate": int(sum(r > TARGET_VS_INTEGRATE for r in vs_int)),
                "worst_vs_ceiling": max(vs_ceil),
                "mean_vs_ceiling": float(np.mean(vs_ceil)),
                "mean_rmse_vs_mean_ceiling": float(np.mean(rmse) / np.mean(ceil)),
                "mean_rmse_mm": float(np.mean(rmse) * 1e3),
            }
        )
    out.sort(key=lambda r: (r["worst_vs_integrate"] > TARGET_VS_INTEGRATE, r["mean_vs_ceiling"]))
    return out


def _fmt_row(cells: list, widths: list[int]) -> str:
    return "  ".join(
        str(c).rjust(w) if i else str(c).ljust(w)
        for i, (c, w) in enumerate(zip(cells, widths, strict=True))
    )


def print_tables(agg: dict, default: str, out: Any = sys.stdout) -> dict:
    """Per-cell RMSE table, rankings, the default's targets and roughness; returns the summary."""
    variants = sorted({k[2] for k in agg}, key=lambda v: (v != default, v != BASELINE, v))
    cells = sorted({k[:2] for k in agg})
    print(
        "\n== RMSE mm vs the true effective profile (mean of L/R and seeds); "
        "ceiling = best linear filter of the channels on the same run ==",
        file=out,
    )
    short = [v.replace("kinematic", "kin").replace("integrate", "int") for v in variants]
    head = (
        ["family", "km/h"]
        + [s + (" (default)" if v == default else "") for s, v in zip(short, variants, strict=True)]
        + ["ceiling", "def/int"]
    )
    widths = [24, 5] + [max(9, len(h)) for h in head[2:-2]] + [7, 7]
    print(_fmt_row(head, widths), file=out)
    for cell in cells:
        row = [cell[0], f"{cell[1]:g}"]
        for v in variants:
            a = agg.get(cell + (v,))
            row.append("-" if a is None else f"{a['rmse_m'] * 1e3:.2f}")
        a0 = agg.get(cell + (BASELINE,), {})
        row.append(f"{a0['ceiling_rmse_m'] * 1e3:.2f}" if "ceiling_rmse_m" in a0 else "-")
        d = agg.get(cell + (default,))
        row.append(f"{d['rmse_m'] / a0['rmse_m']:.2f}" if d and a0 else "-")
        print(_fmt_row(row, widths), file=out)

    families = sorted({c[0] for c in cells})
    untuned = [f for f in families if not any(fam.name == f and fam.tuned for fam in FAMILIES)]
    rankings = {"all families": rank(agg), "untuned families only": rank(agg, untuned)}
    for title, ranking in rankings.items():
        print(f"\n== ranking over {title} (worst case, then mean) ==", file=out)
        head = [
            "variant",
            "cells",
            "worst/int",
            "cells>int",
            "mean/int",
            "worst/ceil",
            "mean/ceil",
            "mean RMSE mm",
            "worst cell",
        ]
        widths = [26, 5, 9, 9, 8, 10, 9, 12, 30]
        print(_fmt_row(head, widths), file=out)
        for r in ranking:
            wc = r["worst_cell"]
            print(
                _fmt_row(
                    [
                        r["variant"] + (" *" if r["variant"] == default else ""),
                        r["cells"],
                        f"{r['worst_vs_integrate']:.2f}",
                        r["cells_worse_than_integrate"],
                        f"{r['mean_vs_integrate']:.2f}",
                        f"{r['worst_vs_ceiling']:.2f}",
                        f"{r['mean_vs_ceiling']:.2f}",
                        f"{r['mean_rmse_mm']:.3f}",
                        f"{wc[0]} {wc[1]:g} km/h" if wc else "-",
                    ],
                    widths,
                ),
                file=out,
            )
    best = rankings["all families"][0]["variant"]
    print(f"\nbest over all families: {best}; pipeline default: {default}", file=out)
    d = next(r for r in rankings["all families"] if r["variant"] == default)
    targets = {
        "never worse than integrate on any cell": {
            "value": d["worst_vs_integrate"],
            "limit": TARGET_VS_INTEGRATE,
            "met": d["worst_vs_integrate"] <= TARGET_VS_INTEGRATE,
            "cells_missed": [
                [c[0], c[1], agg[c + (default,)]["rmse_m"] / agg[c + (BASELINE,)]["rmse_m"]]
                for c in cells
                if agg[c + (default,)]["rmse_m"]
                > TARGET_VS_INTEGRATE * agg[c + (BASELINE,)]["rmse_m"]
            ],
        },
        "mean RMSE within 1.3x of the ceiling": {
            "value": d["mean_rmse_vs_mean_ceiling"],
            "limit": TARGET_VS_CEILING,
            "met": d["mean_rmse_vs_mean_ceiling"] <= TARGET_VS_CEILING,
        },
    }
    print("\n== targets of the default (issue 15) ==", file=out)
    for name, t in targets.items():
        print(
            f"{'met ' if t['met'] else 'MISSED'}  {name}: {t['value']:.3f} (limit {t['limit']:g})",
            file=out,
        )
        for c in t.get("cells_missed", []):
            print(f"        {c[0]} {c[1]:g} km/h: {c[2]:.2f} x integrate", file=out)

    rough_rows = [(cell, agg[cell + (default,)].get("roughness")) for cell in cells]
    rough_rows = [(c, r) for c, r in rough_rows if r]
    if rough_rows:
        print(
            "\n== roughness of the default vs the truth's (same band, same corrections): "
            f"targets |dW| <= {TARGET_W_ERROR}, C within x{TARGET_C_FACTOR} ==",
            file=out,
        )
        head = [
            "family",
            "km/h",
            "fit band c/m",
            "max|dW|",
            "mean dW",
            "max C x",
            "C in CI",
            "W in CI",
        ]
        widths = [24, 5, 13, 7, 7, 7, 7, 7]
        print(_fmt_row(head, widths), file=out)
        for cell, r in rough_rows:
            band = r["fit_band_cpm"]
            print(
                _fmt_row(
                    [
                        cell[0],
                        f"{cell[1]:g}",
                        f"{band[0]:.3g}-{band[1]:.3g}",
                        f"{r['W_error_max_abs']:.3f}",
                        f"{r['W_error_mean']:+.3f}",
                        f"{r['C_factor_max']:.2f}",
                        f"{100 * r['C_in_ci']:.0f}%",
                        f"{100 * r['W_in_ci']:.0f}%",
                    ],
                    widths,
                ),
                file=out,
            )
        w_ok = all(r["W_error_max_abs"] <= TARGET_W_ERROR for _, r in rough_rows)
        c_ok = all(r["C_factor_max"] <= TARGET_C_FACTOR for _, r in rough_rows)
        targets["W within 0.15 on every cell"] = {
            "met": w_ok,
            "value": max(r["W_error_max_abs"] for _, r in rough_rows),
            "limit": TARGET_W_ERROR,
        }
        targets["C within x1.3 on every cell"] = {
            "met": c_ok,
            "value": max(r["C_factor_max"] for _, r in rough_rows),
            "limit": TARGET_C_FACTOR,
        }
        for name in ("W within 0.15 on every cell", "C within x1.3 on every cell"):
            t = targets[name]
            print(
                f"{'met ' if t['met'] else 'MISSED'}  {name}: worst {t['value']:.3f}",
                file=out,
            )
    return {"rankings": rankings, "targets": targets, "best": best}


# --------------------------------------------------------------------------- held-out vehicles
#: variants each random vehicle is estimated with: the default (spectral check on), the
#: vehicle table's modes taken as they are (no check), no inverse filter, plain integration
RANDOM_VARIANTS: dict[str, dict[str, Any]] = {
    "auto": {"method": "kinematic", "inverse_filter": "auto"},
    "table": {"method": "kinematic", "inverse_filter": "vehicle"},
    "none": {"method": "kinematic", "inverse_filter": "none"},
    "integrate": {"method": "integrate", "inverse_filter": "none"},
}
#: a mode decision is *wrong* when the default's RMSE exceeds the better of "no inverse" and
#: "the true vehicle's modes" by more than this factor
WRONG_CALL_FACTOR = 1.1


@dataclass(frozen=True)
class RandomVehicle:
    """One held-out vehicle, soil and terrain drawn at random (none of them tuned on)."""

    index: int
    params: simulate.TractorParameters
    target_bounce_hz: float
    target_roll_hz: float
    W: float
    Gd_n0_m3: float
    speed_kmh: float
    run_seed: int  # the simulated run's seed (terrain, speed, engine and sensor noise)

    def modes(self) -> list[dict[str, Any]]:
        return simulate.TractorModel(self.params).modes()


#: seed of the held-out vehicles' draw that benches/RESULTS.md reports first
RANDOM_VEHICLE_SEED = 20261217


def random_vehicle(index: int, seed: int = RANDOM_VEHICLE_SEED) -> RandomVehicle:
    """Vehicle with bounce 1.8-4 Hz, axle roll 4-11 Hz, damping 3-12 %, masses, tyres, track
    and wheelbase spread like field tractors; terrain W 1.5-3.5 (Gd(n0) in ISO classes B-D);
    speed 2-10 km/h. The stiffnesses are set from the drawn frequencies with the 1-DOF
    formulas of ``dynamics.vehicle_modes``; the 4-DOF model's modes then differ from them
    as a real tractor's differ from a handbook estimate."""
    rng = np.random.default_rng([seed, index])
    body = float(rng.uniform(2500.0, 9500.0))
    frac = float(rng.uniform(0.3, 0.5))
    fb = float(rng.uniform(1.8, 4.0))
    fr = float(rng.uniform(max(4.0, 1.3 * fb), 11.0))
    track = float(rng.uniform(1.5, 2.1))
    wheelbase = float(rng.uniform(2.0, 3.1))
    m_tyre = body * frac / 2.0
    k_front = m_tyre * (2 * math.pi * fb) ** 2
    zeta = float(rng.uniform(0.03, 0.12))
    roll_inertia = k_front * 2 * (track / 2) ** 2 / (2 * math.pi * fr) ** 2
    radius = float(rng.uniform(0.45, 0.8))
    params = simulate.TractorParameters(
        body_mass_kg=body,
        front_axle_mass_kg=float(rng.uniform(0.06, 0.12)) * body,
        front_mass_fraction=frac,
        wheelbase_m=wheelbase,
        track_width_m=track,
        body_pitch_inertia_kgm2=body * (float(rng.uniform(0.32, 0.45)) * wheelbase) ** 2,
        body_roll_inertia_kgm2=body * (float(rng.uniform(0.25, 0.35)) * track) ** 2,
        front_axle_roll_inertia_kgm2=roll_inertia,
        front_tyre_stiffness_n_per_m=k_front,
        front_tyre_damping_ns_per_m=2 * zeta * math.sqrt(k_front * m_tyre),
        rear_tyre_stiffness_n_per_m=k_front * float(rng.uniform(1.3, 2.2)),
        rear_tyre_damping_ns_per_m=2 * zeta * math.sqrt(k_front * m_tyre) * 1.5,
        front_tyre_radius_m=radius,
        rear_tyre_radius_m=radius * float(rng.uniform(1.15, 1.45)),
        front_tyre_width_m=float(rng.uniform(0.25, 0.55)),
        rear_tyre_width_m=float(rng.uniform(0.35, 0.7)),
    )
    return RandomVehicle(
        index,
        params,
        fb,
        fr,
        W=float(rng.uniform(1.5, 3.5)),
        Gd_n0_m3=float(math.exp(rng.uniform(math.log(32e-6), math.log(512e-6)))),
        speed_kmh=float(rng.uniform(2.0, 10.0)),
        # the first draw's runs keep the seeds they were reported with; another draw gets
        # other terrain and noise realisations too
        run_seed=index if seed == RANDOM_VEHICLE_SEED else int(rng.integers(2**31)),
    )


RANDOM_SOILS = {
    "elastic": GRASS.soil,
    "patch": simulate.PatchAverageSoil(crest_flattening=0.2),
}


def run_random_vehicle(rv: RandomVehicle, soil: str, length: float, fs: float, tmp: Path) -> list:
    """Simulate one held-out vehicle and estimate it with and without its [vehicle] table."""
    spec = _spec(C_m3=rv.Gd_n0_m3 * psd.ISO_N0_CPM**rv.W, W=rv.W)(length)
    sim = simulate.simulate_run(
        "hard_field_road",
        speed_kmh=rv.speed_kmh,
        length_m=length,
        seed=rv.run_seed,
        fs_hz=fs,
        vehicle=rv.params,
        terrain=spec,
        soil=RANDOM_SOILS[soil],
    )
    run = io.read_run(simulate.write_run(sim, tmp, name=f"rv-{rv.index}-{soil}"))
    table = rv.params.to_dict()
    model_modes = rv.modes()
    # "table", "none" and "integrate" do not depend on whether the run carries its table
    shared: dict[str, float] = {}
    ceiling_rmse = math.nan
    for label in ("table", "none", "integrate"):
        run.vehicle = dict(table)
        est = pipeline.estimate(run, pipeline.EstimateConfig(**RANDOM_VARIANTS[label]))
        truth = est.validation["truth"]
        shared[label] = float(np.mean([truth[t]["rmse_m"] for t in ("left", "right")]))
        if label == "integrate":
            ceiling_rmse = float(np.mean(list(ceiling(est).values())))
    out = []
    for with_table in (True, False):
        run.vehicle = dict(table) if with_table else {}
        est = pipeline.estimate(run, pipeline.EstimateConfig(**RANDOM_VARIANTS["auto"]))
        truth = est.validation["truth"]
        inv = est.report["preprocessing"]["inverse_filter"]
        rmse = {"auto": float(np.mean([truth[t]["rmse_m"] for t in ("left", "right")]))}
        rmse.update(shared)
        rec: dict[str, Any] = {
            "vehicle": rv.index,
            "soil": soil,
            "with_table": with_table,
            "speed_kmh": rv.speed_kmh,
            "W": rv.W,
            "bounce_hz": rv.target_bounce_hz,
            "roll_hz": rv.target_roll_hz,
            "model_modes_hz": {m["dominant_dof"]: m["frequency_hz"] for m in model_modes},
            "rmse_m": rmse,
            "ceiling_rmse_m": ceiling_rmse,
            "auto_applied": bool(inv["applied"]),
            "auto_modes": {m["name"]: m["fn_hz"] for m in inv.get("modes", [])},
            "auto_check": {
                k: v.get("decision")
                for k, v in inv.get("spectral_check", {}).items()
                if isinstance(v, dict)
            },
            "roughness": roughness_check(est),
        }
        rec["wrong_call"] = rmse["auto"] > WRONG_CALL_FACTOR * min(rmse["none"], rmse["table"])
        out.append(rec)
    return out


def summarise_random(records: list[dict], out: Any = sys.stdout) -> dict[str, Any]:
    """How often the spectral check makes the wrong call on held-out vehicles, and its cost."""
    print(
        "\n== held-out random vehicles: default (auto) vs the true modes unchecked (table), "
        "no inverse (none), integration; RMSE mm ==",
        file=out,
    )
    head = [
        "veh",
        "soil",
        "table",
        "km/h",
        "W",
        "fb/fr Hz",
        "auto modes Hz",
        "auto",
        "table",
        "none",
        "int",
        "ceil",
        "auto/ceil",
        "wrong",
    ]
    widths = [3, 7, 5, 5, 4, 9, 13, 5, 5, 5, 5, 5, 9, 5]
    print(_fmt_row(head, widths), file=out)
    for r in records:
        m = r["rmse_m"]
        modes = "/".join(
            f"{r['auto_modes'][k]:.1f}" if k in r["auto_modes"] else "-" for k in ("bounce", "roll")
        ) + ("" if r["auto_applied"] else " (off)")
        print(
            _fmt_row(
                [
                    r["vehicle"],
                    r["soil"],
                    "yes" if r["with_table"] else "no",
                    f"{r['speed_kmh']:.1f}",
                    f"{r['W']:.1f}",
                    f"{r['bounce_hz']:.1f}/{r['roll_hz']:.1f}",
                    modes,
                    *(f"{m[k] * 1e3:.2f}" for k in ("auto", "table", "none", "integrate")),
                    f"{r['ceiling_rmse_m'] * 1e3:.2f}",
                    f"{m['auto'] / r['ceiling_rmse_m']:.2f}",
                    "WRONG" if r["wrong_call"] else "",
                ],
                widths,
            ),
            file=out,
        )
    summary: dict[str, Any] = {}
    for with_table in (True, False):
        rs = [r for r in records if r["with_table"] == with_table]
        if not rs:
            continue
        key = "with [vehicle] table" if with_table else "without [vehicle] table"
        auto = np.array([r["rmse_m"]["auto"] for r in rs])
        ceil = np.array([r["ceiling_rmse_m"] for r in rs])
        best = np.array([min(r["rmse_m"]["none"], r["rmse_m"]["table"]) for r in rs])
        integ = np.array([r["rmse_m"]["integrate"] for r in rs])
        wrong = [r for r in rs if r["wrong_call"]]
        dws = [abs(r["roughness"][t]["W_error"]) for r in rs for t in ("left", "right")]
        cfs = [r["roughness"][t]["C_factor"] for r in rs for t in ("left", "right")]
        summary[key] = {
            "runs": len(rs),
            "wrong_calls": len(wrong),
            "wrong_call_rate": len(wrong) / len(rs),
            "mean_rmse_vs_mean_ceiling": float(auto.mean() / ceil.mean()),
            "best_simple_vs_mean_ceiling": float(best.mean() / ceil.mean()),
            "worst_vs_integrate": float(np.max(auto / integ)),
            "cost_of_wrong_calls_vs_best": [
                float(r["rmse_m"]["auto"] / min(r["rmse_m"]["none"], r["rmse_m"]["table"]))
                for r in wrong
            ],
            "W_error_max_abs": float(max(dws)),
            "C_factor_max": float(max(cfs)),
        }
        s = summary[key]
        print(
            f"{key}: {s['wrong_calls']}/{s['runs']} wrong calls; mean RMSE / mean ceiling "
            f"{s['mean_rmse_vs_mean_ceiling']:.2f} (better of table/none: "
            f"{s['best_simple_vs_mean_ceiling']:.2f}); worst vs integrate "
            f"{s['worst_vs_integrate']:.2f}; wrong calls cost "
            + (", ".join(f"x{c:.2f}" for c in s["cost_of_wrong_calls_vs_best"]) or "-")
            + f"; max |dW| {s['W_error_max_abs']:.3f}, max C x{s['C_factor_max']:.2f}",
            file=out,
        )
    return summary


@dataclass
class Settings:
    """What one benchmark invocation runs."""

    quick: bool
    seeds: int
    length_m: float
    fs_hz: float
    speeds: tuple[float, ...]
    families: tuple[Family, ...] = FAMILIES
    variants: tuple[str, ...] = field(default_factory=tuple)


def settings_for(args: argparse.Namespace) -> Settings:
    quick = bool(args.quick)
    speeds = (2.56, 5.41, 10.0) if quick else (2.0, 3.58, 5.41, 7.5, 10.0)
    default = default_variant()
    variants = tuple(v for v in VARIANTS if not (quick and v in QUICK_SKIP))
    if args.variants:
        wanted = {v.strip() for v in args.variants.split(",")}
        unknown = wanted - set(VARIANTS)
        if unknown:
            raise SystemExit(f"unknown variants {sorted(unknown)}; choose from {list(VARIANTS)}")
        variants = tuple(v for v in VARIANTS if v in wanted or v == BASELINE)
    if default not in variants:
        variants = (default, *variants)
    return Settings(
        quick=quick,
        seeds=args.seeds if args.seeds is not None else (1 if quick else 2),
        length_m=args.length if args.length is not None else (100.0 if quick else 200.0),
        fs_hz=args.fs,
        speeds=speeds,
        variants=variants,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 speeds, 1 seed, 100 m")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per cell (default 2)")
    parser.add_argument("--length", type=float, default=None, help="run length in m (200)")
    parser.add_argument("--fs", type=float, default=500.0, help="DAQ rate in Hz (500)")
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("accuracy.json"))
    parser.add_argument(
        "--text",
        type=Path,
        default=Path(__file__).with_name("accuracy.txt"),
        help="also write the tables here (default benches/accuracy.txt)",
    )
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument(
        "--variants",
        default=None,
        help="comma-separated variant labels to run (default: all; the default method and "
        "plain integration, which the targets need, are always run)",
    )
    parser.add_argument("--records", action="store_true", help="keep every run's record in JSON")
    parser.add_argument(
        "--random-vehicles",
        type=int,
        default=0,
        metavar="N",
        help="instead: N held-out random vehicles x both soil models, with and without their "
        "[vehicle] table (writes accuracy_random.json/.txt unless --out/--text are given)",
    )
    parser.add_argument(
        "--vehicle-seed",
        type=int,
        default=RANDOM_VEHICLE_SEED,
        help=f"seed of the held-out vehicles' draw (default {RANDOM_VEHICLE_SEED}; another seed "
        "gives vehicles nothing was checked on)",
    )
    args = parser.parse_args(argv)
    if args.random_vehicles:
        return main_random(args)
    if (args.seeds is not None and args.seeds < 1) or (
        args.length is not None and not (math.isfinite(args.length) and args.length >= 40)
    ):
        parser.error("--seeds must be >= 1 and --length >= 40 m")
    st = settings_for(args)
    default = default_variant()
    jobs = [(fam, v, seed) for fam in st.families for v in st.speeds for seed in range(st.seeds)]
    bar = progress_bar(len(jobs), args.no_progress)
    records: list[dict] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="effprof-accuracy-") as tmp:
        for fam, speed, seed in jobs:
            if bar is not None:
                bar.set_description(f"{fam.name} {speed:g} km/h")
            records.extend(
                run_cell(fam, speed, seed, st.length_m, st.fs_hz, Path(tmp), st.variants, default)
            )
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    agg = aggregate(records)
    text_out = sys.stdout
    buffer = None
    if args.text is not None:
        import io as io_mod

        buffer = io_mod.StringIO()
        text_out = buffer
    print(
        f"effprof {effprof.__version__}: {len(jobs)} runs ({len(st.families)} families x "
        f"{len(st.speeds)} speeds x {st.seeds} seed(s), {st.length_m:g} m, {st.fs_hz:g} Hz)",
        file=text_out,
    )
    for fam in st.families:
        print(
            f"  {fam.name}: {fam.description}" + (" [tuned on]" if fam.tuned else ""), file=text_out
        )
    summary = print_tables(agg, default, out=text_out)
    seconds = time.perf_counter() - t0
    print(f"\n{len(jobs)} runs in {seconds:.0f} s", file=text_out)
    if buffer is not None:
        args.text.write_text(buffer.getvalue())
        sys.stdout.write(buffer.getvalue())
    from effprof import ica

    result = {
        "effprof_version": effprof.__version__,
        "python": platform.python_version(),
        "ica_backend": f"{ica.robustica.__module__}.{ica.robustica.__name__}",
        "settings": {
            "quick": st.quick,
            "seeds": st.seeds,
            "length_m": st.length_m,
            "fs_hz": st.fs_hz,
            "speeds_kmh": list(st.speeds),
            "band_cpm": list(BAND_CPM),
            "families": {f.name: f.description for f in st.families},
            "variants": {v: VARIANTS[v] for v in st.variants},
        },
        "default_variant": default,
        "seconds": seconds,
        "summary": summary,
        "aggregate": [
            dict(zip(("family", "speed_kmh", "variant"), k, strict=True), **v)
            for k, v in agg.items()
        ],
        "records": records if args.records else "not kept (use --records)",
    }
    args.out.write_text(json.dumps(result, indent=1, default=str))
    print(f"results in {args.out}")
    return 0


def progress_bar(total: int, disabled: bool):
    """A tqdm bar over ``total`` runs on stderr, or None when progress is switched off."""
    if disabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="run", file=sys.stderr)


def main_random(args: argparse.Namespace) -> int:
    """``--random-vehicles N``: the mode check's calls on vehicles it was not tuned on."""
    here = Path(__file__)
    out_json = (
        args.out
        if args.out != here.with_name("accuracy.json")
        else (here.with_name("accuracy_random.json"))
    )
    out_text = (
        args.text
        if args.text != here.with_name("accuracy.txt")
        else (here.with_name("accuracy_random.txt"))
    )
    length = args.length if args.length is not None else 200.0
    jobs = [
        (random_vehicle(i, args.vehicle_seed), soil)
        for i in range(args.random_vehicles)
        for soil in RANDOM_SOILS
    ]
    bar = progress_bar(len(jobs), args.no_progress)
    records: list[dict] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="effprof-accuracy-") as tmp:
        for rv, soil in jobs:
            records.extend(run_random_vehicle(rv, soil, length, args.fs, Path(tmp)))
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    import io as io_mod

    buffer = io_mod.StringIO()
    print(
        f"effprof {effprof.__version__}: {args.random_vehicles} random vehicles "
        f"(seed {args.vehicle_seed}) x "
        f"{len(RANDOM_SOILS)} soil models ({', '.join(RANDOM_SOILS)}), {length:g} m, "
        f"{args.fs:g} Hz; a wrong call = auto's RMSE > {WRONG_CALL_FACTOR:g} x the better of "
        "table/none",
        file=buffer,
    )
    summary = summarise_random(records, out=buffer)
    seconds = time.perf_counter() - t0
    print(f"\n{len(jobs)} simulated runs in {seconds:.0f} s", file=buffer)
    if out_text is not None:
        out_text.write_text(buffer.getvalue())
    sys.stdout.write(buffer.getvalue())
    out_json.write_text(
        json.dumps(
            {
                "effprof_version": effprof.__version__,
                "seconds": seconds,
                "vehicle_seed": args.vehicle_seed,
                "summary": summary,
                "records": records,
            },
            indent=1,
            default=str,
        )
    )
    print(f"results in {out_json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
