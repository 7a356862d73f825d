"""Tests of the Rust-backed wrappers ``effprof.ica.whiten`` / ``effprof.ica.robustica``."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given
from strategies import LAYOUTS, amari_index, make_mixture, mixtures, with_layout

import effprof
from effprof import ica

# ------------------------------------------------------------------------ no copy, conversions


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("dtype", [np.float64, np.complex128])
def test_float64_and_complex128_reach_the_core_without_copy(recording_core, layout, dtype):
    values = make_mixture(3, 3, 500, complex_=dtype is np.complex128).x.astype(dtype)
    x = with_layout(values, layout)
    ica.robustica(x)
    ica.whiten(x)
    for call in recording_core.calls:
        passed = call[1]
        assert passed is x, f"{call[0]} received a converted array for layout {layout}"
        assert passed.strides == x.strides


@pytest.mark.parametrize(
    "dtype,expected",
    [
        (np.float32, np.float64),
        (np.int32, np.float64),
        (np.int64, np.float64),
        (np.uint16, np.float64),
        (np.float16, np.float64),
        (np.complex64, np.complex128),
    ],
)
def test_other_numeric_dtypes_are_converted_once(recording_core, dtype, expected):
    rng = np.random.default_rng(0)
    x = (rng.uniform(-1, 1, (3, 400)) * 100).astype(dtype)
    if np.dtype(dtype).kind == "c":
        x = x + 1j * rng.uniform(-1, 1, (3, 400)).astype(dtype)
    ica.robustica(x)
    (_, passed, _) = recording_core.calls[0]
    assert passed.dtype == expected
    np.testing.assert_array_equal(passed, x.astype(expected))


def test_options_are_passed_normalised(recording_core):
    x = make_mixture(1, 3, 400).x
    ica.robustica(x, n_sources=np.int64(2), kurtsign=(1, -1), tol=1, max_iter=np.int32(5))
    options = recording_core.calls[0][2]
    assert options["n_sources"] == 2 and type(options["n_sources"]) is int
    assert options["kurtsign"].dtype == np.float64
    np.testing.assert_array_equal(options["kurtsign"], [1.0, -1.0])
    assert options["tol"] == 1.0 and type(options["tol"]) is float
    assert options["max_iter"] == 5 and type(options["max_iter"]) is int
    assert options["w_init"] is None and options["deflation"] == "orthogonalization"


def test_real_w_init_is_made_complex_for_complex_data(recording_core):
    x = make_mixture(1, 2, 400, complex_=True).x
    ica.robustica(x, w_init=np.eye(2))
    assert recording_core.calls[0][2]["w_init"].dtype == np.complex128


def test_results_are_wrapped_in_dataclasses(recording_core):
    result = ica.robustica(make_mixture(1, 3, 400).x)
    assert isinstance(result, ica.RobustICAResult)
    assert isinstance(result.whitening, ica.Whitening)
    assert result.n_iter.dtype == np.int64 and result.converged.dtype == bool


# ---------------------------------------------------------------------- behaviour of the core


@given(mixtures(large=5000))
def test_whitened_data_have_identity_covariance(mixture):
    whitening = ica.whiten(mixture.x)
    z = whitening.transform(mixture.x)
    np.testing.assert_allclose(z @ z.conj().T / z.shape[1], np.eye(z.shape[0]), atol=1e-10)
    assert np.all(np.diff(whitening.eigenvalues) <= 0)
    assert whitening.eigenvalues.dtype == np.float64


@pytest.mark.parametrize("complex_", [False, True])
def test_whitening_is_invariant_to_channel_permutation_up_to_sign(complex_):
    mixture = make_mixture(11, 5, 3000, complex_)
    permutation = np.array([3, 0, 4, 1, 2])
    z = ica.whiten(mixture.x).transform(mixture.x)
    z_perm = ica.whiten(mixture.x[permutation]).transform(mixture.x[permutation])
    for row, row_perm in zip(z, z_perm, strict=True):
        phase = np.vdot(row, row_perm) / np.vdot(row, row)
        assert abs(abs(phase) - 1) < 1e-9
        np.testing.assert_allclose(row_perm, phase * row, atol=1e-8)


@pytest.mark.parametrize("complex_", [False, True], ids=["real", "complex"])
@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_separates_sub_and_super_gaussian_sources(n, complex_):
    kinds = ("uniform", "laplace", "arcsine", "student5", "sine", "exponential")[:n]
    mixture = make_mixture(100 + n, n, 5000, complex_, kinds=kinds)
    result = ica.robustica(mixture.x)
    assert result.converged.all()
    assert amari_index(np.linalg.pinv(result.mixing) @ mixture.a) < 0.05


@pytest.mark.parametrize("deflation,dimred", [("orthogonalization", False), ("regression", False),
                                              ("regression", True)])  # fmt: skip
def test_every_deflation_separates(deflation, dimred):
    mixture = make_mixture(7, 4, 5000, kinds=("uniform", "laplace", "sine", "student5"))
    # With the published stopping rule the last source of regression without dimension
    # reduction is decided by a step along rounding noise (docs/algorithm.md, the reproducible
    # stop): its Amari index moves between 0.03 and 0.07 with the summation order. Separation
    # quality is a property of the algorithm, so measure it with the reproducible stop.
    result = ica.robustica(
        mixture.x, deflation=deflation, dimred=dimred, stop_on_small_gradient=True
    )
    assert amari_index(np.linalg.pinv(result.mixing) @ mixture.a) < 0.05


def test_kurtsign_minus_one_extracts_a_sub_gaussian_source_first():
    kinds = ("laplace", "student5", "uniform", "exponential")
    mixture = make_mixture(21, 4, 5000, kinds=kinds)
    result = ica.robustica(mixture.x, kurtsign=[-1, 0, 0, 0])
    assert result.kurtosis[0] < -1.0
    assert abs(np.corrcoef(result.sources[0], mixture.s[2])[0, 1]) > 0.99


@given(mixtures(large=3000))
def test_mixing_reproduces_centred_data(mixture):
    result = ica.robustica(mixture.x, tol=-1, max_iter=5)
    # the core computes in float64/complex128 whatever the input precision: compare in it too
    x = np.asarray(mixture.x, dtype=np.complex128 if np.iscomplexobj(mixture.x) else np.float64)
    xc = x - x.mean(axis=1, keepdims=True)
    np.testing.assert_allclose(result.mixing @ result.sources, xc, atol=1e-8 * np.abs(xc).max())


def test_convergence_warning_when_max_iter_is_reached():
    x = make_mixture(4, 3, 2000, kinds=("uniform", "laplace", "student5")).x
    with pytest.warns(ica.ConvergenceWarning, match=r"did not converge within max_iter=1"):
        result = ica.robustica(x, tol=1e-12, max_iter=1)
    assert not result.converged[0]


def test_no_warning_for_fixed_trajectories():
    x = make_mixture(4, 3, 2000, kinds=("uniform", "laplace", "student5")).x
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        result = ica.robustica(x, tol=-1, max_iter=4)
    assert result.n_iter.tolist() == [4, 4, 4]
    assert not result.converged.any()


def test_public_names():
    assert set(ica.__all__) >= {
        "robustica", "RobustICA", "RobustICAResult", "whiten", "Whitening", "ConvergenceWarning",
        "clear_buffer_cache",
    }  # fmt: skip
    assert issubclass(ica.ConvergenceWarning, UserWarning)
    assert effprof.robustica is ica.robustica
    assert effprof.Whitening is ica.Whitening


def test_data_at_a_tiny_scale_are_whitened_and_separated():
    # x * 1e-160 has a subnormal covariance (1e-320): the eigendecomposition is done on the
    # covariance scaled by a power of two and the eigenvalues scaled back (as LAPACK does for
    # the reference); the covariance itself is only as precise as subnormal numbers allow.
    from effprof import reference

    mixture = make_mixture(3, 3, 5000, kinds=("uniform", "laplace", "sine"))
    tiny = mixture.x * 1e-160
    whitening = ica.whiten(tiny)
    expected = ica.whiten(mixture.x).eigenvalues * 1e-320
    np.testing.assert_allclose(whitening.eigenvalues, expected, rtol=0.05)
    np.testing.assert_allclose(whitening.eigenvalues, reference.whiten(tiny).eigenvalues, rtol=0.05)
    result = ica.robustica(tiny, stop_on_small_gradient=True)
    assert amari_index(np.linalg.pinv(result.mixing) @ mixture.a) < 0.1


def test_small_scale_without_prewhitening_warns_and_the_relative_stop_separates():
    # The published thresholds are absolute (Q(μ)² > eps): at a 1e-6 scale every step candidate
    # is dropped and all sources "converge" in one iteration. That stays the default (it is the
    # reference's behaviour), with a warning; stop_on_small_gradient uses relative tests and
    # iterates exactly as at unit scale.
    from effprof import reference
    from effprof._validation import ScaleWarning

    mixture = make_mixture(5, 3, 5000, kinds=("uniform", "laplace", "sine"))
    small = mixture.x * 1e-6
    with pytest.warns(ScaleWarning, match="largest channel variance of X is 6.18e-12"):
        published = ica.robustica(small, prewhiten=False)
    assert published.n_iter.tolist() == reference.robustica(small, prewhiten=False).n_iter.tolist()
    assert issubclass(ScaleWarning, RuntimeWarning)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ica.robustica(mixture.x, prewhiten=False)  # unit scale: no warning
        relative = ica.robustica(small, prewhiten=False, stop_on_small_gradient=True)
    unit = ica.robustica(mixture.x, prewhiten=False, stop_on_small_gradient=True)
    assert relative.n_iter.tolist() == unit.n_iter.tolist() and relative.n_iter[0] > 1
    np.testing.assert_allclose(relative.sources * 1e6, unit.sources, rtol=1e-6, atol=1e-9)
    oracle = reference.robustica(small, prewhiten=False, stop_on_small_gradient=True)
    assert oracle.n_iter.tolist() == relative.n_iter.tolist()
    np.testing.assert_allclose(oracle.sources, relative.sources, rtol=1e-8, atol=1e-14)


def test_a_channel_in_other_units_is_not_called_constant():
    # A channel 1e6 times larger than the others: its variance ratio 1e-12 is below rcond, so the
    # published whitening finds the covariance singular and called channel 0 "constant". The
    # whitening of the channels scaled to unit variance is used then; data the published
    # whitening handles (1e4 here) give exactly the published results.
    from effprof import reference

    mixture = make_mixture(5, 3, 5000, kinds=("uniform", "laplace", "sine"))
    for scale in (1e4, 1e6, 1e9, 1e-7):
        x = mixture.x.copy()
        x[1] *= scale
        for mode in ("moments", "datapass"):
            result = ica.robustica(x, stop_on_small_gradient=True, mode=mode)
            unscaled_mixing = result.mixing / np.array([[1.0], [scale], [1.0]])
            assert amari_index(np.linalg.pinv(unscaled_mixing) @ mixture.a) < 0.05, (scale, mode)
        if scale == 1e4:
            oracle = reference.robustica(x, stop_on_small_gradient=True)
            np.testing.assert_allclose(result.sources, oracle.sources, rtol=1e-5, atol=1e-6)
        else:
            with pytest.raises(ValueError, match="singular"):
                reference.robustica(x)
    # genuinely dependent channels are still reported as such
    x = mixture.x.copy()
    x[2] = 3.0 * x[0]
    x[1] *= 1e6
    with pytest.raises(ValueError, match="duplicate|linearly dependent|singular"):
        ica.robustica(x)
    # a constant channel with rounding-level noise is still named constant
    x = mixture.x.copy()
    x[2] = 3.0 + 1e-12 * (np.arange(x.shape[1]) % 7)
    with pytest.raises(ValueError, match="channel 2 is constant"):
        ica.robustica(x)


def test_channels_tens_of_orders_apart_are_separated_or_refused_with_the_reason():
    # The fourth-order moment tensor cannot hold channels 1e100 apart (it used to return
    # unseparated sources): mode="auto" reads the data instead, mode="moments" says why not.
    mixture = make_mixture(5, 3, 5000, kinds=("uniform", "laplace", "sine"))
    x = mixture.x.copy()
    x[1] *= 1e100
    result = ica.robustica(x, stop_on_small_gradient=True)
    unscaled_mixing = result.mixing / np.array([[1.0], [1e100], [1.0]])
    assert amari_index(np.linalg.pinv(unscaled_mixing) @ mixture.a) < 0.05
    with pytest.raises(ValueError, match="dynamic range too large"):
        ica.robustica(x, mode="moments")
