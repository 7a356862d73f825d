"""Pure NumPy/SciPy reference implementation of whitening and RobustICA.

This module restates, line by line, the RobustICA algorithm of V. Zarzoso and P. Comon, "Robust
independent component analysis by iterative maximization of the kurtosis contrast with algebraic
optimal step size", IEEE Trans. Neural Networks 21(2), 248-261, 2010, as specified in
docs/algorithm.md (which follows the authors' 2010 reference implementation). It is
written for clarity, not speed: plain per-iteration array code. The tests use it as the oracle
for the Rust core behind :func:`effprof.ica.robustica`; both have the same signatures, return
the same dataclasses and raise the same errors.

Notation: ``X`` is ``n × T`` (channels × samples), ``E{·}`` the mean over samples, ``^H`` the
conjugate transpose, ``*`` complex conjugation. Real and complex data share one code path
(conjugation is a no-op on real arrays).

The contrast is the normalised kurtosis of the extractor output ``y = w^H z``::

    K(w) = (E|y|⁴ - 2 (E|y|²)² - |E{y²}|²) / (E|y|²)²

which is zero for Gaussian ``y`` and maximised in absolute value by a separating ``w``. Each
iteration moves ``w`` along the normalised gradient ``g`` by the step ``μ`` that maximises the
contrast exactly along the line: ``K(w + μ g)`` is a rational function of ``μ`` whose stationary
points are the roots of a quartic, found algebraically.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np

from effprof._validation import (
    as_data_matrix,
    check_channels,
    check_n_components,
    check_options,
    check_rcond,
    singular_covariance_message,
    warn_not_converged,
)
from effprof.ica import ConvergenceWarning, RobustICAResult, Whitening

__all__ = ["ConvergenceWarning", "RobustICAResult", "Whitening", "robustica", "whiten"]

EPS = np.finfo(np.float64).eps  # 2.22e-16, the threshold the reference uses throughout


# --------------------------------------------------------------------------------------------
# 1-2. Centering and whitening
# --------------------------------------------------------------------------------------------


def whiten(X: Any, n_components: int | None = None, *, rcond: float = 1e-10) -> Whitening:
    """Whiten ``X`` (``channels × samples``) by eigendecomposition of its covariance.

    ``C = Xc Xc^H / T`` with ``Xc = X - E{X}``; ``C = U Λ U^H`` with the eigenvalues sorted in
    descending order (like PCA). With ``m = n_components`` the whitening matrix is
    ``M = Λ_m^{-1/2} U_m^H`` (so ``Z = M Xc`` has ``Z Z^H / T = I``) and the dewhitening matrix
    ``B = U_m Λ_m^{1/2}``.

    The sign (phase) of each eigenvector is arbitrary; it is fixed here by making the entry of
    largest modulus of each eigenvector real and positive, so results are reproducible.

    Raises ``ValueError`` when a kept eigenvalue is below ``rcond`` times the largest (singular
    covariance), naming constant or duplicate channels when it can.
    """
    x = as_data_matrix(X)
    m = check_n_components(n_components, x.shape[0])
    rcond = check_rcond(rcond)
    check_channels(x)
    mean = x.mean(axis=1)
    xc = x - mean[:, np.newaxis]
    return _whiten_centered(xc, mean, m, rcond)


def _whiten_centered(xc: np.ndarray, mean: np.ndarray, m: int, rcond: float) -> Whitening:
    n_samples = xc.shape[1]
    covariance = xc @ xc.conj().T / n_samples
    eigenvalues, vectors = np.linalg.eigh(covariance)  # ascending order
    eigenvalues = eigenvalues[::-1].copy()
    vectors = vectors[:, ::-1]
    largest = eigenvalues[0]
    for index in range(m):
        value = eigenvalues[index]
        if not (largest > 0 and value > 0 and value / largest >= rcond):
            raise ValueError(singular_covariance_message(covariance, eigenvalues, index, rcond))
    vectors = _canonical_phase(vectors[:, :m])
    root = np.sqrt(eigenvalues[:m])
    matrix = vectors.conj().T / root[:, np.newaxis]
    dewhitening = vectors * root[np.newaxis, :]
    return Whitening(mean=mean, matrix=matrix, dewhitening=dewhitening, eigenvalues=eigenvalues)


def _canonical_phase(vectors: np.ndarray) -> np.ndarray:
    """Scale each column so that its entry of largest modulus (first on ties) is real > 0."""
    rows = np.argmax(np.abs(vectors), axis=0)
    pivots = vectors[rows, np.arange(vectors.shape[1])]
    return cast("np.ndarray", vectors * (np.abs(pivots) / pivots)[np.newaxis, :])


# --------------------------------------------------------------------------------------------
# 3. One iteration: kurtosis gradient and optimal step size
# --------------------------------------------------------------------------------------------


def _gradient(
    w: np.ndarray, z: np.ndarray, projector: np.ndarray, power_floor: float = EPS
) -> tuple[np.ndarray, float]:
    """Projected kurtosis gradient at ``w`` (not normalised) and its norm (0 if ``E|y|²`` is
    below ``power_floor``)."""
    n_samples = z.shape[1]
    y = w.conj() @ z
    power = np.abs(y) ** 2  # |y|²
    e_power = np.mean(power)  # E|y|²
    if e_power < power_floor:
        return np.zeros_like(w), 0.0
    e_square = np.mean(y * y)  # E{y²}
    e_fourth = np.mean(power**2)  # E|y|⁴
    a = z @ (power * y.conj()) / n_samples  # E{|y|² y* z}
    b = z @ y / n_samples  # E{y z}
    c = z @ y.conj() / n_samples  # E{y* z}
    p1 = e_fourth - np.abs(e_square) ** 2
    p2 = e_power
    gradient = 4.0 * ((a - b * np.conj(e_square)) * p2 - p1 * c) / p2**3
    gradient = projector @ gradient
    return gradient, float(np.linalg.norm(gradient))


def _optimal_step(
    w: np.ndarray, g: np.ndarray, z: np.ndarray, kurtsign: float, relative: bool = False
) -> float:
    """Step ``μ`` maximising the contrast along ``w + μ g`` (``g`` unit norm), 0 if none.

    Candidates with ``Q(μ)² <= eps`` are dropped (published); ``relative``: ``<= eps E|y|⁴``
    instead, so that the test does not depend on the scale of the data.

    Along the line, ``y + μ γ`` with ``γ = g^H z``: ``K(μ) = P(μ) / Q(μ)² - 2`` where ``P`` is
    the quartic numerator ``E|y+μγ|⁴ - |E{(y+μγ)²}|²`` and ``Q(μ) = E|y+μγ|²``. The stationary
    points are the roots of ``P' Q - 2 P Q'`` (degree 4: the μ⁵ terms cancel).
    """
    y = w.conj() @ z
    gamma = g.conj() @ z
    r = np.real(y * gamma.conj())  # Re(y γ*), samplewise
    y_power = np.abs(y) ** 2
    g_power = np.abs(gamma) ** 2
    e_y_power = np.mean(y_power)
    e_y_square = np.mean(y * y)
    e_y_fourth = np.mean(y_power**2)
    e_g_square = np.mean(gamma * gamma)
    e_g_fourth = np.mean(g_power**2)
    e_yg = np.mean(y * gamma)

    # numerator polynomial P(μ) = h4 μ⁴ + h3 μ³ + h2 μ² + h1 μ + h0
    h4 = e_g_fourth - np.abs(e_g_square) ** 2
    h3 = 4.0 * np.mean(g_power * r) - 4.0 * np.real(e_g_square * np.conj(e_yg))
    h2 = (
        4.0 * np.mean(r**2)
        + 2.0 * np.mean(y_power * g_power)
        - 4.0 * np.abs(e_yg) ** 2
        - 2.0 * np.real(e_y_square * np.conj(e_g_square))
    )
    h1 = 4.0 * np.mean(y_power * r) - 4.0 * np.real(e_y_square * np.conj(e_yg))
    h0 = e_y_fourth - np.abs(e_y_square) ** 2
    # denominator root Q(μ) = i2 μ² + i1 μ + i0
    i2 = np.mean(g_power)
    i1 = 2.0 * np.mean(r)
    i0 = e_y_power
    # numerator of dK/dμ
    a4 = -h3 * i2 + 2.0 * h4 * i1
    a3 = -2.0 * h2 * i2 + h3 * i1 + 4.0 * h4 * i0
    a2 = -3.0 * h1 * i2 + 3.0 * h3 * i0
    a1 = -4.0 * h0 * i2 - h1 * i1 + 2.0 * h2 * i0
    a0 = -2.0 * h0 * i1 + h1 * i0

    # numpy.roots drops vanishing leading coefficients, lowering the degree
    candidates = np.real(np.roots([a4, a3, a2, a1, a0]))
    q_squared = (i2 * candidates**2 + i1 * candidates + i0) ** 2
    # drop candidates where the output power vanishes
    keep = q_squared > (EPS * e_y_power**2 if relative else EPS)
    candidates = candidates[keep]
    if candidates.size == 0:
        return 0.0
    p_values = h4 * candidates**4 + h3 * candidates**3 + h2 * candidates**2 + h1 * candidates + h0
    contrast = p_values / q_squared[keep] - 2.0
    score = kurtsign * contrast if kurtsign != 0 else np.abs(contrast)
    return float(candidates[int(np.argmax(score))])  # first maximum, like MATLAB's max


# --------------------------------------------------------------------------------------------
# 3-4. Deflationary extraction and outputs
# --------------------------------------------------------------------------------------------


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
) -> RobustICAResult:
    """Separate ``X`` (``channels × samples``) by RobustICA; reference of :func:`effprof.robustica`.

    Same arguments, result and errors as :func:`effprof.ica.robustica`.

    Sources are extracted one at a time (deflation). For source ``k``: ``w`` starts at column
    ``k`` of ``w_init``, normalised and projected; each iteration computes the projected
    normalised gradient ``g`` and the optimal step ``μ``, then ``w ← P (w + μ g) / ‖·‖``. The
    loop stops when ``|1 - |w_new^H w|| < tol2`` (``tol2 = sign(tol_s) tol_s² / 2``), when the
    gradient norm is below ``tol_s = tol / sqrt(T)``, when the step is zero, or after
    ``max_iter`` iterations. Then the source is removed: orthogonalization sets
    ``P = I - W W^H``; regression subtracts the least-squares contribution ``h s_k`` of the
    source from ``Z`` (or, with ``dimred``, projects ``Z`` onto the orthogonal complement of
    ``h``, one dimension fewer).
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
    check_channels(x)
    return _robustica(x, options)


def _robustica(
    x: np.ndarray,
    options: dict[str, Any],
    trace: list[tuple[int, float, float, float]] | None = None,
) -> RobustICAResult:
    """RobustICA on validated data and options; appends ``(source, norm_g, step, kept)`` of
    every iteration to ``trace`` when given (a diagnostic for the tests; ``kept`` is
    ``‖P (w + step g)‖ / (‖w‖ + |step|)``, how much of the update survives the projection)."""
    n_out = options["n_sources"]
    signs = options["kurtsign"]
    tol = options["tol"]
    max_iter = options["max_iter"]
    regression = options["deflation"] == "regression"
    reduce_dim = regression and options["dimred"]
    stop_early = options["stop_on_small_gradient"]

    # 1. centering
    n_samples = x.shape[1]
    mean = x.mean(axis=1)
    xc = x - mean[:, np.newaxis]

    # 2. prewhitening (to the first n_sources principal components)
    whitening = None
    if options["prewhiten"]:
        whitening = _whiten_centered(xc, mean, n_out, 1e-10)
        z = whitening.matrix @ xc
    else:
        z = xc.copy()
    dim = z.shape[0]
    w_start = options["w_init"] if options["w_init"] is not None else np.eye(dim, n_out)
    w_start = w_start.astype(z.dtype, copy=False)

    # 3. deflationary extraction
    tol_s = tol / np.sqrt(n_samples)
    tol2 = np.sign(tol_s) * tol_s**2 / 2.0
    extracting = np.zeros((dim, n_out), dtype=z.dtype)
    sources = np.zeros((n_out, n_samples), dtype=z.dtype)
    n_iter = np.zeros(n_out, dtype=np.int64)
    converged = np.zeros(n_out, dtype=bool)
    projector = np.eye(dim, dtype=z.dtype)
    current_dim = dim

    for k in range(n_out):
        w = w_start[:, k]
        if reduce_dim:
            w = w[dim - current_dim :]  # keep the last current_dim entries
        w = w / np.linalg.norm(w)
        w = projector @ w

        # stop_on_small_gradient: thresholds relative to the data's power (the published ones
        # are absolute, and stop data of a small scale at once without prewhitening)
        power_floor = EPS * float(np.max(np.mean(np.abs(z) ** 2, axis=1))) if stop_early else EPS
        iterations = 0
        while True:
            iterations += 1
            gradient, norm_g = _gradient(w, z, projector, power_floor)
            if stop_early and norm_g < tol_s:
                converged[k] = True
                if trace is not None:
                    trace.append((k, norm_g, 0.0, 1.0))
                break
            if norm_g < EPS:
                step = 0.0
            else:
                gradient = gradient / norm_g
                step = _optimal_step(w, gradient, z, signs[k], relative=stop_early)
            w_new = projector @ (w + step * gradient)
            norm_new = np.linalg.norm(w_new)
            if trace is not None:
                trace.append((k, norm_g, step, norm_new / (np.linalg.norm(w) + abs(step))))
            if not norm_new > 0:
                raise ValueError(
                    f"the extracting vector of source {k} vanished: column {k} of w_init lies in "
                    "the span of the vectors already extracted; use another w_init"
                )
            w_new = w_new / norm_new
            th = abs(1.0 - abs(np.vdot(w_new, w)))
            w = w_new
            if th < tol2 or norm_g < tol_s or step == 0.0:
                converged[k] = True
                break
            if iterations >= max_iter:
                break
        n_iter[k] = iterations

        extracting[:current_dim, k] = w
        source = w.conj() @ z
        sources[k] = source

        if k == n_out - 1:
            break
        if not regression:
            projector = np.eye(dim, dtype=z.dtype) - extracting @ extracting.conj().T
            continue
        power = np.real(np.vdot(source, source))  # s s^H
        if power <= EPS:
            continue
        h = z @ source.conj() / power
        if reduce_dim:
            # orthonormal basis of the complement of h: Householder QR (LAPACK geqrf + orgqr),
            # first column (parallel to h) dropped
            basis = np.column_stack([h, np.eye(current_dim, dtype=z.dtype)[:, : current_dim - 1]])
            q, _ = np.linalg.qr(basis, mode="complete")
            z = q[:, 1:].conj().T @ z
            current_dim -= 1
            projector = np.eye(current_dim, dtype=z.dtype)
        else:
            z = z - np.outer(h, source)

    # 4. least-squares mixing estimate on the centred observations
    mixing = xc @ sources.conj().T @ np.linalg.pinv(sources @ sources.conj().T)
    result = RobustICAResult(
        sources=sources,
        mixing=mixing,
        n_iter=n_iter,
        extracting=extracting,
        whitening=whitening,
        converged=converged,
        mean=mean,
    )
    warn_not_converged(converged, tol, max_iter)
    return result
