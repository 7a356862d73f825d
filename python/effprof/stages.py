"""The stages of an estimation, each a function that can be called on its own.

``effprof.pipeline.estimate`` chains them: :func:`channel_roles` (the run's channels checked),
:func:`analysis_run` (speeds below ``stop_speed_mps`` as stops; a recording sampled far above
what the analysis needs decimated, :mod:`effprof.decimation`), :func:`displacements`
(accelerations integrated twice, resampled to the distance grid, band-limited),
:func:`profiles_on_grid` (reference/truth profiles treated alike), the assumption checks
(:func:`effprof.checks.check_assumptions`, :func:`check_warnings`), :func:`separate`
(RobustICA, for the methods that need it), the method (:mod:`effprof.methods`), the inverse
filter (:func:`effprof.dynamics.apply_inverse_filter`), the statistics
(:func:`statistics_profiles`, :func:`roughness_by_profile`) and the report
(:func:`preprocessing_report`, :func:`build_report`). Stages append their messages to a
``warnings`` list the caller passes in.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from effprof import checks, decimation, dynamics, noise_model, preprocess, psd, roughness_stats
from effprof._limits import MAX_ACCEL_MPS2, MAX_PROFILE_M
from effprof.config import EstimateConfig

if TYPE_CHECKING:
    from effprof.pipeline import Estimate

__all__ = [
    "SINGULAR_CONDITION",
    "analysis_run",
    "build_report",
    "channel_roles",
    "check_source_count",
    "check_warnings",
    "displacements",
    "estimate_noise",
    "implausible_roughness",
    "preprocessing_report",
    "profiles_on_grid",
    "record_method_fields",
    "recorded_summary",
    "roughness",
    "roughness_by_profile",
    "separate",
    "speed_summary",
    "statistics_profiles",
    "take_analysis_arrays",
]

#: covariance condition number above which the separation is reduced to the numerical rank
SINGULAR_CONDITION = 1e10


def _no_progress(stage: str) -> None:
    pass


def channel_roles(run: Any) -> list[str]:
    """The channel roles of a run ("left", "right"[, "noise"]), its arrays checked."""
    for attr in ("fs_hz", "time_s", "accel", "speed_mps"):
        if not hasattr(run, attr):
            raise TypeError(f"estimate() needs an effprof.io.Run, got {type(run).__name__}")
    accel = run.accel
    for role in ("left", "right"):
        if role not in accel:
            raise ValueError(
                f"the run has no {role!r} acceleration channel; map one in [channels] {role} = ..."
            )
    unknown = sorted(set(accel) - {"left", "right", "noise"})
    if unknown:
        raise ValueError(f"unknown channel role(s) {unknown}; roles are left, right, noise")
    names = [r for r in ("left", "right", "noise") if r in accel]
    t = np.asarray(run.time_s)
    for r in names:
        a = np.asarray(accel[r])
        if a.shape != t.shape:
            raise ValueError(f"channel {r!r} has shape {a.shape}, time has {t.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"channel {r!r} contains NaN or inf")
        peak = max(float(a.max()), -float(a.min())) if a.size else 0.0  # no |a| copy
        if peak > MAX_ACCEL_MPS2:
            raise ValueError(
                f"channel {r!r} reaches {peak:.3g} m/s², beyond {MAX_ACCEL_MPS2:g}: "
                "accelerations must be in m/s² (convert g or raw counts first)"
            )
    if np.asarray(run.speed_mps).shape != t.shape:
        raise ValueError("speed_mps must have one value per sample")
    return names


def analysis_run(run: Any, cfg: EstimateConfig, warnings: list[str]) -> tuple[Any, dict[str, Any]]:
    """The run the analysis works on, and what was done to it (the report's ``stops`` and
    ``decimation`` entries of ``preprocessing``).

    Speeds above zero but below ``cfg.stop_speed_mps`` (a creeping tractor, GNSS jitter around
    0 at a standstill) are set to 0, so those stretches add no distance and are dropped from
    the distance grid like exact zeros. Then, with ``cfg.decimate``, a recording sampled at
    least :data:`effprof.decimation.MIN_FACTOR` times above the analysis rate is decimated
    (anti-aliased, zero phase) to it: accelerations, reference and true profiles filtered, time
    and speed taken at the kept samples. Otherwise the run's arrays are used as they are.
    """
    speed = np.asarray(run.speed_mps, dtype=float)
    fs = float(run.fs_hz)
    info: dict[str, Any] = {"stops": _stops(speed, fs, cfg.stop_speed_mps), "decimation": None}
    creeping = info["stops"]["creeping_samples"]
    if creeping:
        speed = np.where(speed < cfg.stop_speed_mps, 0.0, speed)
        stops = info["stops"]
        warnings.append(
            f"{creeping} samples move at less than stop_speed_mps = {cfg.stop_speed_mps:g} m/s "
            "but not at 0 (creeping, or GNSS jitter at a standstill): counted as stopped; "
            f"{stops['stretches']} stop(s), {stops['stopped_s']:.1f} s in all, are dropped "
            "from the distance grid"
        )
    rate, highest = decimation.analysis_rate_hz(
        cfg.band_cpm,
        float(np.max(speed)) if speed.size else 0.0,
        _mode_frequencies(run),
        cfg.dx_m,
    )
    q = decimation.decimation_factor(fs, rate) if cfg.decimate else 1
    if q == 1:
        if creeping:
            run = dataclasses.replace(run, speed_mps=speed)
        return run, info
    info["decimation"] = decimation.Decimation(
        input_rate_hz=fs,
        analysis_rate_hz=fs / q,
        factor=q,
        highest_frequency_used_hz=highest,
        filter=decimation.filter_text(q),
    ).to_dict()

    def profiles(d: dict[str, np.ndarray] | None) -> dict[str, np.ndarray] | None:
        if not d:
            return d
        return {r: decimation.decimate(np.asarray(v, dtype=float), q) for r, v in d.items()}

    decimated = dataclasses.replace(
        run,
        fs_hz=fs / q,
        time_s=np.ascontiguousarray(np.asarray(run.time_s, dtype=float)[::q]),
        accel={r: decimation.decimate(np.asarray(a, dtype=float), q) for r, a in run.accel.items()},
        speed_mps=np.ascontiguousarray(speed[::q]),
        reference=profiles(getattr(run, "reference", None)),
        truth=profiles(getattr(run, "truth", None)),
    )
    return decimated, info


def recorded_summary(run: Any) -> dict[str, Any]:
    """What the report says about the run as recorded (rate, samples, duration, speed), taken
    before :func:`take_analysis_arrays` may replace its arrays."""
    n_samples = int(np.asarray(run.time_s).size)
    return {
        "fs_hz": float(run.fs_hz),
        "n_samples": n_samples,
        "speed": speed_summary(np.asarray(run.speed_mps, dtype=float)),
        "duration_s": float(n_samples / float(run.fs_hz)),
    }


def take_analysis_arrays(run: Any, analysed: Any, decimation_entry: dict[str, Any]) -> None:
    """Replace ``run``'s full-rate arrays by those of ``analysed`` (its decimated version), so
    the full-rate ones are freed once nothing else refers to them (``pipeline.estimate``'s
    ``release_input``)."""
    for name in ("fs_hz", "time_s", "accel", "speed_mps", "reference", "truth"):
        setattr(run, name, getattr(analysed, name))
    meta = getattr(run, "meta", None)
    if isinstance(meta, dict):
        meta["decimation"] = dict(decimation_entry)


def _stops(speed: np.ndarray, fs: float, threshold: float) -> dict[str, Any]:
    """Stretches of samples below ``threshold`` m/s (exact zeros included)."""
    stopped = speed < threshold if threshold > 0 else speed <= 0
    edges = np.diff(stopped.astype(np.int8))
    stretches = int(np.count_nonzero(edges == 1)) + int(bool(stopped.size and stopped[0]))
    return {
        "stop_speed_mps": float(threshold),
        "stretches": stretches,
        "stopped_samples": int(np.count_nonzero(stopped)),
        "stopped_s": float(np.count_nonzero(stopped) / fs),
        "creeping_samples": int(np.count_nonzero(stopped & (speed > 0))),
    }


def _mode_frequencies(run: Any) -> list[float]:
    """The natural frequencies (Hz) of the run's [vehicle] modes; none without [vehicle]."""
    vehicle = dict(getattr(run, "vehicle", None) or {})
    if not vehicle:
        return []
    try:
        return [m.fn_hz for m in dynamics.vehicle_modes(vehicle)]
    except (ValueError, TypeError, ZeroDivisionError):
        return []


def displacements(
    run: Any,
    names: list[str],
    cfg: EstimateConfig,
    warnings: list[str],
    step: Callable[[str], None] = _no_progress,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Any]:
    """Accelerations -> band-limited displacements on the distance grid (stages 1-3).

    Returns ``(accel, x, grid, disp, resampling)``: the (n, T) accelerations, the distance of
    each time sample, the grid, the (n, N) displacements on it and the resampling record.
    """
    fs = float(run.fs_hz)
    speed = np.asarray(run.speed_mps, dtype=float)
    with np.errstate(over="ignore"):
        distance = float(np.sum(speed)) / fs
    preprocess.check_grid_size(speed.size, distance, cfg.dx_m, rows=len(names))  # before any work
    step("integrate")
    accel = np.vstack([np.asarray(run.accel[r], dtype=float) for r in names])
    disp_t = preprocess.integrate_twice(accel, fs, cfg.detrend_order)

    step("resample")
    x = preprocess.distance_from_speed(np.asarray(run.time_s, dtype=float), speed)
    grid, disp, rs_info = preprocess.resample_to_distance(
        disp_t,
        x,
        cfg.dx_m,
        antialias_fraction=cfg.antialias_fraction,
        filter_order=cfg.filter_order,
    )
    if rs_info.dropped_stationary_samples:
        warnings.append(
            f"{rs_info.dropped_stationary_samples} samples without forward motion were dropped"
        )
    if rs_info.native_dx_m > cfg.dx_m:
        warnings.append(
            f"the samples are {rs_info.native_dx_m:.3g} m apart, coarser than dx_m = "
            f"{cfg.dx_m:g} m: the grid interpolates between samples"
        )

    step("band-pass")
    fs_space = 1.0 / cfg.dx_m
    if grid.size < 32:
        raise ValueError(f"the distance grid has only {grid.size} points; record too short")
    longest = 1.0 / cfg.band_cpm[0]
    if grid[-1] < 2 * longest:
        warnings.append(
            f"the record ({grid[-1]:.1f} m) is shorter than two of the longest wavelengths in "
            f"band ({longest:.0f} m): the lowest band is poorly resolved"
        )
    disp = preprocess.bandpass(disp, fs_space, cfg.band_cpm, cfg.filter_order, cfg.pad_periods)
    return accel, x, grid, disp, rs_info


def profiles_on_grid(
    profiles: dict[str, np.ndarray] | None, x: np.ndarray, cfg: EstimateConfig, what: str
) -> dict[str, np.ndarray] | None:
    """Measured/true profiles (heights per time sample) onto the grid, band-limited like y."""
    if not profiles:
        return None
    roles = [r for r in ("left", "right") if r in profiles]
    if not roles:
        return None
    stack = np.vstack([np.asarray(profiles[r], dtype=float) for r in roles])
    if stack.shape[1] != x.size:
        raise ValueError(f"{what} profiles must have one value per sample ({x.size})")
    if not np.all(np.isfinite(stack)):
        raise ValueError(f"{what} profiles contain NaN or inf")
    if stack.size and np.max(np.abs(stack)) > MAX_PROFILE_M:
        raise ValueError(
            f"{what} profiles reach {np.max(np.abs(stack)):.3g} m, beyond {MAX_PROFILE_M:g} m: "
            "profiles must be in metres"
        )
    stack = preprocess.detrend(stack, cfg.detrend_order)
    _, on_grid, _ = preprocess.resample_to_distance(
        stack, x, cfg.dx_m, antialias_fraction=cfg.antialias_fraction, filter_order=cfg.filter_order
    )
    on_grid = preprocess.bandpass(
        on_grid, 1.0 / cfg.dx_m, cfg.band_cpm, cfg.filter_order, cfg.pad_periods
    )
    return {r: on_grid[i] for i, r in enumerate(roles)}


#: phrases of the assumption-check warnings that only matter to the ICA methods
_ICA_ONLY_PHRASES = ("kurtosis", "sources requested", "are correlated", "nearly singular")


def _concerns_ica_only(warning: str) -> bool:
    return any(phrase in warning for phrase in _ICA_ONLY_PHRASES)


def check_warnings(report_checks: checks.CheckReport, needs_separation: bool) -> list[str]:
    """The checks' warnings for the report: all of them under an ICA method; without ICA the
    ICA assumptions (non-Gaussian, independent sources) do not concern the method, so those stay
    in the checks section of the report only."""
    if needs_separation:
        return list(report_checks.warnings)
    return [w for w in report_checks.warnings if not _concerns_ica_only(w)]


def check_source_count(cfg: EstimateConfig, names: list[str]) -> None:
    """ICA cannot give more sources than channels (checked for every method)."""
    if cfg.n_sources is not None and cfg.n_sources > len(names):
        raise ValueError(
            f"n_sources = {cfg.n_sources} exceeds the {len(names)} channels: ICA needs at least "
            "as many channels as sources"
        )


def separate(
    disp: np.ndarray,
    names: list[str],
    cfg: EstimateConfig,
    report_checks: checks.CheckReport,
    warnings: list[str],
) -> dict[str, Any]:
    """RobustICA on the displacements: sources, mixing, iterations, convergence, kurtosis.

    A numerically singular covariance separates fewer sources (its numerical rank) unless
    ``n_sources`` is set; duplicate channels (correlation 1) are an error.
    """
    n_sources = cfg.n_sources
    if report_checks.condition_number > SINGULAR_CONDITION and n_sources is None:
        n_sources = max(2, report_checks.numerical_rank)
        if n_sources < len(names):
            warnings.append(
                "covariance numerically singular (condition "
                f"{report_checks.condition_number:.3g}): separating {n_sources} sources "
                f"from {len(names)} channels"
            )
    dup = [
        (names[i], names[j])
        for i in range(len(names))
        for j in range(i + 1, len(names))
        if abs(report_checks.correlation[i, j]) > 1 - 1e-10
    ]
    if dup:
        raise ValueError(
            f"channels {dup[0][0]!r} and {dup[0][1]!r} are duplicates (correlation 1): map "
            "distinct sensors to the roles or drop one"
        )
    from effprof.ica import robustica

    result = robustica(
        disp,
        n_sources=n_sources,
        kurtsign=cfg.kurtsign,
        tol=cfg.tol,
        max_iter=cfg.max_iter,
        deflation=cfg.deflation,
        stop_on_small_gradient=cfg.stop_on_small_gradient,
    )
    separation = {
        "sources": np.asarray(result.sources, dtype=float),
        "mixing": np.asarray(result.mixing, dtype=float),
        "n_iter": np.asarray(result.n_iter).tolist(),
        "converged": np.asarray(result.converged).tolist(),
        "source_kurtosis": np.asarray(result.kurtosis, dtype=float).tolist(),
    }
    if not all(separation["converged"]):
        warnings.append(
            f"RobustICA did not converge for every source within max_iter = {cfg.max_iter}"
        )
    return separation


def record_method_fields(separation: dict[str, Any], info: dict[str, Any]) -> None:
    """The method's source roles and reasons (and its scores) into the separation entry."""
    separation["roles"] = info["roles"]
    separation["reasons"] = info["reasons"]
    for key in ("kinematic_residuals", "energy_share", "assignment"):
        if key in info:
            separation[key] = info[key]


def roughness(
    y: np.ndarray, cfg: EstimateConfig, noise: noise_model.TrackNoise | None = None
) -> psd.Roughness:
    """Roughness statistics of one profile on the grid (noise-corrected when ``noise`` is
    given), with the configured PSD fit."""
    return roughness_stats.track_roughness(y, cfg, noise)


def statistics_profiles(
    left: np.ndarray,
    right: np.ndarray,
    unshrunk: tuple[np.ndarray, np.ndarray] | None,
    inverse_info: dict[str, Any],
    cfg: EstimateConfig,
) -> dict[str, np.ndarray]:
    """The profiles the roughness statistics describe: the estimate without a shrinkage (its
    gain undone; inverse-filtered like the estimate), i.e. the terrain's own spectrum, not the
    MSE-optimal estimate's."""
    for_stats = {"left": left, "right": right}
    if unshrunk is not None:
        for_stats = dict(zip(("left", "right"), unshrunk, strict=True))
        if inverse_info.get("applied"):
            modes = [dynamics.Mode(**m) for m in inverse_info["modes"]]
            ul, ur = dynamics.inverse_filter(
                unshrunk[0],
                unshrunk[1],
                cfg.dx_m,
                float(inverse_info["speed_mps"]),
                modes,
                max_gain=cfg.inverse_max_gain,
            )
            for_stats = {"left": ul, "right": ur}
    return for_stats


def roughness_by_profile(
    for_stats: dict[str, np.ndarray],
    noises: dict[str, noise_model.TrackNoise] | None,
    shrinkage_undone: bool,
    reference: dict[str, np.ndarray] | None,
    truth: dict[str, np.ndarray] | None,
    cfg: EstimateConfig,
    run: Any,
    warnings: list[str],
) -> dict[str, psd.Roughness]:
    """Roughness of the estimate ("left", "right"; corrected for its noise when ``noises``) and
    of the reference/truth profiles ("reference_left", ...); their warnings once each."""
    rough: dict[str, psd.Roughness] = {
        track: roughness(for_stats[track], cfg, noises[track] if noises else None)
        for track in ("left", "right")
    }
    for track in ("left", "right"):
        rough[track].corrections["shrinkage_undone"] = shrinkage_undone
        if noises is not None:
            rough[track].corrections["noise"] = noises[track].to_dict()
    for prefix, d in (("reference", reference), ("truth", truth)):
        if d:
            for r, y in d.items():
                rough[f"{prefix}_{r}"] = roughness(y, cfg)
    for stats in rough.values():
        warnings.extend(f"roughness: {w}" for w in stats.warnings)  # same text per profile: once
    warnings.extend(implausible_roughness(rough, cfg, run))
    return rough


#: Gd(n0) in m³ of a smooth road and of a terrain beyond ISO 8608 class H: a field profile
#: whose band RMS lies outside what these give points at a unit mistake in the accelerations
_SMOOTHEST_GD_N0_M3 = 4e-6
_ROUGHEST_GD_N0_M3 = 4 * 262144e-6


def implausible_roughness(rough: dict[str, Any], cfg: EstimateConfig, run: Any) -> list[str]:
    """A warning when the profiles' band RMS is outside what field terrain gives (a unit
    mistake in the accelerations), else none."""
    lo, hi = cfg.band_cpm
    n0 = psd.ISO_N0_CPM

    def band_rms(gd_n0: float) -> float:  # ISO 8608 spectrum Gd(n0) (n/n0)^-2 over the band
        return math.sqrt(gd_n0 * n0**2 * (1.0 / lo - 1.0 / hi))

    rms = [rough[t].rms_m for t in ("left", "right") if t in rough]
    units = set((getattr(run, "meta", {}) or {}).get("units", {}).values()) or {"m/s2"}
    read_as = "/".join(sorted("m/s²" if u == "m/s2" else u for u in units))
    low, high = band_rms(_SMOOTHEST_GD_N0_M3), band_rms(_ROUGHEST_GD_N0_M3)
    if rms and max(rms) < low:
        return [
            f"the effective profiles' RMS ({max(rms) * 1e3:.2f} mm in {lo:g}-{hi:g} cycles/m) "
            f"is below that of a smooth road ({low * 1e3:.2f} mm at ISO 8608 Gd(n0) = "
            f"{_SMOOTHEST_GD_N0_M3:g} m³), not what a tractor on a field meets: are the "
            f'accelerations in g but read as {read_as}? (set units = "g" in [channels], '
            "or --units g)"
        ]
    if rms and min(rms) > high:
        return [
            f"the effective profiles' RMS ({min(rms) * 1e3:.0f} mm in {lo:g}-{hi:g} cycles/m) "
            f"is above ISO 8608 class H ({high * 1e3:.0f} mm): are the accelerations in m/s² "
            f'but read as {read_as}? (set units = "m/s2")'
        ]
    return []


def preprocessing_report(
    cfg: EstimateConfig,
    speed: np.ndarray,
    rs_info: Any,
    inverse_info: dict[str, Any],
    analysis: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The report's ``preprocessing`` entry (``analysis``: what :func:`analysis_run` did)."""
    return {
        **(analysis or {}),
        "integration": "cumulative trapezoidal x2 after removing the mean acceleration, then "
        f"polynomial detrend of order {cfg.detrend_order}; zero-phase Butterworth band-pass of "
        f"order {cfg.filter_order} on the distance grid",
        "detrend_order": cfg.detrend_order,
        "filter_order": cfg.filter_order,
        "pad_periods": cfg.pad_periods,
        **preprocess.band_hz_from_cpm(cfg.band_cpm, speed),
        "resampling": rs_info.to_dict(),
        "inverse_filter": inverse_info,
    }


def speed_summary(speed: np.ndarray) -> dict[str, Any]:
    return {
        "mean_mps": float(np.mean(speed)),
        "min_mps": float(np.min(speed)),
        "max_mps": float(np.max(speed)),
        "mean_kmh": float(np.mean(speed)) * 3.6,
    }


def build_report(
    est: Estimate,
    run: Any,
    preprocessing: dict[str, Any],
    warnings: list[str],
    recorded: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The report of an estimate (``Estimate.report``, written as report.json); ``recorded``:
    :func:`recorded_summary` of the run as read (default: of ``run`` now)."""
    from effprof import __version__

    recorded = recorded_summary(run) if recorded is None else recorded

    meta = dict(getattr(run, "meta", {}) or {})
    sep = None
    if est.separation is not None:
        sep = {k: v for k, v in est.separation.items() if k != "sources"}
        sep["mixing"] = np.asarray(sep["mixing"]).tolist()
    return {
        "effprof_version": __version__,
        "run": {
            "name": est.run_name,
            "file": meta.get("file"),
            "format": meta.get("format"),
            "channels": meta.get("channels", {r: r for r in est.channel_names}),
            "units": meta.get("units"),
            "fs_hz": recorded["fs_hz"],
            "n_samples": recorded["n_samples"],
            "speed": recorded["speed"],
            "duration_s": recorded["duration_s"],
            "distance_m": float(est.distance_m[-1]),
            "simulation": meta.get("simulation"),
        },
        "method": est.method,
        "parameters": est.config.to_dict(),
        "preprocessing": preprocessing,
        "separation": sep,
        "checks": est.checks.to_dict(),
        "roughness": {k: r.to_dict(include_spectrum=False) for k, r in est.roughness.items()},
        "validation": None,
        "figures": None,
        "warnings": list(dict.fromkeys(warnings)),
    }


def estimate_noise(
    method: str,
    info: dict[str, Any],
    accel: np.ndarray,
    names: list[str],
    fs: float,
    speed: np.ndarray,
    cfg: EstimateConfig,
    inverse_info: dict[str, Any],
    warnings: list[str],
) -> dict[str, noise_model.TrackNoise] | None:
    """The noise model of each estimated track (None, with a warning, when it is unknown)."""
    noises, noise_note = roughness_stats.noise_models(
        method, info, accel, names, fs, speed, cfg, inverse_info
    )
    if noises is None:
        warnings.append(
            f"roughness: not corrected for the estimate's noise ({noise_note}); C and W may be "
            "biased where the noise is not small"
        )
    return noises
