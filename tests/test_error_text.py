"""One source of error text: the NumPy reference, the wrappers and the Rust core raise the same
message for the same problem (the Python validation takes its texts from the core)."""

from __future__ import annotations

import numpy as np
import pytest
from strategies import make_mixture

from effprof import _core, ica, reference


@pytest.fixture(scope="module")
def x():
    return make_mixture(3, 3, 2000).x


def _message(call):
    with pytest.raises((ValueError, TypeError)) as info:
        call()
    return str(info.value)


BAD_OPTIONS = [
    {"n_sources": 5},
    {"n_sources": 0},
    {"tol": float("nan")},
    {"tol": float("inf")},
    {"max_iter": 0},
    {"max_iter": 2**63},
    {"deflation": "deflate"},
    {"dimred": True},
    {"kurtsign": [1.0, 0.0]},
    {"kurtsign": [2.0, 0.0, 1.0]},
    {"w_init": np.eye(2)},
    {"w_init": np.full((3, 3), np.nan)},
    {"w_init": np.eye(3)[:, [0, 2, 2]] * [1, 1, 0]},
    {
        "w_init": np.triu(np.ones((3, 3)), 1) + np.diag([1, 1, 0]),
        "deflation": "regression",
        "dimred": True,
    },
]


@pytest.mark.parametrize("options", BAD_OPTIONS, ids=lambda o: ",".join(o))
def test_bad_options_give_one_message_everywhere(x, options):
    core = _message(lambda: _core.robustica(x, **options))
    assert _message(lambda: reference.robustica(x, **options)) == core
    assert _message(lambda: ica.robustica(x, **options)) == core


def test_bad_mode_and_whitening_options_give_one_message(x):
    core = _message(lambda: _core.robustica(x, mode="fast"))
    assert _message(lambda: ica.robustica(x, mode="fast")) == core
    for kwargs in ({"n_components": 4}, {"n_components": 0}, {"rcond": 1.5}, {"rcond": -1.0}):
        core = _message(lambda kwargs=kwargs: _core.whiten(x, **kwargs))
        assert _message(lambda kwargs=kwargs: reference.whiten(x, **kwargs)) == core
        assert _message(lambda kwargs=kwargs: ica.whiten(x, **kwargs)) == core


def test_bad_data_give_one_message_everywhere(x):
    bad = x.copy()
    bad[1, 1234] = np.inf
    constant = x.copy()
    constant[[0, 2]] = 2.5
    for data in (bad, constant):
        core = _message(lambda data=data: _core.robustica(data))
        assert _message(lambda data=data: reference.robustica(data)) == core
        assert _message(lambda data=data: _core.whiten(data)) == core
        assert _message(lambda data=data: reference.whiten(data)) == core


def test_error_messages_format_numbers_as_python_does():
    text = _core.error_message(
        "ill_conditioned", component=2, eigenvalue_ratio=1.234e-5, rcond=1e-10, rank=2
    )
    assert f"{1.234e-5:.3e}" in text and f"{1e-10:.1e}" in text
    assert "rcond=1e-07 " in _core.error_message("rcond", value=1e-7)
    with pytest.raises(KeyError):
        _core.error_message("no_such_error")


STREAM_SHARED_OPTIONS = [
    {"n_sources": 5},
    {"tol": float("nan")},
    {"max_iter": 0},
    {"max_iter": 2**63},
    {"deflation": "deflate"},
    {"kurtsign": [1.0, 0.0]},
    {"kurtsign": [2.0, 0.0, 1.0]},
]


@pytest.mark.parametrize("options", STREAM_SHARED_OPTIONS, ids=lambda o: ",".join(o))
def test_the_stream_checks_its_robustica_options_with_the_same_words(x, options):
    from effprof import StreamSeparator

    core = _message(lambda: _core.robustica(x, **options))
    assert _message(lambda: StreamSeparator(3, **options)) == core
