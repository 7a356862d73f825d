"""Input and option validation shared by :mod:`effprof.ica` and :mod:`effprof.reference`.

Both implementations call these helpers so that the same bad input raises the same exception
with the same message, whichever implementation is used. The texts of the errors the Rust core
also raises come from the core itself (``effprof._core.error_message``, rust/error.rs), so the
core, the wrappers and the NumPy reference word each problem the same way. Channels and samples
are numbered from 0 (NumPy row and column indices) in every message.
"""

from __future__ import annotations

import numbers
import warnings
from typing import Any, Literal, cast, get_args

import numpy as np

from effprof._core import error_message

__all__ = [
    "ConvergenceWarning",
    "DEFLATIONS",
    "Deflation",
    "ICAMode",
    "MAX_ITER_LIMIT",
    "MODES",
    "as_data_matrix",
    "check_channels",
    "check_options",
    "check_n_components",
    "check_rcond",
    "singular_covariance_message",
    "warn_not_converged",
]

Deflation = Literal["orthogonalization", "regression"]
DEFLATIONS: tuple[Deflation, ...] = get_args(Deflation)
#: how each iteration reaches the fourth-order statistics (see effprof.ica.robustica)
ICAMode = Literal["auto", "datapass", "moments"]
MODES: tuple[ICAMode, ...] = get_args(ICAMode)
# Largest max_iter (iteration counts are int64), as in the core (rust/error.rs).
MAX_ITER_LIMIT = 2**63 - 1


class ConvergenceWarning(UserWarning):
    """A source reached ``max_iter`` iterations without meeting a termination test."""


class ScaleWarning(ConvergenceWarning, RuntimeWarning):
    """The data's scale makes RobustICA's absolute thresholds meaningless (without
    prewhitening): the iterations may stop at once without separating."""


# Without prewhitening, the published tests E|y|² ≥ eps and Q(μ)² > eps compare powers of the
# data with eps: below about this power (or above the upper one, where Q² overflows) they decide
# the iterations instead of the data.
SCALE_POWER_LOW = 1e3 * float(np.sqrt(np.finfo(np.float64).eps))
SCALE_POWER_HIGH = 1e150


def warn_scale(data_power: float | None, prewhiten: bool, stop_on_small_gradient: bool) -> None:
    """Warn (ScaleWarning) when the absolute thresholds of the published stop depend on the
    data's scale: no prewhitening, the published stop, and a largest channel variance outside
    ``[SCALE_POWER_LOW, SCALE_POWER_HIGH]``."""
    if prewhiten or stop_on_small_gradient or data_power is None:
        return
    if SCALE_POWER_LOW <= data_power <= SCALE_POWER_HIGH or not data_power > 0:
        return
    warnings.warn(
        f"the largest channel variance of X is {data_power:.3g}: without prewhitening, the "
        "published termination tests compare powers with an absolute eps=2.2e-16, so at this "
        "scale they may stop the iterations at once without separating; prewhiten, rescale X "
        "(e.g. to unit variance), or pass stop_on_small_gradient=True (scale-relative tests)",
        ScaleWarning,
        stacklevel=3,
    )


_SHAPE_HINT = "expected a 2-D array of shape (channels, samples)"


def as_data_matrix(X: Any, name: str = "X") -> np.ndarray:
    """Return ``X`` as a 2-D float64 or complex128 array, without copying when it already is one.

    float64 and complex128 arrays are returned as they are, whatever their memory layout (C, F,
    transposed, negative or non-unit strides). Other integer and floating dtypes are converted to
    float64, complex64 (and wider complex) to complex128. Booleans, objects, strings, dates and
    structured dtypes raise ``TypeError``; arrays that are not 2-D or have too few samples raise
    ``ValueError``. Values are not inspected here (see :func:`check_channels`).
    """
    if isinstance(X, np.ndarray):
        array = X if type(X) is np.ndarray else np.asarray(X)
    else:
        try:
            array = np.asarray(X)
        except (TypeError, ValueError) as error:
            raise TypeError(
                f"{name} must be a numeric array ({_SHAPE_HINT}); could not convert a "
                f"{type(X).__name__}: {error}"
            ) from error
    kind = array.dtype.kind
    if kind in "iuf":
        if array.dtype != np.float64:
            array = array.astype(np.float64)
    elif kind == "c":
        if array.dtype != np.complex128:
            array = array.astype(np.complex128)
    else:
        raise TypeError(
            f"{name} has dtype {array.dtype} ({_dtype_kind_name(kind)}); expected real or complex "
            "numbers (float64 or complex128; other integer/float/complex dtypes are converted)"
        )
    if array.ndim != 2:
        hint = ""
        if array.ndim == 1:
            hint = "; for a single channel use X[np.newaxis, :]"
        elif array.ndim > 2:
            hint = "; pass one recording at a time"
        raise ValueError(
            f"{name} has {array.ndim} dimension(s) with shape {array.shape}; {_SHAPE_HINT}{hint}"
        )
    n_channels, n_samples = array.shape
    if n_channels == 0 or n_samples == 0:
        raise ValueError(f"{name} is empty (shape {array.shape}); {_SHAPE_HINT}")
    if n_samples <= n_channels:
        raise ValueError(
            f"too few samples: {name} has shape {array.shape}, i.e. {n_channels} channels and "
            f"{n_samples} samples, but RobustICA needs more samples than channels; {_SHAPE_HINT}"
            f" (if your array is (samples, channels), pass {name}.T)"
        )
    return array


def _dtype_kind_name(kind: str) -> str:
    return {
        "b": "boolean",
        "O": "Python objects",
        "U": "text",
        "S": "bytes",
        "M": "datetime",
        "m": "timedelta",
        "V": "structured/void",
    }.get(kind, "not numeric")


_BLOCK = 16384  # samples per block when the sample axis is not contiguous


def check_channels(x: np.ndarray, name: str = "X") -> None:
    """Reject non-finite values and constant channels of the 2-D array ``x`` (no full copy).

    Per-channel minima and maxima are computed by reductions, which propagate NaN and reveal
    infinities; only when one is not finite is the offending channel scanned to name the sample.
    When the samples of a channel are not contiguous (F order, transposed views, strides), the
    reduction runs over blocks of samples copied to a small contiguous buffer, which is much
    faster than a strided reduction.
    """
    parts = (x.real, x.imag) if np.iscomplexobj(x) else (x,)
    constant = np.ones(x.shape[0], dtype=bool)
    for part in parts:
        lowest, highest = _channel_extremes(part)
        bad = ~(np.isfinite(lowest) & np.isfinite(highest))
        if bad.any():
            channel = int(np.flatnonzero(bad)[0])
            row = x[channel]
            sample = int(np.flatnonzero(~np.isfinite(row))[0])
            raise ValueError(error_message("non_finite", channel=channel, sample=sample))
        constant &= lowest == highest
    if constant.any():
        channels = [int(c) for c in np.flatnonzero(constant)]
        raise ValueError(error_message("constant_channels", channels=channels))


def _channel_extremes(part: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    with np.errstate(invalid="ignore"):
        if part.strides[1] == part.itemsize or part.shape[1] <= _BLOCK:
            return part.min(axis=1), part.max(axis=1)
        lowest = np.full(part.shape[0], np.inf)
        highest = np.full(part.shape[0], -np.inf)
        for start in range(0, part.shape[1], _BLOCK):
            block = np.ascontiguousarray(part[:, start : start + _BLOCK])
            # np.fmin/fmax would drop NaN: minimum/maximum propagate it
            np.minimum(lowest, block.min(axis=1), out=lowest)
            np.maximum(highest, block.max(axis=1), out=highest)
        return lowest, highest


def singular_covariance_message(
    covariance: np.ndarray, eigenvalues: np.ndarray, index: int, rcond: float
) -> str:
    """Explain why whitening failed: eigenvalue ``index`` (descending order) is below ``rcond``.

    Names a constant channel or a pair of duplicate / linearly dependent channels when the
    covariance shows one, and suggests ``n_components`` = the numerical rank. The thresholds are
    those of the Rust core (``rust/stats/whitening.rs``), the wording is the core's own.
    """
    largest = float(eigenvalues[0])
    ratio = float(eigenvalues[index]) / largest if largest > 0 else 0.0
    rank = 0
    for value in eigenvalues:
        if not (largest > 0 and value > 0 and value / largest >= rcond):
            break
        rank += 1
    rank = max(rank, 1)
    variances = np.real(np.diag(covariance))
    tiny = max(rcond, np.finfo(np.float64).eps) * variances.max()
    constant = np.flatnonzero(variances <= tiny)
    if constant.size:
        return error_message("constant_channel", channel=int(constant[0]), eigenvalue_ratio=ratio)
    tolerance = max(rcond, 1e-12)
    n = covariance.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            correlation2 = abs(covariance[i, j]) ** 2 / (variances[i] * variances[j])
            if 1.0 - correlation2 <= tolerance:
                return error_message(
                    "duplicate_channels", first=i, second=j, eigenvalue_ratio=ratio, rank=rank
                )
    return error_message(
        "ill_conditioned", component=index, eigenvalue_ratio=ratio, rcond=rcond, rank=rank
    )


def _is_integer(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))


def _is_bool(value: Any) -> bool:
    return isinstance(value, (bool, np.bool_))


def check_n_components(n_components: Any, n_channels: int, name: str = "n_components") -> int:
    """Return the number of components to keep (``n_channels`` when ``None``)."""
    if n_components is None:
        return n_channels
    if not _is_integer(n_components):
        raise TypeError(f"{name} must be an integer or None; got {n_components!r}")
    n_components = int(n_components)
    if not 1 <= n_components <= n_channels:
        raise ValueError(
            error_message("count_out_of_range", name=name, value=n_components, channels=n_channels)
        )
    return cast("int", n_components)


def check_rcond(rcond: Any) -> float:
    """Return ``rcond`` as a float in [0, 1)."""
    if not isinstance(rcond, numbers.Real) or _is_bool(rcond):
        raise TypeError(f"rcond must be a real number; got {rcond!r}")
    rcond = float(rcond)
    if not (0.0 <= rcond < 1.0):
        raise ValueError(error_message("rcond", value=rcond))
    return cast("float", rcond)


def _check_flag(value: Any, name: str) -> bool:
    if not _is_bool(value):
        raise TypeError(f"{name} must be True or False; got {value!r}")
    return bool(value)


def check_mode(mode: Any) -> ICAMode:
    """Return ``mode`` (one of :data:`MODES`)."""
    if mode not in MODES:
        raise ValueError(error_message("unknown_mode", value=str(mode)))
    return cast("ICAMode", mode)


def check_options(
    x: np.ndarray,
    *,
    n_sources: Any,
    kurtsign: Any,
    tol: Any,
    max_iter: Any,
    prewhiten: Any,
    deflation: Any,
    dimred: Any,
    w_init: Any,
    stop_on_small_gradient: Any,
) -> dict[str, Any]:
    """Validate the RobustICA options for data ``x`` (already through :func:`as_data_matrix`).

    Returns them normalised: ``n_sources`` an int, ``kurtsign`` a float64 array of length
    ``n_sources``, ``w_init`` None or an array of shape ``(dim, n_sources)`` with the dtype of
    ``x`` (``dim = n_sources`` with prewhitening, the number of channels without).
    """
    n_channels = x.shape[0]
    n_sources = check_n_components(n_sources, n_channels, "n_sources")
    prewhiten = _check_flag(prewhiten, "prewhiten")
    dimred = _check_flag(dimred, "dimred")
    stop_on_small_gradient = _check_flag(stop_on_small_gradient, "stop_on_small_gradient")

    if not isinstance(deflation, str):
        raise TypeError(f"deflation must be a string, one of {DEFLATIONS}; got {deflation!r}")
    if deflation not in DEFLATIONS:
        raise ValueError(error_message("unknown_deflation", value=deflation))
    if dimred and deflation != "regression":
        raise ValueError(error_message("dimred_needs_regression"))

    if not isinstance(tol, numbers.Real) or _is_bool(tol):
        raise TypeError(f"tol must be a real number; got {tol!r}")
    tol = float(tol)
    if not np.isfinite(tol):
        raise ValueError(error_message("tol", value=tol))
    if not _is_integer(max_iter):
        raise TypeError(f"max_iter must be an integer; got {max_iter!r}")
    max_iter = int(max_iter)
    if not 1 <= max_iter <= MAX_ITER_LIMIT:
        raise ValueError(error_message("max_iter", value=max_iter))

    kurtsign = _check_kurtsign(kurtsign, n_sources)
    dim = n_sources if prewhiten else n_channels
    w_init = _check_w_init(w_init, x, dim, n_sources, deflation == "regression" and dimred)
    return {
        "n_sources": n_sources,
        "kurtsign": kurtsign,
        "tol": tol,
        "max_iter": max_iter,
        "prewhiten": prewhiten,
        "deflation": deflation,
        "dimred": dimred,
        "w_init": w_init,
        "stop_on_small_gradient": stop_on_small_gradient,
    }


def _check_kurtsign(kurtsign: Any, n_sources: int) -> np.ndarray:
    if kurtsign is None:
        return np.zeros(n_sources)
    values = np.asarray(kurtsign)
    if values.dtype.kind not in "iuf":
        raise TypeError(f"kurtsign must contain the numbers -1, 0 or +1; got dtype {values.dtype}")
    if values.ndim != 1 or values.shape[0] != n_sources:
        raise ValueError(
            error_message("kurtsign_length", sources=n_sources, shape=str(values.shape))
        )
    values = values.astype(np.float64)
    if not np.all(np.isin(values, (-1.0, 0.0, 1.0))):
        raise ValueError(error_message("kurtsign_values", values=values.tolist()))
    return values


def _check_w_init(
    w_init: Any, x: np.ndarray, dim: int, n_sources: int, reduced: bool
) -> np.ndarray | None:
    if w_init is None:
        return None
    values = np.asarray(w_init)
    kind = values.dtype.kind
    if kind not in "iufc":
        raise TypeError(f"w_init must be a real or complex array; got dtype {values.dtype}")
    if kind == "c" and not np.iscomplexobj(x):
        raise TypeError("w_init is complex but X is real; pass a real w_init for real data")
    if values.shape != (dim, n_sources):
        raise ValueError(
            error_message("w_init_shape", dim=dim, sources=n_sources, shape=str(values.shape))
        )
    values = values.astype(x.dtype, copy=False)
    if not np.all(np.isfinite(values)):
        raise ValueError(error_message("w_init_non_finite"))
    for k in range(n_sources):
        # with regression + dimension reduction source k only uses the last dim - k entries
        used = values[k:, k] if reduced else values[:, k]
        if not np.any(used != 0):
            raise ValueError(error_message("w_init_zero_column", column=k, reduced=reduced))
    return values


def warn_not_converged(converged: np.ndarray, tol: float, max_iter: int) -> None:
    """Warn (ConvergenceWarning) about sources that stopped at ``max_iter`` (only when tol > 0)."""
    if tol <= 0:
        return
    failed = np.flatnonzero(~np.asarray(converged, dtype=bool))
    if failed.size:
        warnings.warn(
            f"source(s) {failed.tolist()} did not converge within max_iter={max_iter} "
            f"iterations (tol={tol:g}); increase max_iter or tol",
            ConvergenceWarning,
            stacklevel=3,
        )
