"""Every kind of bad input raises ValueError/TypeError naming the problem, in both the Rust-backed
``effprof.ica`` and the pure-NumPy ``effprof.reference`` (same helpers, same messages)."""

from __future__ import annotations

import datetime

import numpy as np
import pytest
from strategies import make_mixture

from effprof import ica, reference

IMPLEMENTATIONS = [pytest.param(ica, id="ica"), pytest.param(reference, id="reference")]


@pytest.fixture(params=IMPLEMENTATIONS)
def impl(request):
    return request.param


@pytest.fixture
def good():
    return make_mixture(0, 3, 400, kinds=("uniform", "laplace", "student5")).x


# --------------------------------------------------------------------------------- dtypes


@pytest.mark.parametrize(
    "values,dtype_name",
    [
        (np.ones((2, 10), dtype=bool), "bool"),
        (np.full((2, 10), "a"), "<U1"),
        (np.array([[object()] * 10] * 2, dtype=object), "object"),
        (np.full((2, 10), np.datetime64("2024-01-01")), "datetime64"),
        (np.full((2, 10), np.timedelta64(1, "s")), "timedelta64"),
    ],
    ids=["bool", "str", "object", "datetime", "timedelta"],
)
@pytest.mark.parametrize("function", ["robustica", "whiten"])
def test_non_numeric_dtype_is_a_type_error_naming_the_dtype(impl, function, values, dtype_name):
    with pytest.raises(TypeError, match=rf"dtype {dtype_name}"):
        getattr(impl, function)(values)


def test_python_objects_that_are_not_arrays(impl):
    with pytest.raises(TypeError, match="dtype"):
        impl.robustica([[datetime.date(2020, 1, 1)] * 5] * 2)


# --------------------------------------------------------------------------------- shapes


@pytest.mark.parametrize("function", ["robustica", "whiten"])
def test_one_dimensional_input_names_the_expected_shape(impl, function):
    with pytest.raises(ValueError, match=r"shape \(channels, samples\).*np\.newaxis"):
        getattr(impl, function)(np.arange(100.0))


@pytest.mark.parametrize("function", ["robustica", "whiten"])
def test_three_dimensional_input_names_the_expected_shape(impl, function):
    with pytest.raises(ValueError, match=r"3 dimension.*\(channels, samples\)"):
        getattr(impl, function)(np.zeros((2, 3, 100)))


@pytest.mark.parametrize("function", ["robustica", "whiten"])
def test_too_few_samples(impl, function):
    x = np.random.default_rng(0).standard_normal((5, 5))
    with pytest.raises(ValueError, match=r"too few samples.*5 channels and 5 samples.*X\.T"):
        getattr(impl, function)(x)


def test_samples_by_channels_orientation_is_diagnosed(impl, good):
    with pytest.raises(ValueError, match=r"too few samples.*pass X\.T"):
        impl.robustica(good.T)


def test_empty_input(impl):
    with pytest.raises(ValueError, match="empty"):
        impl.robustica(np.zeros((0, 10)))


# ---------------------------------------------------------------------------------- values


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("function", ["robustica", "whiten"])
def test_non_finite_value_names_channel_and_sample(impl, function, good, bad):
    x = good.copy()
    x[2, 137] = bad
    with pytest.raises(ValueError, match=r"non-finite.*channel 2, sample 137"):
        getattr(impl, function)(x)


def test_non_finite_imaginary_part_is_found(impl):
    x = make_mixture(1, 2, 300, complex_=True).x
    x[1, 42] = complex(1.0, np.nan)
    with pytest.raises(ValueError, match=r"channel 1, sample 42"):
        impl.robustica(x)


@pytest.mark.parametrize("prewhiten", [True, False])
def test_constant_channel_is_named(impl, good, prewhiten):
    x = good.copy()
    x[1] = 3.5
    with pytest.raises(ValueError, match=r"channel 1 is constant"):
        impl.robustica(x, prewhiten=prewhiten)
    with pytest.raises(ValueError, match=r"channel 1 is constant"):
        impl.whiten(x)


def test_duplicate_channels_are_named(impl, good):
    x = np.vstack([good, good[0]])  # channel 3 copies channel 0
    with pytest.raises(ValueError, match=r"channels 0 and 3 are duplicates.*n_components=3"):
        impl.whiten(x)
    with pytest.raises(ValueError, match=r"channels 0 and 3 are duplicates"):
        impl.robustica(x)


def test_scaled_copy_is_a_duplicate(impl, good):
    x = np.vstack([good, -2.0 * good[1]])
    with pytest.raises(ValueError, match=r"channels 1 and 3 .*linearly dependent"):
        impl.robustica(x)


def test_linear_dependence_without_a_duplicate_suggests_n_components(impl, good):
    x = np.vstack([good, good[0] + good[1] + good[2]])
    with pytest.raises(ValueError, match=r"singular.*rank 3.*n_components=3"):
        impl.whiten(x)
    # reducing to the rank works
    assert impl.whiten(x, 3).matrix.shape == (3, 4)


# --------------------------------------------------------------------------------- options


@pytest.mark.parametrize("n_sources", [0, 4, -1])
def test_n_sources_out_of_range(impl, good, n_sources):
    with pytest.raises(ValueError, match=rf"n_sources={n_sources} is out of range.*\(3\)"):
        impl.robustica(good, n_sources=n_sources)


@pytest.mark.parametrize("n_sources", [2.0, "2", True])
def test_n_sources_must_be_an_integer(impl, good, n_sources):
    with pytest.raises(TypeError, match="n_sources must be an integer"):
        impl.robustica(good, n_sources=n_sources)


@pytest.mark.parametrize("n_components", [0, 4])
def test_whiten_n_components_out_of_range(impl, good, n_components):
    with pytest.raises(ValueError, match=rf"n_components={n_components} is out of range"):
        impl.whiten(good, n_components)


@pytest.mark.parametrize("rcond", [-1e-3, 1.0, np.nan])
def test_whiten_rcond_out_of_range(impl, good, rcond):
    with pytest.raises(ValueError, match="rcond"):
        impl.whiten(good, rcond=rcond)


def test_kurtsign_wrong_length(impl, good):
    with pytest.raises(ValueError, match=r"kurtsign must have one entry per source, length 3"):
        impl.robustica(good, kurtsign=[1, -1])


def test_kurtsign_wrong_length_with_n_sources(impl, good):
    with pytest.raises(ValueError, match=r"length 2"):
        impl.robustica(good, n_sources=2, kurtsign=[1, -1, 0])


def test_kurtsign_scalar_is_rejected(impl, good):
    with pytest.raises(ValueError, match=r"one entry per source"):
        impl.robustica(good, kurtsign=1)


@pytest.mark.parametrize("values", [[2, 0, 0], [0.5, 0, 0], [np.nan, 0, 0]])
def test_kurtsign_values(impl, good, values):
    with pytest.raises(ValueError, match=r"kurtsign values must be -1.*\+1.*0"):
        impl.robustica(good, kurtsign=values)


def test_kurtsign_non_numeric(impl, good):
    with pytest.raises(TypeError, match="kurtsign"):
        impl.robustica(good, kurtsign=["+", "-", "0"])


def test_w_init_wrong_shape(impl, good):
    with pytest.raises(ValueError, match=r"w_init must have shape.*\(2, 2\).*got shape \(3, 3\)"):
        impl.robustica(good, n_sources=2, w_init=np.eye(3))


def test_w_init_shape_without_prewhitening_uses_channel_count(impl, good):
    with pytest.raises(ValueError, match=r"\(3, 2\)"):
        impl.robustica(good, n_sources=2, prewhiten=False, w_init=np.eye(2))
    # the right shape works
    result = impl.robustica(good, n_sources=2, prewhiten=False, w_init=np.eye(3, 2))
    assert result.extracting.shape == (3, 2)


def test_w_init_wrong_dtype(impl, good):
    with pytest.raises(TypeError, match="w_init must be a real or complex array"):
        impl.robustica(good, w_init=np.full((3, 3), "x"))


def test_complex_w_init_for_real_data(impl, good):
    with pytest.raises(TypeError, match="w_init is complex but X is real"):
        impl.robustica(good, w_init=np.eye(3) * (1 + 1j))


def test_w_init_zero_column(impl, good):
    w_init = np.eye(3)
    w_init[:, 1] = 0
    with pytest.raises(ValueError, match="w_init column 1 is zero"):
        impl.robustica(good, w_init=w_init)


def test_w_init_zero_used_part_with_dimension_reduction(impl, good):
    w_init = np.ones((3, 3))
    w_init[2:, 2] = 0  # source 2 only uses entries 2.. of its column
    with pytest.raises(ValueError, match=r"entries 2\.\. of column 2 is zero"):
        impl.robustica(good, deflation="regression", dimred=True, w_init=w_init)


def test_w_init_non_finite(impl, good):
    w_init = np.eye(3)
    w_init[0, 0] = np.nan
    with pytest.raises(ValueError, match="w_init contains NaN or inf"):
        impl.robustica(good, w_init=w_init)


@pytest.mark.parametrize("name", ["deflate", "Orthogonalization", "ortho", ""])
def test_unknown_deflation(impl, good, name):
    with pytest.raises(ValueError, match=r"unknown deflation.*'orthogonalization' or 'regression'"):
        impl.robustica(good, deflation=name)


def test_deflation_must_be_a_string(impl, good):
    with pytest.raises(TypeError, match="deflation must be a string"):
        impl.robustica(good, deflation=1)


def test_dimred_without_regression_is_an_error(impl, good):
    with pytest.raises(ValueError, match=r"dimred=True .* deflation='regression'"):
        impl.robustica(good, dimred=True)


@pytest.mark.parametrize("option", ["prewhiten", "dimred", "stop_on_small_gradient"])
def test_flags_must_be_booleans(impl, good, option):
    with pytest.raises(TypeError, match=rf"{option} must be True or False"):
        impl.robustica(good, **{option: "yes"})


@pytest.mark.parametrize("tol", [np.nan, np.inf])
def test_tol_must_be_finite(impl, good, tol):
    with pytest.raises(ValueError, match=r"tol=.* must be finite"):
        impl.robustica(good, tol=tol)


@pytest.mark.parametrize("tol", ["1e-3", None, True])
def test_tol_must_be_a_number(impl, good, tol):
    with pytest.raises(TypeError, match="tol must be a real number"):
        impl.robustica(good, tol=tol)


@pytest.mark.parametrize("max_iter", [0, -5])
def test_max_iter_must_be_positive(impl, good, max_iter):
    with pytest.raises(ValueError, match=rf"max_iter={max_iter} must be at least 1"):
        impl.robustica(good, max_iter=max_iter)


@pytest.mark.parametrize("max_iter", [10.0, "10", None])
def test_max_iter_must_be_an_integer(impl, good, max_iter):
    with pytest.raises(TypeError, match="max_iter must be an integer"):
        impl.robustica(good, max_iter=max_iter)


def test_options_are_keyword_only(impl, good):
    with pytest.raises(TypeError):
        impl.robustica(good, 2)


# ------------------------------------------------------------------ input changed during a call


def test_input_changed_by_another_thread_during_the_call_is_an_error():
    # The core reads x without the GIL. With the moment tensor, x is read once for the
    # statistics and once more for the sources: a NaN written in between used to give NaN
    # sources without an error.
    import threading
    import time

    x = np.ascontiguousarray(make_mixture(1, 3, 20000).x)
    options = {"mode": "moments", "tol": -1.0, "max_iter": 20000}
    start = time.perf_counter()
    ica.robustica(x.copy(), **options)
    duration = time.perf_counter() - start
    detected = 0
    for _ in range(5):
        data = x.copy()
        timer = threading.Timer(0.5 * duration, lambda data=data: data.__setitem__((1, 7), np.nan))
        timer.start()
        try:
            result = ica.robustica(data, **options)
        except ValueError as error:
            message = str(error)
            # too early: the first pass finds it; in between: the sources' check does
            assert "changed during the call" in message or "non-finite value" in message
            detected += "changed during the call" in message
        else:
            assert np.isfinite(result.sources).all()  # the NaN came after the sources
        finally:
            timer.join()
        if detected:
            break
    assert detected, "the mutation never landed between the two passes; raise max_iter"


@pytest.mark.parametrize("value", [2**63, 2**64, -(2**63) - 1, 10**40])
def test_integer_options_beyond_64_bits_are_value_errors_naming_the_option(value):
    # pyo3 raised a bare OverflowError ("Python int too large to convert to C long")
    import effprof
    from effprof import _core

    x = make_mixture(0, 3, 500).x
    calls = {
        "max_iter": [
            lambda: effprof.robustica(x, max_iter=value),
            lambda: _core.robustica(x, max_iter=value),
            lambda: effprof.RobustICA(max_iter=value).fit(x.T),
            lambda: effprof.StreamSeparator(3, max_iter=value),
        ],
        "n_sources": [
            lambda: _core.robustica(x, n_sources=value),
            lambda: effprof.robustica(x, n_sources=value),
            lambda: effprof.StreamSeparator(3, n_sources=value),
        ],
        "n_components": [
            lambda: _core.whiten(x, value),
            lambda: effprof.RobustICA(n_components=value).fit(x.T),
        ],
        "n_channels": [lambda: effprof.StreamSeparator(value)],
        "update_every": [lambda: effprof.StreamSeparator(3, update_every=value)],
        "window": [lambda: effprof.StreamSeparator(3, window=value)],
    }
    for name, group in calls.items():
        for call in group:
            with pytest.raises(ValueError, match=rf"{name}={value} .*(at most|between)"):
                call()


def test_a_stream_window_of_too_many_blocks_is_refused_before_allocating():
    import effprof

    with pytest.raises(ValueError, match="at most 65536 are kept"):
        effprof.StreamSeparator(3, window=2**40, update_every=1024)
