"""The parameters of an estimation: :class:`EstimateConfig`, one field per parameter.

Each field carries its command-line help as ``metadata["help"]``; ``effprof.cli`` builds one
option per field from it, so the library, the CLI and the report (``parameters``) share one list.
Fields with a fixed set of values are typed with a ``Literal``; the tuples of valid values
(:data:`METHODS`, :data:`INVERSE_FILTERS`, ...) are read from those types.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any, Literal, get_args

import numpy as np

from effprof import checks, metrics, preprocess, psd
from effprof._validation import DEFLATIONS, Deflation

__all__ = [
    "DEFAULT_INVERSE_FILTER",
    "DEFAULT_INVERSE_MAX_GAIN",
    "DEFAULT_KINEMATIC_THRESHOLD",
    "DEFAULT_METHOD",
    "DEFAULT_STOP_SPEED_MPS",
    "DEFLATIONS",
    "INVERSE_FILTERS",
    "METHODS",
    "NOISE_SHRINKAGES",
    "OPTION_BOUNDS",
    "Deflation",
    "EstimateConfig",
    "InverseFilter",
    "KurtSign",
    "MAX_KURTSIGN",
    "Method",
    "NoiseShrinkage",
]

Method = Literal["sources", "subspace", "kinematic", "integrate"]
InverseFilter = Literal["auto", "none", "vehicle", "data"]
NoiseShrinkage = Literal["wiener", "none"]
#: kurtosis signs of the sources to extract: one for all, one per source, or None (any)
KurtSign = int | Sequence[int] | None

METHODS: tuple[Method, ...] = get_args(Method)
INVERSE_FILTERS: tuple[InverseFilter, ...] = get_args(InverseFilter)
NOISE_SHRINKAGES: tuple[NoiseShrinkage, ...] = get_args(NoiseShrinkage)

#: default estimation method and inverse-filter policy, decided by benches/accuracy.py
DEFAULT_METHOD: Method = "kinematic"
DEFAULT_INVERSE_FILTER: InverseFilter = "auto"
#: relative kinematic residual above which a source is called noise (see
#: :func:`effprof.methods.subspace.kinematic_residuals`)
DEFAULT_KINEMATIC_THRESHOLD = 0.45
#: maximum gain of the regularised inverse filter
DEFAULT_INVERSE_MAX_GAIN = 10.0
#: speeds below this count as standing still (m/s): GNSS Doppler speed jitters by a few cm/s
#: around 0 at a standstill, and at a creep below ~0.4 km/h the terrain excites the wheels
#: below ~0.2 Hz over the whole band, where the accelerations carry no profile above the
#: sensors' noise
DEFAULT_STOP_SPEED_MPS = 0.1
#: a stop threshold at or above 0.5 m/s (1.8 km/h) would drop slow field work, not stops
MAX_STOP_SPEED_MPS = 0.5


# Bounds of the size-like options: past them an option only costs time or memory (a 1e-9 m grid
# step, 1e8 PSD bins per decade, 2**63 iterations) without changing the result's meaning. The
# command line gets its options from these fields, so both share the bounds.
OPTION_BOUNDS: dict[str, tuple[float, float]] = {
    "dx_m": (1e-4, 100.0),
    "detrend_order": (0, 10),
    "filter_order": (1, 16),
    "pad_periods": (1e-3, 100.0),
    "max_iter": (1, 1_000_000),
    "psd_min_segments": (1, 1000),
    "psd_bins_per_decade": (1, 1000),
    "inverse_max_gain": (1e-6, 1e6),
    "max_lag_m": (0.0, 1e4),
    "stop_speed_mps": (0.0, MAX_STOP_SPEED_MPS),
}
#: at most one kurtosis sign per channel of the pipeline (left, right, noise)
MAX_KURTSIGN = 3


def _check_bounds(name: str, value: Any) -> None:
    lo, hi = OPTION_BOUNDS[name]
    if not lo <= value <= hi:
        raise ValueError(f"{name} must lie between {lo:g} and {hi:g}, got {value!r}")


def _check_kurtsign(value: Any) -> Any:
    """kurtsign: None, or -1/0/+1 per source (at most MAX_KURTSIGN); checked for every method."""
    if value is None:
        return None
    values = np.asarray(value, dtype=object).ravel() if not np.isscalar(value) else [value]
    if len(values) == 0 or len(values) > MAX_KURTSIGN:
        raise ValueError(
            f"kurtsign must give 1 to {MAX_KURTSIGN} signs (one per source), got {value!r}"
        )
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ValueError(f"kurtsign values must be -1, 0 or +1, got {value!r}")
        if v not in (-1, 0, 1):
            raise ValueError(
                f"kurtsign values must be -1 (sub-Gaussian), +1 (super-Gaussian) or 0 (either), "
                f"got {value!r}"
            )
    return value


def _band(value: Any, name: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high) in cycles/m, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise ValueError(f"{name} must satisfy 0 < low < high (cycles/m), got {value!r}")
    return lo, hi


def _help(text: str) -> dict[str, str]:
    return {"help": text}


@dataclass
class EstimateConfig:
    """All parameters of :func:`effprof.pipeline.estimate`, with defaults (echoed in the report).

    Spatial frequencies are in cycles/m, distances in metres. ``dataclasses.fields`` gives each
    parameter with its help text in ``metadata["help"]``.
    """

    method: Method = field(
        default=DEFAULT_METHOD,
        metadata=_help(
            "estimation method: kinematic (noise-weighted rigid-axle projection of the three "
            "channels), subspace (ICA removes noise sources), sources (paper: one ICA source per "
            "track), integrate (each wheel's own displacement, baseline)"
        ),
    )
    inverse_filter: InverseFilter = field(
        default=DEFAULT_INVERSE_FILTER,
        metadata=_help(
            "inverse tyre/axle filter: auto (when the band reaches the bounce resonance), none, "
            "vehicle ([vehicle] parameters) or data (resonances found in the data)"
        ),
    )
    band_cpm: tuple[float, float] = field(
        default=(0.05, 2.0),
        metadata=_help("analysis band in cycles/m (integration, band-pass, RMS)"),
    )
    dx_m: float = field(
        default=0.02, metadata=_help("spatial step of the output distance grid in metres")
    )
    # integration / filtering
    detrend_order: int = field(
        default=3, metadata=_help("order of the polynomial removed after double integration")
    )
    filter_order: int = field(default=4, metadata=_help("Butterworth filter order (zero-phase)"))
    pad_periods: float = field(
        default=preprocess.DEFAULT_PAD_PERIODS,
        metadata=_help("filter padding in periods of the lowest band frequency"),
    )
    stop_speed_mps: float = field(
        default=DEFAULT_STOP_SPEED_MPS,
        metadata=_help(
            "speeds below this (m/s) count as stops: creeping and GNSS jitter at a standstill "
            f"are dropped from the distance grid like exact zeros (0 to {MAX_STOP_SPEED_MPS:g})"
        ),
    )
    decimate: bool = field(
        default=True,
        metadata=_help(
            "bring recordings sampled far above what the band, the noise floor and the vehicle "
            "modes need down to an analysis rate first (anti-aliased, zero phase; "
            "--no-decimate analyses every sample)"
        ),
    )
    antialias_fraction: float = field(
        default=preprocess.DEFAULT_ANTIALIAS_FRACTION,
        metadata=_help("anti-alias cut-off as a fraction of the grid's Nyquist wavenumber"),
    )
    # ICA
    n_sources: int | None = field(
        default=None,
        metadata=_help("number of ICA sources (none: one per channel, fewer if singular)"),
    )
    kurtsign: KurtSign = field(
        default=None,
        metadata=_help("kurtosis signs of the sources to extract, e.g. -1,-1,1 (none: any)"),
    )
    tol: float = field(default=1e-3, metadata=_help("RobustICA convergence tolerance"))
    max_iter: int = field(default=1000, metadata=_help("RobustICA maximum iterations per source"))
    deflation: Deflation = field(default="orthogonalization", metadata=_help("RobustICA deflation"))
    # The published algorithm steps along a normalised rounding-noise gradient before its
    # gradient test stops it (docs/algorithm.md, "The reproducible stop"); on near-Gaussian
    # terrain sources that makes the later sources depend on 1e-12 perturbations of the data.
    # Stopping first is reproducible.
    stop_on_small_gradient: bool = field(
        default=True,
        metadata=_help(
            "stop RobustICA before stepping along a numerically zero gradient (reproducible; "
            "--no-stop-on-small-gradient gives the published behaviour)"
        ),
    )
    # profiles
    kinematic_threshold: float = field(
        default=DEFAULT_KINEMATIC_THRESHOLD,
        metadata=_help("rigid-axle residual above which a source counts as noise"),
    )
    noise_shrinkage: NoiseShrinkage = field(
        default="wiener",
        metadata=_help(
            "wiener (damp frequencies where the measured sensor noise rivals the profile) or "
            "none (unbiased amplitude)"
        ),
    )
    inverse_max_gain: float = field(
        default=DEFAULT_INVERSE_MAX_GAIN,
        metadata=_help("largest gain of the inverse filter (regularisation)"),
    )
    # statistics
    psd_band_cpm: tuple[float, float] = field(
        default=psd.DEFAULT_BAND_CPM,
        metadata=_help("band of the C/W power-law fit in cycles/m"),
    )
    psd_min_segments: int = field(
        default=psd.DEFAULT_MIN_SEGMENTS, metadata=_help("minimum number of Welch segments")
    )
    psd_bins_per_decade: int = field(
        default=psd.DEFAULT_BINS_PER_DECADE,
        metadata=_help("log-spaced bins per decade of the fit"),
    )
    roughness_segment_m: float | None = field(
        default=50.0,
        metadata=_help(
            "length in metres of the stretches of the report's roughness_segments (none: no "
            "segments)"
        ),
    )
    gaussian_se: float = field(
        default=checks.DEFAULT_GAUSSIAN_SE,
        metadata=_help("kurtosis within this many standard errors of 0 counts as Gaussian"),
    )
    # validation
    ef_threshold_rel: float = field(
        default=metrics.DEFAULT_EF_THRESHOLD_REL,
        metadata=_help("E_f excludes points with |measured| below this fraction of its RMS"),
    )
    ef_threshold_m: float | None = field(
        default=None,
        metadata=_help("E_f excludes points with |measured| below this height in metres"),
    )
    max_lag_m: float = field(
        default=metrics.DEFAULT_MAX_LAG_M,
        metadata=_help("largest alignment lag searched, in metres"),
    )

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.inverse_filter not in INVERSE_FILTERS:
            raise ValueError(
                f"inverse_filter must be one of {', '.join(INVERSE_FILTERS)}, "
                f"got {self.inverse_filter!r}"
            )
        if self.noise_shrinkage not in NOISE_SHRINKAGES:
            raise ValueError(
                f"noise_shrinkage must be one of {NOISE_SHRINKAGES}, got {self.noise_shrinkage!r}"
            )
        if self.deflation not in DEFLATIONS:
            raise ValueError(f"deflation must be one of {DEFLATIONS}, got {self.deflation!r}")
        self.band_cpm = _band(self.band_cpm, "band_cpm")
        self.psd_band_cpm = _band(self.psd_band_cpm, "psd_band_cpm")
        for name in ("dx_m", "pad_periods", "antialias_fraction", "inverse_max_gain"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        for name, lo in (
            ("detrend_order", 0),
            ("filter_order", 1),
            ("max_iter", 1),
            ("psd_min_segments", 1),
            ("psd_bins_per_decade", 1),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")
        if self.n_sources is not None and (
            isinstance(self.n_sources, bool)
            or not isinstance(self.n_sources, (int, np.integer))
            or self.n_sources < 2
        ):
            raise ValueError(f"n_sources must be None or an integer >= 2, got {self.n_sources!r}")
        stop = self.stop_speed_mps
        if isinstance(stop, bool) or not isinstance(stop, (int, float)) or not math.isfinite(stop):
            raise ValueError(f"stop_speed_mps must be a number of m/s, got {stop!r}")
        for name in OPTION_BOUNDS:
            if getattr(self, name) is not None:
                _check_bounds(name, getattr(self, name))
        self.kurtsign = _check_kurtsign(self.kurtsign)
        if not 0 < self.antialias_fraction <= 1:
            raise ValueError(f"antialias_fraction must be in (0, 1], got {self.antialias_fraction}")
        if not isinstance(self.decimate, bool):
            raise ValueError(f"decimate must be true or false, got {self.decimate!r}")
        for name in (
            "kinematic_threshold",
            "gaussian_se",
            "ef_threshold_rel",
            "max_lag_m",
            "stop_speed_mps",
        ):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a non-negative number, got {value!r}")
        if self.roughness_segment_m is not None and not (
            isinstance(self.roughness_segment_m, (int, float))
            and not isinstance(self.roughness_segment_m, bool)
            and math.isfinite(self.roughness_segment_m)
            and self.roughness_segment_m >= 10
        ):
            raise ValueError(
                "roughness_segment_m must be None (no segments) or a length >= 10 m, got "
                f"{self.roughness_segment_m!r}"
            )
        if self.ef_threshold_m is not None and not float(self.ef_threshold_m) >= 0:
            raise ValueError(f"ef_threshold_m must be None or >= 0, got {self.ef_threshold_m!r}")
        if not isinstance(self.tol, (int, float)) or not math.isfinite(self.tol):
            raise ValueError(f"tol must be a finite number, got {self.tol!r}")
        if self.band_cpm[1] >= 0.5 / self.dx_m:
            raise ValueError(
                f"band upper edge {self.band_cpm[1]:g} cycles/m must lie below the grid's Nyquist "
                f"wavenumber {0.5 / self.dx_m:g} cycles/m (dx_m = {self.dx_m:g}); use a smaller "
                "dx_m"
            )

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of every parameter (tuples as lists)."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, tuple):
                value = list(value)
            elif isinstance(value, np.ndarray):
                value = value.tolist()
            out[f.name] = value
        return out

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> EstimateConfig:
        """Build from a dict (unknown keys are an error naming the key)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown estimate parameter(s) {unknown}; known: {sorted(known)}")
        return cls(**values)
