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

from dataclasses import dataclass
from typing import Any

import numpy as np

from effprof import _core
from effprof._validation import (
    ConvergenceWarning,
    as_data_matrix,
    check_n_components,
    check_options,
    check_rcond,
    warn_not_converged,
)

__all__ = [
    "ConvergenceWarning",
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
        return self.matrix @ (array - self.mean[:, np.newaxis])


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
            return (fourth - 2.0 * power**2 - pseudo) / power**2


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


_MODES = ("auto", "datapass", "moments")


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
    mode: str = "auto",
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
            see :func:`clear_buffer_cache`).

    Returns:
        RobustICAResult. Warns :class:`ConvergenceWarning` when a source reaches ``max_iter``
        without converging (never with ``tol <= 0``).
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
    if mode not in _MODES:
        raise ValueError(f"mode must be one of {', '.join(map(repr, _MODES))}, got {mode!r}")
    # NaN/inf and constant channels are diagnosed by the core within its first pass (a separate
    # scan here cost two more passes over the data).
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
        **({} if mode == "auto" else {"mode": mode}),
        **({} if out is None else {"out": out}),
    )
    whitening = raw["whitening"]
    if whitening is not None:
        mean, matrix, dewhitening, eigenvalues = whitening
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


class RobustICA:
    """RobustICA as a scikit-learn style estimator (input ``samples × features``).

    Follows scikit-learn's conventions without depending on it: the constructor only stores its
    arguments, :meth:`get_params`/:meth:`set_params` expose them (so ``sklearn.base.clone`` and
    ``Pipeline`` work), fitted attributes end with an underscore.

    Args:
        n_components: number of sources to extract (default: number of features).
        kurtsign, tol, max_iter, deflation, dimred: as in :func:`robustica`.
        whiten: prewhiten the data before separation.
        w_init: initial extracting vectors, shape ``(dim, n_components)``.
        random_state: seed or ``numpy.random.Generator``; when given (and ``w_init`` is None)
            the initial extracting vectors are drawn at random (standard normal) instead of
            the identity.

    Fitted attributes:
        components_: unmixing matrix, shape ``(k, n_features)``: sources = ``components_ @
            (x - mean_)`` for each sample ``x``.
        mixing_: mixing matrix, shape ``(n_features, k)``.
        mean_: feature means, shape ``(n_features,)``.
        n_iter_: iterations per source, shape ``(k,)``.
        converged_: per-source convergence flags.
        kurtosis_: normalised kurtosis of each extracted source.
        result_: the full :class:`RobustICAResult`.
    """

    def __init__(
        self,
        n_components: int | None = None,
        *,
        kurtsign: Any = None,
        tol: float = 1e-3,
        max_iter: int = 1000,
        whiten: bool = True,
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
        from sklearn.utils import Tags, TargetTags, TransformerTags

        return Tags(
            estimator_type=None,
            target_tags=TargetTags(required=False),
            transformer_tags=TransformerTags(preserves_dtype=["float64"]),
        )

    def __repr__(self) -> str:
        defaults = RobustICA().get_params()
        changed = [
            f"{name}={value!r}"
            for name, value in self.get_params().items()
            if not _same_value(value, defaults[name])
        ]
        return f"RobustICA({', '.join(changed)})"

    def _samples_by_features(self, X: Any) -> np.ndarray:
        array = np.asarray(X) if not isinstance(X, np.ndarray) else X
        if array.ndim != 2:
            raise ValueError(
                f"X has shape {np.shape(array)}; RobustICA expects a 2-D array of shape "
                "(samples, features)"
            )
        return array

    def fit(self, X: Any, y: Any = None) -> RobustICA:
        """Fit on ``X`` of shape ``(n_samples, n_features)``; ``y`` is ignored."""
        self._fit(X)
        return self

    def fit_transform(self, X: Any, y: Any = None) -> np.ndarray:
        """Fit on ``X`` and return the sources, shape ``(n_samples, k)``."""
        return self._fit(X).sources.T

    def _fit(self, X: Any) -> RobustICAResult:
        data = self._samples_by_features(X).T  # a view: channels × samples
        x = as_data_matrix(data)
        n_features = x.shape[0]
        k = check_n_components(self.n_components, n_features)
        w_init = self.w_init
        if w_init is None and self.random_state is not None:
            rng = np.random.default_rng(self.random_state)
            dim = k if self.whiten else n_features
            w_init = rng.standard_normal((dim, k))
            if np.iscomplexobj(x):
                w_init = w_init + 1j * rng.standard_normal((dim, k))
        result = robustica(
            x,
            n_sources=k,
            kurtsign=self.kurtsign,
            tol=self.tol,
            max_iter=self.max_iter,
            prewhiten=self.whiten,
            deflation=self.deflation,
            dimred=self.dimred,
            w_init=w_init,
        )
        self.result_ = result
        self.mean_ = result.mean
        self.mixing_ = result.mixing
        self.components_ = self._unmixing(result, x)
        self.n_iter_ = result.n_iter
        self.converged_ = result.converged
        self.kurtosis_ = result.kurtosis
        self.n_features_in_ = n_features
        return result

    def _unmixing(self, result: RobustICAResult, x: np.ndarray) -> np.ndarray:
        extracting = result.extracting
        if self.deflation == "orthogonalization":
            if result.whitening is not None:
                return extracting.conj().T @ result.whitening.matrix
            return extracting.conj().T
        # regression deflation changes the data between sources; the sources are still linear
        # in the centred data, so the unmixing matrix is their least-squares fit
        xc = x - result.mean[:, np.newaxis]
        return result.sources @ xc.conj().T @ np.linalg.pinv(xc @ xc.conj().T)

    def _check_fitted(self) -> None:
        if not hasattr(self, "components_"):
            raise ValueError("this RobustICA instance is not fitted yet; call fit(X) first")

    def transform(self, X: Any) -> np.ndarray:
        """Sources of ``X`` (``n_samples × n_features``), shape ``(n_samples, k)``."""
        self._check_fitted()
        array = self._samples_by_features(X)
        if array.shape[1] != self.n_features_in_:
            raise ValueError(
                f"X has {array.shape[1]} features, but RobustICA was fitted with "
                f"{self.n_features_in_}"
            )
        return (array - self.mean_) @ self.components_.T

    def inverse_transform(self, X: Any) -> np.ndarray:
        """Data reconstructed from sources ``X`` (``n_samples × k``): ``X mixing_^T + mean_``."""
        self._check_fitted()
        array = self._samples_by_features(X)
        if array.shape[1] != self.mixing_.shape[1]:
            raise ValueError(
                f"X has {array.shape[1]} columns, but the model has {self.mixing_.shape[1]} sources"
            )
        return array @ self.mixing_.T + self.mean_


def _same_value(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return False
    return a is b or (type(a) is type(b) and a == b)
