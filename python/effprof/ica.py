"""RobustICA and whitening: thin Python wrappers over the Rust core ``effprof._core``.

Arrays follow the signal-processing convention of the published RobustICA: ``X`` is
``channels × samples``. :class:`RobustICA` offers the scikit-learn convention (``samples ×
features``) on top. The algorithm is described in ``effprof.reference``, a pure-NumPy
implementation of the same specification that the tests use as an oracle.

float64 and complex128 input is handed to the core as it is, whatever its memory layout (the core
reads arbitrary strides); other numeric dtypes are converted once. Inputs and options are
validated here, before the core is called, with the same helpers as the reference, so both raise
the same errors.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from effprof import _core
from effprof._mapped_files import refuse_file_overlap
from effprof._validation import (
    ConvergenceWarning,
    ICAMode,
    as_data_matrix,
    check_mode,
    check_n_components,
    check_options,
    check_rcond,
    warn_not_converged,
    warn_scale,
)

__all__ = [
    "ConvergenceWarning",
    "NotFittedError",
    "RobustICA",
    "RobustICAResult",
    "Whitening",
    "clear_buffer_cache",
    "robustica",
    "whiten",
]


@dataclass(frozen=True)
class Whitening:
    """A whitening transform ``Z = matrix @ (X - mean[:, None])`` with ``Z Z^H / T = I``.

    Attributes:
        mean: channel means, shape ``(n,)``.
        matrix: whitening matrix ``Λ^{-1/2} U^H`` of the ``m`` kept components, shape ``(m, n)``.
        dewhitening: ``U Λ^{1/2}``, shape ``(n, m)``; ``dewhitening @ Z`` is the projection of
            the centred data onto the kept principal subspace (the PCA mixing estimate).
        eigenvalues: all ``n`` covariance eigenvalues, descending, float64.
    """

    mean: np.ndarray
    matrix: np.ndarray
    dewhitening: np.ndarray
    eigenvalues: np.ndarray

    @property
    def n_components(self) -> int:
        """Number of kept principal components ``m``."""
        return int(self.matrix.shape[0])

    @property
    def explained_variance_ratio(self) -> np.ndarray:
        """Fraction of the total variance carried by each kept component, shape ``(m,)``."""
        total = float(np.sum(self.eigenvalues))
        return self.eigenvalues[: self.n_components] / total

    def transform(self, X: Any) -> np.ndarray:
        """Whiten ``X`` (``channels × samples``, same channels as fitted): ``M (X - mean)``."""
        array = np.asarray(X)
        if array.ndim != 2 or array.shape[0] != self.mean.shape[0]:
            raise ValueError(
                f"X must have shape ({self.mean.shape[0]}, samples) like the data the whitening "
                f"was computed from; got shape {array.shape}"
            )
        return cast("np.ndarray", self.matrix @ (array - self.mean[:, np.newaxis]))


@dataclass(frozen=True)
class RobustICAResult:
    """Result of :func:`robustica` on ``X`` of shape ``(n, T)`` with ``k`` sources.

    Attributes:
        sources: estimated sources ``S``, shape ``(k, T)``, row ``j`` extracted ``j``-th.
        mixing: least-squares mixing ``H = Xc S^H (S S^H)^+``, shape ``(n, k)``; ``Xc ≈ H S``.
        n_iter: iterations spent on each source, shape ``(k,)``.
        extracting: extracting vectors ``W`` (columns) acting on the whitened data (the centred
            data without prewhitening), shape ``(dim, k)``.
        whitening: the :class:`Whitening` used, or None without prewhitening.
        converged: whether a termination test stopped each source (False at ``max_iter``).
        mean: channel means removed before separation, shape ``(n,)``.
    """

    sources: np.ndarray
    mixing: np.ndarray
    n_iter: np.ndarray
    extracting: np.ndarray
    whitening: Whitening | None
    converged: np.ndarray
    mean: np.ndarray

    @property
    def kurtosis(self) -> np.ndarray:
        """Normalised kurtosis of each source, ``(E|y|⁴ - 2(E|y|²)² - |E y²|²) / (E|y|²)²``.

        Zero for Gaussian sources, negative for sub-Gaussian, positive for super-Gaussian.
        """
        y = self.sources
        power = np.mean(np.abs(y) ** 2, axis=1)
        fourth = np.mean(np.abs(y) ** 4, axis=1)
        pseudo = np.abs(np.mean(y * y, axis=1)) ** 2
        with np.errstate(invalid="ignore", divide="ignore"):
            return cast("np.ndarray", (fourth - 2.0 * power**2 - pseudo) / power**2)


def whiten(X: Any, n_components: int | None = None, *, rcond: float = 1e-10) -> Whitening:
    """Whiten ``X`` (``channels × samples``) by eigendecomposition of its covariance.

    ``C = Xc Xc^H / T`` with ``Xc`` the centred data; ``C = U Λ U^H`` with eigenvalues in
    descending order; the whitening matrix is ``Λ^{-1/2} U^H`` restricted to the first
    ``n_components`` components (all by default).

    Raises:
        TypeError: non-numeric dtype.
        ValueError: wrong shape, too few samples, NaN/inf, a constant channel, or a singular
            covariance (the message names duplicate / linearly dependent channels and suggests
            ``n_components``).
    """
    x = as_data_matrix(X)
    m = check_n_components(n_components, x.shape[0])
    rcond = check_rcond(rcond)
    # NaN/inf and constant channels are diagnosed by the core in its one pass over the data.
    mean, matrix, dewhitening, eigenvalues = _core.whiten(x, m, rcond)
    return Whitening(
        mean=np.asarray(mean),
        matrix=np.asarray(matrix),
        dewhitening=np.asarray(dewhitening),
        eigenvalues=np.asarray(eigenvalues, dtype=np.float64),
    )


def robustica(
    X: Any,
    *,
    n_sources: int | None = None,
    kurtsign: Any = None,
    tol: float = 1e-3,
    max_iter: int = 1000,
    prewhiten: bool = True,
    deflation: str = "orthogonalization",
    dimred: bool = False,
    w_init: Any = None,
    stop_on_small_gradient: bool = False,
    mode: ICAMode = "auto",
    out: np.ndarray | None = None,
) -> RobustICAResult:
    """Separate ``X`` (``channels × samples``) into independent sources by RobustICA.

    Deflationary maximisation of the absolute normalised kurtosis with the algebraic optimal step
    size (Zarzoso & Comon, IEEE Trans. Neural Networks 21(2), 2010), reproducing the published
    reference implementation. Real and complex data.

    Args:
        X: data, shape ``(n, T)`` with ``T > n``; float64/complex128 are used without copying.
        n_sources: number ``k`` of sources to extract (default ``n``). With prewhitening the data
            are whitened to their first ``k`` principal components.
        kurtsign: per-source kurtosis sign, length ``k``: ``+1`` super-Gaussian, ``-1``
            sub-Gaussian, ``0`` either (maximise ``|kurtosis|``). Default all 0.
        tol: termination tolerance (scaled by ``1/sqrt(T)``); a negative value runs exactly
            ``max_iter`` iterations per source.
        max_iter: maximum iterations per source.
        prewhiten: whiten before separation (recommended).
        deflation: ``"orthogonalization"`` or ``"regression"``.
        dimred: with regression deflation, reduce the dimension by one after each source.
        w_init: initial extracting vectors, shape ``(dim, k)`` (``dim = k`` with prewhitening,
            ``n`` without); default the identity columns.
        stop_on_small_gradient: stop before stepping when the gradient norm is below
            ``tol / sqrt(T)`` (the reference steps once more along a rounding-noise direction).
        mode: how the fourth-order statistics of each iteration are evaluated: ``"datapass"``
            (two passes over the samples per iteration), ``"moments"`` (one pass accumulating
            the moment tensor, then iterations independent of ``T``; real data only) or
            ``"auto"`` (the moment tensor for real data with up to 24 channels, where it is
            faster). All give the same iterates up to rounding.
        out: optional array to write the sources into, like NumPy's ``out=``: shape ``(k, T)``,
            C-contiguous, writeable, not overlapping ``X``, dtype float64 for real data and
            complex128 for complex data. ``result.sources`` is then ``out`` itself. Without it
            the sources get a new array (whose memory is recycled once that array is released,
            see :func:`clear_buffer_cache`). An ``out`` whose memory overlaps ``X``'s is refused
            (compared by address ranges, so two arrays over one buffer are caught, and, on
            Linux, by file ranges, so two ``np.memmap`` of one file are caught too; elsewhere
            never pass such a pair as ``X`` and ``out``).

    Returns:
        RobustICAResult. Warns :class:`ConvergenceWarning` when a source reaches ``max_iter``
        without converging (never with ``tol <= 0``).

    The core reads ``X`` in place, without a copy and with the GIL released: changing ``X``
    (from another thread, or through another view of its memory) while the call runs is
    undefined. When that makes the sources NaN or inf, the call raises ValueError instead of
    returning them.
    """
    x = as_data_matrix(X)
    options = check_options(
        x,
        n_sources=n_sources,
        kurtsign=kurtsign,
        tol=tol,
        max_iter=max_iter,
        prewhiten=prewhiten,
        deflation=deflation,
        dimred=dimred,
        w_init=w_init,
        stop_on_small_gradient=stop_on_small_gradient,
    )
    mode = check_mode(mode)
    # NaN/inf and constant channels are diagnosed by the core within its first pass (a separate
    # scan here cost two more passes over the data).
    optional: dict[str, Any] = {} if mode == "auto" else {"mode": mode}
    if out is not None:
        if isinstance(out, np.ndarray):
            refuse_file_overlap(x, out)
        optional["out"] = out
    raw = _core.robustica(
        x,
        n_sources=options["n_sources"],
        kurtsign=options["kurtsign"],
        tol=options["tol"],
        max_iter=options["max_iter"],
        prewhiten=options["prewhiten"],
        deflation=options["deflation"],
        dimred=options["dimred"],
        w_init=options["w_init"],
        stop_on_small_gradient=options["stop_on_small_gradient"],
        # the core's default is "auto"; passed only when chosen, so stand-ins stay compatible
        **optional,
    )
    whitening: Whitening | None = None
    if raw["whitening"] is not None:
        mean, matrix, dewhitening, eigenvalues = raw["whitening"]
        whitening = Whitening(
            mean=np.asarray(mean),
            matrix=np.asarray(matrix),
            dewhitening=np.asarray(dewhitening),
            eigenvalues=np.asarray(eigenvalues, dtype=np.float64),
        )
    result = RobustICAResult(
        sources=raw["sources"] if out is not None else np.asarray(raw["sources"]),
        mixing=np.asarray(raw["mixing"]),
        n_iter=np.asarray(raw["n_iter"], dtype=np.int64),
        extracting=np.asarray(raw["extracting"]),
        whitening=whitening,
        converged=np.asarray(raw["converged"], dtype=bool),
        mean=np.asarray(raw["mean"]),
    )
    warn_not_converged(result.converged, options["tol"], options["max_iter"])
    warn_scale(raw.get("data_power"), options["prewhiten"], options["stop_on_small_gradient"])
    return result


def clear_buffer_cache() -> int:
    """Release the memory kept for the next :func:`robustica` call; returns its size in bytes.

    When a sources array that :func:`robustica` returned is released, its memory (if at least
    1 MiB) is kept, one buffer per dtype, and reused by the next call whose output has a similar
    size (the same, or up to 20 % smaller): fresh memory from the operating system has to be zeroed
    by the kernel first, which took as long as the rest of a 3 × 1e6 fit on the machines this was
    measured on. A kept buffer is released as soon as a call needs a different size, so it never
    adds to a call's peak memory; call this to hand it back to the system right away.
    """
    return int(_core.clear_buffer_cache())


class NotFittedError(ValueError, AttributeError):
    """An estimator was used before ``fit`` (raised as scikit-learn's class when installed)."""


#: ``whiten`` values: scikit-learn's FastICA spellings next to booleans
_WHITEN_VALUES = (True, False, "unit-variance", "arbitrary-variance")
_OUTPUTS = ("default", "pandas", "polars")


class RobustICA:
    """RobustICA as a scikit-learn estimator (input ``samples × features``).

    Follows scikit-learn's estimator contract without importing it (it passes
    ``sklearn.utils.estimator_checks.check_estimator`` except ``check_complex_data``: complex
    input is supported on purpose, RobustICA is defined for complex signals): the constructor
    only stores its arguments, :meth:`get_params`/:meth:`set_params` expose them (so
    ``sklearn.base.clone``, ``Pipeline`` and grid searches work), parameters are validated in
    :meth:`fit`, fitted attributes end with an underscore, inputs are checked as
    ``sklearn.utils.check_array`` would (dense only, NaN/inf rejected, numbers stored as
    ``object`` accepted, ``n_features_in_``/``feature_names_in_``), an unfitted estimator
    raises ``NotFittedError``, and :meth:`set_output` returns pandas (or polars) tables.

    Args:
        n_components: number of sources to extract (default: number of features); a float in
            ``(0, 1]`` keeps the fewest principal components whose cumulative explained
            variance reaches that fraction (as in MNE-Python's ICA).
        kurtsign, tol, max_iter, deflation, dimred: as in :func:`robustica`.
        whiten: prewhiten the data before separation: ``True``, ``"unit-variance"`` or
            ``"arbitrary-variance"`` (scikit-learn's FastICA spellings; the sources have unit
            variance either way), or ``False``.
        w_init: initial un-mixing vectors in scikit-learn's orientation: shape
            ``(n_components, dim)``, one row per source, acting on the whitened data
            (``dim = n_components`` with whitening, ``n_features`` without), like FastICA's
            ``w_init``. (:func:`robustica` takes the transpose, one column per source.)
        random_state: seed or ``numpy.random.Generator``; when given (and ``w_init`` is None)
            the initial vectors are drawn at random (standard normal) instead of the identity.

    Fitted attributes:
        components_: unmixing matrix, shape ``(k, n_features)``: sources = ``components_ @
            (x - mean_)`` for each sample ``x``.
        mixing_: mixing matrix, shape ``(n_features, k)``.
        mean_: feature means, shape ``(n_features,)``.
        n_components_: number ``k`` of sources extracted.
        n_iter_: the largest number of iterations any source took (scikit-learn's FastICA
            convention for deflation); per source in ``result_.n_iter``.
        converged_: per-source convergence flags.
        kurtosis_: normalised kurtosis of each extracted source.
        n_features_in_, feature_names_in_: as in scikit-learn (the latter only for tables with
            string column names).
        result_: the full :class:`RobustICAResult`.

    A source reaching ``max_iter`` warns :class:`ConvergenceWarning`, a ``UserWarning`` like
    scikit-learn's ``ConvergenceWarning`` (same base class, so a ``UserWarning`` filter
    catches both).
    """

    def __init__(
        self,
        n_components: int | float | None = None,
        *,
        kurtsign: Any = None,
        tol: float = 1e-3,
        max_iter: int = 1000,
        whiten: bool | str = True,
        deflation: str = "orthogonalization",
        dimred: bool = False,
        w_init: Any = None,
        random_state: Any = None,
    ) -> None:
        self.n_components = n_components
        self.kurtsign = kurtsign
        self.tol = tol
        self.max_iter = max_iter
        self.whiten = whiten
        self.deflation = deflation
        self.dimred = dimred
        self.w_init = w_init
        self.random_state = random_state

    _PARAMETERS = (
        "n_components",
        "kurtsign",
        "tol",
        "max_iter",
        "whiten",
        "deflation",
        "dimred",
        "w_init",
        "random_state",
    )

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """Constructor parameters by name (``deep`` is accepted for scikit-learn; no nesting)."""
        return {name: getattr(self, name) for name in self._PARAMETERS}

    def set_params(self, **params: Any) -> RobustICA:
        """Set constructor parameters by name; unknown names raise ``ValueError``."""
        for name, value in params.items():
            if name not in self._PARAMETERS:
                raise ValueError(
                    f"invalid parameter {name!r} for RobustICA; valid parameters: "
                    f"{', '.join(self._PARAMETERS)}"
                )
            setattr(self, name, value)
        return self

    def __sklearn_tags__(self) -> Any:
        """Estimator tags for scikit-learn >= 1.6 (only called by scikit-learn itself)."""
        from sklearn.utils import InputTags, Tags, TargetTags, TransformerTags

        return Tags(
            estimator_type=None,
            target_tags=TargetTags(required=False),
            transformer_tags=TransformerTags(preserves_dtype=["float64"]),
            input_tags=InputTags(allow_nan=False, sparse=False, two_d_array=True),
        )

    def __sklearn_is_fitted__(self) -> bool:
        return hasattr(self, "components_")

    def __repr__(self) -> str:
        defaults = RobustICA().get_params()
        changed = [
            f"{name}={value!r}"
            for name, value in self.get_params().items()
            if not _same_value(value, defaults[name])
        ]
        return f"RobustICA({', '.join(changed)})"

    # ------------------------------------------------------------------ input validation

    def _validate_data(self, X: Any, *, reset: bool) -> np.ndarray:
        """``X`` as a 2-D numeric array (samples × features), checked like ``check_array``."""
        if _is_sparse(X):
            raise TypeError(
                "sparse input is not supported by RobustICA: a sparse matrix was passed, but "
                "dense data is required. Use X.toarray() to convert it to a dense array."
            )
        names = _feature_names(X)
        array = X if isinstance(X, np.ndarray) else np.asarray(X)
        if array.dtype == object:
            array = _numbers_from_objects(array)
        if array.ndim != 2:
            raise ValueError(
                f"Expected a 2D array of shape (samples, features), got a {array.ndim}D array "
                f"of shape {array.shape} instead. Reshape your data either using "
                "array.reshape(-1, 1) if your data has a single feature or "
                "array.reshape(1, -1) if it contains a single sample."
            )
        if array.dtype.kind not in "biufc":
            raise TypeError(f"X has dtype {array.dtype}; RobustICA needs real or complex numbers")
        if array.shape[0] < 1:
            raise ValueError(
                f"Found array with 0 sample(s) (shape={array.shape}) while a minimum of 1 is "
                "required by RobustICA."
            )
        if array.shape[1] < 1:
            raise ValueError(
                f"Found array with 0 feature(s) (shape={array.shape}) while a minimum of 1 is "
                "required by RobustICA."
            )
        if reset:
            self.n_features_in_ = int(array.shape[1])
            if names is not None:
                self.feature_names_in_ = names
            elif hasattr(self, "feature_names_in_"):
                del self.feature_names_in_
            return array
        if array.shape[1] != self.n_features_in_:
            raise ValueError(
                f"X has {array.shape[1]} features, but RobustICA is expecting "
                f"{self.n_features_in_} features as input."
            )
        fitted_names = getattr(self, "feature_names_in_", None)
        if names is not None and fitted_names is not None and list(names) != list(fitted_names):
            raise ValueError(
                "The feature names should match those that were passed during fit: got "
                f"{list(names)}, fitted with {list(fitted_names)}."
            )
        return array

    def _check_fitted(self) -> None:
        if not hasattr(self, "components_"):
            raise _not_fitted_error(
                "This RobustICA instance is not fitted yet. Call 'fit' with appropriate "
                "arguments before using this estimator."
            )

    def _whiten_flag(self) -> bool:
        value = self.whiten
        if isinstance(value, (bool, np.bool_)):
            return bool(value)
        if isinstance(value, str) and value in _WHITEN_VALUES:
            return True
        raise ValueError(
            f"whiten must be True, False, 'unit-variance' or 'arbitrary-variance'; got {value!r}"
        )

    def _n_sources(self, x: np.ndarray) -> int:
        n_features = x.shape[0]
        value = self.n_components
        if isinstance(value, (float, np.floating)) and not isinstance(value, bool):
            fraction = float(value)
            if not 0.0 < fraction <= 1.0:
                raise ValueError(
                    f"n_components={value!r}: a float is a fraction of the explained variance "
                    "and must lie in (0, 1]; give an integer for a number of components"
                )
            # all eigenvalues come back whatever is kept; keeping one never fails on the
            # rank-deficient data a variance fraction is meant for
            eigenvalues = np.clip(whiten(x, n_components=1).eigenvalues, 0.0, None)
            cumulative = np.cumsum(eigenvalues) / np.sum(eigenvalues)
            # the fewest components reaching the fraction (rounding: 1.0 keeps them all)
            return int(min(np.searchsorted(cumulative, fraction - 1e-12) + 1, n_features))
        return check_n_components(value, n_features)

    def _initial_vectors(self, x: np.ndarray, k: int, whitened: bool) -> Any:
        """w_init in robustica()'s orientation (dim × k) from scikit-learn's (k × dim)."""
        dim = k if whitened else x.shape[0]
        if self.w_init is not None:
            values = np.asarray(self.w_init)
            if values.ndim != 2 or values.shape != (k, dim):
                hint = (
                    " (that is the transpose: w_init takes one row per source, as in "
                    "scikit-learn's FastICA)"
                    if values.ndim == 2 and values.shape == (dim, k) and k != dim
                    else ""
                )
                raise ValueError(
                    f"w_init must have shape (n_components, dim) = ({k}, {dim}), one row per "
                    f"source acting on the {'whitened' if whitened else 'centred'} data; got "
                    f"shape {values.shape}{hint}"
                )
            return values.conj().T
        if self.random_state is None:
            return None
        rng = np.random.default_rng(self.random_state)
        vectors = rng.standard_normal((dim, k))
        if np.iscomplexobj(x):
            vectors = vectors + 1j * rng.standard_normal((dim, k))
        return vectors

    # ----------------------------------------------------------------------- fit/transform

    def fit(self, X: Any, y: Any = None) -> RobustICA:
        """Fit on ``X`` of shape ``(n_samples, n_features)``; ``y`` is ignored."""
        self._fit(X)
        return self

    def fit_transform(self, X: Any, y: Any = None) -> Any:
        """Fit on ``X`` and return the sources, shape ``(n_samples, k)``."""
        return self._wrap_output(self._fit(X).sources.T, X)

    def _fit(self, X: Any) -> RobustICAResult:
        data = self._validate_data(X, reset=True).T  # a view: channels × samples
        x = as_data_matrix(data)
        whitened = self._whiten_flag()
        k = self._n_sources(x)
        result = robustica(
            x,
            n_sources=k,
            kurtsign=self.kurtsign,
            tol=self.tol,
            max_iter=self.max_iter,
            prewhiten=whitened,
            deflation=self.deflation,
            dimred=self.dimred,
            w_init=self._initial_vectors(x, k, whitened),
        )
        self.result_ = result
        self.mean_ = result.mean
        self.mixing_ = result.mixing
        self.components_ = self._unmixing(result, x)
        self.n_components_ = int(result.sources.shape[0])
        self.n_iter_ = int(np.max(result.n_iter)) if result.n_iter.size else 0
        self.converged_ = result.converged
        self.kurtosis_ = result.kurtosis
        return result

    def _unmixing(self, result: RobustICAResult, x: np.ndarray) -> np.ndarray:
        extracting = result.extracting
        if self.deflation == "orthogonalization":
            if result.whitening is not None:
                return cast("np.ndarray", extracting.conj().T @ result.whitening.matrix)
            return cast("np.ndarray", extracting.conj().T)
        # regression deflation changes the data between sources; the sources are still linear
        # in the centred data, so the unmixing matrix is their least-squares fit
        xc = x - result.mean[:, np.newaxis]
        return cast("np.ndarray", result.sources @ xc.conj().T @ np.linalg.pinv(xc @ xc.conj().T))

    def transform(self, X: Any) -> Any:
        """Sources of ``X`` (``n_samples × n_features``), shape ``(n_samples, k)``."""
        self._check_fitted()
        array = self._validate_data(X, reset=False)
        _check_finite(array)
        return self._wrap_output((array - self.mean_) @ self.components_.T, X)

    def inverse_transform(self, X: Any) -> np.ndarray:
        """Data reconstructed from sources ``X`` (``n_samples × k``): ``X mixing_^T + mean_``."""
        self._check_fitted()
        array = X if isinstance(X, np.ndarray) else np.asarray(X)
        if array.dtype == object:
            array = _numbers_from_objects(array)
        if array.ndim != 2:
            raise ValueError(
                f"X has shape {array.shape}; inverse_transform expects a 2-D array of shape "
                "(samples, sources). Reshape your data."
            )
        if array.shape[1] != self.mixing_.shape[1]:
            raise ValueError(
                f"X has {array.shape[1]} columns, but the model has {self.mixing_.shape[1]} sources"
            )
        _check_finite(array)
        return cast("np.ndarray", array @ self.mixing_.T + self.mean_)

    # ----------------------------------------------------------------- feature names, output

    def get_feature_names_out(self, input_features: Any = None) -> np.ndarray:
        """Output names ``robustica0, robustica1, ...`` (one per source), as scikit-learn names
        the outputs of its decompositions; ``input_features`` is checked against the input."""
        self._check_fitted()
        if input_features is not None:
            given = [str(f) for f in input_features]
            fitted = getattr(self, "feature_names_in_", None)
            if len(given) != self.n_features_in_:
                raise ValueError(
                    f"input_features should have length equal to the number of features "
                    f"({self.n_features_in_}), got {len(given)}"
                )
            if fitted is not None and given != list(fitted):
                raise ValueError("input_features is not equal to feature_names_in_")
        return np.asarray([f"robustica{i}" for i in range(self.n_components_)], dtype=object)

    def set_output(self, *, transform: str | None = None) -> RobustICA:
        """Output container of :meth:`transform`/:meth:`fit_transform`: ``"default"`` (NumPy),
        ``"pandas"`` or ``"polars"`` (columns from :meth:`get_feature_names_out`); None keeps
        the current choice. Without a choice, scikit-learn's global ``transform_output`` applies
        when scikit-learn is in use."""
        if transform is None:
            return self
        if transform not in _OUTPUTS:
            raise ValueError(
                f"transform must be one of {', '.join(map(repr, _OUTPUTS))} or None; "
                f"got {transform!r}"
            )
        self._sklearn_output_config = {"transform": transform}
        return self

    def _wrap_output(self, sources: np.ndarray, original: Any) -> Any:
        container = getattr(self, "_sklearn_output_config", {}).get("transform")
        if container is None:
            sklearn = sys.modules.get("sklearn")  # only when the caller uses scikit-learn
            container = sklearn.get_config().get("transform_output", "default") if sklearn else None
        if container in (None, "default"):
            return sources
        columns = list(self.get_feature_names_out())
        if container == "pandas":
            import pandas as pd

            index = getattr(original, "index", None) if _is_dataframe(original) else None
            return pd.DataFrame(sources, columns=columns, index=index)
        import polars as pl

        return pl.DataFrame(sources, schema=columns, orient="row")


def _not_fitted_error(message: str) -> Exception:
    try:
        from sklearn.exceptions import NotFittedError as SklearnNotFittedError
    except ImportError:
        return NotFittedError(message)
    return cast("Exception", SklearnNotFittedError(message))


def _is_sparse(X: Any) -> bool:
    module = type(X).__module__ or ""
    return module.startswith("scipy.sparse") or (
        hasattr(X, "tocsr") and hasattr(X, "nnz") and hasattr(X, "format")
    )


def _is_dataframe(X: Any) -> bool:
    return hasattr(X, "columns") and hasattr(X, "index") and hasattr(X, "iloc")


def _feature_names(X: Any) -> np.ndarray | None:
    columns = getattr(X, "columns", None)
    if columns is None or not hasattr(X, "shape"):
        return None
    names = list(columns)
    if names and all(isinstance(name, str) for name in names):
        return np.asarray(names, dtype=object)
    return None


def _numbers_from_objects(array: np.ndarray) -> np.ndarray:
    """Numbers stored as Python objects -> float64 (complex128 when any is complex)."""
    try:
        return array.astype(np.float64)
    except TypeError as float_error:
        try:
            return array.astype(np.complex128)
        except (TypeError, ValueError):
            raise float_error from None


def _check_finite(array: np.ndarray) -> None:
    if array.dtype.kind in "fc" and not np.all(np.isfinite(array)):
        what = "NaN" if np.any(np.isnan(array)) else "infinity"
        raise ValueError(f"Input X contains {what}; RobustICA needs finite values (NaN or inf).")


def _same_value(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return False
    return a is b or (type(a) is type(b) and a == b)
