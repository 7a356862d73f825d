"""Tests of the pure-NumPy reference RobustICA (the oracle of the Rust core)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import amari_index, make_mixture, mixtures

from effprof import reference
from effprof.ica import ConvergenceWarning, RobustICAResult, Whitening


def normalised_kurtosis(y: np.ndarray) -> float:
    power = np.mean(np.abs(y) ** 2)
    return float((np.mean(np.abs(y) ** 4) - 2 * power**2 - np.abs(np.mean(y * y)) ** 2) / power**2)


# ------------------------------------------------------------------------------------ whitening


@given(mixtures(large=5000))
def test_whitened_data_have_identity_covariance(mixture):
    whitening = reference.whiten(mixture.x)
    z = whitening.transform(mixture.x)
    n_samples = z.shape[1]
    assert isinstance(whitening, Whitening)
    np.testing.assert_allclose(z @ z.conj().T / n_samples, np.eye(z.shape[0]), atol=1e-10)
    assert np.all(np.diff(whitening.eigenvalues) <= 0), "eigenvalues must be descending"
    assert whitening.eigenvalues.dtype == np.float64


@given(mixtures(large=5000), st.data())
def test_reduced_whitening_keeps_leading_components(mixture, data):
    n = mixture.x.shape[0]
    m = data.draw(st.integers(1, n))
    full = reference.whiten(mixture.x)
    reduced = reference.whiten(mixture.x, m)
    assert reduced.matrix.shape == (m, n)
    assert reduced.dewhitening.shape == (n, m)
    assert reduced.eigenvalues.shape == (n,)
    np.testing.assert_allclose(reduced.matrix, full.matrix[:m], rtol=1e-9, atol=1e-12)
    ratio = reduced.explained_variance_ratio
    np.testing.assert_allclose(ratio, full.eigenvalues[:m] / full.eigenvalues.sum())
    # dewhitening inverts whitening on the kept subspace
    np.testing.assert_allclose(reduced.matrix @ reduced.dewhitening, np.eye(m), atol=1e-10)


@pytest.mark.parametrize("complex_", [False, True])
def test_whitening_is_invariant_to_channel_permutation_up_to_sign(complex_):
    mixture = make_mixture(11, 5, 3000, complex_)
    permutation = np.array([3, 0, 4, 1, 2])
    z = reference.whiten(mixture.x).transform(mixture.x)
    z_perm = reference.whiten(mixture.x[permutation]).transform(mixture.x[permutation])
    for row, row_perm in zip(z, z_perm, strict=True):
        phase = np.vdot(row, row_perm) / np.vdot(row, row)
        assert abs(abs(phase) - 1) < 1e-9
        np.testing.assert_allclose(row_perm, phase * row, atol=1e-8)


def test_whitening_matrix_against_eigendecomposition_by_hand():
    rng = np.random.default_rng(3)
    x = rng.standard_normal((3, 200)) * np.array([[3.0], [1.0], [0.2]])
    whitening = reference.whiten(x)
    xc = x - x.mean(axis=1, keepdims=True)
    covariance = xc @ xc.T / x.shape[1]
    np.testing.assert_allclose(whitening.mean, x.mean(axis=1))
    np.testing.assert_allclose(np.sort(whitening.eigenvalues), np.linalg.eigvalsh(covariance))
    # M C M^H = I and B B^H = C
    m = whitening.matrix
    np.testing.assert_allclose(m @ covariance @ m.T, np.eye(3), atol=1e-12)
    b = whitening.dewhitening
    np.testing.assert_allclose(b @ b.T, covariance, atol=1e-12)


# ------------------------------------------------------------------------ contrast and step size


def kurtosis_of(w: np.ndarray, z: np.ndarray) -> float:
    return normalised_kurtosis(w.conj() @ z)


@pytest.mark.parametrize("complex_", [False, True])
def test_gradient_matches_finite_differences(complex_):
    mixture = make_mixture(5, 3, 2000, complex_)
    z = reference.whiten(mixture.x).transform(mixture.x)
    rng = np.random.default_rng(0)
    w = rng.standard_normal(3) + (1j * rng.standard_normal(3) if complex_ else 0)
    gradient, norm = reference._gradient(w, z, np.eye(3))
    assert norm == pytest.approx(np.linalg.norm(gradient))
    step = 1e-6
    ratios = []
    for _ in range(4):
        v = rng.standard_normal(3) + (1j * rng.standard_normal(3) if complex_ else 0)
        derivative = (kurtosis_of(w + step * v, z) - kurtosis_of(w - step * v, z)) / (2 * step)
        ratios.append(derivative / np.real(np.vdot(gradient, v)))
    # the real gradient is exactly dK/dw; the complex one is proportional to dK/dw*
    expected = 1.0 if not complex_ else ratios[0]
    np.testing.assert_allclose(ratios, expected, rtol=1e-5)


@pytest.mark.parametrize("complex_", [False, True])
@pytest.mark.parametrize("kurtsign", [-1.0, 0.0, 1.0])
def test_optimal_step_maximises_contrast_along_the_line(complex_, kurtsign):
    mixture = make_mixture(8, 4, 3000, complex_)
    z = reference.whiten(mixture.x).transform(mixture.x)
    rng = np.random.default_rng(1)
    w = rng.standard_normal(4) + (1j * rng.standard_normal(4) if complex_ else 0)
    w /= np.linalg.norm(w)
    gradient, norm = reference._gradient(w, z, np.eye(4))
    gradient /= norm
    mu = reference._optimal_step(w, gradient, z, kurtsign)

    y, gamma = w.conj() @ z, gradient.conj() @ z

    def score(m):
        lines = y + np.multiply.outer(np.atleast_1d(m), gamma)  # one row per step size
        power = np.mean(np.abs(lines) ** 2, axis=1)
        k = (
            np.mean(np.abs(lines) ** 4, axis=1)
            - 2 * power**2
            - np.abs(np.mean(lines * lines, axis=1)) ** 2
        ) / power**2
        return kurtsign * k if kurtsign else np.abs(k)

    best = score(np.linspace(-20, 20, 4001)).max()
    assert score(mu)[0] >= best - 1e-9
    # and it is a stationary point of the contrast
    h = 1e-5
    assert abs(score(mu + h)[0] - score(mu - h)[0]) / (2 * h) < 1e-4


# ----------------------------------------------------------------------------------- separation


@pytest.mark.parametrize("complex_", [False, True], ids=["real", "complex"])
@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_separates_sub_and_super_gaussian_sources(n, complex_):
    kinds = ("uniform", "laplace", "arcsine", "student5", "sine", "exponential")[:n]
    mixture = make_mixture(100 + n, n, 5000, complex_, kinds=kinds)
    result = reference.robustica(mixture.x)
    assert isinstance(result, RobustICAResult)
    assert result.converged.all()
    assert amari_index(np.linalg.pinv(result.mixing) @ mixture.a) < 0.05


@pytest.mark.parametrize("deflation,dimred", [("regression", False), ("regression", True)])
def test_regression_deflation_separates(deflation, dimred):
    mixture = make_mixture(7, 4, 5000, kinds=("uniform", "laplace", "sine", "student5"))
    result = reference.robustica(mixture.x, deflation=deflation, dimred=dimred)
    assert amari_index(np.linalg.pinv(result.mixing) @ mixture.a) < 0.05
    if dimred:
        # source k lives in a space of dimension n - k: trailing entries of W are zero
        for k in range(4):
            assert np.all(result.extracting[4 - k :, k] == 0)


def test_kurtsign_minus_one_extracts_a_sub_gaussian_source_first():
    kinds = ("laplace", "student5", "uniform", "exponential")
    mixture = make_mixture(21, 4, 5000, kinds=kinds)
    free = reference.robustica(mixture.x)
    assert free.kurtosis[0] > 0  # unconstrained: the most kurtic (super-Gaussian) comes first
    result = reference.robustica(mixture.x, kurtsign=[-1, 0, 0, 0])
    assert result.kurtosis[0] < -1.0
    correlation = np.abs(np.corrcoef(result.sources[0], mixture.s[2])[0, 1])
    assert correlation > 0.99


@given(mixtures(large=3000))
def test_mixing_reproduces_centred_data(mixture):
    result = reference.robustica(mixture.x, tol=-1, max_iter=5)
    # the reference computes in float64/complex128 whatever the input precision: compare in it
    x = np.asarray(mixture.x, dtype=np.complex128 if np.iscomplexobj(mixture.x) else np.float64)
    xc = x - x.mean(axis=1, keepdims=True)
    scale = np.abs(xc).max()
    np.testing.assert_allclose(result.mixing @ result.sources, xc, atol=1e-8 * scale)
    # with tol < 0 only a zero step ends a source before max_iter (and counts as converged)
    assert np.all((result.n_iter == 5) | (result.converged & (result.n_iter < 5)))


def test_output_shapes_for_each_mode():
    mixture = make_mixture(2, 4, 1000, kinds=("uniform", "laplace", "sine", "student5"))
    n, t = mixture.x.shape
    reduced = reference.robustica(mixture.x, n_sources=2)
    assert reduced.sources.shape == (2, t)
    assert reduced.extracting.shape == (2, 2)
    assert reduced.mixing.shape == (n, 2)
    assert reduced.whitening.matrix.shape == (2, n)
    raw = reference.robustica(mixture.x, n_sources=2, prewhiten=False)
    assert raw.whitening is None
    assert raw.extracting.shape == (n, 2)
    # W acts on the centred data without prewhitening
    xc = mixture.x - mixture.x.mean(axis=1, keepdims=True)
    np.testing.assert_allclose(raw.sources, raw.extracting.conj().T @ xc, atol=1e-10)
    np.testing.assert_allclose(
        reduced.sources, reduced.extracting.conj().T @ reduced.whitening.transform(mixture.x)
    )


def test_fixed_trajectory_runs_exactly_max_iter_without_warning():
    mixture = make_mixture(4, 3, 2000, kinds=("uniform", "laplace", "student5"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = reference.robustica(mixture.x, tol=-1.0, max_iter=7)
    assert result.n_iter.tolist() == [7, 7, 7]
    assert not result.converged.any()


def test_warns_when_max_iter_is_reached():
    mixture = make_mixture(4, 3, 2000, kinds=("uniform", "laplace", "student5"))
    with pytest.warns(ConvergenceWarning, match=r"max_iter=1"):
        result = reference.robustica(mixture.x, tol=1e-12, max_iter=1)
    assert not result.converged[0]
    assert issubclass(ConvergenceWarning, UserWarning)


def test_identity_w_init_is_the_default():
    mixture = make_mixture(9, 3, 2000, kinds=("uniform", "laplace", "student5"))
    default = reference.robustica(mixture.x)
    explicit = reference.robustica(mixture.x, w_init=np.eye(3))
    np.testing.assert_array_equal(default.extracting, explicit.extracting)
    other = reference.robustica(mixture.x, w_init=np.ones((3, 3)) + np.eye(3), tol=-1, max_iter=1)
    assert not np.allclose(other.extracting, default.extracting)


def test_stop_on_small_gradient_never_steps_after_a_vanishing_gradient():
    mixture = make_mixture(13, 4, 5000, kinds=("uniform", "laplace", "sine", "student5"))
    default = reference.robustica(mixture.x)
    early = reference.robustica(mixture.x, stop_on_small_gradient=True)
    assert early.converged.all()
    assert np.all(early.n_iter <= default.n_iter)
    # the last source of orthogonalization deflation is fixed by the others: gradient ~ 0
    assert early.n_iter[-1] == 1
    assert amari_index(np.linalg.pinv(early.mixing) @ mixture.a) < 0.05


def test_real_data_give_real_outputs_and_complex_data_complex():
    real = reference.robustica(make_mixture(1, 3, 500).x)
    assert real.sources.dtype == np.float64 and real.extracting.dtype == np.float64
    cplx = reference.robustica(make_mixture(1, 3, 500, complex_=True).x)
    assert cplx.sources.dtype == np.complex128 and cplx.mixing.dtype == np.complex128
    assert cplx.whitening.eigenvalues.dtype == np.float64


def test_kurtosis_property_matches_definition():
    result = reference.robustica(make_mixture(6, 3, 3000).x)
    expected = [normalised_kurtosis(s) for s in result.sources]
    np.testing.assert_allclose(result.kurtosis, expected)
