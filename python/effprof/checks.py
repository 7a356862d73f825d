"""Checks of the separation method's assumptions, reported, never skipped (docs/domain.md,
"Assumption checks").

Independence of the tracks (covariance and correlation of every pair, left/right highlighted),
non-Gaussianity (kurtosis ``Kurt = E{s⁴} − 3 (E{s²})²`` on centred data and the normalised
excess kurtosis with a sub/super/Gaussian label), channel count vs sources, and the covariance
condition number (a rigid, centrally pivoted axle makes 3-channel data nearly rank 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from scipy import signal

#: a label is "Gaussian" when |normalised kurtosis| < this many standard errors sqrt(24/N_eff)
DEFAULT_GAUSSIAN_SE = 2.0
#: below this effective sample size the record is called short in the warnings
SHORT_RECORD_N_EFF = 300
#: condition number above which the covariance is called near-singular
NEAR_SINGULAR_CONDITION = 1e3
#: |correlation| of left/right above which the tracks are called dependent
DEPENDENT_CORRELATION = 0.3


def effective_sample_size(x: np.ndarray) -> float:
    """Number of effectively independent samples of a correlated signal.

    ``N_eff = N / Σ_k ρ_k²`` (ρ the autocorrelation), evaluated from a Welch spectrum P(f) as
    ``N_eff = N (Σ P)² / (M Σ P²)`` over the M one-sided bins; this is 2·B·T for band-limited
    white noise. Capped at N.
    """
    arr = np.asarray(x, dtype=float)
    n = arr.size
    nperseg = max(16, min(n, 2 * n // 9))
    _, p = signal.welch(arr - arr.mean(), nperseg=nperseg, detrend="constant")
    p = p[1:]
    denom = float(np.sum(p**2))
    if denom == 0:
        return float(n)
    return float(min(n, n * float(np.sum(p)) ** 2 / (p.size * denom)))


@dataclass
class CheckReport:
    """Results of :func:`check_assumptions` (arrays indexed like ``names``)."""

    names: list[str]
    covariance: np.ndarray
    correlation: np.ndarray
    kurtosis: np.ndarray
    normalized_kurtosis: np.ndarray
    labels: list[str]
    n_channels: int
    n_sources: int
    condition_number: float
    warnings: list[str] = field(default_factory=list)
    n_samples: int = 0
    n_eff: np.ndarray = field(default_factory=lambda: np.zeros(0))
    kurtosis_se: np.ndarray = field(default_factory=lambda: np.zeros(0))
    eigenvalues: np.ndarray = field(default_factory=lambda: np.zeros(0))
    numerical_rank: int = 0
    midpoint_residual: float | None = None

    def _pair(self, a: str, b: str) -> tuple[int, int] | None:
        if a in self.names and b in self.names:
            return self.names.index(a), self.names.index(b)
        return None

    @property
    def left_right_covariance(self) -> float | None:
        """Cov(left, right) in the signals' units squared (None without both channels)."""
        ij = self._pair("left", "right")
        return None if ij is None else float(self.covariance[ij])

    @property
    def left_right_correlation(self) -> float | None:
        """Correlation coefficient of left and right (None without both channels)."""
        ij = self._pair("left", "right")
        return None if ij is None else float(self.correlation[ij])

    def table(self) -> str:
        """Human-readable summary: pairs (left/right marked *), per-channel kurtosis, warnings."""
        lines = ["Pairs (covariance in signal units², correlation); * = left/right"]
        n = len(self.names)
        for i in range(n):
            for j in range(i + 1, n):
                mark = "*" if {self.names[i], self.names[j]} == {"left", "right"} else " "
                lines.append(
                    f" {mark} {self.names[i]:>8} - {self.names[j]:<8} "
                    f"cov {self.covariance[i, j]: .4e}  corr {self.correlation[i, j]: .3f}"
                )
        lines.append("Channels (Kurt = E{s^4} - 3 E{s^2}^2 on centred data)")
        lines.append(
            f"   {'name':>8} {'Kurt':>12} {'norm. kurt':>10} {'± SE':>6} {'N_eff':>7}  label"
        )
        for i, name in enumerate(self.names):
            lines.append(
                f"   {name:>8} {self.kurtosis[i]: .4e} {self.normalized_kurtosis[i]:>10.3f} "
                f"{self.kurtosis_se[i]:>6.2f} {self.n_eff[i]:>7.0f}  {self.labels[i]}"
            )
        lines.append(
            f"channels {self.n_channels}, sources {self.n_sources}, covariance condition number "
            f"{self.condition_number:.3g} (numerical rank {self.numerical_rank})"
        )
        if self.midpoint_residual is not None:
            lines.append(
                f"rigid-axle kinematics: ||noise - (left+right)/2|| / ||noise|| = "
                f"{self.midpoint_residual:.3f}"
            )
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict."""
        cond = self.condition_number
        return {
            "names": list(self.names),
            "covariance": self.covariance.tolist(),
            "correlation": self.correlation.tolist(),
            "left_right_covariance": self.left_right_covariance,
            "left_right_correlation": self.left_right_correlation,
            "kurtosis": self.kurtosis.tolist(),
            "normalized_kurtosis": self.normalized_kurtosis.tolist(),
            "kurtosis_se": self.kurtosis_se.tolist(),
            "n_eff": self.n_eff.tolist(),
            "labels": list(self.labels),
            "n_channels": self.n_channels,
            "n_sources": self.n_sources,
            "n_samples": self.n_samples,
            "condition_number": cond if math.isfinite(cond) else None,
            "eigenvalues": self.eigenvalues.tolist(),
            "numerical_rank": self.numerical_rank,
            "midpoint_residual": self.midpoint_residual,
            "warnings": list(self.warnings),
        }


def kurtosis(x: np.ndarray) -> np.ndarray:
    """``Kurt = E{s⁴} − 3 (E{s²})²`` of each centred row (signal units to the 4th power)."""
    arr = np.atleast_2d(np.asarray(x, dtype=float))
    c = arr - arr.mean(axis=-1, keepdims=True)
    m2 = np.mean(c**2, axis=-1)
    m4 = np.mean(c**4, axis=-1)
    return cast("np.ndarray", m4 - 3.0 * m2**2)


def normalized_kurtosis(x: np.ndarray) -> np.ndarray:
    """Scale-free excess kurtosis ``Kurt / (E{s²})²`` of each centred row (0 for a Gaussian)."""
    arr = np.atleast_2d(np.asarray(x, dtype=float))
    c = arr - arr.mean(axis=-1, keepdims=True)
    m2 = np.mean(c**2, axis=-1)
    if np.any(m2 == 0):
        raise ValueError("normalised kurtosis undefined for a constant signal")
    return cast("np.ndarray", (np.mean(c**4, axis=-1) - 3.0 * m2**2) / m2**2)


def check_assumptions(
    signals: np.ndarray,
    names: list[str] | tuple[str, ...],
    n_sources: int | None = None,
    *,
    gaussian_se: float = DEFAULT_GAUSSIAN_SE,
) -> CheckReport:
    """Check the assumptions of the separation on observed ``signals`` (n channels × T samples).

    ``names`` label the rows (the roles "left", "right", "noise" get special treatment);
    ``n_sources`` defaults to the channel count. A label is "Gaussian" when the normalised
    kurtosis is within ``gaussian_se`` standard errors ``sqrt(24 / N_eff)`` of zero, N_eff the
    effective number of independent samples of that signal.
    """
    arr = np.asarray(signals)
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"signals must be a real numeric array, got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    if arr.ndim != 2:
        raise ValueError(f"signals must be 2-D (channels x samples), got shape {arr.shape}")
    n, t = arr.shape
    names = [str(x) for x in names]
    if len(names) != n:
        raise ValueError(f"{len(names)} names given for {n} channels")
    if len(set(names)) != n:
        raise ValueError(f"channel names must be unique, got {names}")
    if t < 32:
        raise ValueError(f"signals have {t} samples; at least 32 are needed for the checks")
    if not np.all(np.isfinite(arr)):
        i, j = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"channel {names[i]!r} contains NaN or inf (first at sample {j})")
    centred = arr - arr.mean(axis=1, keepdims=True)
    var = np.mean(centred**2, axis=1)
    for i in range(n):
        if var[i] <= 1e-300 or np.ptp(arr[i]) <= 1e-12 * max(1.0, float(np.max(np.abs(arr[i])))):
            raise ValueError(
                f"channel {names[i]!r} is constant: it carries no signal; check the column "
                "mapping or drop the channel"
            )
    if n_sources is None:
        n_sources = n
    if not isinstance(n_sources, (int, np.integer)) or n_sources < 1:
        raise ValueError(f"n_sources must be a positive integer, got {n_sources!r}")
    if not (math.isfinite(gaussian_se) and gaussian_se > 0):
        raise ValueError(f"gaussian_se must be positive, got {gaussian_se!r}")

    cov = centred @ centred.T / t  # Cov(a, b) = E{ab} - E{a}E{b}
    sd = np.sqrt(np.diag(cov))
    corr = np.clip(cov / np.outer(sd, sd), -1.0, 1.0)
    kurt = kurtosis(arr)
    nkurt = normalized_kurtosis(arr)
    n_eff = np.array([effective_sample_size(row) for row in arr])
    se = np.sqrt(24.0 / n_eff)
    labels = []
    for k, s in zip(nkurt, se, strict=True):
        if abs(k) < gaussian_se * s:
            labels.append("Gaussian")
        else:
            labels.append("sub-Gaussian" if k < 0 else "super-Gaussian")
    eig = np.linalg.eigvalsh(cov)[::-1]
    cond = float(eig[0] / eig[-1]) if eig[-1] > 0 else float("inf")
    rank = int(np.count_nonzero(eig > eig[0] * n * np.finfo(float).eps * 10))

    warnings: list[str] = []
    if n_sources > n:
        warnings.append(
            f"{n_sources} sources requested from {n} channels: ICA needs at least as many "
            "channels as sources"
        )
    lr = ("left" in names) and ("right" in names)
    if lr:
        i, j = names.index("left"), names.index("right")
        rho = corr[i, j]
        if abs(rho) > DEPENDENT_CORRELATION:
            warnings.append(
                f"left and right are correlated (ρ = {rho:.2f}): the tracks share long waves and "
                "are not independent sources; one separated source per track loses the shared "
                "part (the default 'kinematic' and 'subspace' keep it)"
            )
    for i, name in enumerate(names):
        if labels[i] == "Gaussian":
            warnings.append(
                f"{name}: normalised kurtosis {nkurt[i]:.2f} is within {gaussian_se:g} standard "
                f"errors (± {se[i]:.2f}) of 0: not distinguishable from Gaussian, which ICA "
                "cannot separate"
            )
    if float(np.min(n_eff)) < SHORT_RECORD_N_EFF:
        warnings.append(
            f"short record: only ~{np.min(n_eff):.0f} independent samples (N_eff) in the "
            f"shortest-correlated channel; sample kurtosis is uncertain by ± {np.max(se):.2f} "
            "(as large as the sources' own kurtosis); longer records separate better"
        )
    if not math.isfinite(cond) or cond > NEAR_SINGULAR_CONDITION:
        warnings.append(
            f"covariance nearly singular (condition number {cond:.3g}, numerical rank {rank} of "
            f"{n}): expected for a rigid, centrally pivoted axle (midpoint ≈ mean of the wheels); "
            "the smallest-variance direction holds mainly noise"
        )
    midpoint_residual = None
    if lr and "noise" in names:
        i, j, m = names.index("left"), names.index("right"), names.index("noise")
        kin = centred[m] - 0.5 * (centred[i] + centred[j])
        midpoint_residual = float(np.linalg.norm(kin) / np.linalg.norm(centred[m]))
    for i in range(n):
        for j in range(i + 1, n):
            if corr[i, j] > 1 - 1e-10:
                warnings.append(
                    f"channels {names[i]!r} and {names[j]!r} are identical up to scale "
                    "(correlation 1): one is a duplicate"
                )
    return CheckReport(
        names=names,
        covariance=cov,
        correlation=corr,
        kurtosis=kurt,
        normalized_kurtosis=nkurt,
        labels=labels,
        n_channels=n,
        n_sources=int(n_sources),
        condition_number=cond,
        warnings=warnings,
        n_samples=t,
        n_eff=n_eff,
        kurtosis_se=se,
        eigenvalues=eig,
        numerical_rank=rank,
        midpoint_residual=midpoint_residual,
    )
