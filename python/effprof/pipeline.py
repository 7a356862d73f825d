"""The stages chained once: Run -> displacements -> checks -> separation -> profiles -> statistics.

The CLI, demo, batch and benchmarks call :func:`estimate` and :func:`validate` rather than
re-chaining the stages. Everything is SI inside (m, s, m/s); the report shows mm/km/h only as
extra display fields.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from effprof import checks as checks_mod
from effprof import metrics, noise_model, preprocess, psd, roughness_stats
from effprof import profile as profile_mod
from effprof._limits import MAX_ACCEL_MPS2, MAX_PROFILE_M
from effprof.config import (
    DEFAULT_INVERSE_FILTER,
    DEFAULT_METHOD,
    DEFLATIONS,
    INVERSE_FILTERS,
    NOISE_SHRINKAGES,
    OPTION_BOUNDS,
    EstimateConfig,
)

#: "auto" inverts the tyre/axle dynamics when the band's top reaches this fraction of the bounce
#: frequency (there the transmissibility already exceeds ~1.3)
AUTO_INVERSE_FRACTION = 0.5
#: "auto" takes a resonance found in the data when it lies within this relative distance of the
#: vehicle parameters' prediction (or when there are no parameters)
AUTO_MODE_TOLERANCE = 0.3
#: covariance condition number above which the separation is reduced to the numerical rank
SINGULAR_CONDITION = 1e10

__all__ = [
    "DEFAULT_INVERSE_FILTER",
    "DEFAULT_METHOD",
    "DEFLATIONS",
    "INVERSE_FILTERS",
    "NOISE_SHRINKAGES",
    "OPTION_BOUNDS",
    "STAGES",
    "Estimate",
    "EstimateConfig",
    "check",
    "config_for",
    "estimate",
    "validate",
]


def config_for(run: Any, explicit: dict | None = None) -> EstimateConfig:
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
    separation: dict | None
    checks: checks_mod.CheckReport
    roughness: dict[str, psd.Roughness]
    validation: dict[str, dict] | None
    report: dict = field(default_factory=dict)
    run: Any = None  # the io.Run this came from (not serialised)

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


def _check_run(run: Any) -> list[str]:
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
        if a.size and np.max(np.abs(a)) > MAX_ACCEL_MPS2:
            raise ValueError(
                f"channel {r!r} reaches {np.max(np.abs(a)):.3g} m/s², beyond {MAX_ACCEL_MPS2:g}: "
                "accelerations must be in m/s² (convert g or raw counts first)"
            )
    if np.asarray(run.speed_mps).shape != t.shape:
        raise ValueError("speed_mps must have one value per sample")
    return names


def _profiles_on_grid(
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


def _roughness(
    y: np.ndarray, cfg: EstimateConfig, noise: noise_model.TrackNoise | None = None
) -> psd.Roughness:
    return roughness_stats.track_roughness(y, cfg, noise)


def _kinematic_profiles(
    disp: np.ndarray,
    accel: np.ndarray,
    names: list[str],
    fs: float,
    speed: np.ndarray,
    cfg: EstimateConfig,
    warnings: list[str],
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Method "kinematic": noise levels, consistency check, GLS projection, Wiener shrinkage;
    plain integration (with a warning saying why) when the kinematics cannot be used."""
    levels, note = _kinematic_noise_levels(accel, names, fs, speed, cfg)
    return _kinematic_from_levels(disp, names, levels, note, speed, cfg, warnings)


def _kinematic_noise_levels(
    accel: np.ndarray, names: list[str], fs: float, speed: np.ndarray, cfg: EstimateConfig
) -> tuple[np.ndarray | None, str]:
    """Sensor noise levels for the kinematic method (None and the reason when unknown)."""
    min_hz = max(10.0, 4.0 * float(np.max(speed)) * cfg.band_cpm[1])
    if "noise" in names:
        return profile_mod.sensor_noise_levels(accel, names, fs, min_hz=min_hz)
    return None, "no axle-midpoint ('noise') channel to check kinematics against"


def _kinematic_from_levels(
    disp: np.ndarray,
    names: list[str],
    levels: np.ndarray | None,
    note: str,
    speed: np.ndarray,
    cfg: EstimateConfig,
    warnings: list[str],
) -> tuple[np.ndarray, np.ndarray, dict]:
    """The kinematic method given the sensor noise levels (shared by batch and stream)."""
    consistency = None
    if levels is not None:
        v_mean = float(np.mean(speed))
        band_hz = (cfg.band_cpm[0] * v_mean, cfg.band_cpm[1] * v_mean)
        consistency = profile_mod.kinematic_consistency(disp, names, levels, band_hz)
        if consistency > profile_mod.KINEMATIC_CONSISTENCY_LIMIT:
            levels, note = (
                None,
                (
                    f"the midpoint does not follow the rigid-axle kinematics in band (residual "
                    f"variance {consistency:.3g} x what sensor noise explains, limit "
                    f"{profile_mod.KINEMATIC_CONSISTENCY_LIMIT:g}); is 'noise' the axle "
                    "midpoint?"
                ),
            )
    if levels is None:
        # unknown noise levels: weighting by a guess could let a noisy midpoint in, so
        # the wheels are taken as they are (plain integration)
        warnings.append(f"kinematic: {note}; fell back to plain integration")
        left, right, info = profile_mod.profiles_from_integration(disp, names)
        info["fallback"] = "integrate"
    else:
        left, right, info = profile_mod.kinematic_projection(disp, names, levels)
        info["accel_noise_psd"] = levels.tolist()
        if cfg.noise_shrinkage == "wiener":
            v_mean = float(np.mean(speed))
            shrunk = {}
            for track, y in (("left", left), ("right", right)):
                weights = np.asarray(info["weights"][track])
                y_noise_psd = float(np.sum(weights**2 * levels))
                shrunk[track] = profile_mod.wiener_shrink(
                    y,
                    cfg.dx_m,
                    v_mean,
                    y_noise_psd,
                    cfg.band_cpm,
                    filter_order=cfg.filter_order,
                )
            info["_unshrunk"] = (left, right)
            (left, info_l), (right, info_r) = shrunk["left"], shrunk["right"]
            info["wiener"] = {"left": info_l, "right": info_r}
    info["noise_shrinkage"] = cfg.noise_shrinkage if levels is not None else "none"
    info["noise_levels_note"] = note
    info["kinematic_consistency"] = consistency
    info["description"] = (
        "plain integration (the kinematic projection could not be used: see noise_levels_note)"
        if levels is None
        else "noise-weighted (GLS) projection of the three channels onto the rigid-axle plane "
        "X_mid = (X_left + X_right)/2, sensor noise measured from the kinematic residual"
        + (
            ", then Wiener shrinkage against that noise"
            if info["noise_shrinkage"] == "wiener"
            else ""
        )
    )
    return left, right, info


def _inverse_modes(run: Any, kind: str, fs: float, warnings: list[str]) -> tuple[list, str]:
    """Modes for the inverse filter: from [vehicle] parameters or identified in the data."""
    if kind == "vehicle":
        return profile_mod.vehicle_modes(dict(getattr(run, "vehicle", {}) or {})), "vehicle"
    try:
        found, mode_warnings = profile_mod.identify_modes(
            np.asarray(run.accel["left"], dtype=float),
            np.asarray(run.accel["right"], dtype=float),
            fs,
        )
    except ValueError:
        if kind == "data":
            raise
        found, mode_warnings = [], []  # auto: too short to identify; vehicle values or nothing
    if kind == "data":
        warnings.extend(mode_warnings)
        return found, "data"
    # auto: the resonances as found in the data (tyre pressure, load and soil shift them from
    # nominal values), each checked against the vehicle's prediction when parameters exist
    try:
        nominal = {m.name: m for m in profile_mod.vehicle_modes(dict(run.vehicle or {}))}
    except (ValueError, TypeError, AttributeError):
        nominal = {}
    by_name = {m.name: m for m in found}
    modes, origin = [], []
    for name in ("bounce", "roll"):
        seen, expected = by_name.get(name), nominal.get(name)
        if seen is not None and (
            expected is None or abs(seen.fn_hz / expected.fn_hz - 1) <= AUTO_MODE_TOLERANCE
        ):
            modes.append(seen)
            origin.append(f"{name}: data")
        elif expected is not None:
            modes.append(expected)
            origin.append(f"{name}: vehicle" + (" (data peak implausible)" if seen else ""))
        else:
            origin.append(f"{name}: none found")
    return modes, ", ".join(origin)


def _apply_inverse_filter(
    run: Any,
    cfg: EstimateConfig,
    left: np.ndarray,
    right: np.ndarray,
    speed: np.ndarray,
    fs: float,
    warnings: list[str],
    modes_origin: tuple[list, str] | None = None,
) -> tuple[dict, np.ndarray, np.ndarray]:
    """The inverse tyre/axle filter where ``cfg.inverse_filter`` asks for it; ``modes_origin``
    (modes, where from) when already known (a stream), else found by :func:`_inverse_modes`."""
    info: dict = {"kind": cfg.inverse_filter, "applied": False}
    if cfg.inverse_filter == "none":
        return info, left, right
    v_mean = float(np.mean(speed))
    if modes_origin is None:
        modes_origin = _inverse_modes(run, cfg.inverse_filter, fs, warnings)
    modes, origin = modes_origin
    info["modes_from"] = origin
    info["modes"] = [m.to_dict() for m in modes]
    top_hz = cfg.band_cpm[1] * v_mean
    if cfg.inverse_filter == "auto":
        bounce = [m for m in modes if m.name == "bounce"]
        if not bounce:
            info["reason"] = "no bounce mode known or identified: not applied"
            return info, left, right
        ratio = top_hz / bounce[0].fn_hz
        if ratio < AUTO_INVERSE_FRACTION:
            info["reason"] = (
                f"band top {top_hz:.3g} Hz is {ratio:.2f} of the bounce frequency "
                f"{bounce[0].fn_hz:.3g} Hz (< {AUTO_INVERSE_FRACTION:g}): dynamics negligible, "
                "not applied"
            )
            return info, left, right
        info["reason"] = (
            f"band top {top_hz:.3g} Hz reaches {ratio:.2f} of the bounce frequency "
            f"{bounce[0].fn_hz:.3g} Hz (>= {AUTO_INVERSE_FRACTION:g}): applied"
        )
    left, right = profile_mod.inverse_filter(
        left, right, cfg.dx_m, v_mean, modes, max_gain=cfg.inverse_max_gain
    )
    info.update(
        {
            "applied": True,
            "speed_mps": v_mean,
            "max_gain": cfg.inverse_max_gain,
            "note": "1-DOF transmissibilities of bounce (L+R)/2 and roll (L-R)/2 inverted at "
            "the mean speed with Tikhonov regularisation",
        }
    )
    if np.ptp(speed) > 0.2 * v_mean:
        warnings.append("speed varies by more than 20 %: the inverse filter used the mean speed")
    return info, left, right


def _displacements(
    run: Any, names: list[str], cfg: EstimateConfig, step: Any, warnings: list[str]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Any]:
    """Accelerations -> band-limited displacements on the distance grid (stages 1-3)."""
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


#: phrases of the assumption-check warnings that only matter to the ICA methods
_ICA_ONLY_PHRASES = ("kurtosis", "sources requested", "are correlated", "nearly singular")


def _concerns_ica_only(warning: str) -> bool:
    return any(phrase in warning for phrase in _ICA_ONLY_PHRASES)


def check(run: Any, config: EstimateConfig | None = None) -> checks_mod.CheckReport:
    """The assumption checks of a run (``effprof check``) without running ICA.

    Integrates, resamples and band-limits the channels exactly as :func:`estimate` does and
    returns :func:`effprof.checks.check_assumptions` on the displacements; warnings from the
    preprocessing (short record, dropped samples, the run's own) come first in its warnings.
    """
    names = _check_run(run)
    cfg = config_for(run) if config is None else config
    if not isinstance(cfg, EstimateConfig):
        raise TypeError(f"config must be an EstimateConfig, got {type(cfg).__name__}")
    warnings: list[str] = list(getattr(run, "meta", {}).get("warnings", []) or [])
    _, _, _, disp, _ = _displacements(run, names, cfg, _Progress(None), warnings)
    report = checks_mod.check_assumptions(disp, names, cfg.n_sources, gaussian_se=cfg.gaussian_se)
    report.warnings[:0] = list(dict.fromkeys(warnings))
    return report


def estimate(run: Any, config: EstimateConfig | None = None, *, progress: Any = None) -> Estimate:
    """Estimate the left/right effective profiles of a run and their statistics.

    ``progress``: None (quiet), a callable receiving each stage name, or a tqdm-like object
    (``set_description`` / ``update``). Validation against the run's reference/truth is done
    automatically when present (see :func:`validate`).
    """
    cfg = config_for(run) if config is None else config
    if not isinstance(cfg, EstimateConfig):
        raise TypeError(f"config must be an EstimateConfig, got {type(cfg).__name__}")
    step = _Progress(progress)
    names = _check_run(run)
    warnings: list[str] = list(getattr(run, "meta", {}).get("warnings", []) or [])
    fs = float(run.fs_hz)
    speed = np.asarray(run.speed_mps, dtype=float)

    accel, x, grid, disp, rs_info = _displacements(run, names, cfg, step, warnings)
    reference = _profiles_on_grid(getattr(run, "reference", None), x, cfg, "reference")
    truth = _profiles_on_grid(getattr(run, "truth", None), x, cfg, "truth")
    n_grid = grid.size
    for d in (reference, truth):
        if d:
            for r in d:
                d[r] = d[r][:n_grid]

    step("checks")
    report_checks = checks_mod.check_assumptions(
        disp, names, cfg.n_sources, gaussian_se=cfg.gaussian_se
    )
    if cfg.method in ("sources", "subspace"):
        warnings.extend(report_checks.warnings)
    else:
        # the ICA assumptions (non-Gaussian, independent sources) do not concern a method
        # without ICA: they stay in the checks section of the report, not among the warnings
        warnings.extend(w for w in report_checks.warnings if not _concerns_ica_only(w))

    step("separate")
    separation = None
    if cfg.n_sources is not None and cfg.n_sources > len(names):
        raise ValueError(
            f"n_sources = {cfg.n_sources} exceeds the {len(names)} channels: ICA needs at least "
            "as many channels as sources"
        )
    if cfg.method in ("sources", "subspace"):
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

    step("profiles")
    if cfg.method == "integrate":
        left, right, info = profile_mod.profiles_from_integration(disp, names)
    elif cfg.method == "sources":
        left, right, info = profile_mod.profiles_from_sources(
            disp, names, separation["mixing"], separation["sources"]
        )
    elif cfg.method == "kinematic":
        left, right, info = _kinematic_profiles(disp, accel, names, fs, speed, cfg, warnings)
    else:
        left, right, info = profile_mod.profiles_from_subspace(
            disp,
            names,
            separation["mixing"],
            separation["sources"],
            kinematic_threshold=cfg.kinematic_threshold,
        )
    unshrunk = info.pop("_unshrunk", None)
    projection = None
    if cfg.method == "kinematic":
        projection = {k: v for k, v in info.items() if k not in ("roles", "reasons")}
    if separation is not None:
        separation["roles"] = info["roles"]
        separation["reasons"] = info["reasons"]
        for key in ("kinematic_residuals", "energy_share", "assignment"):
            if key in info:
                separation[key] = info[key]
    inverse_info, left, right = _apply_inverse_filter(run, cfg, left, right, speed, fs, warnings)

    step("statistics")
    # roughness of the estimate without the shrinkage (its gain undone) and with its noise
    # PSD subtracted: what the terrain's own spectrum is, not the MSE-optimal estimate's
    for_stats = {"left": left, "right": right}
    if unshrunk is not None:
        for_stats = dict(zip(("left", "right"), unshrunk, strict=True))
        if inverse_info.get("applied"):
            modes = [profile_mod.Mode(**m) for m in inverse_info["modes"]]
            ul, ur = profile_mod.inverse_filter(
                unshrunk[0],
                unshrunk[1],
                cfg.dx_m,
                float(inverse_info["speed_mps"]),
                modes,
                max_gain=cfg.inverse_max_gain,
            )
            for_stats = {"left": ul, "right": ur}
    noises, noise_note = roughness_stats.noise_models(
        cfg.method, info, accel, names, fs, speed, cfg, inverse_info
    )
    if noises is None:
        warnings.append(
            f"roughness: not corrected for the estimate's noise ({noise_note}); C and W may be "
            "biased where the noise is not small"
        )
    rough: dict[str, psd.Roughness] = {
        track: _roughness(for_stats[track], cfg, noises[track] if noises else None)
        for track in ("left", "right")
    }
    for track in ("left", "right"):
        rough[track].corrections["shrinkage_undone"] = unshrunk is not None
        if noises is not None:
            rough[track].corrections["noise"] = noises[track].to_dict()
    for prefix, d in (("reference", reference), ("truth", truth)):
        if d:
            for r, y in d.items():
                rough[f"{prefix}_{r}"] = _roughness(y, cfg)
    for r in rough.values():
        warnings.extend(f"roughness: {w}" for w in r.warnings)  # same text per profile: once
    warnings.extend(_implausible_roughness(rough, cfg, run))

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
    preprocessing = {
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
    est.report = _build_report(est, run, preprocessing, warnings)
    est.report["projection"] = projection
    if cfg.roughness_segment_m is not None:
        est.report["roughness_segments"] = roughness_stats.segments(for_stats, cfg, noises, grid)
    if reference:
        est.report["effective_vs_original"] = roughness_stats.effective_vs_original(rough)
    if reference or truth:
        validate(est)
    return est


#: Gd(n0) in m³ of a smooth road and of a terrain beyond ISO 8608 class H: a field profile
#: whose band RMS lies outside what these give points at a unit mistake in the accelerations
_SMOOTHEST_GD_N0_M3 = 4e-6
_ROUGHEST_GD_N0_M3 = 4 * 262144e-6


def _implausible_roughness(rough: dict, cfg: EstimateConfig, run: Any) -> list[str]:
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


def _speed_summary(speed: np.ndarray) -> dict:
    return {
        "mean_mps": float(np.mean(speed)),
        "min_mps": float(np.min(speed)),
        "max_mps": float(np.max(speed)),
        "mean_kmh": float(np.mean(speed)) * 3.6,
    }


def _build_report(est: Estimate, run: Any, preprocessing: dict, warnings: list[str]) -> dict:
    from effprof import __version__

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
            "fs_hz": float(run.fs_hz),
            "n_samples": int(np.asarray(run.time_s).size),
            "speed": _speed_summary(np.asarray(run.speed_mps, dtype=float)),
            "duration_s": float(np.asarray(run.time_s).size / float(run.fs_hz)),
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
) -> dict:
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

    def _vs(target: dict[str, np.ndarray]) -> dict:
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

    out: dict = {}
    if est.reference:
        out.update(_vs(est.reference))
    if est.truth:
        out["truth"] = _vs(est.truth)
    est.validation = out
    est.report["validation"] = out
    est.report["validation_definitions"] = VALIDATION_DEFINITIONS
    return out
