"""Accuracy benchmark: every estimation method against the simulator's ground truth.

Run as a script (not a test)::

    python benches/accuracy.py            # full sweep (~10-15 min on 2 cores), JSON next to it
    python benches/accuracy.py --quick    # short runs, one seed: checks the machinery

Each simulated run is written to files (``effprof.simulate.write_run``) and read back with
``effprof.io.read_run``, so the benchmark exercises the path a user's data takes; every method
goes through ``effprof.pipeline.estimate``. Errors are measured in the analysis band
(0.05-2 cycles/m) against the true effective profiles (and, as the paper did, against the
profiler's measurement of the original profile), per track, then averaged over tracks and seeds.

Sections:

- ``presets``: the three terrain presets at 2-10 km/h (including the paper's 2.56, 3.58 and
  5.41 km/h), every method with every inverse filter. Decides the default.
- ``roughness``: ISO 8608 classes B-E on rigid ground.
- ``noise``: accelerometer noise levels.
- ``coherence``: left/right track coherence.

The ceiling is the best linear filter of the three channel displacements fitted to the truth
on the same run (per-frequency least squares, smoothed over neighbouring frequencies): what no
linear estimator using these channels can beat on that run.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import effprof
from effprof import io, pipeline, simulate

#: the paper's Table 1 (Wang et al. 2021), hard field road, left/right tracks
PAPER_TABLE1 = {"rmse_mm": (3.7, 5.4), "ef_percent": (5.6, 8.9), "speeds_kmh": (2.56, 3.58, 5.41)}
#: targets of the default method (issue 4) on hard_field_road, band 0.05-2 cycles/m
TARGET_RMSE_MM = {2.56: 2.5, 3.58: 2.0, 5.41: 2.0}
TARGET_CORR = {2.56: 0.93, 3.58: 0.97, 5.41: 0.97}
TARGET_GRASS_RMSE_MM = 2.5
INVERSE_FILTERS = ("none", "vehicle", "data", "auto")
#: estimation variants: label -> EstimateConfig fields (every method of effprof.profile.METHODS,
#: and the kinematic projection without its noise shrinkage)
METHOD_VARIANTS = {
    "sources": {"method": "sources"},
    "subspace": {"method": "subspace"},
    "kinematic": {"method": "kinematic", "noise_shrinkage": "wiener"},
    "kinematic-unshrunk": {"method": "kinematic", "noise_shrinkage": "none"},
    "integrate": {"method": "integrate"},
}
BASELINE = ("integrate", "none")


@dataclass
class Scenario:
    """One simulated run setting (several seeds each)."""

    section: str
    preset: str
    speed_kmh: float
    label: str = ""
    terrain: object = None  # simulate.TerrainSpec override
    soil: object = None
    sensor_noise_mps2: float = 0.02
    methods: tuple = tuple(METHOD_VARIANTS)
    filters: tuple = INVERSE_FILTERS


def scenarios(quick: bool) -> list[Scenario]:
    """The benchmark's settings."""
    speeds = (2.56, 5.41) if quick else (2.0, 2.56, 3.58, 5.41, 7.5, 10.0)
    presets = ("hard_field_road", "grass_field") if quick else tuple(simulate.PRESETS)
    out = [Scenario("presets", p, v, label=p) for p in presets for v in speeds]
    sweep_filters = ("none", "auto")
    hard = simulate.get_preset("hard_field_road").terrain
    for iso in ("B", "C", "D", "E") if not quick else ("C",):
        spec = simulate.TerrainSpec.from_iso8608(
            iso,
            n_low_cpm=hard.n_low_cpm,
            excess_kurtosis=hard.excess_kurtosis,
            kurtosis_band_cpm=hard.kurtosis_band_cpm,
            coherence=hard.coherence,
            coherence_cutoff_cpm=hard.coherence_cutoff_cpm,
        )
        for v in (3.58, 7.5) if not quick else (3.58,):
            out.append(
                Scenario(
                    "roughness",
                    "hard_field_road",
                    v,
                    f"ISO {iso}",
                    spec,
                    None,
                    0.02,
                    filters=sweep_filters,
                )
            )
    for noise in (0.005, 0.02, 0.05, 0.1) if not quick else (0.05,):
        for v in (2.56, 5.41) if not quick else (2.56,):
            out.append(
                Scenario(
                    "noise",
                    "hard_field_road",
                    v,
                    f"noise {noise:g} m/s2",
                    None,
                    None,
                    noise,
                    filters=sweep_filters,
                )
            )
    coherences = (("none", 0.35), ("exponential", 0.1), ("exponential", 1.0), ("full", 0.35))
    for model, cutoff in coherences if not quick else coherences[:1]:
        spec = hard.with_changes(coherence=model, coherence_cutoff_cpm=cutoff)
        label = f"coherence {model}" + (f" {cutoff:g}" if model == "exponential" else "")
        out.append(
            Scenario(
                "coherence", "hard_field_road", 3.58, label, spec, None, 0.02, filters=sweep_filters
            )
        )
    return out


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


def _summary(validation: dict) -> dict[str, float]:
    """Mean over tracks of the error measures in one validation dict (left/right)."""
    keys = ("rmse_m", "nrmse", "correlation", "ef_percent")
    out = {k: float(np.mean([validation[t][k] for t in ("left", "right")])) for k in keys}
    # amplitude fidelity (a shrinking estimator trades it for RMSE): RMS estimate / RMS target
    out["rms_ratio"] = float(
        np.mean(
            [
                validation[t]["rms_estimate_m"] / validation[t]["rms_measured_m"]
                for t in ("left", "right")
            ]
        )
    )
    return out


def run_scenario(sc: Scenario, seed: int, length_m: float, fs_hz: float, tmp: Path) -> list[dict]:
    """Simulate, write, read back and estimate with every method/filter; one record each."""
    sim = simulate.simulate_run(
        sc.preset,
        speed_kmh=sc.speed_kmh,
        length_m=length_m,
        seed=seed,
        fs_hz=fs_hz,
        sensor_noise_mps2=sc.sensor_noise_mps2,
        terrain=sc.terrain,
        soil=sc.soil,
    )
    run = io.read_run(simulate.write_run(sim, tmp, name=f"run-{seed}"))
    base = {
        "section": sc.section,
        "preset": sc.preset,
        "label": sc.label,
        "speed_kmh": sc.speed_kmh,
        "sensor_noise_mps2": sc.sensor_noise_mps2,
        "seed": seed,
    }
    records = []
    for method in sc.methods:
        for inv in sc.filters:
            t0 = time.perf_counter()
            cfg = pipeline.EstimateConfig(inverse_filter=inv, **METHOD_VARIANTS[method])
            est = pipeline.estimate(run, cfg)
            rec = dict(base, method=method, inverse_filter=inv)
            rec["seconds"] = time.perf_counter() - t0
            rec["truth"] = _summary(est.validation["truth"])
            rec["profiler"] = _summary(est.validation)
            rec["inverse_applied"] = bool(est.report["preprocessing"]["inverse_filter"]["applied"])
            if method == "integrate" and inv == "none":
                c = ceiling(est)
                rec["ceiling_rmse_m"] = float(np.mean(list(c.values())))
            records.append(rec)
    return records


def aggregate(records: list[dict]) -> dict[tuple, dict]:
    """Mean over seeds per (section, label, speed, noise, method, filter)."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        key = (
            r["section"],
            r["label"],
            r["speed_kmh"],
            r["sensor_noise_mps2"],
            r["method"],
            r["inverse_filter"],
        )
        groups.setdefault(key, []).append(r)
    out = {}
    for key, rs in groups.items():
        agg = {
            "n_seeds": len(rs),
            "truth": {k: float(np.mean([r["truth"][k] for r in rs])) for k in rs[0]["truth"]},
            "profiler": {
                k: float(np.mean([r["profiler"][k] for r in rs])) for k in rs[0]["profiler"]
            },
            "inverse_applied": float(np.mean([r["inverse_applied"] for r in rs])),
        }
        ceil = [r["ceiling_rmse_m"] for r in rs if "ceiling_rmse_m" in r]
        if ceil:
            agg["ceiling_rmse_m"] = float(np.mean(ceil))
        out[key] = agg
    return out


def candidates(agg: dict) -> list[tuple[str, str]]:
    return sorted({(k[4], k[5]) for k in agg if k[0] == "presets"})


def evaluate_targets(agg: dict, cand: tuple[str, str]) -> dict:
    """Targets of issue 4 for one method+filter, from the presets section."""
    method, inv = cand
    checks = []
    for (sec, label, v, _noise, m, f), a in agg.items():
        if sec != "presets" or (m, f) != cand:
            continue
        base = agg[(sec, label, v, _noise) + BASELINE]
        rmse_mm = a["truth"]["rmse_m"] * 1e3
        checks.append(  # the baseline cannot beat itself: counted as missed
            {
                "target": f"better than integrate: {label} {v:g} km/h",
                "value": rmse_mm,
                "limit": base["truth"]["rmse_m"] * 1e3,
                "met": (m, f) != BASELINE and rmse_mm < base["truth"]["rmse_m"] * 1e3,
            }
        )
        if label == "hard_field_road" and v in TARGET_RMSE_MM:
            checks.append(
                {
                    "target": f"hard road RMSE at {v:g} km/h",
                    "value": rmse_mm,
                    "limit": TARGET_RMSE_MM[v],
                    "met": rmse_mm <= TARGET_RMSE_MM[v],
                }
            )
            corr = a["truth"]["correlation"]
            checks.append(
                {
                    "target": f"hard road correlation at {v:g} km/h",
                    "value": corr,
                    "limit": TARGET_CORR[v],
                    "met": corr >= TARGET_CORR[v],
                }
            )
        if label == "grass_field" and v in TARGET_RMSE_MM:
            checks.append(
                {
                    "target": f"grass RMSE at {v:g} km/h",
                    "value": rmse_mm,
                    "limit": TARGET_GRASS_RMSE_MM,
                    "met": rmse_mm <= TARGET_GRASS_RMSE_MM,
                }
            )
    mean_rmse = float(
        np.mean(
            [
                a["truth"]["rmse_m"]
                for k, a in agg.items()
                if k[0] == "presets" and (k[4], k[5]) == cand
            ]
        )
    )
    return {
        "method": method,
        "inverse_filter": inv,
        "targets_met": sum(c["met"] for c in checks),
        "targets_total": len(checks),
        "mean_rmse_mm": mean_rmse * 1e3,
        "checks": checks,
    }


SHORT = {
    "sources": "src",
    "subspace": "sub",
    "kinematic": "kin",
    "kinematic-unshrunk": "kinU",
    "integrate": "int",
}


def _fmt_row(cells: list, widths: list[int]) -> str:
    return "  ".join(
        str(c).rjust(w) if i else str(c).ljust(w)
        for i, (c, w) in enumerate(zip(cells, widths, strict=True))
    )


def print_tables(agg: dict, ranking: list[dict], out=sys.stdout) -> None:
    cands = candidates(agg)
    rows = sorted({k[:4] for k in agg})
    sections = []
    for r in rows:
        if r[0] not in sections:
            sections.append(r[0])
    for section in sections:
        print(
            f"\n== {section}: RMSE mm vs true effective profile (mean of L/R and seeds) ==",
            file=out,
        )
        cols = [
            c
            for c in cands
            if any(k[:4] in rows and k[0] == section and (k[4], k[5]) == c for k in agg)
        ]
        head = ["setting", "km/h"] + [f"{SHORT[m]}/{f[:4]}" for m, f in cols] + ["ceiling"]
        widths = [24, 5] + [9] * len(cols) + [7]
        print(_fmt_row(head, widths), file=out)
        for r in rows:
            if r[0] != section:
                continue
            cells = [r[1], f"{r[2]:g}"]
            for c in cols:
                a = agg.get(r + c)
                cells.append("-" if a is None else f"{a['truth']['rmse_m'] * 1e3:.2f}")
            a0 = agg.get(r + BASELINE, {})
            cells.append(f"{a0['ceiling_rmse_m'] * 1e3:.2f}" if "ceiling_rmse_m" in a0 else "-")
            print(_fmt_row(cells, widths), file=out)
    # paper-style table for the default and the paper's method
    best = ranking[0]
    print(
        "\n== Table 1 analogue: hard_field_road, paper's speeds (vs truth | vs profiler) ==",
        file=out,
    )
    head = [
        "method/filter",
        "km/h",
        "RMSE",
        "nRMSE",
        "corr",
        "E_f %",
        "RMS ratio",
        "prof RMSE",
        "prof E_f %",
        "paper RMSE",
        "paper E_f %",
    ]
    widths = [28, 5, 6, 6, 6, 7, 9, 9, 10, 10, 11]
    print(_fmt_row(head, widths), file=out)
    shown = [
        (best["method"], best["inverse_filter"]),
        ("kinematic-unshrunk", best["inverse_filter"]),
        ("sources", "none"),
        BASELINE,
    ]
    for m, f in dict.fromkeys(shown):
        for v in PAPER_TABLE1["speeds_kmh"]:
            a = agg.get(("presets", "hard_field_road", v, 0.02, m, f))
            if a is None:
                continue
            t, p = a["truth"], a["profiler"]
            print(
                _fmt_row(
                    [
                        f"{m}/{f}",
                        f"{v:g}",
                        f"{t['rmse_m'] * 1e3:.2f}",
                        f"{t['nrmse']:.3f}",
                        f"{t['correlation']:.3f}",
                        f"{t['ef_percent']:.1f}",
                        f"{t['rms_ratio']:.3f}",
                        f"{p['rmse_m'] * 1e3:.2f}",
                        f"{p['ef_percent']:.1f}",
                        "3.7-5.4",
                        "5.6-8.9",
                    ],
                    widths,
                ),
                file=out,
            )
    print("\n== ranking on the targets of issue 4 (presets section) ==", file=out)
    for r in ranking:
        print(
            f"{r['method']:>10}/{r['inverse_filter']:<8} targets met {r['targets_met']:>2}/"
            f"{r['targets_total']:<2}  mean RMSE {r['mean_rmse_mm']:.3f} mm",
            file=out,
        )
    print(f"\nwinner: method={best['method']} inverse_filter={best['inverse_filter']}", file=out)
    for c in best["checks"]:
        if not c["met"]:
            print(f"  missed: {c['target']}: {c['value']:.3f} vs limit {c['limit']:.3f}", file=out)
    default_cfg = pipeline.EstimateConfig()
    default = (pipeline.DEFAULT_METHOD, pipeline.DEFAULT_INVERSE_FILTER)
    winner_cfg = pipeline.EstimateConfig(
        inverse_filter=best["inverse_filter"], **METHOD_VARIANTS[best["method"]]
    )
    same = winner_cfg == default_cfg
    print(
        f"pipeline default: method={default[0]} inverse_filter={default[1]} "
        f"({'matches the winner' if same else 'DIFFERS from the winner'})",
        file=out,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short runs, one seed")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per setting (default 3)")
    parser.add_argument("--length", type=float, default=None, help="run length in m (200)")
    parser.add_argument("--fs", type=float, default=500.0, help="DAQ rate in Hz (500)")
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("accuracy.json"))
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--records", action="store_true", help="keep every run's record in JSON")
    args = parser.parse_args(argv)
    n_seeds = args.seeds if args.seeds is not None else (1 if args.quick else 3)
    length = args.length if args.length is not None else (60.0 if args.quick else 200.0)
    if n_seeds < 1 or not (math.isfinite(length) and length >= 20):
        parser.error("--seeds must be >= 1 and --length >= 20 m")
    scs = scenarios(args.quick)
    jobs = [(sc, seed) for sc in scs for seed in range(n_seeds)]
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), unit="run", file=sys.stderr)
    records: list[dict] = []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="effprof-accuracy-") as tmp:
        for sc, seed in jobs:
            if bar is not None:
                bar.set_description(f"{sc.section} {sc.label} {sc.speed_kmh:g} km/h")
            records.extend(run_scenario(sc, seed, length, args.fs, Path(tmp)))
            if bar is not None:
                bar.update(1)
    if bar is not None:
        bar.close()
    agg = aggregate(records)
    ranking = sorted(
        (evaluate_targets(agg, c) for c in candidates(agg)),
        key=lambda r: (-r["targets_met"], r["mean_rmse_mm"]),
    )
    print_tables(agg, ranking)
    from effprof import ica

    result = {
        "effprof_version": effprof.__version__,
        "python": platform.python_version(),
        "ica_backend": f"{ica.robustica.__module__}.{ica.robustica.__name__}",
        "settings": {
            "quick": args.quick,
            "seeds": n_seeds,
            "length_m": length,
            "fs_hz": args.fs,
            "band_cpm": [0.05, 2.0],
        },
        "seconds": time.perf_counter() - t0,
        "paper_table1": PAPER_TABLE1,
        "targets": {
            "rmse_mm": TARGET_RMSE_MM,
            "correlation": TARGET_CORR,
            "grass_rmse_mm": TARGET_GRASS_RMSE_MM,
        },
        "winner": {"method": ranking[0]["method"], "inverse_filter": ranking[0]["inverse_filter"]},
        "ranking": ranking,
        "aggregate": [
            dict(
                zip(
                    (
                        "section",
                        "label",
                        "speed_kmh",
                        "sensor_noise_mps2",
                        "method",
                        "inverse_filter",
                    ),
                    k,
                    strict=True,
                ),
                **v,
            )
            for k, v in agg.items()
        ],
        "records": records if args.records else "not kept (use --records)",
    }
    args.out.write_text(json.dumps(result, indent=1, default=str))
    print(f"\n{len(jobs)} runs in {result['seconds']:.0f} s; results in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
