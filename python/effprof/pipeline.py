"""The stages chained once: Run -> displacements -> checks -> separation -> profiles -> statistics.

The CLI, demo, batch and benchmarks call :func:`estimate` and :func:`validate` rather than
re-chaining the stages; the stages themselves are functions of :mod:`effprof.stages`, the
methods live in :mod:`effprof.methods` and the inverse filter in :mod:`effprof.dynamics`.
Everything is SI inside (m, s, m/s); the report shows mm/km/h only as extra display fields.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from effprof import checks as checks_mod
from effprof import dynamics, methods, metrics, psd, roughness_stats, stages
from effprof.config import (
    DEFAULT_INVERSE_FILTER,
    DEFAULT_METHOD,
    DEFLATIONS,
    INVERSE_FILTERS,
    NOISE_SHRINKAGES,
    OPTION_BOUNDS,
    EstimateConfig,
)

__all__ = [
    "DEFAULT_INVERSE_FILTER",
    "DEFAULT_METHOD",
    "DEFLATIONS",
    "INVERSE_FILTERS",
    "NOISE_SHRINKAGES",
    "OPTION_BOUNDS",
    "STAGES",
    "VALIDATION_DEFINITIONS",
    "Estimate",
    "EstimateConfig",
    "check",
    "config_for",
    "estimate",
    "validate",
]


def config_for(run: Any, explicit: dict[str, Any] | None = None) -> EstimateConfig:
    """The run's configuration: defaults, then its run description's ``[estimate]`` section,
    then ``explicit`` fields (e.g. command-line options). Unknown or invalid ``[estimate]``
    fields are errors naming the run description."""
    meta = getattr(run, "meta", {}) or {}
    values = dict(meta.get("estimate") or {})
    for key, value in list(values.items()):
        if isinstance(value, list) and key.endswith("_cpm"):
            values[key] = tuple(value)
    where = meta.get("toml") or "the run description"
    try:
        base = EstimateConfig.from_dict(values) if values else EstimateConfig()
    except (TypeError, ValueError) as exc:
        raise ValueError(f"[estimate] in {where}: {exc}") from None
    if not explicit:
        return base
    merged = {**base.to_dict(), **explicit}
    for key, value in list(merged.items()):
        if isinstance(value, list) and key.endswith("_cpm"):
            merged[key] = tuple(value)
    return EstimateConfig.from_dict(merged)


@dataclass
class Estimate:
    """Result of :func:`estimate` (see the domain contract)."""

    run_name: str
    method: str
    config: EstimateConfig
    distance_m: np.ndarray
    left_m: np.ndarray
    right_m: np.ndarray
    reference: dict[str, np.ndarray] | None
    truth: dict[str, np.ndarray] | None
    displacements: np.ndarray
    channel_names: list[str]
    separation: dict[str, Any] | None
    checks: checks_mod.CheckReport
    roughness: dict[str, psd.Roughness]
    validation: dict[str, dict[str, Any]] | None
    report: dict[str, Any] = field(default_factory=dict[str, Any])
    # the io.Run this came from (not serialised); at the analysis rate when estimated with
    # release_input=True (the command line's way: the full-rate arrays are freed)
    run: Any = None

    @property
    def dx_m(self) -> float:
        return self.config.dx_m

    def to_dataframe(self) -> Any:
        """The profiles as a pandas DataFrame over ``distance_m`` (:mod:`effprof.export`)."""
        from effprof.export import to_dataframe

        return to_dataframe(self)

    def to_xarray(self) -> Any:
        """Profiles and PSDs as an xarray Dataset with units (:mod:`effprof.export`)."""
        from effprof.export import to_xarray

        return to_xarray(self)

    def save(self, path: Any, **options: Any) -> Any:
        """Write to ``path`` in the format its extension names (.csv, .npz, .mat, .crg,
        .parquet, .nc, .json; see :func:`effprof.export.save`); returns the path."""
        from effprof.export import save

        return save(self, path, **options)

    def summary(self) -> str:
        """A few lines: method, band, record, roughness per profile, validation errors."""
        from effprof.summary import estimate_summary

        return estimate_summary(self)

    def __repr__(self) -> str:
        from effprof.summary import estimate_repr

        return estimate_repr(self)

    def _repr_html_(self) -> str:
        from effprof.summary import estimate_html

        return estimate_html(self)


class _Progress:
    """Adapter for a callable(stage) or a tqdm-like object (set_description/update)."""

    def __init__(self, progress: Any) -> None:
        self._p = progress

    def __call__(self, stage: str) -> None:
        p = self._p
        if p is None:
            return
        if hasattr(p, "update"):
            if hasattr(p, "set_description"):
                p.set_description(stage)
            p.update(1)
        elif callable(p):
            p(stage)


STAGES = ("integrate", "resample", "band-pass", "checks", "separate", "profiles", "statistics")


def check(run: Any, config: EstimateConfig | None = None) -> checks_mod.CheckReport:
    """The assumption checks of a run (``effprof check``) without running ICA.

    Integrates, resamples and band-limits the channels exactly as :func:`estimate` does and
    returns :func:`effprof.checks.check_assumptions` on the displacements; warnings from the
    preprocessing (short record, dropped samples, the run's own) come first in its warnings.
    """
    names = stages.channel_roles(run)
    cfg = config_for(run) if config is None else config
    if not isinstance(cfg, EstimateConfig):
        raise TypeError(f"config must be an EstimateConfig, got {type(cfg).__name__}")
    warnings: list[str] = list(getattr(run, "meta", {}).get("warnings", []) or [])
    analysed, _ = stages.analysis_run(run, cfg, warnings)
    _, _, _, disp, _ = stages.displacements(analysed, names, cfg, warnings)
    report = checks_mod.check_assumptions(disp, names, cfg.n_sources, gaussian_se=cfg.gaussian_se)
    report.warnings[:0] = list(dict.fromkeys(warnings))
    return report


def estimate(
    run: Any,
    config: EstimateConfig | None = None,
    *,
    progress: Any = None,
    release_input: bool = False,
) -> Estimate:
    """Estimate the left/right effective profiles of a run and their statistics.

    ``progress``: None (quiet), a callable receiving each stage name, or a tqdm-like object
    (``set_description`` / ``update``). Validation against the run's reference/truth is done
    automatically when present (see :func:`validate`).

    ``release_input``: when the run is decimated, replace its full-rate arrays by the
    analysis-rate ones (the ``run`` object changes: ``fs_hz``, ``time_s``, ``accel``,
    ``speed_mps``, ``reference``, ``truth``; ``meta["decimation"]`` says from what), so that
    a long recording is not held through the estimate when nothing else refers to it. The
    report still describes the run as recorded. For callers that read a run for this one
    estimate (the command line); by default the run is left as it is.
    """
    cfg = config_for(run) if config is None else config
    if not isinstance(cfg, EstimateConfig):
        raise TypeError(f"config must be an EstimateConfig, got {type(cfg).__name__}")
    step = _Progress(progress)
    names = stages.channel_roles(run)
    warnings: list[str] = list(getattr(run, "meta", {}).get("warnings", []) or [])
    method = methods.get_method(cfg.method)
    # the run at the analysis rate, stops applied; `run` itself stays as read (report, .run)
    analysed, analysis = stages.analysis_run(run, cfg, warnings)
    recorded = stages.recorded_summary(run)
    if release_input and analysis["decimation"] is not None:
        stages.take_analysis_arrays(run, analysed, analysis["decimation"])
    fs = float(analysed.fs_hz)
    speed = np.asarray(analysed.speed_mps, dtype=float)

    accel, x, grid, disp, rs_info = stages.displacements(analysed, names, cfg, warnings, step)
    reference = stages.profiles_on_grid(getattr(analysed, "reference", None), x, cfg, "reference")
    truth = stages.profiles_on_grid(getattr(analysed, "truth", None), x, cfg, "truth")
    for d in (reference, truth):
        if d:
            for r in d:
                d[r] = d[r][: grid.size]

    step("checks")
    report_checks = checks_mod.check_assumptions(
        disp, names, cfg.n_sources, gaussian_se=cfg.gaussian_se
    )
    warnings.extend(stages.check_warnings(report_checks, method.needs_separation))

    step("separate")
    stages.check_source_count(cfg, names)
    separation = None
    if method.needs_separation:
        separation = stages.separate(disp, names, cfg, report_checks, warnings)

    step("profiles")
    data = methods.MethodInput(disp, names, accel, fs, speed, cfg)
    if separation is not None:
        data.mixing, data.sources = separation["mixing"], separation["sources"]
    result = method.estimate_profiles(data)
    warnings.extend(result.warnings)
    if separation is not None:
        stages.record_method_fields(separation, result.info)
    inverse_info, left, right = dynamics.apply_inverse_filter(
        analysed, cfg, result.left, result.right, speed, fs, warnings
    )

    step("statistics")
    for_stats = stages.statistics_profiles(left, right, result.unshrunk, inverse_info, cfg)
    noises = stages.estimate_noise(
        cfg.method, result.info, accel, names, fs, speed, cfg, inverse_info, warnings
    )
    rough = stages.roughness_by_profile(
        for_stats, noises, result.unshrunk is not None, reference, truth, cfg, run, warnings
    )

    est = Estimate(
        run_name=str(getattr(run, "name", "run")),
        method=cfg.method,
        config=cfg,
        distance_m=grid,
        left_m=left,
        right_m=right,
        reference=reference,
        truth=truth,
        displacements=disp,
        channel_names=names,
        separation=separation,
        checks=report_checks,
        roughness=rough,
        validation=None,
        run=run,
    )
    preprocessing = stages.preprocessing_report(cfg, speed, rs_info, inverse_info, analysis)
    est.report = stages.build_report(est, run, preprocessing, warnings, recorded)
    est.report["projection"] = result.projection
    if cfg.roughness_segment_m is not None:
        est.report["roughness_segments"] = roughness_stats.segments(for_stats, cfg, noises, grid)
    if reference:
        est.report["effective_vs_original"] = roughness_stats.effective_vs_original(rough)
    if reference or truth:
        validate(est)
    return est


#: what the validation numbers mean, written next to them in report.json
VALIDATION_DEFINITIONS = {
    "rmse_m": "sqrt(mean((estimate - measured)^2)) after alignment (Eq. 9)",
    "ef_percent": "mean((estimate - measured) / measured) x 100 (Eq. 10): > 0 the estimate lies "
    "above the measurement on average, < 0 below",
    "ef_excluded": "points left out of E_f because |measured| < ef_threshold_m (near-zero "
    "heights, where the ratio is meaningless)",
    "nrmse": "rmse / RMS(measured)",
    "energy_ratio": "sum(estimate^2) / sum(measured^2): 1 = amplitude kept, < 1 smoother",
    "lag_m": "shift applied to align the estimate with the measurement",
}


def validate(
    est: Estimate,
    *,
    max_lag_m: float | None = None,
    ef_threshold_rel: float | None = None,
    ef_threshold_m: float | None = None,
) -> dict[str, Any]:
    """Error measures of the estimate vs the profiler reference (keys "left"/"right") and vs the
    simulator's truth (under "truth"), on the same grid and band; stored in the estimate.

    Raises ValueError when the run has neither reference nor truth profiles.
    """
    cfg = est.config
    max_lag_m = cfg.max_lag_m if max_lag_m is None else max_lag_m
    ef_rel = cfg.ef_threshold_rel if ef_threshold_rel is None else ef_threshold_rel
    ef_abs = cfg.ef_threshold_m if ef_threshold_m is None else ef_threshold_m
    if not est.reference and not est.truth:
        raise ValueError(
            "nothing to validate against: the run has no [reference] (profiler) profiles"
        )
    estimates = {"left": est.left_m, "right": est.right_m}

    def _vs(target: dict[str, np.ndarray]) -> dict[str, Any]:
        return {
            r: metrics.compare(
                estimates[r],
                target[r],
                cfg.dx_m,
                max_lag_m=max_lag_m,
                ef_threshold_m=ef_abs,
                ef_threshold_rel=ef_rel,
            )
            for r in ("left", "right")
            if r in target
        }

    out: dict[str, Any] = {}
    if est.reference:
        out.update(_vs(est.reference))
    if est.truth:
        out["truth"] = _vs(est.truth)
    est.validation = out
    est.report["validation"] = out
    est.report["validation_definitions"] = VALIDATION_DEFINITIONS
    return out
